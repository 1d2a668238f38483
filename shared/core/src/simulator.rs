//! The hardware stand-in: true attitude, platform angles, both gyro triads (equation 1,
//! exact, each sample the mean rate over its interval) and both encoders.

use crate::frames::{Mat3, Vec3, body_to_platform_a, mounting_delta, rotation_x};
use crate::motion::{BodyMotion, ModulationProfile};
use crate::motor::{MotorCommand, PlatformState};
use crate::scenario::Scenario;
use crate::sensors::{BiasDrift, EncoderModel, Stream, draw_gyro_errors, normal, rng};
use crate::state::GyroErrors;
use crate::units::{RAD_PER_DEG, arw_to_sample_sigma_rad_s};
use nalgebra::{Quaternion, UnitQuaternion};
use rand_chacha::ChaCha8Rng;

/// What the sensors deliver for one sample time: both triads' mean rates over the interval
/// that ends at `time_s`, and both encoder angles at `time_s`. Sample 0 carries encoder
/// angles only (no interval has elapsed); its gyro fields are zero.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorSample {
    pub index: u64,
    pub time_s: f64,
    pub gyro_a_rad_s: Vec3,
    pub gyro_b_rad_s: Vec3,
    pub encoder_a_rad: f64,
    pub encoder_b_rad: f64,
}

/// What really happened at one sample time; flight code never sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    pub index: u64,
    pub time_s: f64,
    /// Body to reference frame.
    pub attitude: UnitQuaternion<f64>,
    pub body_rate_rad_s: Vec3,
    pub phi_a_rad: f64,
    pub phi_b_rad: f64,
    /// The gyro errors in force (bias including its drift, if any).
    pub errors: GyroErrors,
}

/// Four-point Gauss-Legendre nodes on [-1, 1] and their weights: exact for polynomials of
/// degree 7, so the interval mean of these smooth rates is exact to rounding.
const GAUSS_NODES: [f64; 4] = [
    -0.861_136_311_594_052_6,
    -0.339_981_043_584_856_3,
    0.339_981_043_584_856_3,
    0.861_136_311_594_052_6,
];
const GAUSS_WEIGHTS: [f64; 4] = [
    0.347_854_845_137_453_9,
    0.652_145_154_862_546_1,
    0.652_145_154_862_546_1,
    0.347_854_845_137_453_9,
];

pub struct Simulator {
    dt_s: f64,
    sample_count: usize,
    motion: BodyMotion,
    errors: GyroErrors,
    transfer_a: Mat3,
    transfer_b: Mat3,
    mounting: Mat3,
    gyro_sigma_rad_s: f64,
    drift: Option<BiasDrift>,
    drift_a: Vec3,
    drift_b: Vec3,
    encoder_a: EncoderModel,
    encoder_b: EncoderModel,
    gyro_noise: ChaCha8Rng,
    encoder_noise: ChaCha8Rng,
    next_index: u64,
    attitude: UnitQuaternion<f64>,
    platform_a: PlatformState,
    platform_b: PlatformState,
    /// Commands by `from_sample % 4`.
    commands: [Option<MotorCommand>; 4],
    in_force: MotorCommand,
    late_commands: u64,
    consecutive_late: u64,
}

impl Simulator {
    pub fn new(s: &Scenario) -> Simulator {
        let errors = draw_gyro_errors(s);
        let [x, y, z] = s.motion.initial_attitude_xyz_deg.map(|d| d * RAD_PER_DEG);
        Simulator {
            dt_s: s.sample_period_s(),
            sample_count: s.sample_count(),
            motion: BodyMotion::from_scenario(s),
            transfer_a: errors.a.transfer_matrix(),
            transfer_b: errors.b.transfer_matrix(),
            mounting: mounting_delta(errors.delta_rad),
            errors,
            gyro_sigma_rad_s: arw_to_sample_sigma_rad_s(
                s.gyro.arw_deg_sqrt_h,
                s.run.sample_rate_hz,
            ),
            drift: BiasDrift::from_scenario(s),
            drift_a: Vec3::zeros(),
            drift_b: Vec3::zeros(),
            encoder_a: EncoderModel::from_scenario(s, 0),
            encoder_b: EncoderModel::from_scenario(s, 1),
            gyro_noise: rng(s.run.seed, Stream::GyroNoise),
            encoder_noise: rng(s.run.seed, Stream::EncoderNoise),
            next_index: 0,
            attitude: UnitQuaternion::from_euler_angles(x, y, z),
            platform_a: Self::initial_platform(s),
            platform_b: Self::initial_platform(s),
            commands: [None; 4],
            in_force: MotorCommand::default(),
            late_commands: 0,
            consecutive_late: 0,
        }
    }

    /// Both platforms start on the profile, already turning at its rate.
    fn initial_platform(s: &Scenario) -> PlatformState {
        let start = ModulationProfile::from_scenario(s).at(0.0);
        PlatformState {
            angle_rad: start.angle_rad,
            rate_rad_s: start.rate_rad_s,
        }
    }

    /// Hands the sim a motor command; the command from sample `k` drives the interval that
    /// ends at sample `k + 2`.
    pub fn submit_command(&mut self, command: MotorCommand) {
        self.commands[(command.from_sample % 4) as usize] = Some(command);
    }

    /// Whether the motor command the next sample's interval needs has arrived (always true
    /// for the first two samples, which run on the initial command).
    pub fn has_due_command(&self) -> bool {
        let Some(due) = self.next_index.checked_sub(2) else {
            return true;
        };
        self.commands[(due % 4) as usize].is_some_and(|c| c.from_sample == due)
    }

    /// Intervals for which the due motor command had not arrived (the last one was held).
    pub fn late_commands(&self) -> u64 {
        self.late_commands
    }

    /// The command for the interval that ends at sample `index`.
    fn command_for(&mut self, index: u64) -> MotorCommand {
        if index < 2 {
            return self.in_force;
        }
        let due = index - 2;
        match self.commands[(due % 4) as usize] {
            Some(c) if c.from_sample == due => {
                self.in_force = c;
                self.consecutive_late = 0;
            }
            _ => {
                self.late_commands += 1;
                self.consecutive_late += 1;
                // The drive's own watchdog: one late command is held, then the platform
                // coasts at its rate rather than accelerate on a stale command.
                if self.consecutive_late > 1 {
                    self.in_force.accel_a_rad_s2 = 0.0;
                    self.in_force.accel_b_rad_s2 = 0.0;
                }
            }
        }
        self.in_force
    }

    /// The constant errors this run drew.
    pub fn errors(&self) -> &GyroErrors {
        &self.errors
    }

    /// Total number of samples, including the encoder-only sample 0.
    pub fn sample_count(&self) -> usize {
        self.sample_count + 1
    }

    fn time_of(&self, index: u64) -> f64 {
        index as f64 * self.dt_s
    }

    /// True rate of platform A's frame and of platform B's frame, each in its own frame,
    /// `tau` into the interval that starts at `t0`.
    fn platform_rates(&self, t0: f64, tau: f64, command: &MotorCommand) -> (Vec3, Vec3) {
        let w = self.motion.body_rate_rad_s(t0 + tau);
        let a = self.platform_a.at(command.accel_a_rad_s2, tau);
        let b = self.platform_b.at(command.accel_b_rad_s2, tau);
        let rate_a = body_to_platform_a(a.angle_rad) * (w + Vec3::new(0.0, a.rate_rad_s, 0.0));
        let rate_b =
            rotation_x(b.angle_rad) * (self.mounting * w + Vec3::new(b.rate_rad_s, 0.0, 0.0));
        (rate_a, rate_b)
    }

    /// Mean platform rates over `[t0, t0 + dt]`.
    fn mean_platform_rates(&self, t0: f64, command: &MotorCommand) -> (Vec3, Vec3) {
        let half = self.dt_s / 2.0;
        let mut sum_a = Vec3::zeros();
        let mut sum_b = Vec3::zeros();
        for (node, weight) in GAUSS_NODES.iter().zip(GAUSS_WEIGHTS) {
            let (a, b) = self.platform_rates(t0, half * (1.0 + node), command);
            sum_a += a * weight;
            sum_b += b * weight;
        }
        (sum_a / 2.0, sum_b / 2.0)
    }

    /// Classical RK4 on the quaternion over `[t0, t0 + dt]` with the analytic body rate,
    /// in two sub-steps: error far below a nanoradian over the paper's run.
    fn integrate_attitude(&mut self, t0: f64) {
        let derivative = |q: &Quaternion<f64>, t: f64| {
            let w = self.motion.body_rate_rad_s(t);
            q * Quaternion::new(0.0, w.x, w.y, w.z) * 0.5
        };
        let h = self.dt_s / 2.0;
        let mut q = *self.attitude.quaternion();
        for sub in 0..2 {
            let t = t0 + sub as f64 * h;
            let k1 = derivative(&q, t);
            let k2 = derivative(&(q + k1 * (h / 2.0)), t + h / 2.0);
            let k3 = derivative(&(q + k2 * (h / 2.0)), t + h / 2.0);
            let k4 = derivative(&(q + k3 * h), t + h);
            q += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        self.attitude = UnitQuaternion::from_quaternion(q);
    }

    /// The next sample and its truth, or None after the run's last sample.
    pub fn next_sample(&mut self) -> Option<(SensorSample, TruthSample)> {
        let index = self.next_index;
        if index as usize > self.sample_count {
            return None;
        }
        self.next_index += 1;
        let t = self.time_of(index);
        let mut sample = SensorSample {
            index,
            time_s: t,
            ..SensorSample::default()
        };
        if index > 0 {
            let t0 = self.time_of(index - 1);
            let command = self.command_for(index);
            let (mean_a, mean_b) = self.mean_platform_rates(t0, &command);
            self.platform_a.advance(command.accel_a_rad_s2, self.dt_s);
            self.platform_b.advance(command.accel_b_rad_s2, self.dt_s);
            if let Some(drift) = self.drift {
                drift.step(&mut self.drift_a, &mut self.gyro_noise);
                drift.step(&mut self.drift_b, &mut self.gyro_noise);
            }
            let sigma = self.gyro_sigma_rad_s;
            let noise_a = Vec3::from_fn(|_, _| sigma * normal(&mut self.gyro_noise));
            let noise_b = Vec3::from_fn(|_, _| sigma * normal(&mut self.gyro_noise));
            sample.gyro_a_rad_s =
                self.transfer_a * mean_a + self.errors.a.bias_rad_s + self.drift_a + noise_a;
            sample.gyro_b_rad_s =
                self.transfer_b * mean_b + self.errors.b.bias_rad_s + self.drift_b + noise_b;
            self.integrate_attitude(t0);
        }
        let (phi_a_rad, phi_b_rad) = (self.platform_a.angle_rad, self.platform_b.angle_rad);
        sample.encoder_a_rad = self
            .encoder_a
            .measure(phi_a_rad, normal(&mut self.encoder_noise));
        sample.encoder_b_rad = self
            .encoder_b
            .measure(phi_b_rad, normal(&mut self.encoder_noise));
        let mut errors = self.errors;
        errors.a.bias_rad_s += self.drift_a;
        errors.b.bias_rad_s += self.drift_b;
        let truth = TruthSample {
            index,
            time_s: t,
            attitude: self.attitude,
            body_rate_rad_s: self.motion.body_rate_rad_s(t),
            phi_a_rad,
            phi_b_rad,
            errors,
        };
        Some((sample, truth))
    }
}

impl Iterator for Simulator {
    type Item = (SensorSample, TruthSample);
    fn next(&mut self) -> Option<Self::Item> {
        self.next_sample()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn null_scenario() -> Scenario {
        Scenario::load(
            None,
            &[
                "gyro.arw_deg_sqrt_h=0".into(),
                "gyro.bias_deg_h=0".into(),
                "gyro.scale_factor_ppm=0".into(),
                "gyro.misalignment_mrad=0".into(),
                "mounting.delta_mrad=0".into(),
                "encoder.noise_arcsec=0".into(),
                "encoder.resolution_bits=0".into(),
                "run.duration_s=1".into(),
            ],
        )
        .unwrap()
    }

    #[test]
    fn error_free_gyro_reads_the_mean_platform_rate() {
        let s = null_scenario();
        let mut sim = Simulator::new(&s);
        let (first, _) = sim.next_sample().unwrap();
        assert_eq!(first.gyro_a_rad_s, Vec3::zeros());
        let (sample, truth) = sim.nth(99).unwrap();
        assert_eq!(sample.index, 100);
        // The platform-A reading expressed in the body, minus the platform rate, is the body
        // rate (to second order in the interval).
        let phi = truth.phi_a_rad;
        let body = body_to_platform_a(phi).transpose() * sample.gyro_a_rad_s;
        let phid = ModulationProfile::from_scenario(&s)
            .at(truth.time_s - 0.0005)
            .rate_rad_s;
        let w_mid = BodyMotion::from_scenario(&s).body_rate_rad_s(truth.time_s - 0.0005);
        assert!((body - Vec3::new(0.0, phid, 0.0) - w_mid).norm() < 1e-3);
        assert!((sample.encoder_a_rad - phi).abs() < 1e-15);
    }

    #[test]
    fn runs_are_reproducible() {
        let s = Scenario::load(None, &["run.duration_s=0.1".into()]).unwrap();
        let a: Vec<_> = Simulator::new(&s).map(|(x, _)| x).collect();
        let b: Vec<_> = Simulator::new(&s).map(|(x, _)| x).collect();
        assert_eq!(a.len(), 101);
        assert_eq!(a, b);
    }

    #[test]
    fn attitude_integration_matches_a_constant_rate_rotation() {
        let s = Scenario::load(
            None,
            &[
                "motion.body_rate_amplitude_rad_s=[0.0, 0.0, 0.3]".into(),
                "motion.body_rate_frequency_hz=[0.0, 0.0, 0.0]".into(),
                "motion.body_rate_phase_deg=[0.0, 0.0, 90.0]".into(),
                "run.duration_s=10".into(),
            ],
        )
        .unwrap();
        let (_, truth) = Simulator::new(&s).last().unwrap();
        let expected = UnitQuaternion::from_euler_angles(0.0, 0.0, 3.0);
        assert!(truth.attitude.angle_to(&expected) < 1e-12);
    }
}
