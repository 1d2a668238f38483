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
//! (stack, static). Only this linear algebra is theirs: the step model (compensated rates,
//! innovation, the Jacobian rows `F`, the noise inputs `C_pA^b`, `C_pB^b`, `alpha`, `beta`)
//! is the filter's own `StepModel`, and the sample sequencing (checks, anchoring, refusals,
//! gating, counters, rate predictors) is the filter's own `StepSequencer`, which drives
//! either reference through the `StepAlgebra` trait exactly as it drives the structured
//! step (all three are hidden items of `dimu_core::filter`). So the references are the same
//! filter as `ModulationFilter`, step for step, and what they check is the structured linear
//! algebra and the closed forms `q_phi`, `r` and `s` of the model, which they do not use.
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
//! G = [C_pA^b, -C_pB^b, alpha, beta, 0, 0]          (3 x 10; from the StepModel)
//! Gamma = [-dt G(1,:); dt G(0,:); 0]                (27 x 10)
//! D = [e_mA + e_hA; e_mB + e_hB; G(2,:)]            (3 x 10)
//! ```
//!
//! which gives exactly the `Q`, `R` and `S` of `filter.rs`.
#![allow(dead_code)] // each including target uses a different part

use dimu_core::filter::{
    Applied, FilterCounters, FilterSettings, Refusal, StepAlgebra, StepModel, StepReport,
    StepSequencer,
};
use dimu_core::offline::OfflineRun;
use dimu_core::sample::SensorSample;
use dimu_core::scenario::Scenario;
use dimu_core::state::{
    EPS_A, EPS_B, ERROR_STATE_COUNT, PHI_A, PHI_B, STATE_COUNT, StateMatrix, StateVector,
};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use std::borrow::Cow;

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

/// How the noise enters the rate difference, `G` (3 x 10), and the diagonal of `W`, from
/// the filter's step model and settings.
fn noise_input(
    m: &StepModel,
    settings: &FilterSettings,
) -> (SMatrix<f64, 3, NOISE_COUNT>, SVector<f64, NOISE_COUNT>) {
    let mut g = SMatrix::<f64, 3, NOISE_COUNT>::zeros();
    g.fixed_view_mut::<3, 3>(0, 0).copy_from(&m.c_pa_b);
    g.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-m.c_pb_b));
    g.set_column(MID_A, &m.alpha);
    g.set_column(MID_B, &m.beta);
    let sg = settings.gyro_sigma_rad_s;
    let mut w = SVector::<f64, NOISE_COUNT>::zeros();
    w.fixed_rows_mut::<6>(0).fill(sg * sg);
    // The start reading is midpoint plus half-difference; the two are independent, each of
    // the midpoint's variance, when both readings are equally noisy (every synchronous
    // run, which is what the references are checked on).
    w[MID_A] = m.midpoint_variance_rad2[0];
    w[HALF_DIFF_A] = m.midpoint_variance_rad2[0];
    w[MID_B] = m.midpoint_variance_rad2[1];
    w[HALF_DIFF_B] = m.midpoint_variance_rad2[1];
    (g, w)
}

/// The state and covariance storage and the dense step: the only part that differs between
/// the dynamic and the static reference (and, through `StepAlgebra`, from the filter).
pub trait DenseAlgebra: StepAlgebra + Clone {
    /// Zero state, covariance `prior`.
    fn new(prior: &StateMatrix) -> Self;
    fn covariance(&self) -> StateMatrix;
}

/// A dense step driven by the filter's own sequencing.
#[derive(Debug, Clone)]
pub struct ReferenceFilter<A> {
    sequencer: StepSequencer,
    algebra: A,
}

pub type DenseDynamicFilter = ReferenceFilter<DynamicAlgebra>;
pub type DenseStaticFilter = ReferenceFilter<StaticAlgebra>;

impl<A: DenseAlgebra> ReferenceFilter<A> {
    pub fn new(settings: FilterSettings) -> ReferenceFilter<A> {
        ReferenceFilter {
            algebra: A::new(&settings.prior_covariance()),
            sequencer: StepSequencer::new(settings),
        }
    }

    pub fn state(&self) -> StateVector {
        self.algebra.state().into_owned()
    }

    pub fn covariance(&self) -> StateMatrix {
        self.algebra.covariance()
    }

    pub fn counters(&self) -> FilterCounters {
        self.sequencer.counters()
    }

    pub fn process(&mut self, sample: &SensorSample) -> Result<StepReport, Refusal> {
        self.sequencer.process(&mut self.algebra, sample)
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
    fn new(prior: &StateMatrix) -> Self {
        DynamicAlgebra {
            x: DVector::zeros(STATE_COUNT),
            p: DMatrix::from_column_slice(STATE_COUNT, STATE_COUNT, prior.as_slice()),
        }
    }

    fn covariance(&self) -> StateMatrix {
        StateMatrix::from_column_slice(self.p.as_slice())
    }
}

impl StepAlgebra for DynamicAlgebra {
    fn state(&self) -> Cow<'_, StateVector> {
        Cow::Owned(StateVector::from_column_slice(self.x.as_slice()))
    }

    fn anchor(&mut self, encoder_a_rad: f64, encoder_b_rad: f64, variance_rad2: [f64; 2]) {
        self.x[PHI_A] = encoder_a_rad;
        self.x[PHI_B] = encoder_b_rad;
        for (phi, variance) in [PHI_A, PHI_B].into_iter().zip(variance_rad2) {
            self.p.row_mut(phi).fill(0.0);
            self.p.column_mut(phi).fill(0.0);
            self.p[(phi, phi)] = variance;
        }
    }

    fn apply(&mut self, m: &StepModel, settings: &FilterSettings) -> Applied {
        let n = STATE_COUNT;
        let dt = m.dt;
        let (g, w) = noise_input(m, settings);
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
            gamma[(PHI_A, j)] = -dt * g[(1, j)];
            gamma[(PHI_B, j)] = dt * g[(0, j)];
            d[(2, j)] = g[(2, j)];
        }
        d[(0, MID_A)] = 1.0;
        d[(0, HALF_DIFF_A)] = 1.0;
        d[(1, MID_B)] = 1.0;
        d[(1, HALF_DIFF_B)] = 1.0;
        let w = DMatrix::from_diagonal(&DVector::from_column_slice(w.as_slice()));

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
        let gated = settings.gated(nis);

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
        Applied::Done { nis, gated }
    }

    fn symmetrise(&mut self) {
        self.p = (&self.p + self.p.transpose()) * 0.5;
    }
}

/// Stack matrices, sized at compile time: `SMatrix` throughout.
#[derive(Debug, Clone)]
pub struct StaticAlgebra {
    x: StateVector,
    p: StateMatrix,
}

impl DenseAlgebra for StaticAlgebra {
    fn new(prior: &StateMatrix) -> Self {
        StaticAlgebra {
            x: StateVector::zeros(),
            p: *prior,
        }
    }

    fn covariance(&self) -> StateMatrix {
        self.p
    }
}

impl StepAlgebra for StaticAlgebra {
    fn state(&self) -> Cow<'_, StateVector> {
        Cow::Borrowed(&self.x)
    }

    fn anchor(&mut self, encoder_a_rad: f64, encoder_b_rad: f64, variance_rad2: [f64; 2]) {
        self.x[PHI_A] = encoder_a_rad;
        self.x[PHI_B] = encoder_b_rad;
        for (phi, variance) in [PHI_A, PHI_B].into_iter().zip(variance_rad2) {
            self.p.row_mut(phi).fill(0.0);
            self.p.column_mut(phi).fill(0.0);
            self.p[(phi, phi)] = variance;
        }
    }

    fn apply(&mut self, m: &StepModel, settings: &FilterSettings) -> Applied {
        const N: usize = STATE_COUNT;
        let dt = m.dt;
        let (g, w) = noise_input(m, settings);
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
            gamma[(PHI_A, j)] = -dt * g[(1, j)];
            gamma[(PHI_B, j)] = dt * g[(0, j)];
            d[(2, j)] = g[(2, j)];
        }
        d[(0, MID_A)] = 1.0;
        d[(0, HALF_DIFF_A)] = 1.0;
        d[(1, MID_B)] = 1.0;
        d[(1, HALF_DIFF_B)] = 1.0;
        let w = SMatrix::<f64, NOISE_COUNT, NOISE_COUNT>::from_diagonal(&w);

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
        let gated = settings.gated(nis);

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
        Applied::Done { nis, gated }
    }

    fn symmetrise(&mut self) {
        self.p = (self.p + self.p.transpose()) * 0.5;
    }
}
