//! The devices a scenario's `[hardware]` section names, opened and set up: the gyros'
//! buffers, the encoders' counters and event streams, the motors' PWM drives. What the
//! acquisition, the motor process, the launcher and the simulator (feeding a fake tree)
//! share.

use std::path::{Path, PathBuf};

use dimu_core::devices::Device;
use dimu_core::devices::hardware::{
    CounterEncoderConfig, CounterRead, HardwareConfig, IioChannels, IioImuConfig, PwmMotorConfig,
};
use dimu_core::scenario::Scenario;

use crate::counter::{
    CounterDevice, CounterEvent, CounterWatch, EncoderScale, count_watch, set_up_watch,
};
use crate::error::{DriverError, Result};
use crate::iio::{BufferConfig, GyroChannels, GyroKind, IioDevice, IioSelector, TriggerChoice};
use crate::pwm::{Direction, MotorDrive, MotorDriveConfig, PwmChip};
use crate::record_stream::RecordStream;

/// Where a device's kernel trees are: sysfs, /dev and configfs. A real device's are
/// `[hardware]`'s; a simulated one's, the run folder's fake tree ([`crate::simulated`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Roots {
    /// The sysfs root (`/sys`).
    pub sys: PathBuf,
    /// The /dev root.
    pub dev: PathBuf,
    /// Where configfs is mounted (for an hrtimer trigger).
    pub config: PathBuf,
}

impl Roots {
    /// `[hardware]`'s roots: where the real devices are.
    pub fn of(hw: &HardwareConfig) -> Roots {
        Roots {
            sys: PathBuf::from(&hw.sys_root),
            dev: PathBuf::from(&hw.dev_root),
            config: PathBuf::from(&hw.config_root),
        }
    }
}

/// A device's section and the roots it is found under.
#[derive(Debug, Clone, PartialEq)]
pub struct Placed<C> {
    /// The device's `[hardware.*]` section (for a simulated device, its fake's).
    pub config: C,
    /// Where it is.
    pub roots: Roots,
    /// Whether it is a simulated device beside real ones.
    pub simulated: bool,
}

/// The four sensing devices as a run with devices reads them: the real ones from
/// `[hardware]`, the simulated ones from the run folder's fake tree.
#[derive(Debug, Clone, PartialEq)]
pub struct SensingDevices {
    /// IMU A's and IMU B's gyros.
    pub imus: [Placed<IioImuConfig>; 2],
    /// Encoder A's and encoder B's counters.
    pub encoders: [Placed<CounterEncoderConfig>; 2],
}

impl SensingDevices {
    /// The sensing devices of `scenario`'s run in `run_dir`; `None` when none is real (the
    /// simulator then hands its readings over without devices). An error names a sensing
    /// device that has neither a section nor a place in `simulated`.
    pub fn of(scenario: &Scenario, run_dir: &Path) -> Result<Option<SensingDevices>> {
        let hw = &scenario.hardware;
        if !hw.sensors_on_hardware() {
            return Ok(None);
        }
        let roots = [Roots::of(hw), crate::simulated::roots(run_dir)];
        let imu = |d: Device| {
            place(hw, d, &roots, gyro_config(hw, d), || {
                crate::simulated::imu_config(scenario, d)
            })
        };
        let encoder = |d: Device| {
            place(hw, d, &roots, encoder_config(hw, d), || {
                crate::simulated::encoder_config(d)
            })
        };
        Ok(Some(SensingDevices {
            imus: [imu(Device::ImuA)?, imu(Device::ImuB)?],
            encoders: [encoder(Device::EncoderA)?, encoder(Device::EncoderB)?],
        }))
    }
}

/// `device` where it is: a simulated one as its fake (`fake_section`) under the run folder's
/// roots (`roots[1]`), a real one as its `section` under `[hardware]`'s (`roots[0]`).
fn place<C: Clone>(
    hw: &HardwareConfig,
    device: Device,
    roots: &[Roots; 2],
    section: Option<&C>,
    fake_section: impl FnOnce() -> C,
) -> Result<Placed<C>> {
    let simulated = hw.is_simulated(device);
    let config = if simulated {
        fake_section()
    } else {
        section.cloned().ok_or_else(|| {
            DriverError::InvalidArgument(format!(
                "[hardware.{0}] is missing and {0} is not in [hardware] simulated",
                device.name()
            ))
        })?
    };
    Ok(Placed {
        config,
        roots: roots[usize::from(simulated)].clone(),
        simulated,
    })
}

/// A gyro's buffer, started, and its char device opened for non-blocking reads.
#[derive(Debug)]
pub struct GyroInput {
    /// The device in sysfs (its buffer disabled when dropped).
    pub device: IioDevice,
    /// The enabled triad's layout and calibration.
    pub channels: GyroChannels,
    /// Its char device, read without blocking.
    pub stream: RecordStream,
    /// What the device was set up with, for the run's report.
    pub setup: String,
}

/// What picks the device `config` names.
pub fn selector(config: &IioImuConfig) -> IioSelector {
    IioSelector {
        name: config.name.clone(),
        label: config.label.clone(),
        bus_device: config.bus_device.clone(),
        index: config.index,
    }
}

/// The device `config` selects under `roots`.
pub fn find_gyro(roots: &Roots, config: &IioImuConfig) -> Result<IioDevice> {
    IioDevice::select(&roots.sys, &roots.dev, &selector(config))
}

/// Finds both gyros (refusing one device selected twice: the kernel lets one reader open
/// it, the second would get EBUSY), enables each one's triad and timestamp, sets its rate
/// (`rates_hz` unless the config gives one), its trigger and its scale, and starts its
/// buffer.
pub fn open_gyros(gyros: [&Placed<IioImuConfig>; 2], rates_hz: [f64; 2]) -> Result<[GyroInput; 2]> {
    let [a, b] = gyros.map(|g| find_gyro(&g.roots, &g.config));
    let (a, b) = (a?, b?);
    let configs = gyros.map(|g| &g.config);
    if a.sysfs_dir() == b.sysfs_dir() {
        return Err(DriverError::InvalidArgument(format!(
            "imu_a ({}) and imu_b ({}) select the same device {}: the kernel lets one reader \
             open it. Give each a different label, bus_device or index",
            selector(configs[0]).describe(),
            selector(configs[1]).describe(),
            a.sysfs_dir().display()
        )));
    }
    Ok([
        start_gyro(&gyros[0].roots, a, configs[0], rates_hz[0])?,
        start_gyro(&gyros[1].roots, b, configs[1], rates_hz[1])?,
    ])
}

fn start_gyro(
    roots: &Roots,
    mut device: IioDevice,
    config: &IioImuConfig,
    rate_hz: f64,
) -> Result<GyroInput> {
    let buffer = BufferConfig {
        kind: match config.channels {
            IioChannels::Anglvel => GyroKind::Rate,
            IioChannels::Deltaangl => GyroKind::DeltaAngle,
        },
        sampling_frequency_hz: Some(config.sampling_frequency_hz.unwrap_or(rate_hz)),
        trigger: TriggerChoice::from_config(config.trigger.as_deref()),
        config_root: roots.config.clone(),
        scale_override_deg_per_lsb: config.scale_override_deg_per_lsb,
        buffer_length: config.buffer_length,
        watermark: None,
        timestamp: true,
    };
    let started = device.start_buffer(&buffer)?;
    let stream = RecordStream::open(
        device.char_dev_path(),
        started.channels.layout().scan_bytes(),
    )?;
    let setup = format!(
        "{} ({}{}): trigger {}, {} Hz taken, scale {}",
        device.name(),
        device
            .sysfs_dir()
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned()),
        device
            .label()
            .map_or(String::new(), |l| format!(", label {l}")),
        started.trigger,
        started
            .rate_taken_hz
            .map_or("?".to_string(), crate::iio::device::format_hz),
        started.scale.describe()
    );
    Ok(GyroInput {
        device,
        channels: started.channels,
        stream,
        setup,
    })
}

/// An encoder's counter, enabled, its scale, and its event stream.
#[derive(Debug)]
pub struct EncoderInput {
    /// The counter in sysfs.
    pub counter: CounterDevice,
    /// Counts to radians.
    pub scale: EncoderScale,
    /// Its char device, read without blocking: only for `read = "events"`. The kernel lets
    /// one reader open `/dev/counterN` at a time, so `read = "count"` leaves it closed for
    /// another (`counter_chrdev_open`: EBUSY for a second open).
    pub stream: Option<RecordStream>,
    /// With `stream`: the watch whose events are readings.
    pub watch: CounterWatch,
}

impl EncoderInput {
    /// The counter as the run's report states it: name, entry, counts per revolution.
    pub fn describe(&self, config: &CounterEncoderConfig) -> String {
        format!(
            "{} (counter{}): {} counts/rev, zero at {}",
            config.name,
            self.counter.index(),
            config.counts_per_revolution,
            config.zero_count
        )
    }
}

/// Finds the encoder's counter, enables count 0, presets it to `zero_count` (unless the
/// scenario says the count is absolute) and, to read events, opens its char device.
pub fn open_encoder(roots: &Roots, config: &CounterEncoderConfig) -> Result<EncoderInput> {
    let counter = CounterDevice::find(&roots.sys, &roots.dev, &config.name)?;
    let count = counter.count(0)?;
    count.enable()?;
    if config.preset_zero_at_start {
        preset(&count, config)?;
    }
    let scale = EncoderScale::new(config.counts_per_revolution as f64, config.zero_count)?;
    let watch = encoder_watch(config);
    let stream = match config.read {
        CounterRead::Events => {
            let stream = RecordStream::open(counter.char_dev_path(), CounterEvent::SIZE)?;
            set_up_watch(stream.file(), stream.path(), &watch)?;
            Some(stream)
        }
        CounterRead::Count => None,
    };
    Ok(EncoderInput {
        counter,
        scale,
        stream,
        watch,
    })
}

/// Writes `zero_count` into count 0 and reads it back: the platform is at its zero mark.
fn preset(count: &crate::counter::Count, config: &CounterEncoderConfig) -> Result<()> {
    let zero = u64::try_from(config.zero_count).map_err(|_| {
        DriverError::InvalidArgument(format!("zero_count {} is negative", config.zero_count))
    })?;
    let refused = |why: String| {
        DriverError::InvalidArgument(format!(
            "encoder `{}`: cannot preset {}/count to zero_count {zero}: {why}. A driver that \
             does not take a written count needs an absolute count: set \
             preset_zero_at_start = false and zero_count to the count at the zero mark",
            config.name,
            count.dir().display()
        ))
    };
    count.write(zero).map_err(|e| refused(e.to_string()))?;
    let back = count.read()?;
    if back != zero {
        return Err(refused(format!("it reads back {back}")));
    }
    Ok(())
}

/// The watch of an encoder's readings: count 0's value on the scenario's event and channel.
pub fn encoder_watch(config: &CounterEncoderConfig) -> CounterWatch {
    count_watch(0, config.event, config.event_channel)
}

/// The gyro config of `device`.
pub fn gyro_config(hw: &HardwareConfig, device: Device) -> Option<&IioImuConfig> {
    match device {
        Device::ImuA => hw.imu_a.as_ref(),
        Device::ImuB => hw.imu_b.as_ref(),
        _ => None,
    }
}

/// The encoder config of `device`.
pub fn encoder_config(hw: &HardwareConfig, device: Device) -> Option<&CounterEncoderConfig> {
    match device {
        Device::EncoderA => hw.encoder_a.as_ref(),
        Device::EncoderB => hw.encoder_b.as_ref(),
        _ => None,
    }
}

fn motor_configs(hw: &HardwareConfig) -> [Option<&PwmMotorConfig>; 2] {
    [hw.motor_a.as_ref(), hw.motor_b.as_ref()]
}

fn drive_config(m: &PwmMotorConfig) -> MotorDriveConfig {
    MotorDriveConfig {
        period_ns: m.period_ns,
        max_command: m.max_accel_rad_s2,
        // Validated: a direction GPIO, or the polarity where the scenario says so.
        direction: match &m.direction_path {
            Some(path) => Direction::Gpio(PathBuf::from(path)),
            None => Direction::Polarity,
        },
    }
}

/// Platform A's and B's PWM drives, exported, set up at rest and enabled, where the
/// scenario names them.
pub fn open_motor_drives(hw: &HardwareConfig) -> Result<[Option<MotorDrive>; 2]> {
    let sys = PathBuf::from(&hw.sys_root);
    let open = |m: Option<&PwmMotorConfig>| -> Result<Option<MotorDrive>> {
        let Some(m) = m else { return Ok(None) };
        let channel = PwmChip::open(&sys, m.chip)?.export(m.channel)?;
        MotorDrive::new(channel, drive_config(m)).map(Some)
    };
    let [a, b] = motor_configs(hw);
    Ok([open(a)?, open(b)?])
}

/// Puts every drive the scenario names at rest and disables it (duty 0, enable 0), without
/// exporting anything: what the launcher does when the motor process is gone. Returns what
/// could not be done.
pub fn disable_motor_drives(hw: &HardwareConfig) -> Vec<DriverError> {
    let sys = Path::new(&hw.sys_root);
    let mut problems = Vec::new();
    for m in motor_configs(hw).into_iter().flatten() {
        // No chip, no drive left on.
        if !crate::pwm::pwm_class_dir(sys)
            .join(format!("pwmchip{}", m.chip))
            .is_dir()
        {
            continue;
        }
        let result = PwmChip::open(sys, m.chip).and_then(|chip| {
            let dir = chip.dir().join(format!("pwm{}", m.channel));
            if !dir.is_dir() {
                return Ok(());
            }
            let channel = chip.export(m.channel)?;
            channel.set_duty_cycle_ns(0)?;
            channel.disable()
        });
        if let Err(e) = result {
            problems.push(e);
        }
    }
    problems
}
