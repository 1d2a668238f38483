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
//! sequences of `r`: each is fitted by least squares to the windows (six unknowns: three
//! biases and three scale factors), and the one whose fit leaves a residual consistent with
//! the noise, while the other's does not, is the faulty unit.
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
use crate::analysis::chi_square::chi_square_quantile;
use crate::attitude::{body_increment_from_a, body_increment_from_b};
use crate::filter::FilterSettings;
use crate::frames::{Mat3, Vec3, body_to_platform_a, mounting_delta, rotation_x};
use crate::sample::SensorSample;
use crate::state::{ERROR_STATE_COUNT, GyroErrors, StateMatrix};
use nalgebra::{SMatrix, SVector};

/// Windows the hypotheses are fitted over.
pub const WINDOWS: usize = 4;
/// Unknowns per hypothesis: three bias steps, or three scale-factor steps.
const UNKNOWNS: usize = 3;
/// Columns of a unit's signature: its three scale-factor steps, then its three biases.
const SIGNATURE: usize = 6;
const ROWS: usize = 3 * WINDOWS;

type Regressor = SMatrix<f64, 3, SIGNATURE>;
type Sensitivity = SMatrix<f64, 3, ERROR_STATE_COUNT>;
pub type ErrorCovariance = SMatrix<f64, ERROR_STATE_COUNT, ERROR_STATE_COUNT>;

/// The test's thresholds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParitySettings {
    /// Length of a window, s (its samples follow from the sample rate).
    pub window_s: f64,
    /// A hypothesis's fit residual at or below this is consistent with the noise
    /// (chi-square, `3 WINDOWS - 3` degrees of freedom, 99 %).
    pub consistent: f64,
    /// How much worse the other hypothesis must fit (log-likelihood ratio times two: 9.2
    /// is 100 to 1).
    pub margin: f64,
}

impl Default for ParitySettings {
    fn default() -> Self {
        ParitySettings {
            window_s: 0.5,
            consistent: chi_square_quantile((ROWS - UNKNOWNS) as f64, 0.99),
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
    /// Noise variance of each component of `r`, rad^2.
    variance: Vec3,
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
            samples: 0,
        }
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
    done: [Window; WINDOWS],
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
            done: [Window::empty(); WINDOWS],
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
        self.current = Window::empty();
        self.done_count = 0;
        self.suspect = false;
        self.previous = None;
        self.reference = None;
        self.candidate = None;
    }

    /// The estimate the windows since the last agreement were compensated with, and its
    /// error states' covariance: the last one before a fault's onset.
    pub fn reference(&self) -> Option<(GyroErrors, ErrorCovariance)> {
        self.reference.map(|r| (r, self.reference_p))
    }

    /// A sample whose devices the checks flagged: the window under way is dropped.
    pub fn gap(&mut self) {
        self.current = Window::empty();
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
        let w = &mut self.current;
        if w.samples == 0 {
            // The encoders' end angles enter once per window (the turns telescope).
            w.variance = Vec3::new(2.0, 2.0, 0.0) * self.encoder_variance_rad2;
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
        if w.samples < self.window_samples {
            return None;
        }
        Some(self.close_window(*estimate, covariance))
    }

    fn close_window(&mut self, estimate: GyroErrors, p: &StateMatrix) -> ParityVerdict {
        self.done.rotate_left(1);
        self.done[WINDOWS - 1] = self.current;
        self.done_count = (self.done_count + 1).min(WINDOWS);
        self.current = Window::empty();
        let newest = self.newest_statistic();
        if !self.suspect {
            // One window alone beyond chance (chi-square, 3 degrees of freedom, 1 in 1000)
            // is a fault's onset: the windows from it on are fitted, with the reference
            // from before it.
            if newest > chi_square_quantile(3.0, 0.999) {
                self.suspect = true;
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
        if self.done_count < WINDOWS {
            return ParityVerdict::Suspect { statistic: newest };
        }
        self.suspect = false;
        self.done_count = 0;
        self.candidate = None;
        let Some((r, whiten)) = self.whitened() else {
            return ParityVerdict::NotIsolated {
                statistic: f64::NAN,
                fit_a: f64::NAN,
                fit_b: f64::NAN,
            };
        };
        let statistic = r.norm_squared();
        // The windows since the onset together within chance (99 %): a false alarm.
        if statistic <= chi_square_quantile(ROWS as f64, 0.99) {
            return ParityVerdict::Agree { statistic };
        }
        // Each unit's better fit of its two hypotheses: a bias step, or a scale step.
        let best_of = |m: SMatrix<f64, ROWS, SIGNATURE>| {
            let m = whiten * m;
            let scale = fit(&r, &m.fixed_columns::<UNKNOWNS>(0).into_owned());
            let bias = fit(&r, &m.fixed_columns::<UNKNOWNS>(UNKNOWNS).into_owned());
            scale.min(bias)
        };
        let fit_a = best_of(self.stacked(|w| &w.m_a));
        let fit_b = best_of(self.stacked(|w| &w.m_b));
        let s = self.settings;
        let (unit, best, worst) = if fit_a <= fit_b {
            (Unit::ImuA, fit_a, fit_b)
        } else {
            (Unit::ImuB, fit_b, fit_a)
        };
        if best <= s.consistent && worst - best >= s.margin {
            ParityVerdict::Isolated {
                unit,
                confidence: 1.0 / (1.0 + (-(worst - best) / 2.0).exp()),
                statistic,
                fit_a,
                fit_b,
            }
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
    /// uncertainty, which all windows share).
    fn whitened(&self) -> Option<(SVector<f64, ROWS>, SMatrix<f64, ROWS, ROWS>)> {
        let mut r = SVector::<f64, ROWS>::zeros();
        let mut j = SMatrix::<f64, ROWS, ERROR_STATE_COUNT>::zeros();
        let mut cov = SMatrix::<f64, ROWS, ROWS>::identity();
        for (n, w) in self.done.iter().enumerate() {
            for i in 0..3 {
                r[3 * n + i] = w.r[i];
                j.set_row(3 * n + i, &w.sensitivity.row(i));
                cov[(3 * n + i, 3 * n + i)] = w.variance[i];
            }
        }
        let estimate_part = j * self.reference_p * j.transpose();
        cov += estimate_part;
        let l = cov.cholesky()?;
        let whiten = l.l().try_inverse()?;
        Some((whiten * r, whiten))
    }

    /// The newest window's own whitened sum of squares.
    fn newest_statistic(&self) -> f64 {
        let w = &self.done[WINDOWS - 1];
        let mut cov = w.sensitivity * self.reference_p * w.sensitivity.transpose();
        for i in 0..3 {
            cov[(i, i)] += w.variance[i];
        }
        cov.cholesky()
            .map_or(f64::INFINITY, |c| w.r.dot(&c.solve(&w.r)))
    }

    fn stacked(&self, signature: impl Fn(&Window) -> &Regressor) -> SMatrix<f64, ROWS, SIGNATURE> {
        let mut m = SMatrix::<f64, ROWS, SIGNATURE>::zeros();
        for (n, w) in self.done.iter().enumerate() {
            for i in 0..3 {
                m.set_row(3 * n + i, &signature(w).row(i));
            }
        }
        m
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
    let svd = normalised.svd(true, true);
    match svd.solve(r, 1e-6) {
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
    use crate::devices::faults::{
        Axis, DeviceFaultKind, DeviceFaultSpec, FaultedPart, schedule_device_fault,
    };
    use crate::offline::OfflineRun;
    use crate::scenario::Scenario;

    /// The verdicts of a 16 s run with `fault` from 8 s (the filter running as usual).
    fn verdicts(fault: Option<DeviceFaultSpec>) -> Vec<(f64, ParityVerdict)> {
        let mut s = Scenario::load(None, &["run.duration_s=16".into()]).unwrap();
        if let Some(f) = &fault {
            schedule_device_fault(&mut s, f);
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

    /// The case, 200 deg/h on every axis for 2 s at 8 s: IMU B's is isolated;
    /// IMU A's is not (its platform turns about body y, and over these 2 s its signature
    /// stays too close to B's to pass the margin), and is never blamed on B.
    #[test]
    fn a_bias_step_is_found_in_its_unit_and_never_in_the_other() {
        for part in [FaultedPart::ImuA, FaultedPart::ImuB] {
            let spec = DeviceFaultSpec::new(part, DeviceFaultKind::BiasStep, 8.0, 2.0);
            let v = verdicts(Some(spec));
            let found = isolated(&v);
            let disagreed = v
                .iter()
                .any(|(t, v)| *t <= 10.5 && matches!(v, ParityVerdict::NotIsolated { .. }));
            match part {
                FaultedPart::ImuB => {
                    assert_eq!(found.len(), 1, "{v:?}");
                    assert_eq!(found[0].1, Unit::ImuB);
                    assert!(found[0].0 > 8.0 && found[0].0 <= 10.5, "{found:?}");
                }
                _ => {
                    assert!(found.is_empty(), "A's step blamed: {found:?}");
                    assert!(disagreed, "the disagreement is reported: {v:?}");
                }
            }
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
