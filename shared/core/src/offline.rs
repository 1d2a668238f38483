//! One run of a scenario in one process: simulator, filter and attitude in lockstep. The
//! same library code runs across processes in the real-time pipeline.

use crate::attitude::{AttitudeIntegrator, attitude_error_rad, body_increment_from_b};
use crate::filter::{FilterSettings, ModulationFilter, Refusal, StepReport};
use crate::motion::ModulationProfile;
use crate::motor::MotorController;
use crate::scenario::Scenario;
use crate::simulator::{SensorSample, Simulator, TruthSample};
use crate::state::{GyroErrors, STATE_COUNT, StateVector};
use nalgebra::UnitQuaternion;

/// A view of one step, borrowed from the run.
pub struct StepView<'a> {
    pub sample: &'a SensorSample,
    pub truth: &'a TruthSample,
    pub report: &'a Result<StepReport, Refusal>,
    pub filter: &'a ModulationFilter,
    pub attitude: &'a AttitudeTracks,
}

impl StepView<'_> {
    /// The true value of every state at this step.
    pub fn true_state(&self) -> StateVector {
        true_state(self.truth)
    }

    /// Estimate minus truth.
    pub fn state_error(&self) -> StateVector {
        self.filter.state() - self.true_state()
    }
}

pub fn true_state(truth: &TruthSample) -> StateVector {
    let mut x = StateVector::zeros();
    x[0] = truth.phi_a_rad;
    x[1] = truth.phi_b_rad;
    x.fixed_rows_mut::<{ STATE_COUNT - 2 }>(2)
        .copy_from(&truth.errors.to_error_vector());
    x
}

/// Attitude integrated with the compensated and with the raw rate of IMU B.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeTracks {
    pub compensated: AttitudeIntegrator,
    pub raw: AttitudeIntegrator,
    pub compensated_error_rad: f64,
    pub raw_error_rad: f64,
}

impl AttitudeTracks {
    pub fn new(initial: UnitQuaternion<f64>) -> AttitudeTracks {
        AttitudeTracks {
            compensated: AttitudeIntegrator::new(initial),
            raw: AttitudeIntegrator::new(initial),
            compensated_error_rad: 0.0,
            raw_error_rad: 0.0,
        }
    }

    /// Integrates one interval, ending at `sample`, that started at `previous`.
    pub fn step(
        &mut self,
        previous: &SensorSample,
        sample: &SensorSample,
        estimate: &GyroErrors,
        dt_s: f64,
    ) {
        let (start, end) = (previous.encoder_b_rad, sample.encoder_b_rad);
        match body_increment_from_b(&sample.gyro_b_rad_s, start, end, dt_s, estimate) {
            Some(inc) if inc.iter().all(|v| v.is_finite()) => self.compensated.step(&inc),
            _ => self.compensated.break_sequence(),
        }
        match body_increment_from_b(&sample.gyro_b_rad_s, start, end, dt_s, &GyroErrors::ZERO) {
            Some(inc) if inc.iter().all(|v| v.is_finite()) => self.raw.step(&inc),
            _ => self.raw.break_sequence(),
        }
    }

    /// Repeats the last interval's body increment on both tracks (the rate held over an
    /// interval whose readings cannot be used).
    pub fn hold_last_increment(&mut self) {
        self.compensated.repeat_last_increment();
        self.raw.repeat_last_increment();
    }

    pub fn measure_against(&mut self, truth: &TruthSample) {
        self.compensated_error_rad =
            attitude_error_rad(&self.compensated.attitude(), &truth.attitude);
        self.raw_error_rad = attitude_error_rad(&self.raw.attitude(), &truth.attitude);
    }
}

/// The whole chain for one scenario, stepped one sample at a time.
pub struct OfflineRun {
    simulator: Simulator,
    motor: MotorController,
    filter: ModulationFilter,
    dt_s: f64,
    previous: Option<SensorSample>,
    current: Option<(SensorSample, TruthSample, Result<StepReport, Refusal>)>,
    attitude: Option<AttitudeTracks>,
}

impl OfflineRun {
    pub fn new(scenario: &Scenario) -> OfflineRun {
        OfflineRun {
            simulator: Simulator::new(scenario),
            motor: MotorController::new(
                ModulationProfile::from_scenario(scenario),
                scenario.sample_period_s(),
            ),
            filter: ModulationFilter::new(FilterSettings::from_scenario(scenario)),
            dt_s: scenario.sample_period_s(),
            previous: None,
            current: None,
            attitude: None,
        }
    }

    /// The constant errors the simulator drew.
    pub fn true_errors(&self) -> GyroErrors {
        *self.simulator.errors()
    }

    /// Number of samples the run will produce.
    pub fn sample_count(&self) -> usize {
        self.simulator.sample_count()
    }

    /// Advances one sample; None at the end of the run.
    pub fn next_step(&mut self) -> Option<StepView<'_>> {
        let (sample, truth) = self.simulator.next_sample()?;
        let command = self
            .motor
            .command(sample.index, sample.encoder_a_rad, sample.encoder_b_rad);
        self.simulator.submit_command(command);
        let report = self.filter.process(&sample);
        let tracks = self
            .attitude
            .get_or_insert_with(|| AttitudeTracks::new(truth.attitude));
        if let Some(previous) = &self.previous {
            tracks.step(
                previous,
                &sample,
                &self.filter.estimated_errors(),
                self.dt_s,
            );
        }
        tracks.measure_against(&truth);
        self.previous = Some(sample);
        self.current = Some((sample, truth, report));
        let (sample, truth, report) = self.current.as_ref().expect("just stored");
        Some(StepView {
            sample,
            truth,
            report,
            filter: &self.filter,
            attitude: self.attitude.as_ref().expect("just stored"),
        })
    }

    pub fn filter(&self) -> &ModulationFilter {
        &self.filter
    }
}
