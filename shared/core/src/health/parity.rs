//! The parity test between the two triads: which unit a plausible fault (a bias or
//! scale-factor step) is in.
//!
//! # The signatures
//!
//! Each triad, compensated with the estimate, gives the body's rotation over an interval
//! (`attitude::body_increment_from_a`, `body_increment_from_b`). Summed over a window of
//! samples, their difference `r = sum (dtheta_A - dtheta_B)` is noise while both units match
//! their estimated errors: the body motion cancels, and the platforms' own turns cancel
//! exactly (each is the encoder's end angle minus its start angle). An error the estimate
//! does not hold reaches `r` through the unit's own platform rotation (model.md, equation 1):
//!
//! * a step `d_eps_A` in IMU A's bias adds `sum C_pA^b(phi_A) dt * d_eps_A`, and a step
//!   `d_k` in its scale factors `sum C_pA^b(phi_A) diag(J_A) dt * d_k`: A's errors turn with
//!   platform A, about the body's y axis;
//! * the same steps in IMU B subtract `sum C_delta^T R_x(phi_B)^T dt * d_eps_B` (and
//!   `... diag(J_B) ... d_k`): B's errors turn with platform B, about the body's x axis.
//!
//! Over several windows the platforms turn, and the two hypotheses predict different
//! sequences of `r`: each is fitted by least squares to the windows (three biases, or three
//! scale factors), and the one whose fit leaves a residual consistent with the noise, while
//! the other's is at least 100 times less likely, is the faulty unit.
//!
//! # The test
//!
//! * **Onset**: one window beyond chance (chi-square, 3 degrees of freedom, 1 in 1000). The
//!   windows from it on are compensated with the reference estimate from before it.
//! * **Noise**: the gyros' over the window, the encoders' at its two ends (smoothed: a
//!   quadratic fitted to the readings either side, [`super::boundary`], which cuts a
//!   boundary's noise about five times), and the reference estimate's own uncertainty,
//!   propagated through the columns of F; consecutive windows share a boundary's noise.
//! * **Looks**: the first at [`WINDOWS`] windows from the onset, then one per window up to
//!   [`MAX_WINDOWS`]; each hypothesis may last any number of windows from the onset (the
//!   fault may have ended). At each look, first the null: the windows since the onset
//!   together within chance (chi-square at 99 %, three degrees of freedom per window) end
//!   the test as a chance onset. Then the verdict is the first look that isolates, else
//!   "not isolated" at the last.
//!
//! Early in a run the reference estimate's uncertainty is as large as the noise (50 deg/h
//! on each bias at 8 s of the default scenario): much of one unit's step can then pass for
//! an error of the estimate plus a step of the other unit. Before the boundaries were
//! smoothed, IMU A's 200 deg/h step at 8 s was "not isolated" for that reason (fit residuals
//! 7.7 against 11.8); it is now isolated at 99.4 %.
//!
//! # Where it cannot tell them apart
//!
//! A step along a unit's own rotation axis (IMU A's y, IMU B's x) does not turn: it reaches
//! `r` as a constant along that body axis. The other unit explains a constant along its
//! rotation axis's normal plane only where its platform does not turn over the windows: near
//! the ends of the modulation's travel, or with its motor stalled. Then both fits pass or
//! both fail, the margin between them is small, and the verdict is "not isolated", never a
//! guess. The same holds when the body's rate is too small for a scale step to show.

use super::Unit;
use super::boundary::BoundarySmoother;
use crate::analysis::chi_square::chi_square_quantile;
use crate::attitude::{body_increment_from_a, body_increment_from_b};
use crate::filter::FilterSettings;
use crate::frames::{Mat3, Vec3, body_to_platform_a, mounting_delta, rotation_x};
use crate::sample::SensorSample;
use crate::state::{ERROR_STATE_COUNT, GyroErrors, StateMatrix};
use nalgebra::{SMatrix, SVector};

/// Windows from the onset on at the first look: the hypotheses are fitted from then on.
pub const WINDOWS: usize = 4;
/// Windows from the onset on at the last look. A test that has not isolated the fault
/// goes on gathering windows up to this many: each adds the platforms' further turn while
/// the fault lasts, and, once it has ended, windows free of it that pin down the reference
/// estimate's own error (which the filter's covariance alone leaves wide early in a run).
pub const MAX_WINDOWS: usize = 8;
/// Unknowns per hypothesis: three bias steps, or three scale-factor steps.
const UNKNOWNS: usize = 3;
/// Columns of a unit's signature: its three scale-factor steps, then its three biases.
const SIGNATURE: usize = 6;
const ROWS: usize = 3 * MAX_WINDOWS;

type Regressor = SMatrix<f64, 3, SIGNATURE>;
type Sensitivity = SMatrix<f64, 3, ERROR_STATE_COUNT>;
pub type ErrorCovariance = SMatrix<f64, ERROR_STATE_COUNT, ERROR_STATE_COUNT>;

/// The test's thresholds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParitySettings {
    /// Length of a window, s (its samples follow from the sample rate).
    pub window_s: f64,
    /// The encoder readings either side of a window's boundary that its smoothed angles
    /// are fitted to, s ([`BoundarySmoother`]).
    pub boundary_half_width_s: f64,
    /// A hypothesis's fit residual is consistent with the noise at or below this quantile
    /// of its chi-square (the degrees of freedom: the rows fitted less three).
    pub consistent_probability: f64,
    /// How much worse the other hypothesis must fit (log-likelihood ratio times two: 9.2
    /// is 100 to 1).
    pub margin: f64,
}

impl Default for ParitySettings {
    fn default() -> Self {
        ParitySettings {
            window_s: 0.5,
            boundary_half_width_s: 0.025,
            consistent_probability: 0.99,
            margin: 9.21,
        }
    }
}

/// What a window's end found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParityVerdict {
    /// The units agree.
    Agree { statistic: f64 },
    /// A window disagreed: the next ones decide.
    Suspect { statistic: f64 },
    /// They disagree and the fault's signature is this unit's.
    Isolated {
        unit: Unit,
        /// The posterior probability of `unit` between the two hypotheses.
        confidence: f64,
        statistic: f64,
        fit_a: f64,
        fit_b: f64,
    },
    /// They disagree and the signatures do not tell which.
    NotIsolated {
        statistic: f64,
        fit_a: f64,
        fit_b: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Window {
    r: Vec3,
    /// How `r` moves with each of the 25 error states' estimate errors: the estimate's own
    /// uncertainty is part of what `r` may show while both units are healthy.
    sensitivity: Sensitivity,
    m_a: Regressor,
    m_b: Regressor,
    /// The gyros' noise variance in each component of `r`, rad^2.
    variance: Vec3,
    /// The encoders' at the window's start and end: B's turn is in `r`'s x, A's in its y.
    start_variance: Vec3,
    end_variance: Vec3,
    /// Whether the window starts where the one before it ended: the two share that
    /// boundary's encoder angles, and so their noise.
    continues: bool,
    samples: usize,
}

impl Window {
    fn empty() -> Window {
        Window {
            r: Vec3::zeros(),
            sensitivity: Sensitivity::zeros(),
            m_a: Regressor::zeros(),
            m_b: Regressor::zeros(),
            variance: Vec3::zeros(),
            start_variance: Vec3::zeros(),
            end_variance: Vec3::zeros(),
            continues: false,
            samples: 0,
        }
    }

    /// The noise variance of each component of `r`, rad^2.
    fn total_variance(&self) -> Vec3 {
        self.variance + self.start_variance + self.end_variance
    }
}

/// The test's memory: the window under way, the last complete ones, the estimate they are
/// compensated with.
#[derive(Debug, Clone)]
pub struct ParityMonitor {
    settings: ParitySettings,
    /// Samples per window: `settings.window_s` at the filter's sample period.
    window_samples: usize,
    /// Both units' gyro noise per sample, as an angle, rad^2.
    gyro_variance_rad2: f64,
    encoder_variance_rad2: f64,
    current: Window,
    /// A window that has reached its length, waiting for the readings after its end that
    /// smooth the boundary's encoder angles; then closed.
    pending: Option<Window>,
    smoother: BoundarySmoother,
    /// The windows from the onset on, in order.
    done: [Window; MAX_WINDOWS],
    done_count: usize,
    /// Since a window that disagreed: the windows from it on are being gathered.
    suspect: bool,
    previous: Option<SensorSample>,
    /// The estimate the windows are compensated with: the one at the end of the last
    /// window that agreed (an estimate that has begun to follow a fault is not used).
    reference: Option<GyroErrors>,
    candidate: Option<GyroErrors>,
    /// The error states' covariance that goes with `reference` and `candidate`.
    reference_p: ErrorCovariance,
    candidate_p: ErrorCovariance,
}

impl ParityMonitor {
    pub fn new(filter: &FilterSettings, settings: ParitySettings) -> ParityMonitor {
        let dt = filter.sample_period_s;
        ParityMonitor {
            settings,
            window_samples: ((settings.window_s / dt).round() as usize).max(1),
            gyro_variance_rad2: 2.0 * (filter.gyro_sigma_rad_s * dt).powi(2),
            encoder_variance_rad2: filter.encoder_variance_rad2,
            current: Window::empty(),
            pending: None,
            smoother: BoundarySmoother::new((settings.boundary_half_width_s / dt).round() as usize),
            done: [Window::empty(); MAX_WINDOWS],
            done_count: 0,
            suspect: false,
            previous: None,
            reference: None,
            candidate: None,
            reference_p: ErrorCovariance::zeros(),
            candidate_p: ErrorCovariance::zeros(),
        }
    }

    /// Starts over: after a gap, or once a verdict has been acted on; windows are then
    /// compensated with `estimate`.
    pub fn restart(&mut self) {
        self.gap();
        self.done_count = 0;
        self.suspect = false;
        self.previous = None;
        self.reference = None;
        self.candidate = None;
    }

    /// Whether a window has disagreed and the windows after it are being gathered.
    pub fn is_suspect(&self) -> bool {
        self.suspect
    }

    /// The estimate the windows since the last agreement were compensated with, and its
    /// error states' covariance: the last one before a fault's onset.
    pub fn reference(&self) -> Option<(GyroErrors, ErrorCovariance)> {
        self.reference.map(|r| (r, self.reference_p))
    }

    /// A sample whose devices the checks flagged: the window under way is dropped, and one
    /// waiting for its boundary.
    pub fn gap(&mut self) {
        self.current = Window::empty();
        self.pending = None;
        self.smoother.clear();
        self.previous = None;
    }

    /// Adds one usable sample; at a window's end, the verdict. `estimate` and `p` are the
    /// filter's after this sample.
    pub fn push(
        &mut self,
        sample: &SensorSample,
        estimate: &GyroErrors,
        covariance: &StateMatrix,
    ) -> Option<ParityVerdict> {
        if self.reference.is_none() {
            self.reference = Some(*estimate);
            self.reference_p = error_block(covariance);
        }
        let reference = self.reference.expect("just set");
        let p = self.previous.replace(*sample)?;
        let dt = sample.time_s - p.time_s;
        let a = body_increment_from_a(
            &sample.gyro_a_rad_s,
            p.encoder_a_rad,
            sample.encoder_a_rad,
            dt,
            &reference,
        );
        let b = body_increment_from_b(
            &sample.gyro_b_rad_s,
            p.encoder_b_rad,
            sample.encoder_b_rad,
            dt,
            &reference,
        );
        let (Some(a), Some(b)) = (a, b) else {
            self.gap();
            return None;
        };
        self.smoother
            .push(sample.time_s, sample.encoder_a_rad, sample.encoder_b_rad);
        let single_reading = self.boundary_variance(1.0);
        let w = &mut self.current;
        if w.samples == 0 && !w.continues {
            // A window after a gap starts at a single reading of each encoder.
            w.start_variance = single_reading;
        }
        w.r += a - b;
        w.variance += Vec3::repeat(self.gyro_variance_rad2);
        let c_a = body_to_platform_a(0.5 * (p.encoder_a_rad + sample.encoder_a_rad)).transpose();
        let c_b = mounting_delta(reference.delta_rad).transpose()
            * rotation_x(0.5 * (p.encoder_b_rad + sample.encoder_b_rad)).transpose();
        add_signature(&mut w.m_a, &c_a, &sample.gyro_a_rad_s, dt);
        add_signature(&mut w.m_b, &(-c_b), &sample.gyro_b_rad_s, dt);
        add_sensitivity(&mut w.sensitivity, &c_a, &c_b, sample, &b, dt);
        w.samples += 1;
        let verdict = self.settle_boundary(&reference, estimate, covariance);
        if self.current.samples >= self.window_samples {
            let ended = std::mem::replace(&mut self.current, Window::empty());
            self.current.continues = true;
            match self.pending.replace(ended) {
                // No readings after it to wait for (no smoothing): closed at once.
                None if self.smoother.half_width() == 0 => {
                    return self.settle_boundary(&reference, estimate, covariance);
                }
                None => {}
                Some(_) => unreachable!("a window waits at most its half width"),
            }
        }
        verdict
    }

    /// The encoder variance of a boundary, as `r` holds it: B's in x, A's in y.
    fn boundary_variance(&self, factor: f64) -> Vec3 {
        Vec3::new(1.0, 1.0, 0.0) * (factor * self.encoder_variance_rad2)
    }

    /// Closes the pending window once the readings after its end are here: its end angles,
    /// which the window under way starts from, are replaced by the smoothed ones.
    fn settle_boundary(
        &mut self,
        reference: &GyroErrors,
        estimate: &GyroErrors,
        covariance: &StateMatrix,
    ) -> Option<ParityVerdict> {
        if self.pending.is_none() || self.current.samples < self.smoother.half_width() {
            return None;
        }
        let smoothed = self.smoother.middle();
        let variance = self.boundary_variance(smoothed.map_or(1.0, |s| s.variance_factor));
        let pending = self.pending.as_mut().expect("checked above");
        if let Some(s) = smoothed {
            // In `r = dtheta_A - dtheta_B`, A's turn enters as `-e_y`, B's as
            // `+C_delta^T e_x` (attitude::body_increment_from_a, _from_b).
            let b_axis = mounting_delta(reference.delta_rad).transpose() * Vec3::x();
            let correction = b_axis * s.correction_b_rad - Vec3::y() * s.correction_a_rad;
            pending.r += correction;
            self.current.r -= correction;
        }
        pending.end_variance = variance;
        self.current.start_variance = variance;
        let pending = self.pending.take().expect("checked above");
        Some(self.close_window(pending, *estimate, covariance))
    }

    fn close_window(
        &mut self,
        window: Window,
        estimate: GyroErrors,
        p: &StateMatrix,
    ) -> ParityVerdict {
        let newest = self.window_statistic(&window);
        if !self.suspect {
            // One window alone beyond chance (chi-square, 3 degrees of freedom, 1 in 1000)
            // is a fault's onset: the windows from it on are fitted, with the reference
            // from before it.
            if newest > chi_square_quantile(3.0, 0.999) {
                self.suspect = true;
                self.done[0] = window;
                self.done_count = 1;
                return ParityVerdict::Suspect { statistic: newest };
            }
            // The estimate at the end of a window that agreed becomes the next windows'
            // reference one window late, so that an estimate that has begun to follow a
            // fault not yet seen is not taken.
            if let Some(candidate) = self.candidate.replace(estimate) {
                self.reference = Some(candidate);
                self.reference_p = self.candidate_p;
            }
            self.candidate_p = error_block(p);
            return ParityVerdict::Agree { statistic: newest };
        }
        self.done[self.done_count] = window;
        self.done_count += 1;
        if self.done_count < WINDOWS {
            return ParityVerdict::Suspect { statistic: newest };
        }
        let verdict = self.decide();
        if !matches!(verdict, ParityVerdict::Suspect { .. }) {
            self.suspect = false;
            self.done_count = 0;
            self.candidate = None;
        }
        verdict
    }

    /// The verdict on the windows since the onset: Suspect while more windows may still
    /// tell the units apart.
    fn decide(&self) -> ParityVerdict {
        let Some((r, whiten)) = self.whitened() else {
            return ParityVerdict::NotIsolated {
                statistic: f64::NAN,
                fit_a: f64::NAN,
                fit_b: f64::NAN,
            };
        };
        let statistic = r.norm_squared();
        let rows = 3 * self.done_count;
        // The windows since the onset together within chance (99 %): a false alarm. Asked at
        // every look, not only the first: a chance onset (one window in a thousand, seven an
        // hour at 0.5 s) that the next windows do not bear out is dropped once they outweigh
        // it, instead of ending "not isolated" when both units fit the noise equally well
        // (issue 26: 30 such alarms in 10 clean flight hours when only the first look asked).
        if statistic <= chi_square_quantile(rows as f64, 0.99) {
            return ParityVerdict::Agree { statistic };
        }
        // Each unit's best fit over its hypotheses: a bias step or a scale step, present
        // from the onset to the end of any window since (the fault may have ended).
        let best_of = |signature: fn(&Window) -> &Regressor| {
            // The whitened signature of a fault lasting `n + 1` windows is that of one
            // lasting `n` plus the whitening's columns of window `n` times its signature.
            let mut m = SMatrix::<f64, ROWS, SIGNATURE>::zeros();
            let mut best = f64::INFINITY;
            for (n, w) in self.done[..self.done_count].iter().enumerate() {
                m += whiten.fixed_columns::<3>(3 * n) * signature(w);
                let scale = fit(&r, &m.fixed_columns::<UNKNOWNS>(0).into_owned());
                let bias = fit(&r, &m.fixed_columns::<UNKNOWNS>(UNKNOWNS).into_owned());
                best = best.min(scale).min(bias);
            }
            best
        };
        let fit_a = best_of(|w| &w.m_a);
        let fit_b = best_of(|w| &w.m_b);
        let s = self.settings;
        let consistent = chi_square_quantile((rows - UNKNOWNS) as f64, s.consistent_probability);
        let (unit, best, worst) = if fit_a <= fit_b {
            (Unit::ImuA, fit_a, fit_b)
        } else {
            (Unit::ImuB, fit_b, fit_a)
        };
        if best <= consistent && worst - best >= s.margin {
            ParityVerdict::Isolated {
                unit,
                confidence: 1.0 / (1.0 + (-(worst - best) / 2.0).exp()),
                statistic,
                fit_a,
                fit_b,
            }
        } else if self.done_count < MAX_WINDOWS {
            ParityVerdict::Suspect { statistic }
        } else {
            ParityVerdict::NotIsolated {
                statistic,
                fit_a,
                fit_b,
            }
        }
    }

    /// The windows' `r` stacked and whitened, and the whitening: the inverse Cholesky
    /// factor of their covariance (each window's noise, plus the reference estimate's
    /// uncertainty, which all windows share). Rows past the windows gathered are zero with
    /// unit variance, which no fit uses.
    fn whitened(&self) -> Option<(SVector<f64, ROWS>, SMatrix<f64, ROWS, ROWS>)> {
        let mut r = SVector::<f64, ROWS>::zeros();
        let mut j = SMatrix::<f64, ROWS, ERROR_STATE_COUNT>::zeros();
        let mut cov = SMatrix::<f64, ROWS, ROWS>::identity();
        let done = &self.done[..self.done_count];
        for (n, w) in done.iter().enumerate() {
            let variance = w.total_variance();
            for i in 0..3 {
                r[3 * n + i] = w.r[i];
                j.set_row(3 * n + i, &w.sensitivity.row(i));
                cov[(3 * n + i, 3 * n + i)] = variance[i];
            }
            // A boundary two windows share: its angle ends one window's turn and starts
            // the next one's, with opposite signs.
            if n > 0 && w.continues {
                for i in 0..2 {
                    let shared = -w.start_variance[i];
                    cov[(3 * (n - 1) + i, 3 * n + i)] = shared;
                    cov[(3 * n + i, 3 * (n - 1) + i)] = shared;
                }
            }
        }
        let estimate_part = j * self.reference_p * j.transpose();
        cov += estimate_part;
        let l = cov.cholesky()?;
        let whiten = l.l().try_inverse()?;
        Some((whiten * r, whiten))
    }

    /// A window's own whitened sum of squares.
    fn window_statistic(&self, w: &Window) -> f64 {
        let mut cov = w.sensitivity * self.reference_p * w.sensitivity.transpose();
        let variance = w.total_variance();
        for i in 0..3 {
            cov[(i, i)] += variance[i];
        }
        cov.cholesky()
            .map_or(f64::INFINITY, |c| w.r.dot(&c.solve(&w.r)))
    }
}

/// The residual sum of squares of the best least-squares fit of a whitened signature `m`
/// to the whitened windows `r`.
fn fit(r: &SVector<f64, ROWS>, m: &SMatrix<f64, ROWS, UNKNOWNS>) -> f64 {
    // Columns scaled to unit norm, so that bias columns (dt) and scale-factor columns
    // (a rate times dt) weigh alike; a column that is all but zero (a rate near zero) is
    // left out rather than fitted to noise.
    let mut normalised = *m;
    for mut col in normalised.column_iter_mut() {
        let norm = col.norm();
        if norm > 1e-9 {
            col /= norm;
        } else {
            col.fill(0.0);
        }
    }
    // Through the 3 x 3 normal equations (the decision runs on the sample path): a
    // singular value of the columns below 1e-6 is one of theirs below 1e-12.
    let gram = normalised.transpose() * normalised;
    let projection = normalised.transpose() * r;
    match gram.svd(true, true).solve(&projection, 1e-12) {
        Ok(solution) => (r - normalised * solution).norm_squared(),
        Err(_) => f64::INFINITY,
    }
}

fn error_block(p: &StateMatrix) -> ErrorCovariance {
    p.fixed_view::<ERROR_STATE_COUNT, ERROR_STATE_COUNT>(2, 2)
        .into_owned()
}

/// Adds one interval to the window's sensitivity to the estimate's errors: `r` is
/// `dtheta_A - dtheta_B`, each compensated as `C (J - C_err J - eps) dt`, so an error `e`
/// in A's estimate moves `r` by `-C_pA^b (J_A^T kron E, E) dt e`, one in B's by
/// `+C_pB^b (J_B^T kron E, E) dt e`, and one in delta by `-[-dtheta_By, dtheta_Bx, 0]`
/// (model.md, section 4: the columns of F).
fn add_sensitivity(
    j: &mut Sensitivity,
    c_a: &Mat3,
    c_b: &Mat3,
    s: &SensorSample,
    increment_b: &Vec3,
    dt: f64,
) {
    for col in 0..3 {
        for row in 0..3 {
            let mut a = j.column_mut(3 * col + row);
            a -= c_a.column(row) * (s.gyro_a_rad_s[col] * dt);
            let mut b = j.column_mut(12 + 3 * col + row);
            b += c_b.column(row) * (s.gyro_b_rad_s[col] * dt);
        }
        let mut bias_a = j.column_mut(9 + col);
        bias_a -= c_a.column(col) * dt;
        let mut bias_b = j.column_mut(21 + col);
        bias_b += c_b.column(col) * dt;
    }
    j[(0, 24)] += increment_b.y;
    j[(1, 24)] -= increment_b.x;
}

/// Adds one interval's columns: three for a bias step, three for a scale-factor step.
fn add_signature(m: &mut Regressor, to_body: &Mat3, reading: &Vec3, dt: f64) {
    for i in 0..3 {
        let column = to_body.column(i) * dt;
        let mut bias = m.column_mut(3 + i);
        bias += column;
        let mut scale = m.column_mut(i);
        scale += column * reading[i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::devices::faults::{Axis, DeviceFaultKind, DeviceFaultSpec, FaultedPart};
    use crate::offline::OfflineRun;
    use crate::scenario::Scenario;

    /// The verdicts of a 16 s run with `fault` from 8 s (the filter running as usual).
    fn verdicts(fault: Option<DeviceFaultSpec>) -> Vec<(f64, ParityVerdict)> {
        let mut s = Scenario::load(None, &["run.duration_s=16".into()]).unwrap();
        if let Some(f) = &fault {
            s.schedule(f.clone());
        }
        let mut run = OfflineRun::new(&s);
        let mut monitor = ParityMonitor::new(run.filter().settings(), ParitySettings::default());
        let mut out = Vec::new();
        while let Some(step) = run.next_step() {
            // The filter needs a few seconds before its estimate is a fair reference.
            if step.truth.time_s < 4.0 {
                continue;
            }
            let estimate = step.filter.estimated_errors();
            if let Some(v) = monitor.push(step.sample, &estimate, step.filter.covariance()) {
                out.push((step.truth.time_s, v));
                if matches!(
                    v,
                    ParityVerdict::Isolated { .. } | ParityVerdict::NotIsolated { .. }
                ) {
                    monitor.restart();
                }
            }
        }
        out
    }

    fn isolated(v: &[(f64, ParityVerdict)]) -> Vec<(f64, Unit)> {
        v.iter()
            .filter_map(|(t, v)| match v {
                ParityVerdict::Isolated { unit, .. } => Some((*t, *unit)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_clean_run_agrees() {
        let v = verdicts(None);
        assert!(v.len() >= 20);
        assert!(
            v.iter()
                .all(|(_, v)| matches!(v, ParityVerdict::Agree { .. })),
            "{v:?}"
        );
    }

    /// The case, 200 deg/h on every axis for 2 s at 8 s: each is isolated on its
    /// own unit once its four windows are in (and the boundary after the last smoothed).
    #[test]
    fn a_bias_step_is_found_in_its_unit_and_never_in_the_other() {
        for (part, unit) in [
            (FaultedPart::ImuA, Unit::ImuA),
            (FaultedPart::ImuB, Unit::ImuB),
        ] {
            let spec = DeviceFaultSpec::new(part, DeviceFaultKind::BiasStep, 8.0, 2.0);
            let v = verdicts(Some(spec));
            let found = isolated(&v);
            assert_eq!(found.len(), 1, "{unit:?}: {v:?}");
            assert_eq!(found[0].1, unit, "{v:?}");
            assert!(found[0].0 > 8.0 && found[0].0 <= 10.5, "{found:?}");
        }
    }

    /// A z-axis step on A alone is isolated.
    #[test]
    fn a_z_bias_step_on_a_is_isolated() {
        let mut spec = DeviceFaultSpec::new(FaultedPart::ImuA, DeviceFaultKind::BiasStep, 8.0, 2.0);
        spec.axis = Some(Axis::Z);
        let found = isolated(&verdicts(Some(spec)));
        assert_eq!(
            found.iter().map(|f| f.1).collect::<Vec<_>>(),
            vec![Unit::ImuA],
            "{found:?}"
        );
    }
}
