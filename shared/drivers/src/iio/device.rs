//! One IIO device: found by its `name` under `<sys>/bus/iio/devices/iio:deviceN/`, its
//! buffer set up and enabled through sysfs (Documentation/ABI/testing/sysfs-bus-iio:
//! `scan_elements/`, `sampling_frequency`, `current_timestamp_clock`,
//! `trigger/current_trigger`, `buffer/length`, `buffer/watermark`, `buffer/enable`), and its
//! char device `<dev>/iio:deviceN` opened for the scans.

use std::fs::File;
use std::path::{Path, PathBuf};

use dimu_core::devices::Device;

use crate::error::{DriverError, Result};
use crate::iio::buffer_plan::{AttrWrite, BufferPlanInputs, buffer_writes};
use crate::iio::channels::{self, ChannelCalibration};
use crate::iio::layout::{ScanElement, ScanLayout, TIMESTAMP};
use crate::iio::parts::{ResolvedScale, resolve_scale};
use crate::iio::reading::{GyroChannels, GyroKind, GyroReader};
use crate::iio::select::{IioSelector, select};
use crate::iio::trigger::{IioTrigger, TriggerChoice, remove_created, resolve_trigger};
use crate::sysfs;

/// `<sys>/bus/iio/devices`.
pub fn iio_devices_dir(sys_root: &Path) -> PathBuf {
    sys_root.join("bus/iio/devices")
}

/// How to set up a gyro's buffer.
#[derive(Debug, Clone, PartialEq)]
pub struct BufferConfig {
    /// Which channel triad to enable.
    pub kind: GyroKind,
    /// Written to `sampling_frequency` when given, Hz.
    pub sampling_frequency_hz: Option<f64>,
    /// The trigger written to `trigger/current_trigger`.
    pub trigger: TriggerChoice,
    /// Where configfs is mounted (for an hrtimer trigger).
    pub config_root: PathBuf,
    /// The datasheet's sensitivity, deg (or deg/s) per LSB, instead of the driver's text.
    pub scale_override_deg_per_lsb: Option<f64>,
    /// `buffer/length`, scans.
    pub buffer_length: u32,
    /// `buffer/watermark` when given, scans (a blocking read waits for this many).
    pub watermark: Option<u32>,
    /// Enable `in_timestamp` (the reading's timestamp; else stamped on arrival).
    pub timestamp: bool,
}

impl Default for BufferConfig {
    fn default() -> Self {
        BufferConfig {
            kind: GyroKind::Rate,
            sampling_frequency_hz: None,
            trigger: TriggerChoice::DataReady,
            config_root: PathBuf::from("/sys/kernel/config"),
            scale_override_deg_per_lsb: None,
            buffer_length: 64,
            watermark: None,
            timestamp: true,
        }
    }
}

/// A started buffer: the triad's layout and calibration, and what the device took.
#[derive(Debug, Clone)]
pub struct StartedBuffer {
    /// The enabled triad's layout and calibration (the scale [`StartedBuffer::scale`]).
    pub channels: GyroChannels,
    /// The trigger set.
    pub trigger: String,
    /// The rate the device reads back after the write, Hz, when one was written.
    pub rate_taken_hz: Option<f64>,
    /// The scale used for the triad, and the kernel's text.
    pub scale: ResolvedScale,
}

/// An IIO device found in sysfs.
#[derive(Debug)]
pub struct IioDevice {
    name: String,
    label: Option<String>,
    index: u32,
    devices_dir: PathBuf,
    sysfs_dir: PathBuf,
    char_dev: PathBuf,
    buffer_enabled: bool,
    trigger: Option<IioTrigger>,
}

impl IioDevice {
    /// The one device whose `name` file reads `name` among
    /// `<sys_root>/bus/iio/devices/iio:device*` (two of that name are an error: select them
    /// by [`IioDevice::select`]); its char device is `<dev_root>/iio:deviceN`.
    pub fn find(sys_root: &Path, dev_root: &Path, name: &str) -> Result<IioDevice> {
        IioDevice::select(sys_root, dev_root, &IioSelector::by_name(name))
    }

    /// The one device `selector` matches (name, and label, bus device or index as given).
    pub fn select(sys_root: &Path, dev_root: &Path, selector: &IioSelector) -> Result<IioDevice> {
        let root = iio_devices_dir(sys_root);
        let found = select(&root, selector)?;
        Ok(IioDevice {
            name: found.name,
            label: found.label,
            index: found.index,
            char_dev: dev_root.join(&found.entry),
            sysfs_dir: found.dir,
            devices_dir: root,
            buffer_enabled: false,
            trigger: None,
        })
    }

    /// The device's `label`, when it has one.
    pub fn label(&self) -> Option<&str> {
        self.label.as_deref()
    }

    /// The device's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// N of `iio:deviceN`.
    pub fn index(&self) -> u32 {
        self.index
    }

    /// `<sys>/bus/iio/devices/iio:deviceN`.
    pub fn sysfs_dir(&self) -> &Path {
        &self.sysfs_dir
    }

    /// `<dev>/iio:deviceN`.
    pub fn char_dev_path(&self) -> &Path {
        &self.char_dev
    }

    /// `scan_elements/`.
    pub fn scan_elements_dir(&self) -> PathBuf {
        self.sysfs_dir.join("scan_elements")
    }

    /// Every scan element, in increasing index, with its current `_en`.
    pub fn scan_elements(&self) -> Result<Vec<ScanElement>> {
        channels::read_scan_elements(&self.scan_elements_dir())
    }

    /// The scale and offset of `channel`.
    pub fn calibration(&self, channel: &str) -> Result<ChannelCalibration> {
        channels::read_calibration(&self.sysfs_dir, channel)
    }

    /// The scale of `channel` as this crate uses it ([`crate::iio::parts`]: the override,
    /// the parts table, or the driver's text where exact) and its offset.
    pub fn resolved_calibration(
        &self,
        channel: &str,
        override_deg_per_lsb: Option<f64>,
    ) -> Result<(ChannelCalibration, ResolvedScale)> {
        let kernel = self.calibration(channel)?;
        let text = sysfs::read_trimmed(&channels::scale_path(&self.sysfs_dir, channel)?)?;
        let ty = channels::channel_type(channel);
        let scale = resolve_scale(&self.name, ty, &text, override_deg_per_lsb).map_err(|e| {
            DriverError::InvalidArgument(format!(
                "{}: the driver's in_{ty}_scale `{}` is exact only to {:.0} ppm and the parts \
                 table does not know `{}`: give the datasheet's sensitivity as \
                 scale_override_deg_per_lsb ((deg/s)/LSB for a rate, deg/LSB for a delta \
                 angle, of the scan's value)",
                self.sysfs_dir.display(),
                e.kernel_text,
                e.uncertainty_ppm,
                self.name
            ))
        })?;
        Ok((
            ChannelCalibration {
                scale: scale.si_per_lsb,
                offset: kernel.offset,
            },
            scale,
        ))
    }

    /// The writes that set up and enable the buffer for `config` with `trigger`, in the
    /// order the kernel needs them ([`crate::iio::buffer_plan`]), from the device's state
    /// now (its buffer disabled).
    pub fn buffer_writes(&self, config: &BufferConfig, trigger: &str) -> Result<Vec<AttrWrite>> {
        let elements = self.scan_elements()?;
        let mut wanted: Vec<String> = config.kind.axis_channels().to_vec();
        if config.timestamp {
            wanted.push(TIMESTAMP.to_string());
        }
        for w in &wanted {
            if !elements.iter().any(|e| &e.name == w) {
                return Err(DriverError::ChannelNotFound {
                    device: self.name.clone(),
                    channel: w.clone(),
                    dir: self.scan_elements_dir(),
                    available: elements.iter().map(|e| e.name.clone()).collect(),
                });
            }
        }
        let rate = match config.sampling_frequency_hz {
            Some(hz) => Some((self.sampling_frequency_attr(config.kind)?, hz)),
            None => None,
        };
        Ok(buffer_writes(&BufferPlanInputs {
            elements: &elements,
            wanted: &wanted,
            rate,
            timestamp_clock: config.timestamp
                && self.sysfs_dir.join("current_timestamp_clock").exists(),
            trigger,
            buffer_length: config.buffer_length,
            watermark: config.watermark,
        }))
    }

    /// Whether `buffer/enable` reads 1.
    pub fn buffer_is_enabled(&self) -> Result<bool> {
        sysfs::read_bool(&self.sysfs_dir.join("buffer/enable"))
    }

    /// Sets up and enables the buffer: disables it if enabled (the kernel refuses scan
    /// changes while it runs), resolves the trigger (the device's data-ready trigger unless
    /// the config says otherwise), makes [`IioDevice::buffer_writes`] (the `config.kind`
    /// axes and the timestamp enabled, every other element disabled, `sampling_frequency`,
    /// `current_timestamp_clock` = `monotonic`, `trigger/current_trigger`, `buffer/length`,
    /// `buffer/watermark`, then `buffer/enable` = 1), reads the rate back and resolves the
    /// triad's scale. A device that took another rate than asked is an error.
    pub fn start_buffer(&mut self, config: &BufferConfig) -> Result<StartedBuffer> {
        if self.buffer_is_enabled()? {
            self.disable()?;
        }
        let rate_hz = match (config.sampling_frequency_hz, &config.trigger) {
            (Some(hz), _) => hz,
            (None, TriggerChoice::Hrtimer) => {
                return Err(DriverError::InvalidArgument(format!(
                    "{}: an hrtimer trigger needs the rate to fire at: give the buffer a \
                     sampling frequency",
                    self.sysfs_dir.display()
                )));
            }
            (None, _) => 0.0,
        };
        let trigger = resolve_trigger(
            &self.devices_dir,
            &config.config_root,
            &self.name,
            self.index,
            &config.trigger,
            rate_hz,
        )?;
        let trigger_name = trigger.name.clone();
        self.trigger = Some(trigger);
        let writes = self.buffer_writes(config, &trigger_name)?;
        let names = config.kind.axis_channels();
        let resolved = [
            self.resolved_calibration(&names[0], config.scale_override_deg_per_lsb)?,
            self.resolved_calibration(&names[1], config.scale_override_deg_per_lsb)?,
            self.resolved_calibration(&names[2], config.scale_override_deg_per_lsb)?,
        ];
        for w in &writes {
            if w.is_enable() {
                self.buffer_enabled = true;
            }
            sysfs::write_attr(&self.sysfs_dir.join(&w.attr), &w.value)?;
        }
        let rate_taken_hz = match config.sampling_frequency_hz {
            Some(hz) => {
                let path = self.sampling_frequency_attr(config.kind)?;
                let taken: f64 = sysfs::read_parsed(&path, "a rate in Hz")?;
                Some(check_rate_taken(&path, hz, taken)?)
            }
            None => None,
        };
        let layout = ScanLayout::from_elements(&self.scan_elements()?);
        let calibration = [resolved[0].0, resolved[1].0, resolved[2].0];
        let channels = GyroChannels::new(layout, config.kind, calibration, &self.name)?;
        Ok(StartedBuffer {
            channels,
            trigger: trigger_name,
            rate_taken_hz,
            scale: resolved[0].1.clone(),
        })
    }

    /// Opens the char device (a FIFO blocks here until its writer opens) and reads
    /// `channels` from it as `device`.
    pub fn open_reader(&self, channels: GyroChannels, device: Device) -> Result<GyroReader<File>> {
        let file =
            File::open(&self.char_dev).map_err(|e| DriverError::io("open", &self.char_dev, e))?;
        Ok(GyroReader::new(
            file,
            channels,
            device,
            self.char_dev.clone(),
        ))
    }

    /// `buffer/enable` = 0. Also done on drop once the buffer was started.
    pub fn disable(&mut self) -> Result<()> {
        sysfs::write_attr(&self.sysfs_dir.join("buffer/enable"), "0")?;
        self.buffer_enabled = false;
        Ok(())
    }

    /// The device's rate attribute: `sampling_frequency` (shared by all channels) or,
    /// failing that, `in_<type>_sampling_frequency` (shared by type, as bmg160's).
    fn sampling_frequency_attr(&self, kind: GyroKind) -> Result<PathBuf> {
        let candidates = [
            self.sysfs_dir.join("sampling_frequency"),
            self.sysfs_dir
                .join(format!("in_{}_sampling_frequency", kind.channel_type())),
        ];
        sysfs::first_existing(&candidates)
            .cloned()
            .ok_or_else(|| DriverError::MissingAttribute {
                what: format!("sampling frequency of `{}`", self.name),
                candidates: candidates.to_vec(),
            })
    }
}

/// The rate a device reads back, checked against the one asked: the ADIS rounds through
/// its decimation (2000 / (dec + 1) Hz), bmg160 takes only 100, 200, 400, 1000 or 2000 Hz,
/// and the run's timing stands on the rate being the scenario's.
pub fn check_rate_taken(path: &Path, asked_hz: f64, taken_hz: f64) -> Result<f64> {
    if (taken_hz - asked_hz).abs() <= 1e-6 * asked_hz.abs().max(1.0) {
        Ok(taken_hz)
    } else {
        Err(DriverError::InvalidArgument(format!(
            "{}: the device took {} Hz for the {} Hz asked: give the scenario a rate the part \
             takes (its `sampling_frequency_hz`, or the run's rate)",
            path.display(),
            format_hz(taken_hz),
            format_hz(asked_hz)
        )))
    }
}

impl Drop for IioDevice {
    /// Disables the buffer and removes an hrtimer trigger this crate made.
    fn drop(&mut self) {
        if self.buffer_enabled {
            let _ = self.disable();
        }
        if let Some(trigger) = &self.trigger
            && trigger.created.is_some()
        {
            let _ = sysfs::write_attr(&self.sysfs_dir.join("trigger/current_trigger"), "");
            remove_created(trigger);
        }
    }
}

/// `hz` as the IIO fixed-point parsers (`iio_str_to_fixpoint`) take it: an integer, or up to
/// six decimals (micro-Hz) without trailing zeros.
pub fn format_hz(hz: f64) -> String {
    if hz.fract() == 0.0 {
        format!("{hz:.0}")
    } else {
        let s = format!("{hz:.6}");
        s.trim_end_matches('0').to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rate_the_device_rounded_is_refused() {
        let p = Path::new("sampling_frequency");
        assert_eq!(check_rate_taken(p, 1000.0, 1000.0).unwrap(), 1000.0);
        let e = check_rate_taken(p, 300.0, 333.333333)
            .unwrap_err()
            .to_string();
        assert!(e.contains("took 333.333333 Hz for the 300 Hz"), "{e}");
    }

    #[test]
    fn hz_text() {
        assert_eq!(format_hz(2000.0), "2000");
        assert_eq!(format_hz(12.5), "12.5");
        assert_eq!(format_hz(0.25), "0.25");
    }
}
