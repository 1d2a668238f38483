//! Platform position loops: the motor controller that makes both platforms track the
//! modulation profile from the encoder angles, and the platform dynamics it drives.
//!
//! A command computed from sample `k` acts over the interval `[t_(k+L-1), t_(k+L)]`, with the
//! lead `L` = 2 plus the acquisition's alignment delay ([`Scenario::motor_command_lead`]):
//! the sample is made `delay` periods after its interval ended, and one more period of
//! actuation delay gives the motor process a whole period to answer in the real-time
//! pipeline.
//!
//! [`Scenario::motor_command_lead`]: crate::scenario::Scenario::motor_command_lead

use crate::motion::{ModulationProfile, PlatformKinematics};

/// Commanded angular acceleration of both platforms, held over one interval.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorCommand {
    /// The sample whose encoder angles produced this command.
    pub from_sample: u64,
    pub accel_a_rad_s2: f64,
    pub accel_b_rad_s2: f64,
}

/// Closed bandwidth of the position loops, Hz, and their damping.
const LOOP_BANDWIDTH_HZ: f64 = 2.0;
const LOOP_DAMPING: f64 = 0.7;
/// Time constant of the low-pass on the encoder-difference rate estimate: 20 ms, well
/// inside the loop's bandwidth at any sample rate (a per-sample weight would not be).
const RATE_FILTER_TIME_CONSTANT_S: f64 = 0.02;

/// PD position loop with profile feedforward, one per platform.
#[derive(Debug, Clone)]
pub struct MotorController {
    profile: ModulationProfile,
    dt_s: f64,
    /// From a command's sample to the midpoint of the interval it drives, s.
    feedforward_lead_s: f64,
    kp: f64,
    kd: f64,
    /// Per-sample weight of the rate low-pass.
    rate_smoothing: f64,
    last: Option<(u64, [f64; 2])>,
    rate_estimate: [f64; 2],
    /// The reference rate through the same low-pass, so that the filter's lag cancels.
    reference_rate_estimate: f64,
    /// Each platform's offset from the profile (angle, rad; rate, rad/s), returning to zero
    /// critically damped: a platform re-acquiring the profile from where it was held, at
    /// rest ([`MotorController::restart_platform`]). Zero in a run without faults.
    reference_offset: [(f64, f64); 2],
}

/// Time constant of a held platform's return to its profile, s.
pub const REACQUIRE_TIME_CONSTANT_S: f64 = 1.0;

impl MotorController {
    /// The scenario's controller: its profile, sample period and command lead.
    pub fn from_scenario(s: &crate::scenario::Scenario) -> MotorController {
        MotorController::new(
            ModulationProfile::from_scenario(s),
            s.sample_period_s(),
            s.motor_command_lead(),
        )
    }

    /// The controller for a sample period and a command lead (in samples, at least 2).
    pub fn new(
        profile: ModulationProfile,
        sample_period_s: f64,
        command_lead: u64,
    ) -> MotorController {
        let wn = std::f64::consts::TAU * LOOP_BANDWIDTH_HZ;
        let start = profile.at(0.0).rate_rad_s;
        MotorController {
            profile,
            dt_s: sample_period_s,
            feedforward_lead_s: (command_lead as f64 - 0.5) * sample_period_s,
            kp: wn * wn,
            kd: 2.0 * LOOP_DAMPING * wn,
            rate_smoothing: (sample_period_s / RATE_FILTER_TIME_CONSTANT_S).min(1.0),
            last: None,
            rate_estimate: [start; 2],
            reference_rate_estimate: start,
            reference_offset: [(0.0, 0.0); 2],
        }
    }

    /// The profile both platforms track.
    pub fn profile(&self) -> &ModulationProfile {
        &self.profile
    }

    pub fn sample_period_s(&self) -> f64 {
        self.dt_s
    }

    /// Platform `i`'s rate as the loop estimates it from its encoder, rad/s.
    pub fn rate_estimate_rad_s(&self, i: usize) -> f64 {
        self.rate_estimate[i]
    }

    /// Platform `i`'s re-acquisition offset from the profile, rad: where the loop wants it
    /// is the profile's angle plus this.
    pub fn reference_offset_rad(&self, i: usize) -> f64 {
        self.reference_offset[i].0
    }

    /// Platform `i` (0 for A, 1 for B) takes up the loop again from `angle_rad`, at rest,
    /// at sample `index`: it tracks the profile plus an offset that starts where the
    /// platform is, at rest, and returns to zero critically damped with
    /// [`REACQUIRE_TIME_CONSTANT_S`], rather than being kicked back at once.
    pub fn restart_platform(&mut self, i: usize, index: u64, angle_rad: f64) {
        let t = index as f64 * self.dt_s;
        self.reference_offset[i] = (
            angle_rad - self.profile.at(t).angle_rad,
            -self.reference_rate_estimate,
        );
        self.rate_estimate[i] = 0.0;
        // The stored angles hold the bad readings of the time it was held.
        self.last = None;
    }

    /// The command answering the encoder angles of sample `index` (at `index * dt`).
    pub fn command(&mut self, index: u64, encoder_a_rad: f64, encoder_b_rad: f64) -> MotorCommand {
        let t = index as f64 * self.dt_s;
        let reference = self.profile.at(t);
        let feedforward = self
            .profile
            .at(t + self.feedforward_lead_s)
            .acceleration_rad_s2;
        let angles = [encoder_a_rad, encoder_b_rad];
        if let Some((last_index, last_angles)) = self.last
            && index == last_index + 1
        {
            for i in 0..2 {
                let raw = (angles[i] - last_angles[i]) / self.dt_s;
                self.rate_estimate[i] += self.rate_smoothing * (raw - self.rate_estimate[i]);
            }
            let reference_raw =
                (reference.angle_rad - self.profile.at(t - self.dt_s).angle_rad) / self.dt_s;
            self.reference_rate_estimate +=
                self.rate_smoothing * (reference_raw - self.reference_rate_estimate);
        }
        self.last = Some((index, angles));
        let offset = self.reference_offset;
        let accel = |i: usize| {
            feedforward
                + self.kp * (reference.angle_rad + offset[i].0 - angles[i])
                + self.kd * (self.reference_rate_estimate + offset[i].1 - self.rate_estimate[i])
        };
        let tau = REACQUIRE_TIME_CONSTANT_S;
        for (angle, rate) in &mut self.reference_offset {
            *rate += (-2.0 / tau * *rate - *angle / (tau * tau)) * self.dt_s;
            *angle += *rate * self.dt_s;
        }
        MotorCommand {
            from_sample: index,
            accel_a_rad_s2: accel(0),
            accel_b_rad_s2: accel(1),
        }
    }

    /// The command for a sample whose encoder angles cannot be used: the profile's
    /// feed-forward alone (open loop), and the next good sample restarts the rate estimate.
    pub fn open_loop(&mut self, index: u64) -> MotorCommand {
        let t = index as f64 * self.dt_s;
        let feedforward = self
            .profile
            .at(t + self.feedforward_lead_s)
            .acceleration_rad_s2;
        self.last = None;
        MotorCommand {
            from_sample: index,
            accel_a_rad_s2: feedforward,
            accel_b_rad_s2: feedforward,
        }
    }
}

/// A platform's true angle and rate; the motor's acceleration is held over each interval, so
/// within it the angle is an exact quadratic in time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlatformState {
    pub angle_rad: f64,
    pub rate_rad_s: f64,
}

impl PlatformState {
    /// Angle and rate `tau` seconds into an interval at constant acceleration.
    pub fn at(&self, accel_rad_s2: f64, tau_s: f64) -> PlatformKinematics {
        PlatformKinematics {
            angle_rad: self.angle_rad
                + self.rate_rad_s * tau_s
                + 0.5 * accel_rad_s2 * tau_s * tau_s,
            rate_rad_s: self.rate_rad_s + accel_rad_s2 * tau_s,
            acceleration_rad_s2: accel_rad_s2,
        }
    }

    pub fn advance(&mut self, accel_rad_s2: f64, dt_s: f64) {
        let end = self.at(accel_rad_s2, dt_s);
        self.angle_rad = end.angle_rad;
        self.rate_rad_s = end.rate_rad_s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The loop tracks at every sample rate (a rate filter tuned per sample once made it
    /// unstable at 100 Hz).
    #[test]
    fn tracks_the_profile_in_closed_loop_at_any_rate() {
        let profile = ModulationProfile {
            amplitude_rad: std::f64::consts::FRAC_PI_2,
            period_s: 15.0,
        };
        for (rate_hz, limit_rad) in [(100.0, 2e-6), (1000.0, 2e-8), (4000.0, 2e-9)] {
            let dt = 1.0 / rate_hz;
            let mut controller = MotorController::new(profile, dt, 2);
            let mut platform = PlatformState {
                angle_rad: 0.0,
                rate_rad_s: profile.at(0.0).rate_rad_s,
            };
            let mut queue = [MotorCommand::default(); 2];
            let mut worst: f64 = 0.0;
            for k in 1..=(30.0 * rate_hz) as u64 {
                // Interval [t_(k-1), t_k] uses the command from sample k - 2.
                let command = queue[(k % 2) as usize];
                platform.advance(command.accel_a_rad_s2, dt);
                worst = worst.max((platform.angle_rad - profile.at(k as f64 * dt).angle_rad).abs());
                queue[(k % 2) as usize] =
                    controller.command(k, platform.angle_rad, platform.angle_rad);
            }
            assert!(
                worst < limit_rad,
                "{rate_hz} Hz: tracking error {worst} rad"
            );
        }
    }
}
