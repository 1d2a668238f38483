//! The position loops made safe against a stuck encoder: a loop closed on an angle that no
//! longer moves while the profile moves on asks for ever more torque, and the platform
//! runs away (over 1 rad/s within a second in the default scenario). Each platform's
//! encoder is checked on every sample with the same checks the spare logic runs
//! ([`EncoderCheck`]); once it is stuck the platform is braked to rest open loop, from the rate it is believed to have (its
//! commands integrated, pulled towards the encoder's rate while that reads clean), and held
//! there: its modulation is frozen. A platform that falls [`STALL_LIMIT_RAD`] behind where
//! the loop wants it, its encoder fine, has a stalled motor: it is held the same way, rather
//! than pushed ever harder and flung back to the profile when the motor frees. A jumping or
//! noisy encoder is left to the loop, which rides it out (a jump is a step of the loop's
//! error, not a runaway). Once its encoder
//! has read clean for
//! [`RETURN_AFTER_SAMPLES`] samples, the loop takes it up again from where it stands and
//! brings it back to the profile smoothly ([`MotorController::restart_platform`]).
//!
//! In a run without faults the checks find nothing and every command is the bare loop's.

use crate::health::checks::{CheckSettings, EncoderCheck, Findings, platform_should_turn};
use crate::health::spare::RETURN_AFTER_SAMPLES;
use crate::motor::{MotorCommand, MotorController};
use crate::scenario::Scenario;

/// Deceleration that brings a held platform to rest, rad/s^2: from the profile's top rate
/// (0.66 rad/s in the default scenario) in under a second, about four times the profile's
/// own largest acceleration.
pub const BRAKE_RAD_S2: f64 = 1.0;

/// How far a tracking platform may fall behind where the loop wants it before its motor is
/// taken for stalled, rad: four times the spare's tracking limit (0.05 rad), well beyond
/// what the loop leaves in any scenario's clean run, and reached within half a second of a
/// stall at the profile's usual rates.
pub const STALL_LIMIT_RAD: f64 = 0.2;

/// What the loop does with one platform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlatformMode {
    /// Closed on its encoder, on the profile.
    Tracking,
    /// Its encoder is stuck: braking open loop.
    Braking,
    /// At rest, commanded nothing, until its encoder reads clean again (tried every
    /// [`RETURN_AFTER_SAMPLES`]: a held platform's encoder cannot show it is alive).
    Held,
}

/// [`MotorController`] with each platform's encoder watched.
#[derive(Debug, Clone)]
pub struct SafeMotorController {
    controller: MotorController,
    settings: CheckSettings,
    checks: [EncoderCheck; 2],
    clean_samples: [u32; 2],
    modes: [PlatformMode; 2],
    /// Each platform's rate as its commands give it, drawn towards the encoder's estimate
    /// while that reads clean, rad/s.
    believed_rate_rad_s: [f64; 2],
    /// Per-sample weight of that draw.
    rate_blend: f64,
}

/// Time constant of the believed rate's draw towards the encoder's, s.
const RATE_BLEND_TIME_CONSTANT_S: f64 = 0.05;

impl SafeMotorController {
    pub fn from_scenario(s: &Scenario) -> SafeMotorController {
        SafeMotorController::new(
            MotorController::from_scenario(s),
            CheckSettings::from_scenario(s),
        )
    }

    pub fn new(controller: MotorController, settings: CheckSettings) -> SafeMotorController {
        let dt_s = controller.sample_period_s();
        let start_rate_rad_s = controller.profile().at(0.0).rate_rad_s;
        SafeMotorController {
            believed_rate_rad_s: [start_rate_rad_s; 2],
            rate_blend: (dt_s / RATE_BLEND_TIME_CONSTANT_S).min(1.0),
            controller,
            settings,
            checks: [EncoderCheck::default(); 2],
            clean_samples: [0; 2],
            modes: [PlatformMode::Tracking; 2],
        }
    }

    pub fn modes(&self) -> [PlatformMode; 2] {
        self.modes
    }

    /// The command answering the encoder angles of sample `index`.
    pub fn command(&mut self, index: u64, encoder_a_rad: f64, encoder_b_rad: f64) -> MotorCommand {
        let dt_s = self.controller.sample_period_s();
        let reference = self.controller.profile().at(index as f64 * dt_s);
        let desired_rad =
            [0, 1].map(|i| reference.angle_rad + self.controller.reference_offset_rad(i));
        let mut command = self.controller.command(index, encoder_a_rad, encoder_b_rad);
        for (i, angle_rad) in [encoder_a_rad, encoder_b_rad].into_iter().enumerate() {
            // A held platform's encoder may rightly repeat its reading.
            let should_turn = match self.modes[i] {
                PlatformMode::Tracking => platform_should_turn(reference.rate_rad_s),
                PlatformMode::Braking => platform_should_turn(self.believed_rate_rad_s[i]),
                PlatformMode::Held => false,
            };
            let stuck = self.checks[i]
                .check(angle_rad, should_turn, &self.settings)
                .contains(Findings::STUCK);
            self.clean_samples[i] = if !stuck {
                self.clean_samples[i].saturating_add(1)
            } else {
                0
            };
            if self.modes[i] == PlatformMode::Tracking && !stuck {
                let encoder_rate = self.controller.rate_estimate_rad_s(i);
                self.believed_rate_rad_s[i] +=
                    self.rate_blend * (encoder_rate - self.believed_rate_rad_s[i]);
            }
            let stalled = (angle_rad - desired_rad[i]).abs() > STALL_LIMIT_RAD;
            self.modes[i] = match self.modes[i] {
                PlatformMode::Tracking if stuck || stalled => PlatformMode::Braking,
                PlatformMode::Braking | PlatformMode::Held
                    if self.clean_samples[i] >= RETURN_AFTER_SAMPLES =>
                {
                    self.controller.restart_platform(i, index, angle_rad);
                    PlatformMode::Tracking
                }
                mode => mode,
            };
            self.override_held(i, &mut command);
        }
        command
    }

    /// Replaces platform `i`'s command while it is not tracking (the brake, then nothing),
    /// and integrates the command into its believed rate.
    fn override_held(&mut self, i: usize, command: &mut MotorCommand) {
        let dt_s = self.controller.sample_period_s();
        let rate_rad_s = self.believed_rate_rad_s[i];
        let accel = match self.modes[i] {
            PlatformMode::Tracking => [command.accel_a_rad_s2, command.accel_b_rad_s2][i],
            PlatformMode::Braking => {
                -rate_rad_s.signum() * (rate_rad_s.abs() / dt_s).min(BRAKE_RAD_S2)
            }
            PlatformMode::Held => 0.0,
        };
        self.believed_rate_rad_s[i] += accel * dt_s;
        if self.modes[i] == PlatformMode::Braking && self.believed_rate_rad_s[i].abs() < 1e-9 {
            self.modes[i] = PlatformMode::Held;
        }
        match i {
            0 => command.accel_a_rad_s2 = accel,
            _ => command.accel_b_rad_s2 = accel,
        }
    }

    /// The command for a sample whose encoder angles cannot be used (see
    /// [`MotorController::open_loop`]); a platform braking or held stays so.
    pub fn open_loop(&mut self, index: u64) -> MotorCommand {
        let mut command = self.controller.open_loop(index);
        for i in 0..2 {
            self.override_held(i, &mut command);
        }
        command
    }
}

#[cfg(test)]
mod tests {
    use crate::devices::faults::{DeviceFaultKind, DeviceFaultSpec, FaultedPart};
    use crate::motion::ModulationProfile;
    use crate::offline::OfflineRun;
    use crate::scenario::Scenario;

    /// Platform B's true angle through a 20 s run with its encoder stuck for 2 s at 8 s:
    /// (the largest rate from 9 s to 10 s, the travel from 9 s to 10 s, the largest
    /// distance from the profile over the last second).
    fn platform_b_with_encoder_stuck() -> (f64, f64, f64) {
        let mut s = Scenario::load(None, &["run.duration_s=20".into()]).unwrap();
        s.schedule(DeviceFaultSpec::new(
            FaultedPart::EncoderB,
            DeviceFaultKind::Stuck,
            8.0,
            2.0,
        ));
        let profile = ModulationProfile::from_scenario(&s);
        let mut run = OfflineRun::new(&s);
        let (mut previous, mut at_9s): (Option<(f64, f64)>, Option<f64>) = (None, None);
        let (mut held_rate, mut held_travel, mut off_at_end) = (0.0f64, 0.0f64, 0.0f64);
        while let Some(step) = run.next_step() {
            let (t, phi) = (step.truth.time_s, step.truth.phi_b_rad);
            if (9.0..10.0).contains(&t) {
                let start = *at_9s.get_or_insert(phi);
                held_travel = held_travel.max((phi - start).abs());
                if let Some((t0, phi0)) = previous {
                    held_rate = held_rate.max(((phi - phi0) / (t - t0)).abs());
                }
            }
            if t >= 19.0 {
                off_at_end = off_at_end.max((phi - profile.at(t).angle_rad).abs());
            }
            previous = Some((t, phi));
        }
        (held_rate, held_travel, off_at_end)
    }

    /// The loop does not chase a stuck encoder: the platform is braked to rest within a
    /// second of the fault and held (the bare loop drove it off at over 1 rad/s), and after
    /// the encoder is back it returns to its profile. Held, it creeps at the believed
    /// rate's error (a few mrad/s) and twitches when the loop tries the encoder again,
    /// every 200 samples.
    #[test]
    fn a_stuck_encoder_freezes_its_platform_then_it_returns_to_the_profile() {
        let (held_rate, held_travel, off_at_end) = platform_b_with_encoder_stuck();
        assert!(held_rate < 0.03, "{held_rate} rad/s while held");
        assert!(held_travel < 0.01, "{held_travel} rad of travel while held");
        assert!(
            off_at_end < 0.05,
            "{off_at_end} rad from the profile at the end"
        );
    }

    /// Platform B's largest rate, rad/s, over a 20 s run with its motor stalled for 2 s at
    /// 8 s, from the stall's end on, and its largest distance from the profile over the last
    /// second.
    fn platform_b_after_a_stall() -> (f64, f64) {
        let mut s = Scenario::load(None, &["run.duration_s=20".into()]).unwrap();
        s.schedule(DeviceFaultSpec::new(
            FaultedPart::MotorB,
            DeviceFaultKind::Stalled,
            8.0,
            2.0,
        ));
        let profile = ModulationProfile::from_scenario(&s);
        let mut run = OfflineRun::new(&s);
        let mut previous: Option<(f64, f64)> = None;
        let (mut after_rate, mut off_at_end) = (0.0f64, 0.0f64);
        while let Some(step) = run.next_step() {
            let (t, phi) = (step.truth.time_s, step.truth.phi_b_rad);
            if let Some((t0, phi0)) = previous
                && t >= 10.0
            {
                after_rate = after_rate.max(((phi - phi0) / (t - t0)).abs());
            }
            if t >= 19.0 {
                off_at_end = off_at_end.max((phi - profile.at(t).angle_rad).abs());
            }
            previous = Some((t, phi));
        }
        (after_rate, off_at_end)
    }

    /// A stalled motor is not pushed ever harder: when it frees, the platform goes back to
    /// its profile at about 1 rad/s (the profile's own rate plus the critically damped
    /// return), where the bare loop, its error grown over the 2 s, flung it at 7.3 rad/s.
    #[test]
    fn a_freed_motor_returns_to_the_profile_gently() {
        let (after_rate, off_at_end) = platform_b_after_a_stall();
        assert!(after_rate < 1.5, "{after_rate} rad/s after the stall");
        assert!(
            off_at_end < 0.05,
            "{off_at_end} rad from the profile at the end"
        );
    }
}
