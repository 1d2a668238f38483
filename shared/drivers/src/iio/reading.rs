//! From a gyro's scans to [`DeviceReading`]s: which three channels are the axes, their
//! scale and offset (the IIO convention `(raw + offset) * scale`, sysfs-bus-iio
//! `in_anglvel_scale`, `in_deltaangl_scale`), and a sequence counter.

use std::io::Read;
use std::path::PathBuf;

use dimu_core::devices::{Device, DeviceReading, Quantity};

use crate::clock::monotonic_now_ns;
use crate::error::{DriverError, Result};
use crate::iio::channels::ChannelCalibration;
use crate::iio::layout::{Scan, ScanLayout};
use crate::iio::reader::ScanReader;

/// What a gyro's three channels measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GyroKind {
    /// `in_anglvel_{x,y,z}`: angular rate, rad/s.
    #[default]
    Rate,
    /// `in_deltaangl_{x,y,z}`: angle increment over the sample interval, rad (ADIS1647x,
    /// ADIS1650x).
    DeltaAngle,
}

impl GyroKind {
    /// The IIO channel type.
    pub fn channel_type(self) -> &'static str {
        match self {
            GyroKind::Rate => "anglvel",
            GyroKind::DeltaAngle => "deltaangl",
        }
    }

    /// The three axis channel names, x, y, z.
    pub fn axis_channels(self) -> [String; 3] {
        let t = self.channel_type();
        [format!("{t}_x"), format!("{t}_y"), format!("{t}_z")]
    }

    /// The reading's quantity.
    pub fn quantity(self) -> Quantity {
        match self {
            GyroKind::Rate => Quantity::Rate,
            GyroKind::DeltaAngle => Quantity::DeltaAngle,
        }
    }
}

/// A gyro's scan layout with the three axes located and calibrated.
#[derive(Debug, Clone, PartialEq)]
pub struct GyroChannels {
    layout: ScanLayout,
    kind: GyroKind,
    axis_values: [usize; 3],
    calibration: [ChannelCalibration; 3],
}

impl GyroChannels {
    /// Locates the `kind` axes in `layout`; `device` names the device in errors.
    pub fn new(
        layout: ScanLayout,
        kind: GyroKind,
        calibration: [ChannelCalibration; 3],
        device: &str,
    ) -> Result<GyroChannels> {
        let names = kind.axis_channels();
        let mut axis_values = [0usize; 3];
        for (slot, name) in axis_values.iter_mut().zip(&names) {
            let e = layout
                .element(name)
                .ok_or_else(|| DriverError::ChannelNotFound {
                    device: device.to_string(),
                    channel: name.clone(),
                    dir: PathBuf::from("(enabled scan elements)"),
                    available: layout.elements().iter().map(|e| e.name.clone()).collect(),
                })?;
            *slot = e.first_value;
        }
        Ok(GyroChannels {
            layout,
            kind,
            axis_values,
            calibration,
        })
    }

    /// The scan layout.
    pub fn layout(&self) -> &ScanLayout {
        &self.layout
    }

    /// Rate or delta angle.
    pub fn kind(&self) -> GyroKind {
        self.kind
    }

    /// The axes' scale and offset, x, y, z.
    pub fn calibration(&self) -> [ChannelCalibration; 3] {
        self.calibration
    }

    /// The reading of `scan` as device `device`, number `seq`. The timestamp is the scan's
    /// own; `arrival_ns` stands in when the layout has none. When the three axes share
    /// scale and offset the reading carries the raw counts with them; otherwise each axis
    /// is folded to SI units (`raw = (r + o) * s`, scale 1, offset 0).
    pub fn to_reading(
        &self,
        scan: &Scan,
        device: Device,
        seq: u64,
        arrival_ns: i64,
    ) -> DeviceReading {
        let counts = self
            .axis_values
            .map(|i| scan.values.get(i).copied().unwrap_or(0) as f64);
        let [c0, c1, c2] = self.calibration;
        let shared = c0 == c1 && c1 == c2;
        let (raw, scale, offset) = if shared {
            (counts, c0.scale, c0.offset)
        } else {
            let mut raw = counts;
            for (r, c) in raw.iter_mut().zip(&self.calibration) {
                *r = (*r + c.offset) * c.scale;
            }
            (raw, 1.0, 0.0)
        };
        DeviceReading {
            device,
            seq,
            timestamp_ns: scan.timestamp_ns.unwrap_or(arrival_ns),
            quantity: self.kind.quantity(),
            raw,
            scale,
            offset,
        }
    }
}

/// Reads a gyro's [`DeviceReading`]s from a stream of scans, numbering them.
#[derive(Debug)]
pub struct GyroReader<R> {
    scans: ScanReader<R>,
    channels: GyroChannels,
    device: Device,
    next_seq: u64,
}

impl<R: Read> GyroReader<R> {
    /// Readings of `device` from `source`, the first numbered 0; `path` names the stream.
    pub fn new(
        source: R,
        channels: GyroChannels,
        device: Device,
        path: impl Into<PathBuf>,
    ) -> Self {
        GyroReader {
            scans: ScanReader::new(source, channels.layout.clone(), path),
            channels,
            device,
            next_seq: 0,
        }
    }

    /// Numbers the next reading `seq` (to continue a count across reopenings).
    pub fn with_next_seq(mut self, seq: u64) -> Self {
        self.next_seq = seq;
        self
    }

    /// The number the next reading will carry.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// The channels decoded.
    pub fn channels(&self) -> &GyroChannels {
        &self.channels
    }

    /// The next reading; `Ok(None)` at the end of the stream. Without a timestamp channel
    /// the reading is stamped with `CLOCK_MONOTONIC` on arrival.
    pub fn read_reading(&mut self) -> Result<Option<DeviceReading>> {
        let Some(scan) = self.scans.read_scan()? else {
            return Ok(None);
        };
        let arrival_ns = if scan.timestamp_ns.is_some() {
            0
        } else {
            monotonic_now_ns()?
        };
        let reading = self
            .channels
            .to_reading(&scan, self.device, self.next_seq, arrival_ns);
        self.next_seq += 1;
        Ok(Some(reading))
    }

    /// The scan reader back.
    pub fn into_scans(self) -> ScanReader<R> {
        self.scans
    }
}
