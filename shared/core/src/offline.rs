//! One run of a scenario in one process: simulator, acquisition, motor, filter and attitude
//! in lockstep. The same library code runs across processes in the real-time pipeline.

use crate::attitude::{
    AttitudeIntegrator, attitude_error_rad, body_increment_from_a, body_increment_from_b,
};
use crate::devices::Device;
use crate::devices::DeviceReading;
use crate::devices::align::{Aligned, Aligner};
use crate::devices::transport::seconds_to_ns;
use crate::filter::{FilterSettings, ModulationFilter, Refusal, StepReport};
use crate::health::Unit;
use crate::health::spare::{AttitudeSource, Decision, Spare, UnitState};
use crate::motor::MotorCommand;
use crate::motor_safety::SafeMotorController;
use crate::sample::SensorSample;
use crate::scenario::Scenario;
use crate::simulator::{MAX_READINGS_PER_TICK, Simulator, TruthSample};
use crate::state::{GyroErrors, STATE_COUNT, StateVector};
use nalgebra::UnitQuaternion;

/// The simulator's devices through the acquisition's alignment, as the pipeline's `sim` and
/// `acquisition` make them: the filter's samples, each with the truth at its end.
pub struct SimulatedAcquisition {
    simulator: Simulator,
    aligner: Aligner,
    readings: Vec<DeviceReading>,
    /// The truth of the ticks not yet aligned, by tick index.
    truths: [Option<TruthSample>; 8],
}

impl SimulatedAcquisition {
    pub fn new(scenario: &Scenario) -> SimulatedAcquisition {
        SimulatedAcquisition {
            simulator: Simulator::new(scenario),
            aligner: Aligner::new(scenario),
            readings: Vec::with_capacity(MAX_READINGS_PER_TICK),
            truths: [None; 8],
        }
    }

    /// The next aligned sample and its truth; None at the end of the run.
    pub fn next_sample(&mut self) -> Option<(Aligned, TruthSample)> {
        self.next_sample_with(|_, _| {})
    }

    /// As [`SimulatedAcquisition::next_sample`], with `transport` editing each tick's
    /// arrived readings first (tests: a lost, late or mis-stamped reading).
    pub fn next_sample_with(
        &mut self,
        mut transport: impl FnMut(u64, &mut Vec<DeviceReading>),
    ) -> Option<(Aligned, TruthSample)> {
        loop {
            let truth = self.simulator.next_tick(&mut self.readings)?;
            transport(truth.index, &mut self.readings);
            self.truths[truth.index as usize % 8] = Some(truth);
            let now_ns = seconds_to_ns(truth.time_s);
            let (aligned, _) = self.aligner.align(truth.index, now_ns, &self.readings);
            if let Some(aligned) = aligned {
                let k = aligned.sample.index;
                let truth = self.truths[k as usize % 8]
                    .filter(|t| t.index == k)
                    .expect("the truth of a sample within the alignment delay is kept");
                return Some((aligned, truth));
            }
        }
    }

    pub fn submit_command(&mut self, command: MotorCommand) {
        self.simulator.submit_command(command);
    }

    pub fn simulator(&self) -> &Simulator {
        &self.simulator
    }

    pub fn aligner(&self) -> &Aligner {
        &self.aligner
    }
}

/// A view of one step, borrowed from the run.
pub struct StepView<'a> {
    pub sample: &'a SensorSample,
    /// The aligned sample with what was missing from it.
    pub aligned: &'a Aligned,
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
    /// The nominal sample period, s.
    pub nominal_period_s: f64,
    pub compensated: AttitudeIntegrator,
    pub raw: AttitudeIntegrator,
    pub compensated_error_rad: f64,
    pub raw_error_rad: f64,
}

impl AttitudeTracks {
    pub fn new(initial: UnitQuaternion<f64>, nominal_period_s: f64) -> AttitudeTracks {
        AttitudeTracks {
            nominal_period_s,
            compensated: AttitudeIntegrator::new(initial),
            raw: AttitudeIntegrator::new(initial),
            compensated_error_rad: 0.0,
            raw_error_rad: 0.0,
        }
    }

    /// The acquisition's interval, unless a time fault moved a sample's time: then the
    /// nominal one for the samples between.
    fn interval_s(&self, previous: &SensorSample, sample: &SensorSample) -> f64 {
        let nominal_s = self.nominal_period_s * sample.index.saturating_sub(previous.index) as f64;
        let measured_s = sample.time_s - previous.time_s;
        if (measured_s - nominal_s).abs() <= 0.5 * self.nominal_period_s {
            measured_s
        } else {
            nominal_s
        }
    }

    /// Integrates one interval, ending at `sample`, that started at `previous` (over the
    /// interval between their times, which the acquisition measured).
    pub fn step(&mut self, previous: &SensorSample, sample: &SensorSample, estimate: &GyroErrors) {
        let dt_s = self.interval_s(previous, sample);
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

    /// Integrates one interval with IMU A, the spare, on the compensated track (IMU B is
    /// out); the raw track holds the body rate, having no raw B reading to integrate.
    pub fn step_from_a(
        &mut self,
        previous: &SensorSample,
        sample: &SensorSample,
        estimate: &GyroErrors,
    ) {
        let dt_s = self.interval_s(previous, sample);
        let (start, end) = (previous.encoder_a_rad, sample.encoder_a_rad);
        match body_increment_from_a(&sample.gyro_a_rad_s, start, end, dt_s, estimate) {
            Some(inc) if inc.iter().all(|v| v.is_finite()) => self.compensated.step(&inc),
            _ => self.compensated.break_sequence(),
        }
        self.raw.hold_body_rate();
    }

    /// Holds the body rate on both tracks over an interval whose readings cannot be used
    /// ([`AttitudeIntegrator::hold_body_rate`]).
    pub fn hold_last_increment(&mut self) {
        self.compensated.hold_body_rate();
        self.raw.hold_body_rate();
    }

    pub fn measure_against(&mut self, truth: &TruthSample) {
        self.compensated_error_rad =
            attitude_error_rad(&self.compensated.attitude(), &truth.attitude);
        self.raw_error_rad = attitude_error_rad(&self.raw.attitude(), &truth.attitude);
    }
}

/// The whole chain for one scenario, stepped one sample at a time.
pub struct OfflineRun {
    source: SimulatedAcquisition,
    motor: SafeMotorController,
    filter: ModulationFilter,
    /// The last sample integrated (a held one keeps the last usable values).
    nominal_period_s: f64,
    previous: Option<SensorSample>,
    /// Whether `previous` holds the last usable values rather than its own.
    previous_held: bool,
    last_usable: Option<SensorSample>,
    /// The last sample, if IMU A and its encoder were in it.
    previous_a: Option<SensorSample>,
    current: Option<(Aligned, TruthSample, Result<StepReport, Refusal>)>,
    attitude: Option<AttitudeTracks>,
    /// The second unit as a spare (`filter.redundancy`).
    spare: Option<Spare>,
}

impl OfflineRun {
    pub fn new(scenario: &Scenario) -> OfflineRun {
        let filter = ModulationFilter::new(FilterSettings::from_scenario(scenario));
        OfflineRun {
            source: SimulatedAcquisition::new(scenario),
            motor: SafeMotorController::from_scenario(scenario),
            spare: scenario
                .filter
                .redundancy
                .then(|| Spare::new(scenario, &filter)),
            filter,
            nominal_period_s: scenario.sample_period_s(),
            previous: None,
            previous_held: false,
            last_usable: None,
            previous_a: None,
            current: None,
            attitude: None,
        }
    }

    /// What the spare logic found and did, if it runs.
    pub fn spare(&self) -> Option<&Spare> {
        self.spare.as_ref()
    }

    /// The constant errors the simulator drew.
    pub fn true_errors(&self) -> GyroErrors {
        *self.source.simulator().errors()
    }

    /// Number of samples the run will produce.
    pub fn sample_count(&self) -> usize {
        self.source.simulator().sample_count()
    }

    /// Advances one sample; None at the end of the run.
    pub fn next_step(&mut self) -> Option<StepView<'_>> {
        self.next_step_with(|_, _| {})
    }

    /// As [`OfflineRun::next_step`], with `transport` editing each tick's arrived readings
    /// (see [`SimulatedAcquisition::next_sample_with`]).
    pub fn next_step_with(
        &mut self,
        transport: impl FnMut(u64, &mut Vec<DeviceReading>),
    ) -> Option<StepView<'_>> {
        let (aligned, truth) = self.source.next_sample_with(transport)?;
        let period_s = self.nominal_period_s;
        let sample = aligned.sample;
        // What the pipeline's motor, filter and attitude do with the acquisition's sample.
        let decision = match (&mut self.spare, aligned.usable()) {
            (Some(spare), true) => spare.before_filter(&sample),
            (Some(spare), false) => {
                spare.gap();
                Decision {
                    filter_sample: false,
                    attitude_from: AttitudeSource::Hold,
                }
            }
            _ => Decision {
                filter_sample: true,
                attitude_from: AttitudeSource::ImuB,
            },
        };
        let (command, report) = if aligned.usable() {
            let command =
                self.motor
                    .command(sample.index, sample.encoder_a_rad, sample.encoder_b_rad);
            let report = if decision.filter_sample {
                self.filter.process(&sample)
            } else {
                Err(self
                    .filter
                    .refuse_unusable(sample.index, "a unit is out (device check)"))
            };
            if let Some(spare) = &mut self.spare {
                spare.after_filter(&sample, &mut self.filter, report.is_ok());
            }
            (command, report)
        } else {
            let refusal = self
                .filter
                .refuse_unusable(sample.index, "flagged suspect by the acquisition");
            (self.motor.open_loop(sample.index), Err(refusal))
        };
        self.source.submit_command(command);
        let tracks = self
            .attitude
            .get_or_insert_with(|| AttitudeTracks::new(truth.attitude, period_s));
        let estimate = self.filter.estimated_errors();
        // IMU A and its encoder in this sample and the one before: with the spare on, the
        // attitude goes on with A where B's parts are missing or were (a held interval).
        let a_present =
            !aligned.missing.contains(Device::ImuA) && !aligned.missing.contains(Device::EncoderA);
        let spare_a_in = self
            .spare
            .as_ref()
            .is_some_and(|s| s.state(Unit::ImuA) == UnitState::In);
        let previous_a = self
            .previous_a
            .filter(|p| spare_a_in && a_present && p.index + 1 == sample.index);
        let b_usable = aligned.usable_for_attitude();
        match &self.previous {
            None => {}
            Some(previous) if b_usable && !self.previous_held => match decision.attitude_from {
                AttitudeSource::ImuB => tracks.step(previous, &sample, &estimate),
                AttitudeSource::ImuA => tracks.step_from_a(previous, &sample, &estimate),
                AttitudeSource::Hold => tracks.hold_last_increment(),
            },
            // IMU B's parts missing, or back after held values whose encoder angle is
            // stale: IMU A if it can, else the body rate held (as the pipeline's attitude
            // does).
            Some(_) => match previous_a {
                Some(previous_a) => tracks.step_from_a(&previous_a, &sample, &estimate),
                None => tracks.hold_last_increment(),
            },
        }
        let integrated = if b_usable {
            self.last_usable = Some(sample);
            sample
        } else {
            // The last usable sample's values held over this interval.
            let mut held = self.last_usable.unwrap_or_default();
            held.index = sample.index;
            held.time_s = sample.time_s;
            held
        };
        self.previous_a = a_present.then_some(sample);
        tracks.measure_against(&truth);
        self.previous_held = !aligned.usable_for_attitude();
        self.previous = Some(integrated);
        self.current = Some((aligned, truth, report));
        let (aligned, truth, report) = self.current.as_ref().expect("just stored");
        Some(StepView {
            sample: &aligned.sample,
            aligned,
            truth,
            report,
            filter: &self.filter,
            attitude: self.attitude.as_ref().expect("just stored"),
        })
    }

    pub fn filter(&self) -> &ModulationFilter {
        &self.filter
    }

    /// The acquisition's alignment (its counters).
    pub fn aligner(&self) -> &Aligner {
        self.source.aligner()
    }
}
