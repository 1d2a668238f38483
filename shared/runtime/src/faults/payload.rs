//! What faults and checks need from a message: its sample index and time (its
//! [`DataMessage`] accessors, generated from its declaration in [`crate::messages`]), and
//! its data (the physical values, not the header or counters) to freeze, garble, bias and
//! check, which is each message's own fault semantics and written here by hand.

use super::spec::FaultParams;
use crate::messages::DataMessage;
use crate::messages::{AttitudeMsg, DeviceFrame, EstimateMsg, MotorCommandMsg, SensorSampleMsg};
use dimu_core::devices::{Device, Quantity};
use dimu_core::state::{EPS_B, ERROR_STATE_COUNT};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// The most physical values any message has (a full device frame's readings).
const MAX_VALUES: usize = 3 * crate::messages::FRAME_READINGS;

/// Bounds beyond which a value is implausible (out of range), per message kind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DataLimits {
    pub max_rate_rad_s: f64,
    pub max_angle_rad: f64,
    pub max_accel_rad_s2: f64,
    /// The prior one-sigma of each error state; an estimate beyond `estimate_sigmas` of
    /// them is implausible.
    pub prior_sigma: [f64; ERROR_STATE_COUNT],
    pub estimate_sigmas: f64,
}

/// Largest plausible platform acceleration command, rad/s^2 (the profile needs 0.3, the
/// loop's start-up transient a few).
const MAX_ACCEL_RAD_S2: f64 = 100.0;
/// An estimate beyond this many prior sigmas is implausible.
const ESTIMATE_SIGMAS: f64 = 20.0;

impl DataLimits {
    /// The pipeline's bounds for `scenario`: the filter's own rate and angle limits and prior.
    pub fn for_scenario(scenario: &dimu_core::scenario::Scenario) -> DataLimits {
        let settings = dimu_core::filter::FilterSettings::from_scenario(scenario);
        DataLimits {
            max_rate_rad_s: settings.max_rate_rad_s,
            max_angle_rad: settings.max_angle_rad,
            max_accel_rad_s2: MAX_ACCEL_RAD_S2,
            prior_sigma: settings.prior_sigma,
            estimate_sigmas: ESTIMATE_SIGMAS,
        }
    }
}

/// Why a message's data is unusable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataProblem {
    NonFinite,
    OutOfRange,
}

/// A message that faults can act on and checks can judge.
pub trait FaultPayload: DataMessage {
    /// Moves the sample's timestamp by `dt_s` (a clock fault); a message without a time of
    /// its own says what its time is.
    fn shift_time(&mut self, dt_s: f64, _period_s: f64) {
        if let Some(time_s) = self.time_s() {
            self.set_time_s(time_s + dt_s);
        }
    }
    /// Visits every physical value of the message.
    fn for_each_value(&mut self, visit: &mut dyn FnMut(&mut f64));
    /// Plausible but wrong: biased or scaled as `params` say.
    fn make_wrong(&mut self, params: &FaultParams);
    /// Range checks beyond finiteness.
    fn in_range(&self, limits: &DataLimits) -> bool;

    /// Takes `frozen`'s data, keeping this message's header, index and time (a stuck
    /// sensor: fresh samples, frozen values).
    fn freeze_to(&mut self, frozen: &Self) {
        let mut values = [0.0; MAX_VALUES];
        let mut n = 0;
        let mut copy = *frozen;
        copy.for_each_value(&mut |v| {
            values[n.min(MAX_VALUES - 1)] = *v;
            n += 1;
        });
        let mut i = 0;
        self.for_each_value(&mut |v| {
            *v = values[i.min(MAX_VALUES - 1)];
            i += 1;
        });
    }

    /// Random values: one in eight NaN, one in eight +-Inf, the rest uniform over +-1e3.
    fn garble(&mut self, rng: &mut ChaCha8Rng) {
        self.for_each_value(&mut |v| {
            *v = match rng.random_range(0..8) {
                0 => f64::NAN,
                1 => {
                    if rng.random_bool(0.5) {
                        f64::INFINITY
                    } else {
                        f64::NEG_INFINITY
                    }
                }
                _ => rng.random_range(-1e3..1e3),
            }
        });
    }

    /// A hash of the data's bits: equal for a stuck sensor's repeated values.
    fn data_signature(&self) -> u64 {
        let mut hash = 0xcbf2_9ce4_8422_2325u64;
        let mut copy = *self;
        copy.for_each_value(&mut |v| {
            hash ^= v.to_bits();
            hash = hash.wrapping_mul(0x0100_0000_01b3);
        });
        hash
    }

    /// Non-finite values first, then the range checks.
    fn check_data(&self, limits: &DataLimits) -> Result<(), DataProblem> {
        let mut finite = true;
        let mut copy = *self;
        copy.for_each_value(&mut |v| finite &= v.is_finite());
        if !finite || !self.time_s().is_none_or(f64::is_finite) {
            Err(DataProblem::NonFinite)
        } else if !self.in_range(limits) {
            Err(DataProblem::OutOfRange)
        } else {
            Ok(())
        }
    }
}

fn sensor_in_range(gyros: [&[f64; 3]; 2], encoders: [f64; 2], limits: &DataLimits) -> bool {
    gyros
        .iter()
        .all(|g| g.iter().all(|w| w.abs() <= limits.max_rate_rad_s))
        && encoders.iter().all(|e| e.abs() <= limits.max_angle_rad)
}

/// A device frame's values are its readings' counts; a wrong one is IMU A's rate readings
/// biased (delta-angle readings, whose interval the frame does not know, are left alone).
impl FaultPayload for DeviceFrame {
    /// A clock fault: the frame's time and every reading's timestamp move together.
    fn shift_time(&mut self, dt_s: f64, _period_s: f64) {
        self.time_s += dt_s;
        let dt_ns = (dt_s * 1e9).round() as i64;
        let n = (self.count as usize).min(self.readings.len());
        for r in &mut self.readings[..n] {
            r.timestamp_ns = r.timestamp_ns.saturating_add(dt_ns);
        }
    }
    fn for_each_value(&mut self, visit: &mut dyn FnMut(&mut f64)) {
        let n = (self.count as usize).min(self.readings.len());
        for r in &mut self.readings[..n] {
            let axes = if r.quantity == Quantity::Angle as u32 {
                1
            } else {
                3
            };
            r.raw[..axes].iter_mut().for_each(&mut *visit);
        }
    }
    fn make_wrong(&mut self, params: &FaultParams) {
        let n = (self.count as usize).min(self.readings.len());
        for r in &mut self.readings[..n] {
            if r.device == Device::ImuA as u32 && r.quantity == Quantity::Rate as u32 {
                r.raw
                    .iter_mut()
                    .for_each(|w| *w += params.bias_rad_s / r.scale);
            }
        }
    }
    fn in_range(&self, limits: &DataLimits) -> bool {
        self.used().iter().all(|r| {
            let bound = match Quantity::from_code(r.quantity as u8) {
                Some(Quantity::Rate) => limits.max_rate_rad_s,
                // An increment over at most a tenth of a second.
                Some(Quantity::DeltaAngle) => limits.max_rate_rad_s * 0.1,
                Some(Quantity::Angle) => limits.max_angle_rad,
                None => return false,
            };
            Device::from_code(r.device as u8).is_some()
                && (0..3).all(|axis| ((r.raw[axis] + r.offset) * r.scale).abs() <= bound)
        })
    }
}

/// Sensor samples carry the filter's readings in named fields (not the encoder variance
/// scales or the alignment age: they say how the readings were taken).
impl FaultPayload for SensorSampleMsg {
    fn for_each_value(&mut self, visit: &mut dyn FnMut(&mut f64)) {
        self.gyro_a_rad_s.iter_mut().for_each(&mut *visit);
        self.gyro_b_rad_s.iter_mut().for_each(&mut *visit);
        visit(&mut self.encoder_a_rad);
        visit(&mut self.encoder_b_rad);
    }
    fn make_wrong(&mut self, params: &FaultParams) {
        self.gyro_a_rad_s
            .iter_mut()
            .for_each(|w| *w += params.bias_rad_s);
    }
    fn in_range(&self, limits: &DataLimits) -> bool {
        let encoders = [self.encoder_a_rad, self.encoder_b_rad];
        sensor_in_range([&self.gyro_a_rad_s, &self.gyro_b_rad_s], encoders, limits)
    }
}

/// Commands carry no time of their own (their declaration names none).
impl FaultPayload for MotorCommandMsg {
    /// A command's time is the sample it answers.
    fn shift_time(&mut self, dt_s: f64, period_s: f64) {
        let samples = (dt_s / period_s).round() as i64;
        self.from_sample = self.from_sample.saturating_add_signed(samples);
    }
    fn for_each_value(&mut self, visit: &mut dyn FnMut(&mut f64)) {
        visit(&mut self.accel_a_rad_s2);
        visit(&mut self.accel_b_rad_s2);
    }
    fn make_wrong(&mut self, params: &FaultParams) {
        self.accel_a_rad_s2 *= 1.0 + params.scale;
        self.accel_b_rad_s2 *= 1.0 + params.scale;
    }
    fn in_range(&self, limits: &DataLimits) -> bool {
        self.accel_a_rad_s2.abs() <= limits.max_accel_rad_s2
            && self.accel_b_rad_s2.abs() <= limits.max_accel_rad_s2
    }
}

impl FaultPayload for EstimateMsg {
    /// The state; the covariance is garbled with it but not hashed (a stuck estimate shows
    /// in its state), and the NIS is NaN by design when a sample was refused.
    fn for_each_value(&mut self, visit: &mut dyn FnMut(&mut f64)) {
        self.state.iter_mut().for_each(&mut *visit);
    }
    fn make_wrong(&mut self, params: &FaultParams) {
        for axis in 0..3 {
            self.state[EPS_B + axis] += params.bias_rad_s;
        }
    }
    fn in_range(&self, limits: &DataLimits) -> bool {
        let angles_ok = self.state[..2]
            .iter()
            .all(|a| a.abs() <= limits.max_angle_rad * 2.0);
        let errors_ok = self.state[2..]
            .iter()
            .zip(&limits.prior_sigma)
            .all(|(x, sigma)| x.abs() <= limits.estimate_sigmas * sigma);
        let n = dimu_core::state::STATE_COUNT;
        let diagonal_ok = (0..n).all(|i| {
            let v = self.covariance[i * n + i];
            v.is_finite() && v >= 0.0
        });
        angles_ok && errors_ok && diagonal_ok
    }
    fn garble(&mut self, rng: &mut ChaCha8Rng) {
        let mut garbled = 0.0;
        self.for_each_value(&mut |v| {
            *v = match rng.random_range(0..8) {
                0 => f64::NAN,
                1 => f64::INFINITY,
                _ => rng.random_range(-1e3..1e3),
            };
            garbled = *v;
        });
        self.covariance
            .iter_mut()
            .step_by(29)
            .for_each(|v| *v = garbled);
    }
}

impl FaultPayload for AttitudeMsg {
    fn for_each_value(&mut self, visit: &mut dyn FnMut(&mut f64)) {
        self.compensated_wxyz.iter_mut().for_each(&mut *visit);
        self.raw_wxyz.iter_mut().for_each(&mut *visit);
    }
    /// Rotates the compensated attitude by `angle_rad` about body z.
    fn make_wrong(&mut self, params: &FaultParams) {
        let [w, x, y, z] = self.compensated_wxyz;
        let (s, c) = (0.5 * params.angle_rad).sin_cos();
        // q * (c, 0, 0, s)
        self.compensated_wxyz = [w * c - z * s, x * c + y * s, y * c - x * s, z * c + w * s];
    }
    /// Both attitudes unit quaternions.
    fn in_range(&self, _limits: &DataLimits) -> bool {
        let unit = |q: &[f64; 4]| (q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-6;
        unit(&self.compensated_wxyz) && unit(&self.raw_wxyz)
    }
}
