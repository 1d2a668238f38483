//! The acquisition's alignment: from the devices' own streams to the filter's samples.
//!
//! IMU B is the master: the filter's sample `k` is IMU B's interval from its sample `k - 1`
//! to `k`, at the instants its clock fit gives (`τ(k-1)`, `τ(k)` on the machine's clock).
//! Over that interval the sample carries
//!
//! * IMU B's reading `k` as it is (a delta angle divided by the fitted interval);
//! * IMU A's mean rate over the same interval: the cubic through IMU A's accumulated angle
//!   at four of its own instants, taken at both ends, differenced and divided by the
//!   interval (when the interval is exactly one of IMU A's, its reading as it is);
//! * each encoder's angle at `τ(k)` by linear interpolation between its readings on either
//!   side (the filter rotates with the mean of the angles at both ends, the interval's
//!   midpoint angle, model.md 5), with the interpolated angle's noise variance in units of
//!   one reading's, which the filter uses.
//!
//! Sample `k` is made when the acquisition is handed IMU B's sample `k + delay` period
//! (`acquisition.alignment_delay_samples`): the time the others' readings get to arrive.
//! What has not arrived by then is missing, and the sample goes out flagged with what is
//! missing instead of a guess. A reading stamped in the future, or off its device's fitted
//! clock, is refused and counted. `docs/timing.md` has the timing model and the measured
//! effect of each timing error.

use super::clock::ClockFit;
use super::interpolate::{cubic, linear};
use super::{Device, DeviceReading, Quantity};
use crate::frames::Vec3;
use crate::sample::SensorSample;
use crate::scenario::Scenario;

/// Readings kept per device, by sequence number: far more than any alignment delay needs.
const RING: usize = 256;

/// A set of devices, one bit each (`1 << Device as u8`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DeviceSet(pub u8);

impl DeviceSet {
    /// What attitude integration reads: IMU B's rate and encoder B's angle.
    pub const ATTITUDE_NEEDS: DeviceSet =
        DeviceSet((1 << Device::ImuB as u8) | (1 << Device::EncoderB as u8));

    pub fn insert(&mut self, d: Device) {
        self.0 |= 1 << d as u8;
    }
    pub fn contains(&self, d: Device) -> bool {
        self.0 & (1 << d as u8) != 0
    }
    pub fn is_empty(&self) -> bool {
        self.0 == 0
    }
    pub fn iter(&self) -> impl Iterator<Item = Device> + '_ {
        Device::ALL.into_iter().filter(|d| self.contains(*d))
    }
}

/// One aligned sample and what went into it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aligned {
    pub sample: SensorSample,
    /// Devices whose readings for this sample had not arrived (the sample is unusable).
    pub missing: DeviceSet,
    /// How long after the interval's end the sample was made, s.
    pub age_s: f64,
}

impl Aligned {
    /// Whether every part is in (the filter needs all four).
    pub fn usable(&self) -> bool {
        self.missing.is_empty()
    }

    /// Whether the parts the attitude integrates (IMU B and encoder B) are in.
    pub fn usable_for_attitude(&self) -> bool {
        self.missing.0 & DeviceSet::ATTITUDE_NEEDS.0 == 0
    }
}

/// What the alignment found, counted over the run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AlignmentCounters {
    pub samples: u64,
    /// Samples flagged for a missing part.
    pub flagged: u64,
    /// Samples flagged for a missing part, by device.
    pub missing: [u64; 4],
    /// Readings refused for a timestamp later than their arrival.
    pub future_timestamps: u64,
    /// Readings refused for a timestamp off their device's fitted clock.
    pub implausible_timestamps: u64,
    /// The oldest sample made, s after its interval's end.
    pub max_age_s: f64,
}

/// What one hand-over of readings brought that the acquisition refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Refused {
    pub future: u32,
    pub implausible: u32,
}

#[derive(Debug, Clone, Copy)]
struct Kept {
    seq: u64,
    quantity: Quantity,
    value: Vec3,
    /// Its timestamp, s (used as its instant on a stamped track).
    stamped_s: f64,
}

#[derive(Debug)]
struct DeviceTrack {
    clock: ClockFit,
    ring: Box<[Option<Kept>; RING]>,
    /// Readings' instants are their stamps rather than the fitted clock's.
    stamped: bool,
}

impl DeviceTrack {
    fn get(&self, seq: u64) -> Option<&Kept> {
        self.ring[seq as usize % RING]
            .as_ref()
            .filter(|k| k.seq == seq)
    }

    fn time(&self, seq: u64) -> f64 {
        if self.stamped
            && let Some(k) = self.get(seq)
        {
            return k.stamped_s;
        }
        self.clock
            .time_s(seq)
            .unwrap_or(seq as f64 * self.clock.nominal_period_s())
    }

    /// The angle increment of gyro reading `seq` over its own interval.
    fn increment(&self, seq: u64) -> Option<Vec3> {
        let k = self.get(seq)?;
        Some(match k.quantity {
            Quantity::DeltaAngle => k.value,
            _ => k.value * (self.time(seq) - self.time(seq.checked_sub(1)?)),
        })
    }

    /// The mean rate over the interval ending at gyro reading `seq`, if it is exactly
    /// `[t0, t1]`.
    fn reading_over(&self, seq: u64, t0: f64, t1: f64) -> Option<Vec3> {
        let k = self.get(seq)?;
        match k.quantity {
            Quantity::DeltaAngle => Some(k.value / (t1 - t0)),
            _ => Some(k.value),
        }
    }
}

/// The alignment of the four streams into the filter's samples.
#[derive(Debug)]
pub struct Aligner {
    delay: u64,
    tracks: [DeviceTrack; 4],
    future_tolerance_ns: i64,
    max_encoder_gap: u64,
    counters: AlignmentCounters,
}

impl Aligner {
    pub fn new(s: &Scenario) -> Aligner {
        let a = &s.acquisition;
        let track = |device: Device| DeviceTrack {
            clock: ClockFit::new(
                s.devices.of(device).rate_hz(s.run.sample_rate_hz),
                a.timestamp_jitter_us * 1e-6,
                a.clock_prior_ppm,
            ),
            ring: Box::new([None; RING]),
            stamped: false,
        };
        Aligner {
            delay: a.alignment_delay_samples as u64,
            tracks: Device::ALL.map(track),
            future_tolerance_ns: (a.future_tolerance_us * 1e3).round() as i64,
            max_encoder_gap: a.max_encoder_gap_periods.floor() as u64,
            counters: AlignmentCounters::default(),
        }
    }

    /// Takes `device`'s readings at their stamps (a device read when asked, not sampled on
    /// a clock of its own: an encoder's count read at IMU B's scan).
    pub fn set_stamped(&mut self, device: Device) {
        self.tracks[device as usize].stamped = true;
    }

    /// Master periods between an interval's end and its aligned sample.
    pub fn delay_samples(&self) -> u64 {
        self.delay
    }

    pub fn counters(&self) -> &AlignmentCounters {
        &self.counters
    }

    /// The fitted clock of `device`.
    pub fn clock(&self, device: Device) -> &ClockFit {
        &self.tracks[device as usize].clock
    }

    /// Takes the readings that arrived by `now_ns` (machine clock), refusing those stamped
    /// in the future or off their clock.
    pub fn take(&mut self, now_ns: i64, readings: &[DeviceReading]) -> Refused {
        let mut refused = Refused::default();
        for r in readings {
            if r.timestamp_ns > now_ns.saturating_add(self.future_tolerance_ns) {
                refused.future += 1;
                continue;
            }
            let track = &mut self.tracks[r.device as usize];
            // A stamped reading's instant is its stamp: the fit only finds its neighbours.
            if track.clock.take(r.seq, r.timestamp_ns).is_err() && !track.stamped {
                refused.implausible += 1;
                continue;
            }
            track.ring[r.seq as usize % RING] = Some(Kept {
                seq: r.seq,
                quantity: r.quantity,
                value: r.values(),
                stamped_s: r.timestamp_ns as f64 * 1e-9,
            });
        }
        self.counters.future_timestamps += refused.future as u64;
        self.counters.implausible_timestamps += refused.implausible as u64;
        refused
    }

    /// Takes the readings handed over with IMU B's period `tick` (at `now_ns`) and makes
    /// the sample due then, `delay` periods back (none in the first `delay` periods).
    pub fn align(
        &mut self,
        tick: u64,
        now_ns: i64,
        readings: &[DeviceReading],
    ) -> (Option<Aligned>, Refused) {
        let refused = self.take(now_ns, readings);
        let Some(k) = tick.checked_sub(self.delay) else {
            return (None, refused);
        };
        let aligned = self.sample(k, now_ns);
        let c = &mut self.counters;
        c.samples += 1;
        c.flagged += u64::from(!aligned.usable());
        for d in aligned.missing.iter() {
            c.missing[d as usize] += 1;
        }
        c.max_age_s = c.max_age_s.max(aligned.age_s);
        (Some(aligned), refused)
    }

    /// Sample `k` from what has arrived.
    pub fn sample(&self, k: u64, now_ns: i64) -> Aligned {
        let master = &self.tracks[Device::ImuB as usize];
        let t1 = master.time(k);
        let mut sample = SensorSample {
            index: k,
            time_s: t1,
            ..SensorSample::default()
        };
        let mut missing = DeviceSet::default();
        match self.encoder_angle(Device::EncoderA, t1) {
            Some((angle, variance_scale)) => {
                sample.encoder_a_rad = angle;
                sample.encoder_variance_scale[0] = variance_scale;
            }
            None => missing.insert(Device::EncoderA),
        }
        match self.encoder_angle(Device::EncoderB, t1) {
            Some((angle, variance_scale)) => {
                sample.encoder_b_rad = angle;
                sample.encoder_variance_scale[1] = variance_scale;
            }
            None => missing.insert(Device::EncoderB),
        }
        if k > 0 {
            let t0 = master.time(k - 1);
            match master.reading_over(k, t0, t1) {
                Some(rate) => sample.gyro_b_rad_s = rate,
                None => missing.insert(Device::ImuB),
            }
            match self.imu_a_mean_rate(t0, t1) {
                Some(rate) => sample.gyro_a_rad_s = rate,
                None => missing.insert(Device::ImuA),
            }
        }
        Aligned {
            sample,
            missing,
            age_s: now_ns as f64 * 1e-9 - t1,
        }
    }

    /// IMU A's mean rate over `[t0, t1]` (machine clock, s).
    fn imu_a_mean_rate(&self, t0: f64, t1: f64) -> Option<Vec3> {
        let a = &self.tracks[Device::ImuA as usize];
        let j0 = a.clock.seq_at_or_before(t0)?;
        let j1 = a.clock.seq_at_or_before(t1)?;
        if j1 == j0 + 1 && a.time(j0) == t0 && a.time(j1) == t1 {
            return a.reading_over(j1, t0, t1);
        }
        // Accumulated angle at IMU A's instants j0 - 2 ..= j1 + 1, from 0 at the first.
        let first = j0.checked_sub(2)?;
        let last = j1 + 1;
        if last - first > 16 {
            return None;
        }
        let mut knots = [(0.0, Vec3::zeros()); 18];
        let mut angle = Vec3::zeros();
        knots[0] = (a.time(first), angle);
        for (i, seq) in (first + 1..=last).enumerate() {
            angle += a.increment(seq)?;
            knots[i + 1] = (a.time(seq), angle);
        }
        let angle_at = |t: f64, j: u64| -> Vec3 {
            let base = (j - 2 - first) as usize;
            let stencil: [(f64, Vec3); 4] = std::array::from_fn(|i| knots[base + i]);
            Vec3::from_fn(|axis, _| cubic(stencil.map(|s| s.0), stencil.map(|s| s.1[axis]), t))
        };
        Some((angle_at(t1, j1) - angle_at(t0, j0)) / (t1 - t0))
    }

    /// An encoder's angle at `t` and its noise variance in units of one reading's.
    fn encoder_angle(&self, device: Device, t: f64) -> Option<(f64, f64)> {
        let e = &self.tracks[device as usize];
        if e.stamped {
            return self.stamped_angle(e, t);
        }
        let m = e.clock.seq_at_or_before(t)?;
        if let Some(at) = e.get(m)
            && e.time(m) == t
        {
            return Some((at.value.x, 1.0));
        }
        // The last reading at or before `t` and the first after it, at most `gap` apart
        // (on a fitted clock the fit's order; on a stamped one, the stamps').
        let gap = self.max_encoder_gap;
        let below = (m.saturating_sub(gap - 1)..=m)
            .rev()
            .find(|&s| e.get(s).is_some())?;
        let above = (m + 1..=below + gap).find(|&s| e.get(s).is_some())?;
        let (v0, v1) = (e.get(below)?.value.x, e.get(above)?.value.x);
        Some(linear(e.time(below), v0, e.time(above), v1, t))
    }

    /// On a stamped track: between the last reading stamped at or before `t` and the first
    /// after it, at most `max_encoder_gap` nominal periods apart.
    fn stamped_angle(&self, e: &DeviceTrack, t: f64) -> Option<(f64, f64)> {
        let kept = || e.ring.iter().flatten();
        let below = kept()
            .filter(|k| k.stamped_s <= t)
            .max_by(|a, b| a.stamped_s.total_cmp(&b.stamped_s))?;
        let above = kept()
            .filter(|k| k.stamped_s > t)
            .min_by(|a, b| a.stamped_s.total_cmp(&b.stamped_s))?;
        let widest_s = self.max_encoder_gap as f64 * e.clock.nominal_period_s();
        (above.stamped_s - below.stamped_s <= widest_s).then(|| {
            linear(
                below.stamped_s,
                below.value.x,
                above.stamped_s,
                above.value.x,
                t,
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encoder(device: Device, seq: u64, t_s: f64, angle_rad: f64) -> DeviceReading {
        DeviceReading {
            device,
            seq,
            timestamp_ns: (t_s * 1e9).round() as i64,
            quantity: Quantity::Angle,
            raw: [angle_rad, 0.0, 0.0],
            scale: 1.0,
            offset: 0.0,
        }
    }

    /// A stamped encoder (read when asked) is interpolated at its stamps, however
    /// irregular, and only across the widest gap allowed.
    #[test]
    fn a_stamped_encoder_is_placed_by_its_stamps() {
        let s = Scenario::default();
        let mut aligner = Aligner::new(&s);
        aligner.set_stamped(Device::EncoderA);
        let rate_rad_s = 0.5;
        let stamps = [0.0001, 0.0013, 0.0019, 0.0032, 0.0041];
        let readings: Vec<_> = stamps
            .iter()
            .enumerate()
            .map(|(n, &t)| encoder(Device::EncoderA, n as u64, t, rate_rad_s * t))
            .collect();
        aligner.take(10_000_000, &readings);
        for t in [0.001, 0.002, 0.003] {
            let (angle, variance) = aligner.encoder_angle(Device::EncoderA, t).unwrap();
            assert!((angle - rate_rad_s * t).abs() < 1e-12, "{angle} at {t}");
            assert!((0.5..=1.0).contains(&variance));
        }
        // Beyond the last stamp there is nothing to interpolate with.
        assert!(aligner.encoder_angle(Device::EncoderA, 0.005).is_none());
        // A gap wider than max_encoder_gap_periods (3 ms here) is not bridged.
        let mut sparse = Aligner::new(&s);
        sparse.set_stamped(Device::EncoderA);
        sparse.take(
            10_000_000,
            &[
                encoder(Device::EncoderA, 0, 0.000, 0.0),
                encoder(Device::EncoderA, 1, 0.0045, 0.00225),
            ],
        );
        assert!(sparse.encoder_angle(Device::EncoderA, 0.002).is_none());
    }
}
