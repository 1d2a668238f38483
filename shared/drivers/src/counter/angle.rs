//! Encoder counts to platform angle: a [`DeviceReading`] of quantity
//! [`Quantity::Angle`] with `raw = count`, `scale = 2π / counts_per_revolution`,
//! `offset = -zero_count`, so that `(raw + offset) * scale` is the angle in rad from the
//! zero mark.

use std::f64::consts::TAU;

use dimu_core::devices::{Device, DeviceReading, Quantity};

use crate::clock::monotonic_now_ns;
use crate::counter::device::Count;
use crate::error::{DriverError, Result};

/// An encoder's counts per revolution and zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderScale {
    counts_per_revolution: f64,
    zero_count: i64,
}

impl EncoderScale {
    /// `counts_per_revolution` (lines × counts per line, e.g. 4 × lines for
    /// `quadrature x4`) must be positive and finite; `zero_count` is the count at angle 0.
    pub fn new(counts_per_revolution: f64, zero_count: i64) -> Result<EncoderScale> {
        if !(counts_per_revolution.is_finite() && counts_per_revolution > 0.0) {
            return Err(DriverError::InvalidArgument(format!(
                "counts per revolution {counts_per_revolution} is not a positive number"
            )));
        }
        Ok(EncoderScale {
            counts_per_revolution,
            zero_count,
        })
    }

    /// Counts per revolution.
    pub fn counts_per_revolution(&self) -> f64 {
        self.counts_per_revolution
    }

    /// The count at angle 0.
    pub fn zero_count(&self) -> i64 {
        self.zero_count
    }

    /// rad per count.
    pub fn scale_rad_per_count(&self) -> f64 {
        TAU / self.counts_per_revolution
    }

    /// The angle of `count`, rad (not wrapped: a count past one revolution gives more than 2π).
    pub fn angle_rad(&self, count: u64) -> f64 {
        (count as f64 - self.zero_count as f64) * self.scale_rad_per_count()
    }

    /// The reading of `count` at `timestamp_ns` as `device`, number `seq`.
    pub fn reading(
        &self,
        device: Device,
        seq: u64,
        count: u64,
        timestamp_ns: i64,
    ) -> DeviceReading {
        DeviceReading {
            device,
            seq,
            timestamp_ns,
            quantity: Quantity::Angle,
            raw: [count as f64, 0.0, 0.0],
            scale: self.scale_rad_per_count(),
            offset: -(self.zero_count as f64),
        }
    }
}

/// Reads an encoder's count from sysfs as numbered angle readings.
#[derive(Debug, Clone)]
pub struct EncoderReader {
    count: Count,
    scale: EncoderScale,
    device: Device,
    next_seq: u64,
}

impl EncoderReader {
    /// Readings of `device` from `count`, the first numbered 0.
    pub fn new(count: Count, scale: EncoderScale, device: Device) -> EncoderReader {
        EncoderReader {
            count,
            scale,
            device,
            next_seq: 0,
        }
    }

    /// The number the next reading will carry.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Reads the count, stamped with the midpoint of `CLOCK_MONOTONIC` before and after the
    /// read (the sysfs read's own latency halved).
    pub fn read_reading(&mut self) -> Result<DeviceReading> {
        let before = monotonic_now_ns()?;
        let count = self.count.read()?;
        let after = monotonic_now_ns()?;
        Ok(self.stamp(count, before + (after - before) / 2))
    }

    /// Reads the count, stamped with the caller's `timestamp_ns`.
    pub fn read_reading_at(&mut self, timestamp_ns: i64) -> Result<DeviceReading> {
        let count = self.count.read()?;
        Ok(self.stamp(count, timestamp_ns))
    }

    fn stamp(&mut self, count: u64, timestamp_ns: i64) -> DeviceReading {
        let r = self
            .scale
            .reading(self.device, self.next_seq, count, timestamp_ns);
        self.next_seq += 1;
        r
    }
}
