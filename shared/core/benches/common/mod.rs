//! Dense reference implementations of the 27-state filter step, shared by
//! `benches/filter_step.rs` and `tests/dense_reference.rs` (not a target of its own).
//!
//! They are the filter "as a user would write it first": the per-step model is turned into
//! the full 27 x 27 `Phi`, 27 x 10 `Gamma`, 3 x 27 `H`, 3 x 10 `D` and 10 x 10 `W`, then
//!
//! ```text
//! Q  = Gamma W Gamma^T + Q_drift,  R = D W D^T,  S = Gamma W D^T
//! K  = (Phi P H^T + S)(H P H^T + R)^-1                 (Cholesky solve)
//! x' = f(x) + K nu
//! P' = Phi P Phi^T + Q - K (H P Phi^T + S^T)
//! ```
//!
//! with full dense products, once with `DMatrix` (heap, dynamic) and once with `SMatrix`
//! (stack, static). The model-building part is a copy of `ModulationFilter::step_model`
//! (private in `src/filter.rs`) and the sample sequencing a copy of its `process`, so both
//! references are the same filter as `ModulationFilter`, step for step.
//!
//! The noise vector. `filter.rs` uses two closed forms: the gyro noise is isotropic after
//! rotation (`2 sg^2 I`), and the midpoint angle `(e_k + e_{k+1}) / 2` of each encoder has
//! half an encoder reading's variance and correlates with the encoder measurement `e_k`
//! (covariance `var_enc / 2`). Eight noise terms (`v_A`, `v_B`, two midpoint angles) cannot
//! give both `R(0,0) = var_enc` and `R(0,2) = alpha_z var_enc / 2`, so the encoder reading
//! is split into two independent halves, `e_k = m + h` with `m = (e_k + e_{k+1}) / 2` and
//! `h = (e_k - e_{k+1}) / 2`, each of variance `var_enc / 2`:
//!
//! ```text
//! w = [v_A (3), v_B (3), m_A, m_B, h_A, h_B],  W = diag(sg^2 I6, var_enc/2 I4)
//! G = [C_pA^b, -C_pB^b, alpha, beta, 0, 0]          (3 x 10; alpha, beta as in filter.rs)
//! Gamma = [-dt G(1,:); dt G(0,:); 0]                (27 x 10)
//! D = [e_mA + e_hA; e_mB + e_hB; G(2,:)]            (3 x 10)
//! ```
//!
//! which gives exactly the `Q`, `R` and `S` of `filter.rs`.
#![allow(dead_code)] // each including target uses a different part

use dimu_core::filter::{FilterCounters, FilterSettings, Refusal, StepOutcome, StepReport};
use dimu_core::frames::{
    body_to_platform_a, body_to_platform_a_derivative, mounting_delta, rotation_x,
    rotation_x_derivative,
};
use dimu_core::offline::OfflineRun;
use dimu_core::regressor::RatePredictor;
use dimu_core::scenario::Scenario;
use dimu_core::simulator::SensorSample;
use dimu_core::state::{
    C_A, C_B, DELTA, EPS_A, EPS_B, ERROR_STATE_COUNT, GyroErrors, PHI_A, PHI_B, STATE_COUNT,
    StateMatrix, StateVector,
};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};

/// Noise terms per step: both triads, the two midpoint angles, the two half-differences.
pub const NOISE_COUNT: usize = 10;
const MID_A: usize = 6;
const MID_B: usize = 7;
const HALF_DIFF_A: usize = 8;
const HALF_DIFF_B: usize = 9;

/// The first `count` sensor samples of a scenario (the closed motor loop as in
/// `OfflineRun`).
pub fn scenario_samples(scenario: &Scenario, count: usize) -> Vec<SensorSample> {
    let mut run = OfflineRun::new(scenario);
    let mut samples = Vec::with_capacity(count);
    while samples.len() < count {
        let Some(step) = run.next_step() else { break };
        samples.push(*step.sample);
    }
    samples
}

/// Everything one step needs, in the form the dense products take it.
#[derive(Debug, Clone)]
pub struct DenseModel {
    pub phid_a: f64,
    pub phid_b: f64,
    pub innovation: SVector<f64, 3>,
    /// Jacobian of the rate difference on the 25 error states.
    pub f: SMatrix<f64, 3, ERROR_STATE_COUNT>,
    /// How the noise enters the rate difference.
    pub g: SMatrix<f64, 3, NOISE_COUNT>,
    /// Diagonal of W.
    pub w: SVector<f64, NOISE_COUNT>,
}

#[derive(Debug, Clone, Copy)]
struct LastSample {
    index: u64,
    time_s: f64,
    encoder_a_rad: f64,
    encoder_b_rad: f64,
}

/// The model of the step from `last` to `sample`; a copy of `ModulationFilter::step_model`
/// with the noise left as G and W instead of its closed forms. None if the estimated sensor
/// model is singular.
fn dense_model(
    settings: &FilterSettings,
    x: &StateVector,
    predictor_a: &RatePredictor,
    predictor_b: &RatePredictor,
    last: &LastSample,
    sample: &SensorSample,
) -> Option<DenseModel> {
    let sg = settings.gyro_sigma_rad_s;
    let var_enc = settings.encoder_variance_rad2;
    let mid_a = 0.5 * (last.encoder_a_rad + sample.encoder_a_rad);
    let mid_b = 0.5 * (last.encoder_b_rad + sample.encoder_b_rad);
    let c_pa_b = body_to_platform_a(mid_a).transpose();
    let c_pb_b = rotation_x(mid_b).transpose();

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

    let jbar_a = predictor_a.predict(&sample.gyro_a_rad_s);
    let jbar_b = predictor_b.predict(&sample.gyro_b_rad_s);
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

    // G = [C_pA^b, -C_pB^b, dC_pA^b/dphi J_A, -dC_pB^b/dphi J_B, 0, 0] (model.md 4).
    let alpha = body_to_platform_a_derivative(mid_a).transpose() * jbar_a;
    let beta = -(rotation_x_derivative(mid_b).transpose() * jbar_b);
    let mut g = SMatrix::<f64, 3, NOISE_COUNT>::zeros();
    g.fixed_view_mut::<3, 3>(0, 0).copy_from(&c_pa_b);
    g.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-c_pb_b));
    g.set_column(MID_A, &alpha);
    g.set_column(MID_B, &beta);
    let half = var_enc / 2.0;
    let mut w = SVector::<f64, NOISE_COUNT>::repeat(half);
    w.fixed_rows_mut::<6>(0).fill(sg * sg);
    Some(DenseModel {
        phid_a,
        phid_b,
        innovation,
        f,
        g,
        w,
    })
}

/// What the linear algebra did with a step.
pub enum Applied {
    NotPositive,
    Done { nis: f64, gated: bool },
}

/// The state and covariance storage and the dense step: the only part that differs between
/// the dynamic and the static reference.
pub trait DenseAlgebra: Clone {
    fn new(prior_sigma: &[f64; ERROR_STATE_COUNT]) -> Self;
    fn state(&self) -> StateVector;
    fn covariance(&self) -> StateMatrix;
    /// Platform angles from the encoders, uncorrelated with the error states.
    fn anchor(&mut self, encoder_a_rad: f64, encoder_b_rad: f64, variance: f64);
    /// Update and prediction with full dense matrices; `dt` is the measured interval.
    fn apply(&mut self, m: &DenseModel, settings: &FilterSettings, dt: f64) -> Applied;
}

/// The filter around a dense step: a copy of `ModulationFilter::process`.
#[derive(Debug, Clone)]
pub struct ReferenceFilter<A> {
    settings: FilterSettings,
    algebra: A,
    last: Option<LastSample>,
    predictor_a: RatePredictor,
    predictor_b: RatePredictor,
    consecutive_gated: u32,
    counters: FilterCounters,
}

pub type DenseDynamicFilter = ReferenceFilter<DynamicAlgebra>;
pub type DenseStaticFilter = ReferenceFilter<StaticAlgebra>;

impl<A: DenseAlgebra> ReferenceFilter<A> {
    pub fn new(settings: FilterSettings) -> ReferenceFilter<A> {
        let window = settings.regressor_window;
        ReferenceFilter {
            algebra: A::new(&settings.prior_sigma),
            settings,
            last: None,
            predictor_a: RatePredictor::new(window),
            predictor_b: RatePredictor::new(window),
            consecutive_gated: 0,
            counters: FilterCounters::default(),
        }
    }

    pub fn state(&self) -> StateVector {
        self.algebra.state()
    }

    pub fn covariance(&self) -> StateMatrix {
        self.algebra.covariance()
    }

    pub fn counters(&self) -> FilterCounters {
        self.counters
    }

    pub fn process(&mut self, sample: &SensorSample) -> Result<StepReport, Refusal> {
        let result = self.process_inner(sample);
        if result.is_err() {
            self.counters.refused += 1;
        }
        result
    }

    fn process_inner(&mut self, sample: &SensorSample) -> Result<StepReport, Refusal> {
        let index = sample.index;
        if let Err(refusal) = self.settings.check_encoders(sample) {
            self.last = None;
            return Err(refusal);
        }
        let Some(last) = self.last else {
            return Ok(self.anchor(sample));
        };
        if sample.time_s <= last.time_s {
            return Err(Refusal::NonMonotonicTime {
                index,
                time_s: sample.time_s,
                previous_s: last.time_s,
            });
        }
        if let Err(refusal) = self.settings.check_gyros(sample) {
            self.anchor(sample);
            return Err(refusal);
        }
        let dt = sample.time_s - last.time_s;
        if index != last.index + 1
            || (dt - self.settings.sample_period_s).abs() > 0.5 * self.settings.sample_period_s
        {
            return Ok(self.anchor(sample));
        }
        let x = self.algebra.state();
        let model = dense_model(
            &self.settings,
            &x,
            &self.predictor_a,
            &self.predictor_b,
            &last,
            sample,
        )
        .ok_or(Refusal::SingularCompensation { index })?;
        self.predictor_a.push(&sample.gyro_a_rad_s);
        self.predictor_b.push(&sample.gyro_b_rad_s);
        let innovation = [
            model.innovation[0],
            model.innovation[1],
            model.innovation[2],
        ];
        let (nis, gated) = match self.algebra.apply(&model, &self.settings, dt) {
            Applied::NotPositive => {
                self.anchor(sample);
                return Err(Refusal::InnovationCovarianceNotPositive { index });
            }
            Applied::Done { nis, gated } => (nis, gated),
        };
        let outcome = if gated {
            self.counters.gated += 1;
            self.consecutive_gated += 1;
            if self.consecutive_gated >= self.settings.reanchor_after_gated {
                let mut report = self.anchor(sample);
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
        self.last = Some(LastSample {
            index,
            time_s: sample.time_s,
            encoder_a_rad: sample.encoder_a_rad,
            encoder_b_rad: sample.encoder_b_rad,
        });
        Ok(StepReport {
            index,
            time_s: sample.time_s,
            outcome,
            nis,
            innovation,
        })
    }

    fn anchor(&mut self, sample: &SensorSample) -> StepReport {
        let initial = self.counters.updated + self.counters.gated + self.counters.reanchored == 0
            && self.last.is_none();
        self.algebra.anchor(
            sample.encoder_a_rad,
            sample.encoder_b_rad,
            self.settings.encoder_variance_rad2,
        );
        self.predictor_a.reset();
        self.predictor_b.reset();
        self.consecutive_gated = 0;
        self.last = Some(LastSample {
            index: sample.index,
            time_s: sample.time_s,
            encoder_a_rad: sample.encoder_a_rad,
            encoder_b_rad: sample.encoder_b_rad,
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
}

fn bias_states() -> impl Iterator<Item = usize> {
    (EPS_A..EPS_A + 3).chain(EPS_B..EPS_B + 3)
}

/// Heap matrices, sized at run time: `DMatrix` / `DVector` throughout.
#[derive(Debug, Clone)]
pub struct DynamicAlgebra {
    x: DVector<f64>,
    p: DMatrix<f64>,
}

impl DenseAlgebra for DynamicAlgebra {
    fn new(prior_sigma: &[f64; ERROR_STATE_COUNT]) -> Self {
        let mut p = DMatrix::zeros(STATE_COUNT, STATE_COUNT);
        for (i, sigma) in prior_sigma.iter().enumerate() {
            p[(2 + i, 2 + i)] = sigma * sigma;
        }
        DynamicAlgebra {
            x: DVector::zeros(STATE_COUNT),
            p,
        }
    }

    fn state(&self) -> StateVector {
        StateVector::from_column_slice(self.x.as_slice())
    }

    fn covariance(&self) -> StateMatrix {
        StateMatrix::from_column_slice(self.p.as_slice())
    }

    fn anchor(&mut self, encoder_a_rad: f64, encoder_b_rad: f64, variance: f64) {
        self.x[PHI_A] = encoder_a_rad;
        self.x[PHI_B] = encoder_b_rad;
        for phi in [PHI_A, PHI_B] {
            self.p.row_mut(phi).fill(0.0);
            self.p.column_mut(phi).fill(0.0);
            self.p[(phi, phi)] = variance;
        }
    }

    fn apply(&mut self, m: &DenseModel, settings: &FilterSettings, dt: f64) -> Applied {
        let n = STATE_COUNT;
        let mut phi = DMatrix::<f64>::identity(n, n);
        let mut h = DMatrix::<f64>::zeros(3, n);
        for j in 0..ERROR_STATE_COUNT {
            phi[(PHI_A, 2 + j)] = -dt * m.f[(1, j)];
            phi[(PHI_B, 2 + j)] = dt * m.f[(0, j)];
            h[(2, 2 + j)] = m.f[(2, j)];
        }
        h[(0, PHI_A)] = 1.0;
        h[(1, PHI_B)] = 1.0;
        let mut gamma = DMatrix::<f64>::zeros(n, NOISE_COUNT);
        let mut d = DMatrix::<f64>::zeros(3, NOISE_COUNT);
        for j in 0..NOISE_COUNT {
            gamma[(PHI_A, j)] = -dt * m.g[(1, j)];
            gamma[(PHI_B, j)] = dt * m.g[(0, j)];
            d[(2, j)] = m.g[(2, j)];
        }
        d[(0, MID_A)] = 1.0;
        d[(0, HALF_DIFF_A)] = 1.0;
        d[(1, MID_B)] = 1.0;
        d[(1, HALF_DIFF_B)] = 1.0;
        let w = DMatrix::from_diagonal(&DVector::from_column_slice(m.w.as_slice()));

        let mut q = &gamma * &w * gamma.transpose();
        let bias_variance = settings.bias_variance_rate_rad2_s3 * dt;
        if bias_variance > 0.0 {
            for i in bias_states() {
                q[(i, i)] += bias_variance;
            }
        }
        let r = &d * &w * d.transpose();
        let s = &gamma * &w * d.transpose();
        let nu = DVector::from_column_slice(m.innovation.as_slice());

        let innovation_cov = &h * &self.p * h.transpose() + r;
        let Some(chol) = innovation_cov.cholesky() else {
            return Applied::NotPositive;
        };
        let nis = nu.dot(&chol.solve(&nu));
        let gated = settings.gate_nis > 0.0 && nis > settings.gate_nis;

        let mut fx = self.x.clone();
        fx[PHI_A] += dt * m.phid_a;
        fx[PHI_B] += dt * m.phid_b;
        let predicted = &phi * &self.p * phi.transpose() + q;
        if gated {
            self.x = fx;
            self.p = predicted;
        } else {
            let m_mat = &phi * &self.p * h.transpose() + &s;
            let k = chol.solve(&m_mat.transpose()).transpose();
            let x = fx + &k * &nu;
            let p = predicted - &k * (&h * &self.p * phi.transpose() + s.transpose());
            self.x = x;
            self.p = p;
        }
        self.p = (&self.p + self.p.transpose()) * 0.5;
        Applied::Done { nis, gated }
    }
}

/// Stack matrices, sized at compile time: `SMatrix` throughout.
#[derive(Debug, Clone)]
pub struct StaticAlgebra {
    x: StateVector,
    p: StateMatrix,
}

impl DenseAlgebra for StaticAlgebra {
    fn new(prior_sigma: &[f64; ERROR_STATE_COUNT]) -> Self {
        let mut p = StateMatrix::zeros();
        for (i, sigma) in prior_sigma.iter().enumerate() {
            p[(2 + i, 2 + i)] = sigma * sigma;
        }
        StaticAlgebra {
            x: StateVector::zeros(),
            p,
        }
    }

    fn state(&self) -> StateVector {
        self.x
    }

    fn covariance(&self) -> StateMatrix {
        self.p
    }

    fn anchor(&mut self, encoder_a_rad: f64, encoder_b_rad: f64, variance: f64) {
        self.x[PHI_A] = encoder_a_rad;
        self.x[PHI_B] = encoder_b_rad;
        for phi in [PHI_A, PHI_B] {
            self.p.row_mut(phi).fill(0.0);
            self.p.column_mut(phi).fill(0.0);
            self.p[(phi, phi)] = variance;
        }
    }

    fn apply(&mut self, m: &DenseModel, settings: &FilterSettings, dt: f64) -> Applied {
        const N: usize = STATE_COUNT;
        let mut phi = SMatrix::<f64, N, N>::identity();
        let mut h = SMatrix::<f64, 3, N>::zeros();
        for j in 0..ERROR_STATE_COUNT {
            phi[(PHI_A, 2 + j)] = -dt * m.f[(1, j)];
            phi[(PHI_B, 2 + j)] = dt * m.f[(0, j)];
            h[(2, 2 + j)] = m.f[(2, j)];
        }
        h[(0, PHI_A)] = 1.0;
        h[(1, PHI_B)] = 1.0;
        let mut gamma = SMatrix::<f64, N, NOISE_COUNT>::zeros();
        let mut d = SMatrix::<f64, 3, NOISE_COUNT>::zeros();
        for j in 0..NOISE_COUNT {
            gamma[(PHI_A, j)] = -dt * m.g[(1, j)];
            gamma[(PHI_B, j)] = dt * m.g[(0, j)];
            d[(2, j)] = m.g[(2, j)];
        }
        d[(0, MID_A)] = 1.0;
        d[(0, HALF_DIFF_A)] = 1.0;
        d[(1, MID_B)] = 1.0;
        d[(1, HALF_DIFF_B)] = 1.0;
        let w = SMatrix::<f64, NOISE_COUNT, NOISE_COUNT>::from_diagonal(&m.w);

        let mut q = gamma * w * gamma.transpose();
        let bias_variance = settings.bias_variance_rate_rad2_s3 * dt;
        if bias_variance > 0.0 {
            for i in bias_states() {
                q[(i, i)] += bias_variance;
            }
        }
        let r = d * w * d.transpose();
        let s = gamma * w * d.transpose();
        let nu = m.innovation;

        let innovation_cov = h * self.p * h.transpose() + r;
        let Some(chol) = innovation_cov.cholesky() else {
            return Applied::NotPositive;
        };
        let nis = nu.dot(&chol.solve(&nu));
        let gated = settings.gate_nis > 0.0 && nis > settings.gate_nis;

        let mut fx = self.x;
        fx[PHI_A] += dt * m.phid_a;
        fx[PHI_B] += dt * m.phid_b;
        let predicted = phi * self.p * phi.transpose() + q;
        if gated {
            self.x = fx;
            self.p = predicted;
        } else {
            let m_mat = phi * self.p * h.transpose() + s;
            let k = chol.solve(&m_mat.transpose()).transpose();
            self.x = fx + k * nu;
            self.p = predicted - k * (h * self.p * phi.transpose() + s.transpose());
        }
        self.p = (self.p + self.p.transpose()) * 0.5;
        Applied::Done { nis, gated }
    }
}
