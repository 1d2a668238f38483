//! The 27-state modulation filter (paper, equations 6-7; model.md section 5).
//!
//! States: both platform angles and the 25 constant gyro errors. Measurements: both encoder
//! angles and the z component of the difference of the two triads' rates in the body frame.
//! The same noise drives the platform-angle dynamics and the measurement, so the filter is
//! the one-step predictor with same-step correlated noise `E[w_k v_k^T] = S`:
//!
//! ```text
//! K  = (Phi P H^T + S)(H P H^T + R)^-1
//! x' = f(x) + K (y - h(x))
//! P' = Phi P Phi^T + Q - K (H P Phi^T + S^T)
//! ```
//!
//! Two choices beyond the paper, both measured by the NEES tests:
//! - `f` and `h` compensate the readings with the current estimate exactly (the inverse of
//!   equation 1) instead of the linear `J_m - F x`, so second-order terms of the errors
//!   (about 0.4 deg/h at the default error sizes) never bias the estimate; the Jacobians are
//!   the paper's `F` and `G`.
//! - `F` and `G` are built from a rate predicted from earlier samples ([`RatePredictor`]),
//!   never from the current noisy reading (the errors-in-variables trap).
//!
//! Structure: only rows 0-1 of `Phi` differ from identity and the first two rows of `H` are
//! selectors, so a step is O(n^2), on the stack, with no allocation.
//!
//! The dense reference implementations that check this step (`benches/common/mod.rs`) use
//! the filter's own step model and sample sequencing through a small interface hidden from
//! these docs (`StepModel`, `StepAlgebra`, `StepSequencer`): they replace only the linear
//! algebra.

use crate::frames::{
    Mat3, Vec3, body_to_platform_a, body_to_platform_a_derivative, mounting_delta, rotation_x,
    rotation_x_derivative,
};
use crate::regressor::RatePredictor;
use crate::sample::SensorSample;
use crate::scenario::Scenario;
use crate::state::*;
use crate::units::*;
use nalgebra::{Matrix3, SMatrix, SVector};
use std::borrow::Cow;
use std::fmt;

type Row25 = SVector<f64, ERROR_STATE_COUNT>;

/// What the filter assumes; built once from a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterSettings {
    pub sample_period_s: f64,
    /// Per-sample gyro noise of each triad, rad/s.
    pub gyro_sigma_rad_s: f64,
    /// Per-reading encoder variance (noise plus quantisation), rad^2.
    pub encoder_variance_rad2: f64,
    /// Prior one-sigma of the 25 error states, in state order.
    pub prior_sigma: [f64; ERROR_STATE_COUNT],
    /// Growth rate of each bias state's variance (Gauss-Markov drift), (rad/s)^2 per second;
    /// a step adds this times its interval.
    pub bias_variance_rate_rad2_s3: f64,
    /// NIS above which an innovation is refused; 0 disables the gate.
    pub gate_nis: f64,
    pub regressor_window: usize,
    /// Readings beyond these are refused as implausible.
    pub max_rate_rad_s: f64,
    pub max_angle_rad: f64,
    /// After this many gated steps in a row the platform angles are taken afresh from the
    /// encoders.
    pub reanchor_after_gated: u32,
}

/// Floors on the assumed noise, so that an error-free scenario still gives a well-posed
/// filter: 0.01 deg/sqrt(h) and 0.1 arcsec.
const FLOOR_ARW_DEG_SQRT_H: f64 = 0.01;
const FLOOR_ENCODER_ARCSEC: f64 = 0.1;

impl FilterSettings {
    pub fn from_scenario(s: &Scenario) -> FilterSettings {
        let f = &s.filter;
        let arw = f
            .gyro_arw_deg_sqrt_h
            .unwrap_or(s.gyro.arw_deg_sqrt_h)
            .max(FLOOR_ARW_DEG_SQRT_H);
        let encoder_sigma = arcsec_to_rad(
            f.encoder_noise_arcsec
                .unwrap_or(s.encoder.noise_arcsec)
                .max(FLOOR_ENCODER_ARCSEC),
        );
        let quantisation = if s.encoder.resolution_bits > 0 {
            encoder_lsb_rad(s.encoder.resolution_bits).powi(2) / 12.0
        } else {
            0.0
        };
        let sf = ppm_to_ratio(f.prior_scale_factor_ppm);
        let mis = mrad_to_rad(f.prior_misalignment_mrad);
        let bias = deg_h_to_rad_s(f.prior_bias_deg_h);
        let mut prior_sigma = [0.0; ERROR_STATE_COUNT];
        for start in [0usize, 12] {
            for col in 0..3 {
                for row in 0..3 {
                    prior_sigma[start + 3 * col + row] = if row == col { sf } else { mis };
                }
            }
            for i in 0..3 {
                prior_sigma[start + 9 + i] = bias;
            }
        }
        prior_sigma[24] = mrad_to_rad(f.prior_delta_mrad);
        let dt = s.sample_period_s();
        let instability = deg_h_to_rad_s(s.gyro.bias_instability_deg_h);
        FilterSettings {
            sample_period_s: dt,
            gyro_sigma_rad_s: arw_to_sample_sigma_rad_s(arw, s.run.sample_rate_hz),
            encoder_variance_rad2: encoder_sigma * encoder_sigma + quantisation,
            prior_sigma,
            bias_variance_rate_rad2_s3: 2.0 * instability * instability
                / s.gyro.bias_correlation_time_s,
            gate_nis: f.gate_nis,
            regressor_window: f.regressor_window,
            max_rate_rad_s: 35.0,
            max_angle_rad: 4.0 * std::f64::consts::PI,
            reanchor_after_gated: 5,
        }
    }

    /// The covariance a new filter starts from: the priors on the error states, nothing on
    /// the platform angles (the first sample anchors them).
    #[doc(hidden)]
    pub fn prior_covariance(&self) -> StateMatrix {
        let mut p = StateMatrix::zeros();
        for (i, sigma) in self.prior_sigma.iter().enumerate() {
            p[(2 + i, 2 + i)] = sigma * sigma;
        }
        p
    }

    /// Whether the gate refuses an innovation of this NIS (the step then only predicts).
    #[doc(hidden)]
    pub fn gated(&self, nis: f64) -> bool {
        self.gate_nis > 0.0 && nis > self.gate_nis
    }

    /// The noise variances of a sample's two encoder angles, rad^2.
    pub fn reading_variances_rad2(&self, s: &SensorSample) -> [f64; 2] {
        s.encoder_variance_scale
            .map(|scale| self.encoder_variance_rad2 * scale)
    }

    /// Refuses encoder angles that are not finite or beyond the platform's travel.
    pub fn check_encoders(&self, s: &SensorSample) -> Result<(), Refusal> {
        for (encoder, angle_rad) in [('A', s.encoder_a_rad), ('B', s.encoder_b_rad)] {
            if !angle_rad.is_finite() {
                return Err(Refusal::NonFiniteEncoder {
                    index: s.index,
                    encoder,
                });
            }
            if angle_rad.abs() > self.max_angle_rad {
                return Err(Refusal::EncoderOutOfRange {
                    index: s.index,
                    encoder,
                    angle_rad,
                });
            }
        }
        Ok(())
    }

    /// Refuses gyro readings that are not finite or beyond the sensor's range.
    pub fn check_gyros(&self, s: &SensorSample) -> Result<(), Refusal> {
        for (triad, rate) in [('A', &s.gyro_a_rad_s), ('B', &s.gyro_b_rad_s)] {
            if rate.iter().any(|v| !v.is_finite()) {
                return Err(Refusal::NonFiniteGyro {
                    index: s.index,
                    triad,
                });
            }
            if let Some(&rate_rad_s) = rate.iter().find(|v| v.abs() > self.max_rate_rad_s) {
                return Err(Refusal::GyroOutOfRange {
                    index: s.index,
                    triad,
                    rate_rad_s,
                });
            }
        }
        Ok(())
    }
}

/// Why a sample did not reach the state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Refusal {
    NonFiniteGyro {
        index: u64,
        triad: char,
    },
    GyroOutOfRange {
        index: u64,
        triad: char,
        rate_rad_s: f64,
    },
    NonFiniteEncoder {
        index: u64,
        encoder: char,
    },
    EncoderOutOfRange {
        index: u64,
        encoder: char,
        angle_rad: f64,
    },
    NonMonotonicTime {
        index: u64,
        time_s: f64,
        previous_s: f64,
    },
    /// The innovation covariance lost positive definiteness: an alarm, the step is skipped.
    InnovationCovarianceNotPositive {
        index: u64,
    },
    /// The error estimates make the sensor model singular: an alarm, the step is skipped.
    SingularCompensation {
        index: u64,
    },
    /// The input checks upstream of the filter found the sample unusable (stuck, out of
    /// order, re-timed, implausible): it is not even looked at.
    UnusableInput {
        index: u64,
        reason: &'static str,
    },
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Refusal::NonFiniteGyro { index, triad } => {
                write!(f, "sample {index}: gyro {triad} reading is NaN or infinite")
            }
            Refusal::GyroOutOfRange {
                index,
                triad,
                rate_rad_s,
            } => {
                write!(
                    f,
                    "sample {index}: gyro {triad} reads {rate_rad_s} rad/s, beyond the sensor's range"
                )
            }
            Refusal::NonFiniteEncoder { index, encoder } => write!(
                f,
                "sample {index}: encoder {encoder} reading is NaN or infinite"
            ),
            Refusal::EncoderOutOfRange {
                index,
                encoder,
                angle_rad,
            } => {
                write!(
                    f,
                    "sample {index}: encoder {encoder} reads {angle_rad} rad, beyond the platform's travel"
                )
            }
            Refusal::NonMonotonicTime {
                index,
                time_s,
                previous_s,
            } => {
                write!(
                    f,
                    "sample {index}: time {time_s} s does not follow the previous sample's {previous_s} s"
                )
            }
            Refusal::InnovationCovarianceNotPositive { index } => {
                write!(
                    f,
                    "sample {index}: innovation covariance is not positive definite"
                )
            }
            Refusal::UnusableInput { index, reason } => {
                write!(f, "sample {index}: unusable input ({reason})")
            }
            Refusal::SingularCompensation { index } => {
                write!(f, "sample {index}: estimated sensor model is singular")
            }
        }
    }
}

impl std::error::Error for Refusal {}

/// What a step did with an accepted sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepOutcome {
    /// First sample: platform angles taken from the encoders.
    Initialised,
    /// Normal measurement update and prediction.
    Updated,
    /// Innovation beyond the gate: predicted without the update.
    Gated,
    /// Platform angles taken afresh from the encoders after a gap or a refusal; the error
    /// estimates are kept.
    Reanchored,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    pub index: u64,
    pub time_s: f64,
    pub outcome: StepOutcome,
    /// Normalised innovation squared (3 degrees of freedom); 0 when no update was tried.
    pub nis: f64,
    pub innovation: [f64; 3],
}

/// Counts of what happened to the samples, for reports and health.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FilterCounters {
    pub updated: u64,
    pub gated: u64,
    pub reanchored: u64,
    pub refused: u64,
}

#[derive(Debug, Clone)]
pub struct ModulationFilter {
    sequencer: StepSequencer,
    algebra: StructuredStep,
}

#[derive(Debug, Clone, Copy)]
struct LastSample {
    index: u64,
    time_s: f64,
    encoder_a_rad: f64,
    encoder_b_rad: f64,
    /// The encoder angles' noise variances (A, B), rad^2.
    encoder_variance_rad2: [f64; 2],
}

impl ModulationFilter {
    pub fn new(settings: FilterSettings) -> ModulationFilter {
        ModulationFilter {
            algebra: StructuredStep {
                x: StateVector::zeros(),
                p: settings.prior_covariance(),
            },
            sequencer: StepSequencer::new(settings),
        }
    }

    /// A filter that resumes from a published estimate and covariance (after a restart).
    pub fn resume(settings: FilterSettings, x: StateVector, p: StateMatrix) -> ModulationFilter {
        let mut filter = ModulationFilter::new(settings);
        filter.algebra.x = x;
        filter.algebra.p = p;
        filter
    }

    /// Goes back to an earlier state and covariance (a checkpoint from before a fault);
    /// the platform angles re-anchor on the next sample, the counters go on.
    pub fn rewind(&mut self, x: StateVector, p: StateMatrix) {
        self.algebra.x = x;
        self.algebra.p = p;
        self.sequencer.restart();
    }

    pub fn settings(&self) -> &FilterSettings {
        &self.sequencer.settings
    }

    /// Puts the error states `states` (indices into the 27-state vector) back to an
    /// earlier estimate `x` (the 25 error states) with its covariance `p` (25 x 25): a
    /// healthy unit whose estimate followed a fault of the other unit before the fault was
    /// isolated. Their correlations with the other states are dropped.
    pub fn restore(&mut self, states: &[usize], x: &ErrorVector, p: &SMatrix<f64, 25, 25>) {
        let (state, cov) = (&mut self.algebra.x, &mut self.algebra.p);
        for &i in states {
            state[i] = x[i - 2];
            for j in 0..STATE_COUNT {
                cov[(i, j)] = 0.0;
                cov[(j, i)] = 0.0;
            }
        }
        for &i in states {
            for &j in states {
                cov[(i, j)] = p[(i - 2, j - 2)];
            }
        }
    }

    /// Re-opens the covariance of the error states `start..start + len` (a unit whose
    /// errors stepped): they forget what they learnt, take their prior variance again and
    /// lose their correlations, so the filter re-estimates them from the data that follow
    /// instead of carrying a wrong estimate with a small sigma.
    pub fn reopen(&mut self, start: usize, len: usize) {
        let p = &mut self.algebra.p;
        for i in start..start + len {
            for j in 0..STATE_COUNT {
                p[(i, j)] = 0.0;
                p[(j, i)] = 0.0;
            }
            let sigma = self.sequencer.settings.prior_sigma[i - 2];
            p[(i, i)] = sigma * sigma;
        }
    }

    /// State estimate at the time of the last accepted sample.
    pub fn state(&self) -> &StateVector {
        &self.algebra.x
    }

    pub fn covariance(&self) -> &StateMatrix {
        &self.algebra.p
    }

    pub fn estimated_errors(&self) -> GyroErrors {
        GyroErrors::from_state(&self.algebra.x)
    }

    pub fn counters(&self) -> FilterCounters {
        self.sequencer.counters
    }

    /// Feeds one sensor sample. Refused samples never touch the error estimates; a refusal
    /// that breaks the sample sequence makes the next good sample re-anchor the platform
    /// angles.
    pub fn process(&mut self, sample: &SensorSample) -> Result<StepReport, Refusal> {
        self.sequencer.process(&mut self.algebra, sample)
    }

    /// Refuses a sample the input checks found unusable: nothing of it reaches the state,
    /// and the next good sample re-anchors the platform angles.
    pub fn refuse_unusable(&mut self, index: u64, reason: &'static str) -> Refusal {
        self.sequencer.last = None;
        self.sequencer.counters.refused += 1;
        Refusal::UnusableInput { index, reason }
    }
}

/// One step's linearised model, as the filter builds it from its estimate and the sample
/// pair (model.md 4-5): the nonlinear propagation and innovation, the Jacobian rows, how the
/// noise enters, and the closed forms of the noise covariances the filter uses.
///
/// With `F` the 3 x 25 Jacobian of the body-frame rate difference on the error states, the
/// step's matrices are `Phi = I` except rows 0-1 on the error states, `[-dt F(1,:); dt F(0,:)]`,
/// and `H = [e_0; e_1; 0 0 F(2,:)]`. The rate difference takes the triads' noise through
/// `c_pa_b` and `-c_pb_b` and the midpoint angles' noise through `alpha` and `beta`, which
/// gives the closed forms `q_phi`, `r` and `s`.
///
/// Not a stable interface: it exists so that the dense reference implementations (the
/// `dimu-core` bench `filter_step` and the test `dense_reference`) check the filter's own
/// model instead of a copy of it.
#[doc(hidden)]
#[derive(Debug, Clone, PartialEq)]
pub struct StepModel {
    /// The interval from the previous sample to this one, s; Phi, Q and S all use it.
    pub dt: f64,
    /// Rates of the platform angles from the compensated readings: `f(x)` advances the
    /// angles by `dt` times these.
    pub phid_a: f64,
    pub phid_b: f64,
    /// `y - h(x)`: both encoder residuals of the previous sample and the z component of the
    /// compensated rate difference.
    pub innovation: SVector<f64, 3>,
    /// Rows of F (3 x 25).
    pub f: SMatrix<f64, 3, ERROR_STATE_COUNT>,
    /// `C_pA^b` and `C_pB^b` at the interval's midpoint angles: the rate difference takes
    /// triad A's noise through the first and triad B's through minus the second.
    pub c_pa_b: Mat3,
    pub c_pb_b: Mat3,
    /// How the noise of the midpoint angles of A and B enters the rate difference
    /// (`dC_pA^b/dphi J_A` and `-dC_pB^b/dphi J_B`, with the predicted rates).
    pub alpha: Vec3,
    pub beta: Vec3,
    /// Noise variance of each midpoint angle (A, B): a quarter of the sum of its two
    /// readings' variances, rad^2.
    pub midpoint_variance_rad2: [f64; 2],
    /// Closed form of Q on the platform angles (rows and columns 0-1).
    pub q_phi: Matrix3<f64>,
    /// Closed form of R.
    pub r: Matrix3<f64>,
    /// Rows 0 and 1 of S (the only non-zero ones), as a 2 x 3, closed form.
    pub s: SMatrix<f64, 2, 3>,
}

/// What [`StepAlgebra::apply`] did with a step.
#[doc(hidden)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Applied {
    /// The innovation covariance is not positive definite; nothing was changed.
    NotPositive,
    /// Predicted, and updated unless `gated` ([`FilterSettings::gated`] on `nis`).
    Done { nis: f64, gated: bool },
}

/// The storage of the state and covariance and the linear algebra of one step: what the
/// filter's own step and the dense references differ in. [`StepSequencer`] drives it.
///
/// Not a stable interface (see [`StepModel`]).
#[doc(hidden)]
pub trait StepAlgebra {
    /// The current state estimate.
    fn state(&self) -> Cow<'_, StateVector>;
    /// Sets the platform angles to the encoder angles, with variances `variance_rad2` (A, B)
    /// and no correlation to anything; keeps the error states and their covariance.
    fn anchor(&mut self, encoder_a_rad: f64, encoder_b_rad: f64, variance_rad2: [f64; 2]);
    /// The measurement update (skipped when the gate refuses the innovation) and the
    /// prediction of one step, including the bias drift `settings.bias_variance_rate_rad2_s3
    /// * model.dt` on the six bias states. Leaves the covariance as computed: the sequencer
    /// calls [`StepAlgebra::symmetrise`] after it unless it re-anchors.
    fn apply(&mut self, model: &StepModel, settings: &FilterSettings) -> Applied;
    /// Replaces the covariance with the mean of itself and its transpose.
    fn symmetrise(&mut self);
}

/// The sample sequencing of [`ModulationFilter`]: input checks, anchoring and re-anchoring,
/// refusals, the gate's consequences, the counters, the rate predictors and the step model;
/// generic over the [`StepAlgebra`] that holds the state and does the linear algebra.
///
/// Not a stable interface (see [`StepModel`]).
#[doc(hidden)]
#[derive(Debug, Clone)]
pub struct StepSequencer {
    settings: FilterSettings,
    last: Option<LastSample>,
    predictor_a: RatePredictor,
    predictor_b: RatePredictor,
    consecutive_gated: u32,
    counters: FilterCounters,
}

impl StepSequencer {
    pub fn new(settings: FilterSettings) -> StepSequencer {
        let window = settings.regressor_window;
        StepSequencer {
            settings,
            last: None,
            predictor_a: RatePredictor::new(window),
            predictor_b: RatePredictor::new(window),
            consecutive_gated: 0,
            counters: FilterCounters::default(),
        }
    }

    pub fn settings(&self) -> &FilterSettings {
        &self.settings
    }

    pub fn counters(&self) -> FilterCounters {
        self.counters
    }

    /// Forgets the sample sequence: the next sample re-anchors.
    fn restart(&mut self) {
        self.last = None;
        self.predictor_a.reset();
        self.predictor_b.reset();
        self.consecutive_gated = 0;
    }

    /// [`ModulationFilter::process`] with `algebra` holding the state.
    pub fn process<A: StepAlgebra>(
        &mut self,
        algebra: &mut A,
        sample: &SensorSample,
    ) -> Result<StepReport, Refusal> {
        let result = self.process_inner(algebra, sample);
        if result.is_err() {
            self.counters.refused += 1;
        }
        result
    }

    fn process_inner<A: StepAlgebra>(
        &mut self,
        algebra: &mut A,
        sample: &SensorSample,
    ) -> Result<StepReport, Refusal> {
        let index = sample.index;
        if let Err(refusal) = self.settings.check_encoders(sample) {
            self.last = None;
            return Err(refusal);
        }
        let Some(last) = self.last else {
            return Ok(self.anchor(algebra, sample));
        };
        if sample.time_s <= last.time_s {
            return Err(Refusal::NonMonotonicTime {
                index,
                time_s: sample.time_s,
                previous_s: last.time_s,
            });
        }
        if let Err(refusal) = self.settings.check_gyros(sample) {
            // The interval is lost: restart the angle track at this sample's encoders.
            self.anchor(algebra, sample);
            return Err(refusal);
        }
        let dt = sample.time_s - last.time_s;
        if index != last.index + 1
            || (dt - self.settings.sample_period_s).abs() > 0.5 * self.settings.sample_period_s
        {
            return Ok(self.anchor(algebra, sample));
        }
        let model = self
            .step_model(&algebra.state(), &last, sample, dt)
            .ok_or(Refusal::SingularCompensation { index })?;
        self.predictor_a.push(&sample.gyro_a_rad_s);
        self.predictor_b.push(&sample.gyro_b_rad_s);
        let Applied::Done { nis, gated } = algebra.apply(&model, &self.settings) else {
            self.anchor(algebra, sample);
            return Err(Refusal::InnovationCovarianceNotPositive { index });
        };
        let innovation = [
            model.innovation[0],
            model.innovation[1],
            model.innovation[2],
        ];
        let outcome = if gated {
            self.counters.gated += 1;
            self.consecutive_gated += 1;
            if self.consecutive_gated >= self.settings.reanchor_after_gated {
                let mut report = self.anchor(algebra, sample);
                report.nis = nis;
                report.innovation = innovation;
                return Ok(report);
            }
            StepOutcome::Gated
        } else {
            self.counters.updated += 1;
            self.consecutive_gated = 0;
            StepOutcome::Updated
        };
        algebra.symmetrise();
        self.last = Some(LastSample {
            index,
            time_s: sample.time_s,
            encoder_a_rad: sample.encoder_a_rad,
            encoder_b_rad: sample.encoder_b_rad,
            encoder_variance_rad2: self.settings.reading_variances_rad2(sample),
        });
        Ok(StepReport {
            index,
            time_s: sample.time_s,
            outcome,
            nis,
            innovation,
        })
    }

    /// Takes the platform angles from this sample's encoders, with no correlation to the
    /// error states; keeps the error estimates and their covariance.
    fn anchor<A: StepAlgebra>(&mut self, algebra: &mut A, sample: &SensorSample) -> StepReport {
        let initial = self.counters.updated + self.counters.gated + self.counters.reanchored == 0
            && self.last.is_none();
        algebra.anchor(
            sample.encoder_a_rad,
            sample.encoder_b_rad,
            self.settings.reading_variances_rad2(sample),
        );
        self.predictor_a.reset();
        self.predictor_b.reset();
        self.consecutive_gated = 0;
        self.last = Some(LastSample {
            index: sample.index,
            time_s: sample.time_s,
            encoder_a_rad: sample.encoder_a_rad,
            encoder_b_rad: sample.encoder_b_rad,
            encoder_variance_rad2: self.settings.reading_variances_rad2(sample),
        });
        let outcome = if initial {
            StepOutcome::Initialised
        } else {
            self.counters.reanchored += 1;
            StepOutcome::Reanchored
        };
        StepReport {
            index: sample.index,
            time_s: sample.time_s,
            outcome,
            nis: 0.0,
            innovation: [0.0; 3],
        }
    }

    /// Compensated rates, innovation, Jacobians and noise for the step over the interval
    /// `dt` (s) from `last` to `sample`, linearised about the estimate `x`: Q and S are
    /// formed with the same interval as Phi. None if the estimated sensor model is singular.
    fn step_model(
        &self,
        x: &StateVector,
        last: &LastSample,
        sample: &SensorSample,
        dt: f64,
    ) -> Option<StepModel> {
        let sg = self.settings.gyro_sigma_rad_s;
        // Each encoder angle's variance at the interval's start and end (1 reading's, or
        // less when the acquisition interpolated it).
        let [var_a_start, var_b_start] = last.encoder_variance_rad2;
        let [var_a_end, var_b_end] = self.settings.reading_variances_rad2(sample);
        // Rotate the interval's mean rate with the interval's midpoint angle (model.md 5).
        let mid_a = 0.5 * (last.encoder_a_rad + sample.encoder_a_rad);
        let mid_b = 0.5 * (last.encoder_b_rad + sample.encoder_b_rad);
        let c_pa_b = body_to_platform_a(mid_a).transpose();
        let c_pb_b = rotation_x(mid_b).transpose();

        // Nonlinear propagation and measurement: the exact compensation with the estimate.
        let est = GyroErrors::from_state(x);
        let rate_a = est.a.compensate(&sample.gyro_a_rad_s)?;
        let rate_b = est.b.compensate(&sample.gyro_b_rad_s)?;
        let a = c_pa_b * rate_a;
        let b = c_pb_b * rate_b;
        let d = mounting_delta(est.delta_rad) * a - b;
        let (sin_delta, cos_delta) = est.delta_rad.sin_cos();
        let phid_a = d.y / cos_delta;
        let phid_b = d.y * sin_delta / cos_delta - d.x;
        let innovation = SVector::<f64, 3>::new(
            last.encoder_a_rad - x[PHI_A],
            last.encoder_b_rad - x[PHI_B],
            d.z,
        );

        // Jacobians from the noise-free regressor (equation 4 and the G of model.md 4).
        let jbar_a = self.predictor_a.predict(&sample.gyro_a_rad_s);
        let jbar_b = self.predictor_b.predict(&sample.gyro_b_rad_s);
        let body_a = c_pa_b * jbar_a;
        let body_b = c_pb_b * jbar_b;
        let mut f = SMatrix::<f64, 3, ERROR_STATE_COUNT>::zeros();
        for j in 0..3 {
            f.fixed_view_mut::<3, 3>(0, C_A - 2 + 3 * j)
                .copy_from(&(c_pa_b * jbar_a[j]));
            f.fixed_view_mut::<3, 3>(0, C_B - 2 + 3 * j)
                .copy_from(&(c_pb_b * -jbar_b[j]));
        }
        f.fixed_view_mut::<3, 3>(0, EPS_A - 2).copy_from(&c_pa_b);
        f.fixed_view_mut::<3, 3>(0, EPS_B - 2).copy_from(&(-c_pb_b));
        f[(0, DELTA - 2)] = -body_b.y;
        f[(1, DELTA - 2)] = body_a.x;

        // Noise of the rate difference: both triads (isotropic after rotation) and the
        // midpoint-angle noise, whose variance is a quarter of its two readings' (half a
        // reading's when both are whole readings). The start reading is also the angle
        // measurement, correlated with the midpoint through half its variance.
        let alpha = body_to_platform_a_derivative(mid_a).transpose() * jbar_a;
        let beta = -(rotation_x_derivative(mid_b).transpose() * jbar_b);
        let mid_var_a = (var_a_start + var_a_end) / 4.0;
        let mid_var_b = (var_b_start + var_b_end) / 4.0;
        let (half_a, half_b) = (var_a_start / 2.0, var_b_start / 2.0);
        let midpoint_noise = if mid_var_a == mid_var_b {
            // One product when both midpoints are equally noisy (every synchronous run).
            (alpha * alpha.transpose() + beta * beta.transpose()) * mid_var_a
        } else {
            alpha * alpha.transpose() * mid_var_a + beta * beta.transpose() * mid_var_b
        };
        let sigma_n: Mat3 = Mat3::identity() * (2.0 * sg * sg) + midpoint_noise;
        let mut q_phi = Matrix3::zeros();
        q_phi[(0, 0)] = dt * dt * sigma_n[(1, 1)];
        q_phi[(0, 1)] = -dt * dt * sigma_n[(0, 1)];
        q_phi[(1, 0)] = q_phi[(0, 1)];
        q_phi[(1, 1)] = dt * dt * sigma_n[(0, 0)];
        let r = Matrix3::new(
            var_a_start,
            0.0,
            alpha.z * half_a,
            0.0,
            var_b_start,
            beta.z * half_b,
            alpha.z * half_a,
            beta.z * half_b,
            sigma_n[(2, 2)],
        );
        let s = SMatrix::<f64, 2, 3>::new(
            -dt * alpha.y * half_a,
            -dt * beta.y * half_b,
            -dt * sigma_n[(1, 2)],
            dt * alpha.x * half_a,
            dt * beta.x * half_b,
            dt * sigma_n[(0, 2)],
        );
        Some(StepModel {
            dt,
            phid_a,
            phid_b,
            innovation,
            f,
            c_pa_b,
            c_pb_b,
            alpha,
            beta,
            midpoint_variance_rad2: [mid_var_a, mid_var_b],
            q_phi,
            r,
            s,
        })
    }
}

/// The filter's own step: state and covariance on the stack, O(n^2), exploiting the
/// structure of Phi and H.
#[derive(Debug, Clone)]
struct StructuredStep {
    x: StateVector,
    p: StateMatrix,
}

impl StepAlgebra for StructuredStep {
    fn state(&self) -> Cow<'_, StateVector> {
        Cow::Borrowed(&self.x)
    }

    fn anchor(&mut self, encoder_a_rad: f64, encoder_b_rad: f64, variance_rad2: [f64; 2]) {
        self.x[PHI_A] = encoder_a_rad;
        self.x[PHI_B] = encoder_b_rad;
        for i in 0..STATE_COUNT {
            for phi in [PHI_A, PHI_B] {
                self.p[(phi, i)] = 0.0;
                self.p[(i, phi)] = 0.0;
            }
        }
        self.p[(PHI_A, PHI_A)] = variance_rad2[0];
        self.p[(PHI_B, PHI_B)] = variance_rad2[1];
    }

    /// Update and predict, exploiting the structure of Phi and H.
    fn apply(&mut self, m: &StepModel, settings: &FilterSettings) -> Applied {
        let dt = m.dt;
        let f3: Row25 = m.f.row(2).transpose();
        // Phi rows 0 and 1 on the error states.
        let f0: Row25 = m.f.row(1).transpose() * -dt;
        let f1: Row25 = m.f.row(0).transpose() * dt;

        // P H^T: two selector columns and P * [0 0 F3]^T.
        let p_err = self.p.fixed_columns::<ERROR_STATE_COUNT>(2);
        let mut pht = SMatrix::<f64, STATE_COUNT, 3>::zeros();
        pht.set_column(0, &self.p.column(PHI_A));
        pht.set_column(1, &self.p.column(PHI_B));
        pht.set_column(2, &(p_err * f3));
        let tail = |col: usize| pht.fixed_view::<ERROR_STATE_COUNT, 1>(2, col).into_owned();
        let mut innovation_cov = m.r;
        innovation_cov[(0, 0)] += self.p[(0, 0)];
        innovation_cov[(0, 1)] += self.p[(0, 1)];
        innovation_cov[(1, 0)] += self.p[(1, 0)];
        innovation_cov[(1, 1)] += self.p[(1, 1)];
        innovation_cov[(0, 2)] += pht[(0, 2)];
        innovation_cov[(2, 0)] += pht[(0, 2)];
        innovation_cov[(1, 2)] += pht[(1, 2)];
        innovation_cov[(2, 1)] += pht[(1, 2)];
        innovation_cov[(2, 2)] += f3.dot(&tail(2));
        let Some(chol) = innovation_cov.cholesky() else {
            return Applied::NotPositive;
        };
        let whitened = chol
            .l()
            .solve_lower_triangular(&m.innovation)
            .expect("Cholesky factor is invertible");
        let nis = whitened.norm_squared();

        // Phi P Phi^T + Q, common to both paths.
        let u0 = p_err * f0;
        let u1 = p_err * f1;
        let c00 = f0.dot(&u0.fixed_rows::<ERROR_STATE_COUNT>(2));
        let c01 = f0.dot(&u1.fixed_rows::<ERROR_STATE_COUNT>(2));
        let c11 = f1.dot(&u1.fixed_rows::<ERROR_STATE_COUNT>(2));

        let gated = settings.gated(nis);
        let mut z_t = SMatrix::<f64, 3, STATE_COUNT>::zeros();
        if !gated {
            // M = Phi P H^T + S, then Z^T = L^-1 M^T so that K nu = Z (L^-1 nu), K M^T = Z Z^T.
            let mut m_mat = pht;
            for col in 0..3 {
                let t = tail(col);
                m_mat[(0, col)] += f0.dot(&t) + m.s[(0, col)];
                m_mat[(1, col)] += f1.dot(&t) + m.s[(1, col)];
            }
            z_t = chol
                .l()
                .solve_lower_triangular(&m_mat.transpose())
                .expect("Cholesky factor is invertible");
        }

        let p = &mut self.p;
        for i in 0..STATE_COUNT {
            p[(PHI_A, i)] += u0[i];
            p[(i, PHI_A)] += u0[i];
        }
        for i in 0..STATE_COUNT {
            p[(PHI_B, i)] += u1[i];
            p[(i, PHI_B)] += u1[i];
        }
        p[(0, 0)] += c00 + m.q_phi[(0, 0)];
        p[(0, 1)] += c01 + m.q_phi[(0, 1)];
        p[(1, 0)] += c01 + m.q_phi[(1, 0)];
        p[(1, 1)] += c11 + m.q_phi[(1, 1)];
        let bias_variance = settings.bias_variance_rate_rad2_s3 * dt;
        if bias_variance > 0.0 {
            for i in (EPS_A..EPS_A + 3).chain(EPS_B..EPS_B + 3) {
                p[(i, i)] += bias_variance;
            }
        }

        // Propagate the angles with the compensated rates, then correct.
        self.x[PHI_A] += dt * m.phid_a;
        self.x[PHI_B] += dt * m.phid_b;
        if !gated {
            self.x += z_t.transpose() * whitened;
            p.gemm_tr(-1.0, &z_t, &z_t, 1.0);
        }
        Applied::Done { nis, gated }
    }

    fn symmetrise(&mut self) {
        let p = &mut self.p;
        for r in 0..STATE_COUNT {
            for c in (r + 1)..STATE_COUNT {
                let mean = 0.5 * (p[(r, c)] + p[(c, r)]);
                p[(r, c)] = mean;
                p[(c, r)] = mean;
            }
        }
    }
}
