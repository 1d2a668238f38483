//! `motor`: closes both platforms' position loops on the encoder angles and tracks the
//! modulation profile. A sample whose encoders cannot be used gets the open-loop
//! feed-forward command, so the platforms keep following the profile; a platform whose
//! encoder is stuck is braked to rest and held until it reads clean again
//! (`dimu_core::motor_safety`). Where the scenario
//! names PWM motor drives (`[hardware.motor_a]`, `[hardware.motor_b]`), each command also
//! goes to its drive, clamped to the drive's limit; a drive is disabled when its command is
//! not finite, at the end of the run, and by the launcher if this process dies.

use dimu_core::motor_safety::SafeMotorController;
use dimu_drivers::pwm::MotorDrive;
use dimu_drivers::scenario::open_motor_drives;
use dimu_runtime::faults::Findings;
use dimu_runtime::graph::{self, ProcessId};
use dimu_runtime::messages::{MotorCommandMsg, SensorSampleMsg, flags};
use dimu_runtime::pipeline::run_stage;
use dimu_runtime::pipeline::stage::Stage;
use std::process::ExitCode;

/// The process body; `main` of the `dimu-motor` binary and of `dimu process motor`.
pub fn run() -> ExitCode {
    run_stage(|setup| {
        Ok(Motor {
            controller: SafeMotorController::from_scenario(setup.scenario),
            drives: open_motor_drives(&setup.scenario.hardware)?,
        })
    })
}

pub struct Motor {
    controller: SafeMotorController,
    /// Platform A's and B's PWM drives, where the scenario has them.
    drives: [Option<MotorDrive>; 2],
}

impl Motor {
    pub fn simulated(controller: SafeMotorController) -> Motor {
        Motor {
            controller,
            drives: [None, None],
        }
    }

    /// Sends each platform's command to its drive; a drive that cannot take it (a command
    /// that is not finite, a write that fails) is disabled and reported once.
    fn drive(&mut self, accel_rad_s2: [f64; 2]) {
        for (drive, accel) in self.drives.iter_mut().zip(accel_rad_s2) {
            let Some(d) = drive else { continue };
            if let Err(e) = d.command(accel) {
                dimu_runtime::log_line!("motor: drive disabled: {e}");
                let _ = d.disable();
                *drive = None;
            }
        }
    }
}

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
            self.controller.command(
                sample.sample_index,
                sample.encoder_a_rad,
                sample.encoder_b_rad,
            )
        } else {
            self.controller.open_loop(sample.sample_index)
        };
        self.drive([c.accel_a_rad_s2, c.accel_b_rad_s2]);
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

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_core::scenario::Scenario;
    use dimu_runtime::faults::Detection;

    fn motor() -> Motor {
        let s = Scenario::default();
        Motor::simulated(SafeMotorController::from_scenario(&s))
    }

    fn sample(index: u64, flags: u32) -> SensorSampleMsg {
        SensorSampleMsg {
            sample_index: index,
            encoder_a_rad: 0.3,
            encoder_b_rad: -0.2,
            flags,
            ..Default::default()
        }
    }

    #[test]
    fn bad_encoders_get_the_open_loop_command() {
        let (mut closed, mut open) = (motor(), motor());
        let mut expected = motor();
        let mut c = MotorCommandMsg::default();
        closed.answer(&sample(5, 0), Findings::default(), &mut c);
        let loop_command = expected.controller.command(5, 0.3, -0.2);
        assert_eq!(
            (c.from_sample, c.accel_a_rad_s2),
            (5, loop_command.accel_a_rad_s2)
        );
        let mut checks = Findings::default();
        checks.insert(Detection::OutOfRange);
        open.answer(&sample(5, flags::END_OF_RUN), checks, &mut c);
        let feed_forward = motor().controller.open_loop(5);
        assert_eq!(c.accel_a_rad_s2, feed_forward.accel_a_rad_s2);
        assert_eq!(
            c.flags,
            flags::END_OF_RUN,
            "only the end of the run is passed on"
        );
        let mut suspect = motor();
        suspect.answer(&sample(5, flags::SUSPECT), Findings::default(), &mut c);
        assert_eq!(c.accel_b_rad_s2, feed_forward.accel_b_rad_s2);
        assert_eq!(c.flags, 0);
    }
}
