//! One run of a scenario in one process: simulator, acquisition, motor, filter and attitude
//! in lockstep. The same library code runs across processes in the real-time pipeline.

pub use crate::attitude_stepper::AttitudeTracks;
use crate::attitude_stepper::{AttitudeInput, AttitudeStepper};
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
    /// What the spare logic chose for this sample's attitude (IMU B without it).
    pub attitude_from: AttitudeSource,
    /// Whether the spare logic had IMU A in after this sample (false without it).
    pub imu_a_in: bool,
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

/// The whole chain for one scenario, stepped one sample at a time.
pub struct OfflineRun {
    source: SimulatedAcquisition,
    motor: SafeMotorController,
    filter: ModulationFilter,
    nominal_period_s: f64,
    current: Option<(Aligned, TruthSample, Result<StepReport, Refusal>)>,
    /// Made at the first sample, from its true attitude.
    attitude: Option<AttitudeStepper>,
    /// The second unit as a spare (`filter.redundancy`).
    spare: Option<Spare>,
    /// The last sample's attitude source and whether IMU A was in.
    decision: (AttitudeSource, bool),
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
            current: None,
            attitude: None,
            decision: (AttitudeSource::ImuB, false),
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
            (Some(spare), false) => spare.incomplete(),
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
                let reason = self.spare.as_ref().map_or("", Spare::withheld_reason);
                Err(self.filter.refuse_unusable(sample.index, reason))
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
        let stepper = self
            .attitude
            .get_or_insert_with(|| AttitudeStepper::new(truth.attitude, period_s));
        let estimate = self.filter.estimated_errors();
        let imu_a_in = self
            .spare
            .as_ref()
            .is_some_and(|s| s.state(Unit::ImuA) == UnitState::In);
        let a_usable =
            !aligned.missing.contains(Device::ImuA) && !aligned.missing.contains(Device::EncoderA);
        stepper.step(&AttitudeInput {
            sample: &sample,
            b_usable: aligned.usable_for_attitude(),
            a_usable,
            estimate: &estimate,
            source: decision.attitude_from,
            imu_a_in,
        });
        stepper.measure_against(&truth);
        self.decision = (decision.attitude_from, imu_a_in);
        self.current = Some((aligned, truth, report));
        let (aligned, truth, report) = self.current.as_ref().expect("just stored");
        Some(StepView {
            sample: &aligned.sample,
            aligned,
            truth,
            report,
            filter: &self.filter,
            attitude: self.attitude.as_ref().expect("just stored").tracks(),
            attitude_from: self.decision.0,
            imu_a_in: self.decision.1,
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
