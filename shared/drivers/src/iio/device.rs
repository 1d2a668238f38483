//! One IIO device: found by its `name` under `<sys>/bus/iio/devices/iio:deviceN/`, its
//! buffer set up and enabled through sysfs (Documentation/ABI/testing/sysfs-bus-iio:
//! `scan_elements/`, `sampling_frequency`, `current_timestamp_clock`,
//! `trigger/current_trigger`, `buffer/length`, `buffer/watermark`, `buffer/enable`), and its
//! char device `<dev>/iio:deviceN` opened for the scans.

use std::fs::File;
use std::path::{Path, PathBuf};

use dimu_core::devices::Device;

use crate::error::{DriverError, Result};
use crate::iio::channels::{self, ChannelCalibration};
use crate::iio::layout::{ScanElement, ScanLayout, TIMESTAMP};
use crate::iio::reading::{GyroChannels, GyroKind, GyroReader};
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
    /// Written to `trigger/current_trigger` when given (the trigger's `name`).
    pub trigger: Option<String>,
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
            trigger: None,
            buffer_length: 64,
            watermark: None,
            timestamp: true,
        }
    }
}

/// An IIO device found in sysfs.
#[derive(Debug)]
pub struct IioDevice {
    name: String,
    index: u32,
    sysfs_dir: PathBuf,
    char_dev: PathBuf,
    buffer_enabled: bool,
}

impl IioDevice {
    /// The device whose `name` file reads `name`, among `<sys_root>/bus/iio/devices/iio:device*`;
    /// its char device is `<dev_root>/iio:deviceN`.
    pub fn find(sys_root: &Path, dev_root: &Path, name: &str) -> Result<IioDevice> {
        let root = iio_devices_dir(sys_root);
        let entries = if root.is_dir() {
            sysfs::list_dir(&root)?
        } else {
            Vec::new()
        };
        let mut found = Vec::new();
        for entry in entries {
            let Some(index) = sysfs::index_after(&entry, "iio:device") else {
                continue;
            };
            let dir = root.join(&entry);
            let this = sysfs::read_trimmed(&dir.join("name"))?;
            if this == name {
                return Ok(IioDevice {
                    name: this,
                    index,
                    sysfs_dir: dir,
                    char_dev: dev_root.join(&entry),
                    buffer_enabled: false,
                });
            }
            found.push(format!("{this} ({entry})"));
        }
        Err(DriverError::DeviceNotFound {
            subsystem: "iio",
            wanted: name.to_string(),
            root,
            found,
        })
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

    /// Whether `buffer/enable` reads 1.
    pub fn buffer_is_enabled(&self) -> Result<bool> {
        sysfs::read_bool(&self.sysfs_dir.join("buffer/enable"))
    }

    /// Sets up and enables the buffer: disables it if enabled (the kernel refuses scan
    /// changes while it runs), enables the `config.kind` axes (and the timestamp) and
    /// disables every other element, writes `sampling_frequency`,
    /// `current_timestamp_clock` = `monotonic` (when the attribute exists: the default is
    /// `realtime`), `trigger/current_trigger`, `buffer/length`, `buffer/watermark`, then
    /// `buffer/enable` = 1. Returns the axes in the layout of the re-read `_en` files.
    pub fn start_buffer(&mut self, config: &BufferConfig) -> Result<GyroChannels> {
        if self.buffer_is_enabled()? {
            self.disable()?;
        }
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
        let dir = self.scan_elements_dir();
        for e in &elements {
            let on = wanted.contains(&e.name);
            sysfs::write_attr(
                &dir.join(format!("in_{}_en", e.name)),
                if on { "1" } else { "0" },
            )?;
        }
        if let Some(hz) = config.sampling_frequency_hz {
            self.write_sampling_frequency(config.kind, hz)?;
        }
        let clock = self.sysfs_dir.join("current_timestamp_clock");
        if config.timestamp && clock.exists() {
            sysfs::write_attr(&clock, "monotonic")?;
        }
        if let Some(trigger) = &config.trigger {
            sysfs::write_attr(&self.sysfs_dir.join("trigger/current_trigger"), trigger)?;
        }
        sysfs::write_attr(
            &self.sysfs_dir.join("buffer/length"),
            &config.buffer_length.to_string(),
        )?;
        if let Some(w) = config.watermark {
            sysfs::write_attr(&self.sysfs_dir.join("buffer/watermark"), &w.to_string())?;
        }
        let layout = ScanLayout::from_elements(&self.scan_elements()?);
        let names = config.kind.axis_channels();
        let calibration = [
            self.calibration(&names[0])?,
            self.calibration(&names[1])?,
            self.calibration(&names[2])?,
        ];
        let channels = GyroChannels::new(layout, config.kind, calibration, &self.name)?;
        sysfs::write_attr(&self.sysfs_dir.join("buffer/enable"), "1")?;
        self.buffer_enabled = true;
        Ok(channels)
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

    /// Writes the sampling frequency to `sampling_frequency` (shared by all channels) or,
    /// failing that, `in_<type>_sampling_frequency` (shared by type).
    fn write_sampling_frequency(&self, kind: GyroKind, hz: f64) -> Result<()> {
        if !(hz.is_finite() && hz > 0.0) {
            return Err(DriverError::InvalidArgument(format!(
                "sampling frequency {hz} Hz is not a positive number"
            )));
        }
        let candidates = [
            self.sysfs_dir.join("sampling_frequency"),
            self.sysfs_dir
                .join(format!("in_{}_sampling_frequency", kind.channel_type())),
        ];
        let path =
            sysfs::first_existing(&candidates).ok_or_else(|| DriverError::MissingAttribute {
                what: format!("sampling frequency of `{}`", self.name),
                candidates: candidates.to_vec(),
            })?;
        sysfs::write_attr(path, &format_hz(hz))
    }
}

impl Drop for IioDevice {
    fn drop(&mut self) {
        if self.buffer_enabled {
            let _ = self.disable();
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
    fn hz_text() {
        assert_eq!(format_hz(2000.0), "2000");
        assert_eq!(format_hz(12.5), "12.5");
        assert_eq!(format_hz(0.25), "0.25");
    }
}
