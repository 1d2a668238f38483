//! The scenario's `[devices.*]` and `[acquisition]` sections: how each simulated device
//! times, stamps and delivers its readings, and how the acquisition aligns them. Datasheet
//! units (Hz, us, ppm, percent); every field has a default, and all defaults together are
//! the synchronous case (both triads and both encoders sampled at the run's sample
//! instants, stamped exactly, delivered at once), which gives the estimates of a scenario
//! without these sections bit for bit.

use super::Device;
use crate::scenario::ScenarioError;
use serde::{Deserialize, Serialize};

/// What a gyro triad delivers per sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImuOutput {
    /// The mean angular rate over the sample interval, rad/s (most MEMS parts).
    #[default]
    Rate,
    /// The angle increment over the sample interval, rad (ADIS1647x `deltang`).
    DeltaAngle,
}

/// Timing and transport of one device.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeviceTimingConfig {
    /// Nominal output rate, Hz; omitted means the run's `sample_rate_hz`. IMU B, the
    /// master, always runs at the run's rate.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// The rate as a multiple of the run's `sample_rate_hz` (instead of `rate_hz`, so that a
    /// scenario keeps its device ratios at any run rate).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_multiple: Option<f64>,
    /// Instant of the device's first sample after IMU B's first (which is t = 0), us, under
    /// a second (IMU B's is 0 by definition). What it does to the alignment is its part
    /// modulo one period.
    pub phase_us: f64,
    /// Frequency error of the device's own clock, ppm (positive: the device runs fast).
    pub clock_drift_ppm: f64,
    /// One-sigma jitter of the timestamp the machine puts on each reading, us.
    pub timestamp_jitter_us: f64,
    /// Mean delay from the sample instant to the reading reaching the computer, us.
    pub latency_us: f64,
    /// One-sigma jitter of that delay (never below zero), us.
    pub latency_jitter_us: f64,
    /// Readings lost in transport, percent.
    pub dropout_percent: f64,
    /// Gyro triads only: rate or delta-angle output.
    pub output: ImuOutput,
}

impl DeviceTimingConfig {
    /// The device's nominal rate in a run at `sample_rate_hz`, Hz.
    pub fn rate_hz(&self, sample_rate_hz: f64) -> f64 {
        match (self.rate_hz, self.rate_multiple) {
            (Some(hz), _) => hz,
            (None, Some(multiple)) => multiple * sample_rate_hz,
            (None, None) => sample_rate_hz,
        }
    }
}

impl Default for DeviceTimingConfig {
    fn default() -> Self {
        DeviceTimingConfig {
            rate_hz: None,
            rate_multiple: None,
            phase_us: 0.0,
            clock_drift_ppm: 0.0,
            timestamp_jitter_us: 0.0,
            latency_us: 0.0,
            latency_jitter_us: 0.0,
            dropout_percent: 0.0,
            output: ImuOutput::Rate,
        }
    }
}

/// The four devices' timing.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DevicesConfig {
    pub imu_a: DeviceTimingConfig,
    pub imu_b: DeviceTimingConfig,
    pub encoder_a: DeviceTimingConfig,
    pub encoder_b: DeviceTimingConfig,
}

impl DevicesConfig {
    pub fn of(&self, device: Device) -> &DeviceTimingConfig {
        match device {
            Device::ImuA => &self.imu_a,
            Device::ImuB => &self.imu_b,
            Device::EncoderA => &self.encoder_a,
            Device::EncoderB => &self.encoder_b,
        }
    }

    /// Whether every device is sampled at the run's instants and delivered at once.
    pub fn is_synchronous(&self) -> bool {
        Device::ALL.iter().all(|&d| {
            let c = self.of(d);
            c.rate_hz.is_none()
                && c.rate_multiple.is_none()
                && c.phase_us == 0.0
                && c.clock_drift_ppm == 0.0
                && c.timestamp_jitter_us == 0.0
                && c.latency_us == 0.0
                && c.latency_jitter_us == 0.0
                && c.dropout_percent == 0.0
        })
    }

    /// Checks every device's values against the run's sample rate.
    pub fn validate(&self, sample_rate_hz: f64) -> Result<(), ScenarioError> {
        for device in Device::ALL {
            let c = self.of(device);
            let field = |name: &'static str| -> &'static str { device_field(device, name) };
            let fail = |name: &'static str, reason: String| {
                Err(ScenarioError::Invalid {
                    field: field(name),
                    reason,
                })
            };
            if c.rate_hz.is_some() && c.rate_multiple.is_some() {
                return fail(
                    "rate_multiple",
                    "give rate_hz or rate_multiple, not both".into(),
                );
            }
            let rate = c.rate_hz(sample_rate_hz);
            if !(rate.is_finite() && rate > 0.0 && rate <= 100_000.0) {
                return fail("rate_hz", format!("{rate} Hz is not in (0, 100000]"));
            }
            if device == Device::ImuB && rate != sample_rate_hz {
                return fail(
                    "rate_hz",
                    format!(
                        "IMU B is the master clock and runs at run.sample_rate_hz \
                         ({sample_rate_hz} Hz), not {rate} Hz"
                    ),
                );
            }
            if device.is_encoder() && rate < sample_rate_hz {
                return fail(
                    "rate_hz",
                    format!(
                        "{rate} Hz is below the run's {sample_rate_hz} Hz: every interval \
                         needs an encoder reading on each side of its ends"
                    ),
                );
            }
            if !(0.0..1e6).contains(&c.phase_us) {
                return fail(
                    "phase_us",
                    format!("{} us is not in 0 .. 1000000 us", c.phase_us),
                );
            }
            if device == Device::ImuB && c.phase_us != 0.0 {
                return fail(
                    "phase_us",
                    "IMU B's first sample defines t = 0; give the others' phases".into(),
                );
            }
            if !(c.clock_drift_ppm.is_finite() && c.clock_drift_ppm.abs() <= 1000.0) {
                return fail(
                    "clock_drift_ppm",
                    format!("{} ppm is not in -1000..=1000", c.clock_drift_ppm),
                );
            }
            for (name, v) in [
                ("timestamp_jitter_us", c.timestamp_jitter_us),
                ("latency_us", c.latency_us),
                ("latency_jitter_us", c.latency_jitter_us),
            ] {
                if !(v.is_finite() && (0.0..=100_000.0).contains(&v)) {
                    return fail(name, format!("{v} us is not in 0..=100000"));
                }
            }
            if !(0.0..=50.0).contains(&c.dropout_percent) {
                return fail(
                    "dropout_percent",
                    format!("{} % is not in 0..=50", c.dropout_percent),
                );
            }
            if device.is_encoder() && c.output != ImuOutput::Rate {
                return fail("output", "an encoder delivers angles, not rates".into());
            }
        }
        Ok(())
    }
}

/// `devices.<device>.<name>` as a static field name for errors.
fn device_field(device: Device, name: &'static str) -> &'static str {
    macro_rules! fields {
        ($($field:literal),*) => {
            match (device, name) {
                $((Device::ImuA, $field) => concat!("devices.imu_a.", $field),
                  (Device::ImuB, $field) => concat!("devices.imu_b.", $field),
                  (Device::EncoderA, $field) => concat!("devices.encoder_a.", $field),
                  (Device::EncoderB, $field) => concat!("devices.encoder_b.", $field),)*
                _ => "devices",
            }
        };
    }
    fields!(
        "rate_hz",
        "rate_multiple",
        "phase_us",
        "clock_drift_ppm",
        "timestamp_jitter_us",
        "latency_us",
        "latency_jitter_us",
        "dropout_percent",
        "output"
    )
}

/// How the acquisition aligns the devices' readings into the filter's samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AcquisitionConfig {
    /// How many IMU B periods after an interval ends its aligned sample is made: the time
    /// the other devices' readings get to arrive. 0 suits the synchronous case; with
    /// latency and phase offsets, 2 (a reading after each interval end, plus transport).
    pub alignment_delay_samples: u32,
    /// Timestamp jitter the clock fits expect, us (the weight of their drift prior).
    pub timestamp_jitter_us: f64,
    /// One-sigma prior of a device clock's frequency error, ppm.
    pub clock_prior_ppm: f64,
    /// A reading stamped later than it arrived by more than this is refused, us.
    pub future_tolerance_us: f64,
    /// Widest gap between two encoder readings an angle is interpolated across, in encoder
    /// periods (1 = only neighbours; a dropped reading needs 2).
    pub max_encoder_gap_periods: f64,
}

impl Default for AcquisitionConfig {
    fn default() -> Self {
        AcquisitionConfig {
            alignment_delay_samples: 0,
            timestamp_jitter_us: 20.0,
            clock_prior_ppm: 100.0,
            future_tolerance_us: 100.0,
            max_encoder_gap_periods: 3.0,
        }
    }
}

impl AcquisitionConfig {
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let fail =
            |field: &'static str, reason: String| Err(ScenarioError::Invalid { field, reason });
        if self.alignment_delay_samples > 4 {
            return fail(
                "acquisition.alignment_delay_samples",
                format!("{} is not in 0..=4", self.alignment_delay_samples),
            );
        }
        for (field, v) in [
            ("acquisition.timestamp_jitter_us", self.timestamp_jitter_us),
            ("acquisition.future_tolerance_us", self.future_tolerance_us),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return fail(field, format!("{v} us is not a non-negative number"));
            }
        }
        if !(self.clock_prior_ppm.is_finite() && self.clock_prior_ppm > 0.0) {
            return fail(
                "acquisition.clock_prior_ppm",
                format!("{} ppm is not positive", self.clock_prior_ppm),
            );
        }
        if !(self.max_encoder_gap_periods.is_finite() && self.max_encoder_gap_periods >= 1.0) {
            return fail(
                "acquisition.max_encoder_gap_periods",
                format!("{} is below 1 period", self.max_encoder_gap_periods),
            );
        }
        Ok(())
    }
}
