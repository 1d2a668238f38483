//! The other end of a fake device: the simulator writing its readings into a fake tree's
//! char devices as the kernel would deliver them (IIO scans in the enabled layout, with the
//! device's scale; counter events), so that the whole pipeline runs through the drivers with
//! the truth still known. Writes never block: a reading the reader has no room for is
//! dropped and counted, as a kernel buffer overflow drops scans.

use std::fs::File;
use std::io::{ErrorKind, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use dimu_core::devices::DeviceReading;
use dimu_core::devices::hardware::{CounterEncoderConfig, CounterRead, IioImuConfig};

use crate::counter::{CounterDevice, CounterEvent, CounterWatch};
use crate::error::{DriverError, Result};
use crate::iio::{ScanLayout, TIMESTAMP};
use crate::scenario::{Roots, encoder_watch};

/// A non-blocking writer to a char device (FIFO or file).
#[derive(Debug)]
struct Sink {
    file: File,
    path: PathBuf,
    dropped: u64,
}

impl Sink {
    fn open(path: &Path) -> Result<Sink> {
        let file = std::fs::OpenOptions::new()
            .append(true)
            .custom_flags(libc::O_NONBLOCK)
            .open(path)
            .map_err(|e| DriverError::io("open for writing", path, e))?;
        Ok(Sink {
            file,
            path: path.to_path_buf(),
            dropped: 0,
        })
    }

    fn write(&mut self, bytes: &[u8]) -> Result<()> {
        match self.file.write(bytes) {
            Ok(n) if n == bytes.len() => Ok(()),
            Ok(_) => Err(DriverError::InvalidArgument(format!(
                "{}: a record was written in part",
                self.path.display()
            ))),
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                self.dropped += 1;
                Ok(())
            }
            Err(e) => Err(DriverError::io("write", &self.path, e)),
        }
    }
}

/// Feeds one gyro's scans.
#[derive(Debug)]
pub struct GyroFeed {
    sink: Sink,
    layout: ScanLayout,
    /// The enabled triad's element names and SI units per count.
    axes: [(String, f64, f64); 3],
}

impl GyroFeed {
    /// The gyro's enabled layout and calibration as the acquisition set them up (call after
    /// it has started the buffer).
    pub fn open(roots: &Roots, config: &IioImuConfig) -> Result<GyroFeed> {
        let device = crate::scenario::find_gyro(roots, config)?;
        let elements = device.scan_elements()?;
        let layout = ScanLayout::from_elements(&elements);
        let prefix = match config.channels {
            dimu_core::devices::hardware::IioChannels::Anglvel => "anglvel",
            dimu_core::devices::hardware::IioChannels::Deltaangl => "deltaangl",
        };
        let axis = |a: &str| -> Result<(String, f64, f64)> {
            let name = format!("{prefix}_{a}");
            // The part's true sensitivity, as the acquisition resolves it: what a real
            // device's counts mean, not the kernel's rounded text.
            let (c, _) = device.resolved_calibration(&name, config.scale_override_deg_per_lsb)?;
            Ok((name, c.scale, c.offset))
        };
        Ok(GyroFeed {
            sink: Sink::open(device.char_dev_path())?,
            layout,
            axes: [axis("x")?, axis("y")?, axis("z")?],
        })
    }

    /// Writes `reading` as one scan stamped `timestamp_ns` (machine clock).
    pub fn feed(&mut self, reading: &DeviceReading, timestamp_ns: i64) -> Result<()> {
        let counts: Vec<(&str, i64)> = self
            .axes
            .iter()
            .enumerate()
            .map(|(i, (name, scale, offset))| {
                (
                    name.as_str(),
                    (reading.value(i) / scale - offset).round() as i64,
                )
            })
            .chain(std::iter::once((TIMESTAMP, timestamp_ns)))
            .collect();
        let bytes = crate::fake::encode_scan(&self.layout, &counts)?;
        self.sink.write(&bytes)
    }

    /// Scans dropped for want of room.
    pub fn dropped(&self) -> u64 {
        self.sink.dropped
    }
}

/// Feeds one encoder's counter: a counter event per reading, and its count file for a
/// reader of counts.
#[derive(Debug)]
pub struct EncoderFeed {
    sink: Sink,
    counter: CounterDevice,
    rad_per_count: f64,
    zero_count: i64,
    /// The watch the reader set up: its events carry it, as the kernel's do.
    watch: CounterWatch,
    /// Whether the reader reads `count0/count` (`read = "count"`): only then is it written
    /// (a file replaced per reading, at the encoder's rate).
    count_read: bool,
}

impl EncoderFeed {
    /// The encoder's counter and event stream.
    pub fn open(roots: &Roots, config: &CounterEncoderConfig) -> Result<EncoderFeed> {
        let counter = CounterDevice::find(&roots.sys, &roots.dev, &config.name)?;
        Ok(EncoderFeed {
            sink: Sink::open(counter.char_dev_path())?,
            counter,
            rad_per_count: std::f64::consts::TAU / config.counts_per_revolution as f64,
            zero_count: config.zero_count,
            watch: encoder_watch(config),
            count_read: config.read == CounterRead::Count,
        })
    }

    /// Writes `reading`'s angle as a count event stamped `timestamp_ns`.
    pub fn feed(&mut self, reading: &DeviceReading, timestamp_ns: i64) -> Result<()> {
        let count = (reading.value(0) / self.rad_per_count).round() as i64 + self.zero_count;
        let count = u64::try_from(count).map_err(|_| {
            DriverError::InvalidArgument(format!(
                "angle {} rad is below the counter's zero count",
                reading.value(0)
            ))
        })?;
        let event = CounterEvent {
            timestamp_ns: timestamp_ns.max(0) as u64,
            value: count,
            watch: self.watch,
            status: 0,
        };
        self.sink.write(&event.to_bytes())?;
        if !self.count_read {
            return Ok(());
        }
        // Replaced whole, as a sysfs read sees it: never a half-written file.
        let path = self.counter.count(0)?.dir().join("count");
        let staged = path.with_extension("staged");
        std::fs::write(&staged, format!("{count}\n"))
            .map_err(|e| DriverError::io("write", &staged, e))?;
        std::fs::rename(&staged, &path).map_err(|e| DriverError::io("rename", &path, e))
    }

    /// Events dropped for want of room.
    pub fn dropped(&self) -> u64 {
        self.sink.dropped
    }
}
