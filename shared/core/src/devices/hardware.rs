//! The scenario's `[hardware]` section: which devices are real Linux devices (read and driven
//! through the kernel's IIO, generic-counter and PWM interfaces by `dimu-drivers`) instead of
//! the simulator's, and where `/sys` and `/dev` are (a setting, so that tests point them at a
//! fake tree). Absent, everything is simulated.

use super::Device;
use crate::scenario::ScenarioError;
use serde::{Deserialize, Serialize};

/// What a gyro triad's IIO channels deliver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IioChannels {
    /// `in_anglvel_{x,y,z}`: angular rate (BMI088 gyro, most parts).
    #[default]
    Anglvel,
    /// `in_deltaangl_{x,y,z}`: angle increments (ADIS1647x).
    Deltaangl,
}

/// A gyro triad on Linux IIO, buffered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IioImuConfig {
    /// The device's `name` in sysfs: the part as its driver names it (e.g. `adis16470`,
    /// `adis16477-1`, `bmi088_gyro`). Two identical parts share it: tell them apart by
    /// `label`, `bus_device` or `index`.
    pub name: String,
    /// Of the devices named `name`, the one whose `label` attribute reads this (the device
    /// tree's `label` property): the stable choice on a board with two identical parts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// Of the devices named `name`, the one on this bus device: the parent of
    /// `iio:deviceN` in `/sys/devices` (`spi0.0`, `spi1.0`, `1-0068`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bus_device: Option<String>,
    /// The device `iio:deviceN` (N is the probe order: stable only while the board and its
    /// device tree do not change).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index: Option<u32>,
    #[serde(default)]
    pub channels: IioChannels,
    /// Written to the device's `sampling_frequency`; omitted: the run's rate for IMU B, the
    /// device's `[devices]` rate for IMU A. Read back: a device that took another rate
    /// stops the run saying so.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sampling_frequency_hz: Option<f64>,
    /// What triggers the buffer's scans (`trigger/current_trigger`): omitted, the device's
    /// own data-ready trigger (`<name>-dev<N>`, which the ADIS16475 and bmg160 drivers
    /// register but do not select); `"hrtimer"`, a high-resolution timer trigger created
    /// through configfs at the device's rate; any other text, a registered trigger's name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trigger: Option<String>,
    /// The datasheet's sensitivity, degrees per LSB of the scan's value ((deg/s)/LSB for
    /// `anglvel`, deg/LSB for `deltaangl`), instead of the driver's `_scale` text (which
    /// the kernel prints to 9 decimals: 2.4 % low for the ADIS16470's rate). Needed for a
    /// part the drivers' parts table does not know whose `_scale` text is not exact.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_override_deg_per_lsb: Option<f64>,
    /// Scans the kernel buffer holds (`buffer/length`).
    #[serde(default = "default_buffer_length")]
    pub buffer_length: u32,
}

impl IioImuConfig {
    /// A device found by `name` alone, its own trigger, the run's rate, the driver's scale
    /// (or the parts table's), a 128-scan buffer.
    pub fn named(name: &str) -> IioImuConfig {
        IioImuConfig {
            name: name.to_string(),
            label: None,
            bus_device: None,
            index: None,
            channels: IioChannels::default(),
            sampling_frequency_hz: None,
            trigger: None,
            scale_override_deg_per_lsb: None,
            buffer_length: default_buffer_length(),
        }
    }
}

fn default_buffer_length() -> u32 {
    128
}

/// How an encoder's count is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CounterRead {
    /// `count0/count`, read when IMU B's scan arrives and stamped at the read: works with
    /// every counter driver.
    #[default]
    Count,
    /// Timestamped `struct counter_event`s from `/dev/counterN`, for a counter whose driver
    /// pushes an event with the count at each reading (`event`; the watch is set up at
    /// start).
    Events,
}

/// The kernel's counter events (`COUNTER_EVENT_*`, include/uapi/linux/counter.h). None fires
/// per count: an encoder's reading a period comes from a capture (the count latched when a
/// capture input fires, IMU B's data-ready line wired to it), or from an event a driver
/// raises at a rate of its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CounterEventKind {
    Overflow,
    Underflow,
    OverflowUnderflow,
    Threshold,
    Index,
    ChangeOfState,
    #[default]
    Capture,
}

/// An encoder on the Linux generic counter subsystem.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CounterEncoderConfig {
    /// The counter's `name` in sysfs.
    pub name: String,
    /// Counts per platform revolution (after the counter's quadrature mode).
    pub counts_per_revolution: u64,
    /// The count at zero platform angle.
    #[serde(default)]
    pub zero_count: i64,
    /// Write `zero_count` into `count0/count` at start, the platform being at its zero mark
    /// then (a quadrature counter starts at 0 wherever the platform is: without the preset
    /// a `zero_count` of half a revolution would make the start -pi). `false` for a count
    /// that is already absolute (an index-homed or absolute encoder).
    #[serde(default = "preset_by_default")]
    pub preset_zero_at_start: bool,
    #[serde(default)]
    pub read: CounterRead,
    /// With `read = "events"`: the event that carries count 0's value.
    #[serde(default)]
    pub event: CounterEventKind,
    /// With `read = "events"`: the event's channel (for a capture, the capture input).
    #[serde(default)]
    pub event_channel: u8,
}

fn preset_by_default() -> bool {
    true
}

/// A platform motor on the Linux PWM sysfs interface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PwmMotorConfig {
    /// `pwmchipN`.
    pub chip: u32,
    /// `pwmM` of that chip.
    pub channel: u32,
    pub period_ns: u64,
    /// The command (platform acceleration) at full duty, rad/s^2; commands are clamped to it.
    pub max_accel_rad_s2: f64,
    /// The GPIO `value` file of the stage's direction input (1: negative): what an
    /// ordinary PWM+DIR stage needs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction_path: Option<String>,
    /// Instead of a direction GPIO: the sign goes to the PWM polarity (`inversed` for a
    /// negative command), for a stage that reads an inverted waveform as reverse. Never the
    /// default: on a PWM+DIR stage an inverted waveform is a duty of `1 - d` forward, so a
    /// small reverse command would drive near full forward (issue 25).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub sign_by_polarity: bool,
}

/// Which devices are real, and where the kernel's trees are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HardwareConfig {
    pub sys_root: String,
    pub dev_root: String,
    /// Where configfs is mounted (for a gyro's `trigger = "hrtimer"`: its
    /// `iio/triggers/hrtimer/`).
    pub config_root: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub imu_a: Option<IioImuConfig>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub imu_b: Option<IioImuConfig>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub encoder_a: Option<CounterEncoderConfig>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub encoder_b: Option<CounterEncoderConfig>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motor_a: Option<PwmMotorConfig>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motor_b: Option<PwmMotorConfig>,
    /// The simulator writes its readings into these devices instead of publishing them (for
    /// a fake tree: the whole pipeline then runs through the drivers with the truth known).
    pub simulator_feeds_devices: bool,
    /// Sensing devices the simulator stands in for beside real ones (a mixed setup: real
    /// gyros with simulated encoders, or the reverse). Each gets a fake device in the run
    /// folder (`simulated-devices/`) that the simulator feeds and the acquisition reads
    /// through the same drivers as the real ones. A sensing device is either here or has its
    /// section, never both and never neither (a forgotten section must not fly simulated).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub simulated: Vec<Device>,
}

impl Default for HardwareConfig {
    fn default() -> Self {
        HardwareConfig {
            sys_root: "/sys".into(),
            dev_root: "/dev".into(),
            config_root: "/sys/kernel/config".into(),
            imu_a: None,
            imu_b: None,
            encoder_a: None,
            encoder_b: None,
            motor_a: None,
            motor_b: None,
            simulator_feeds_devices: false,
            simulated: Vec::new(),
        }
    }
}

impl HardwareConfig {
    /// Whether the acquisition reads devices through the drivers: some sensing device is
    /// real (the others then simulated ones, [`HardwareConfig::simulated`]).
    pub fn sensors_on_hardware(&self) -> bool {
        Device::ALL.iter().any(|&d| self.has_section(d))
    }

    /// Whether the scenario gives `device`'s `[hardware.*]` section.
    pub fn has_section(&self, device: Device) -> bool {
        match device {
            Device::ImuA => self.imu_a.is_some(),
            Device::ImuB => self.imu_b.is_some(),
            Device::EncoderA => self.encoder_a.is_some(),
            Device::EncoderB => self.encoder_b.is_some(),
        }
    }

    /// Whether `device` is a simulated device beside real ones.
    pub fn is_simulated(&self, device: Device) -> bool {
        self.simulated.contains(&device)
    }

    /// Whether the simulator makes `device`'s readings (so that its device faults happen):
    /// all of them without devices, a simulated one, or any on a fake tree it feeds.
    pub fn simulator_makes(&self, device: Device) -> bool {
        !self.sensors_on_hardware() || self.simulator_feeds_devices || self.is_simulated(device)
    }

    /// Whether a device fault on `part` happens: the simulator makes that device's readings,
    /// or (a motor's fault, which shows in the simulated platform's motion) some device's.
    pub fn simulator_strikes(&self, part: super::faults::FaultedPart) -> bool {
        match part.device() {
            Some(device) => self.simulator_makes(device),
            None => Device::ALL.iter().any(|&d| self.simulator_makes(d)),
        }
    }

    pub fn validate(&self) -> Result<(), ScenarioError> {
        let fail =
            |field: &'static str, reason: String| Err(ScenarioError::Invalid { field, reason });
        if !self.simulated.is_empty() {
            for (i, d) in self.simulated.iter().enumerate() {
                if self.simulated[..i].contains(d) {
                    return fail(
                        "hardware.simulated",
                        format!("{} is listed twice", d.name()),
                    );
                }
                if self.has_section(*d) {
                    return fail(
                        "hardware.simulated",
                        format!(
                            "{0} is listed as simulated and has its [hardware.{0}] section: \
                             it is one or the other",
                            d.name()
                        ),
                    );
                }
            }
            if !self.sensors_on_hardware() {
                return fail(
                    "hardware.simulated",
                    "every sensing device is simulated: leave out [hardware]'s sensing \
                     sections and this list, and the simulator hands its readings over \
                     directly"
                        .into(),
                );
            }
        }
        if self.sensors_on_hardware() {
            let neither: Vec<&str> = Device::ALL
                .iter()
                .filter(|&&d| !self.has_section(d) && !self.is_simulated(d))
                .map(|d| d.name())
                .collect();
            if !neither.is_empty() {
                return fail(
                    "hardware",
                    format!(
                        "{} has no [hardware.*] section and is not in `simulated`: give each \
                         sensing device (imu_a, imu_b, encoder_a, encoder_b) its section, or \
                         list the ones the simulator stands in for, e.g. simulated = [\"{}\"]",
                        neither.join(", "),
                        neither.join("\", \"")
                    ),
                );
            }
        }
        if self.simulator_feeds_devices && !self.sensors_on_hardware() {
            return fail(
                "hardware.simulator_feeds_devices",
                "there are no devices to feed: give the [hardware.imu_*] and [hardware.encoder_*] sections".into(),
            );
        }
        for (field, imu) in [
            ("hardware.imu_a", &self.imu_a),
            ("hardware.imu_b", &self.imu_b),
        ] {
            if let Some(imu) = imu {
                if imu.name.is_empty() {
                    return fail(field, "the device name is empty".into());
                }
                if let Some(hz) = imu.sampling_frequency_hz
                    && !(hz.is_finite() && hz > 0.0)
                {
                    return fail(field, format!("sampling_frequency_hz {hz} is not positive"));
                }
                if imu.buffer_length == 0 {
                    return fail(field, "buffer_length must be at least 1".into());
                }
                if let Some(s) = imu.scale_override_deg_per_lsb
                    && !(s.is_finite() && s > 0.0)
                {
                    return fail(
                        field,
                        format!("scale_override_deg_per_lsb {s} is not positive"),
                    );
                }
                if imu.trigger.as_deref() == Some("") {
                    return fail(
                        field,
                        "trigger is empty: omit it for the device's own data-ready \
                         trigger, or give \"hrtimer\" or a trigger's name"
                            .into(),
                    );
                }
            }
        }
        if let (Some(a), Some(b)) = (&self.imu_a, &self.imu_b)
            && a.name == b.name
            && [
                a.label.is_some() && b.label.is_some() && a.label != b.label,
                a.bus_device.is_some() && b.bus_device.is_some() && a.bus_device != b.bus_device,
                a.index.is_some() && b.index.is_some() && a.index != b.index,
            ]
            .iter()
            .all(|told_apart| !told_apart)
        {
            return fail(
                "hardware.imu_b",
                format!(
                    "imu_a and imu_b are both `{}` and nothing tells them apart: give each \
                     a different label, bus_device or index (the kernel lets one reader \
                     open a device: the second would get EBUSY)",
                    a.name
                ),
            );
        }
        for (field, enc) in [
            ("hardware.encoder_a", &self.encoder_a),
            ("hardware.encoder_b", &self.encoder_b),
        ] {
            if let Some(enc) = enc {
                if enc.counts_per_revolution == 0 {
                    return fail(field, "counts_per_revolution must be positive".into());
                }
                if enc.preset_zero_at_start && enc.zero_count < 0 {
                    return fail(
                        field,
                        format!(
                            "zero_count {} is negative: a counter's count cannot be preset \
                             below 0",
                            enc.zero_count
                        ),
                    );
                }
            }
        }
        for (field, motor) in [
            ("hardware.motor_a", &self.motor_a),
            ("hardware.motor_b", &self.motor_b),
        ] {
            if let Some(m) = motor {
                if m.period_ns == 0 {
                    return fail(field, "period_ns must be positive".into());
                }
                if !(m.max_accel_rad_s2.is_finite() && m.max_accel_rad_s2 > 0.0) {
                    return fail(
                        field,
                        format!("max_accel_rad_s2 {} is not positive", m.max_accel_rad_s2),
                    );
                }
                match (&m.direction_path, m.sign_by_polarity) {
                    (None, false) => {
                        return fail(
                            field,
                            "no direction_path: the command's sign needs the stage's \
                             direction GPIO (`/sys/class/gpio/gpioN/value`); on a PWM+DIR \
                             stage the polarity would turn a small reverse command into near \
                             full forward. Set sign_by_polarity = true only for a stage that \
                             reads an inverted waveform as reverse"
                                .into(),
                        );
                    }
                    (Some(_), true) => {
                        return fail(
                            field,
                            "both direction_path and sign_by_polarity: the sign goes to one \
                             of them"
                                .into(),
                        );
                    }
                    _ => {}
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_motor(direction_path: Option<&str>, sign_by_polarity: bool) -> HardwareConfig {
        HardwareConfig {
            motor_a: Some(PwmMotorConfig {
                chip: 0,
                channel: 0,
                period_ns: 50_000,
                max_accel_rad_s2: 20.0,
                direction_path: direction_path.map(String::from),
                sign_by_polarity,
            }),
            ..Default::default()
        }
    }

    /// A motor's sign goes to its direction GPIO, or to the polarity only where the
    /// scenario says the stage reads it so: never by default (issue 25).
    #[test]
    fn a_motor_needs_its_direction_gpio_unless_the_stage_takes_polarity_as_sign() {
        let error = with_motor(None, false).validate().unwrap_err().to_string();
        assert!(
            error.contains("hardware.motor_a") && error.contains("no direction_path"),
            "{error}"
        );
        let both = with_motor(Some("/sys/class/gpio/gpio17/value"), true);
        assert!(both.validate().is_err());
        with_motor(Some("/sys/class/gpio/gpio17/value"), false)
            .validate()
            .expect("PWM+DIR");
        with_motor(None, true).validate().expect("sign by polarity");
    }

    fn two_gyros(a: IioImuConfig, b: IioImuConfig) -> HardwareConfig {
        let encoder = || CounterEncoderConfig {
            name: "e".into(),
            counts_per_revolution: 4096,
            zero_count: 0,
            preset_zero_at_start: true,
            read: CounterRead::Count,
            event: CounterEventKind::Capture,
            event_channel: 0,
        };
        HardwareConfig {
            imu_a: Some(a),
            imu_b: Some(b),
            encoder_a: Some(encoder()),
            encoder_b: Some(encoder()),
            ..Default::default()
        }
    }

    /// Issue 25, mixed setups: each sensing device has its section or is simulated, never
    /// both and never neither; all four simulated is the plain simulator, said so.
    #[test]
    fn a_mixed_setup_names_every_sensing_device_once() {
        let gyros_only = HardwareConfig {
            imu_a: Some(IioImuConfig::named("adis16470")),
            imu_b: Some(IioImuConfig::named("bmi088_gyro")),
            ..Default::default()
        };
        let error = gyros_only.validate().unwrap_err().to_string();
        assert!(
            error.contains("encoder_a, encoder_b has no [hardware.*] section")
                && error.contains(r#"simulated = ["encoder_a", "encoder_b"]"#),
            "{error}"
        );
        let mixed = HardwareConfig {
            simulated: vec![Device::EncoderA, Device::EncoderB],
            ..gyros_only.clone()
        };
        mixed.validate().expect("real gyros, simulated encoders");
        assert!(mixed.sensors_on_hardware());
        assert!(mixed.simulator_makes(Device::EncoderA) && !mixed.simulator_makes(Device::ImuA));
        let both = HardwareConfig {
            simulated: vec![Device::ImuA, Device::EncoderA, Device::EncoderB],
            ..gyros_only.clone()
        };
        let error = both.validate().unwrap_err().to_string();
        assert!(
            error.contains("imu_a is listed as simulated and has its"),
            "{error}"
        );
        let twice = HardwareConfig {
            simulated: vec![Device::EncoderA, Device::EncoderA, Device::EncoderB],
            ..gyros_only
        };
        assert!(
            twice
                .validate()
                .unwrap_err()
                .to_string()
                .contains("listed twice")
        );
        let all = HardwareConfig {
            simulated: Device::ALL.to_vec(),
            ..Default::default()
        };
        let error = all.validate().unwrap_err().to_string();
        assert!(
            error.contains("every sensing device is simulated"),
            "{error}"
        );
        // In a scenario file, by the devices' names; a motor is not a sensing device.
        let parsed: HardwareConfig =
            toml::from_str("simulated = [\"imu_a\", \"imu_b\"]").expect("names");
        assert_eq!(parsed.simulated, [Device::ImuA, Device::ImuB]);
        assert!(toml::from_str::<HardwareConfig>("simulated = [\"motor_a\"]").is_err());
    }

    /// Two identical parts share their driver's name: the scenario must say which is which
    /// (issue 25), by label, bus device or index.
    #[test]
    fn two_gyros_of_one_part_need_something_that_tells_them_apart() {
        let part = IioImuConfig::named("adis16470");
        let error = two_gyros(part.clone(), part.clone())
            .validate()
            .unwrap_err()
            .to_string();
        assert!(error.contains("nothing tells them apart"), "{error}");
        let labelled = |label: &str| IioImuConfig {
            label: Some(label.into()),
            ..part.clone()
        };
        two_gyros(labelled("imu_a"), labelled("imu_b"))
            .validate()
            .expect("told apart by label");
        assert!(two_gyros(labelled("x"), labelled("x")).validate().is_err());
        let at = |index| IioImuConfig {
            index: Some(index),
            ..part.clone()
        };
        two_gyros(at(0), at(1)).validate().expect("by index");
        two_gyros(
            IioImuConfig::named("adis16470"),
            IioImuConfig::named("bmi088_gyro"),
        )
        .validate()
        .expect("two parts");
    }
}
