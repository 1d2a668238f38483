//! `motor`: closes both platforms' position loops on the encoder angles and tracks the
//! modulation profile. A sample whose encoders cannot be used gets the open-loop
//! feed-forward command, so the platforms keep following the profile.

use dimu_core::motion::ModulationProfile;
use dimu_core::motor::MotorController;
use dimu_runtime::faults::Findings;
use dimu_runtime::graph::{self, ProcessId};
use dimu_runtime::messages::{MotorCommandMsg, SensorSampleMsg, flags};
use dimu_runtime::pipeline::stage::{Stage, run_stage};
use std::process::ExitCode;

/// The process body; `main` of the `dimu-motor` binary and of `dimu process motor`.
pub fn run() -> ExitCode {
    run_stage(|ctx| {
        Ok(Motor(MotorController::new(
            ModulationProfile::from_scenario(&ctx.scenario),
            ctx.timing.sample_period_s,
        )))
    })
}

pub struct Motor(MotorController);

impl Stage for Motor {
    type Input = SensorSampleMsg;
    type Output = MotorCommandMsg;
    const PROCESS: ProcessId = ProcessId::Motor;
    const INPUT: graph::Topic<SensorSampleMsg> = graph::SENSOR_SAMPLE;
    const OUTPUT: graph::Topic<MotorCommandMsg> = graph::MOTOR_COMMAND;

    fn answer(
        &mut self,
        sample: &SensorSampleMsg,
        checks: Findings,
        command: &mut MotorCommandMsg,
    ) -> Findings {
        let c = if checks.usable() && sample.flags & flags::SUSPECT == 0 {
            self.0.command(
                sample.sample_index,
                sample.encoder_a_rad,
                sample.encoder_b_rad,
            )
        } else {
            self.0.open_loop(sample.sample_index)
        };
        *command = MotorCommandMsg {
            from_sample: c.from_sample,
            accel_a_rad_s2: c.accel_a_rad_s2,
            accel_b_rad_s2: c.accel_b_rad_s2,
            flags: sample.flags & flags::END_OF_RUN,
            ..Default::default()
        };
        command.header.sample_time_ns = sample.header.sample_time_ns;
        Findings::default()
    }
}
