//! The simulated way from a device to the computer: the timestamp's jitter, the transport
//! latency and its jitter, lost readings, and the delivery of what has arrived by a given
//! instant, in order of arrival.

use super::config::DeviceTimingConfig;
use super::{Device, DeviceReading};
use crate::sensors::normal;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// One device's transport: its random draws come from a stream of their own, drawn only when
/// the scenario asks for jitter, latency or loss (so the synchronous case draws nothing).
#[derive(Debug, Clone)]
pub struct DeviceLink {
    timestamp_jitter_s: f64,
    latency_s: f64,
    latency_jitter_s: f64,
    dropout_probability: f64,
    rng: ChaCha8Rng,
}

/// Where a reading goes: the instant the machine stamps on it and the instant it arrives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Delivery {
    pub timestamp_ns: i64,
    pub arrival_ns: i64,
}

impl DeviceLink {
    pub fn new(config: &DeviceTimingConfig, seed: u64, device: Device) -> DeviceLink {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Streams 1..=3 are the sensors' (`sensors::Stream`); the links take 8 onwards.
        rng.set_stream(8 + device as u64);
        DeviceLink {
            timestamp_jitter_s: config.timestamp_jitter_us * 1e-6,
            latency_s: config.latency_us * 1e-6,
            latency_jitter_s: config.latency_jitter_us * 1e-6,
            dropout_probability: config.dropout_percent / 100.0,
            rng,
        }
    }

    /// The delivery of a reading sampled at `instant_s`, or None if it is lost.
    pub fn deliver(&mut self, instant_s: f64) -> Option<Delivery> {
        if self.dropout_probability > 0.0 && self.rng.random::<f64>() < self.dropout_probability {
            return None;
        }
        let mut stamped_s = instant_s;
        if self.timestamp_jitter_s > 0.0 {
            stamped_s += self.timestamp_jitter_s * normal(&mut self.rng);
        }
        let mut latency_s = self.latency_s;
        if self.latency_jitter_s > 0.0 {
            latency_s += self.latency_jitter_s * normal(&mut self.rng);
        }
        let timestamp_ns = seconds_to_ns(stamped_s);
        // A reading arrives after it was sampled and, the machine's clock being one clock,
        // not before the machine stamped it.
        let arrival_ns = seconds_to_ns(instant_s + latency_s.max(0.0)).max(timestamp_ns);
        Some(Delivery {
            timestamp_ns,
            arrival_ns,
        })
    }
}

pub fn seconds_to_ns(t_s: f64) -> i64 {
    (t_s * 1e9).round() as i64
}

/// Readings on their way, handed out by arrival (ties in the order they were sent).
#[derive(Debug, Default)]
pub struct InFlight {
    queue: BinaryHeap<Reverse<(i64, u64, Slot)>>,
    sent: u64,
}

/// A reading in the queue, ordered only by its place in it.
#[derive(Debug, Clone, Copy)]
struct Slot(DeviceReading);

impl PartialEq for Slot {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}
impl Eq for Slot {}
impl PartialOrd for Slot {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Slot {
    fn cmp(&self, _: &Self) -> std::cmp::Ordering {
        std::cmp::Ordering::Equal
    }
}

impl InFlight {
    pub fn with_capacity(capacity: usize) -> InFlight {
        InFlight {
            queue: BinaryHeap::with_capacity(capacity),
            sent: 0,
        }
    }

    pub fn send(&mut self, reading: DeviceReading, arrival_ns: i64) {
        self.queue
            .push(Reverse((arrival_ns, self.sent, Slot(reading))));
        self.sent += 1;
    }

    /// Moves every reading that has arrived by `now_ns` into `out`, at most `limit` of
    /// them (the rest wait for the next call).
    pub fn arrived(&mut self, now_ns: i64, limit: usize, out: &mut Vec<DeviceReading>) {
        while out.len() < limit {
            match self.queue.peek() {
                Some(Reverse((arrival, _, _))) if *arrival <= now_ns => {
                    let Reverse((_, _, Slot(reading))) = self.queue.pop().expect("peeked");
                    out.push(reading);
                }
                _ => break,
            }
        }
    }

    pub fn len(&self) -> usize {
        self.queue.len()
    }

    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_ideal_link_stamps_and_delivers_at_the_instant() {
        let mut link = DeviceLink::new(&DeviceTimingConfig::default(), 1, Device::ImuA);
        let d = link.deliver(0.123).unwrap();
        assert_eq!((d.timestamp_ns, d.arrival_ns), (123_000_000, 123_000_000));
    }

    #[test]
    fn readings_are_handed_out_by_arrival_and_no_more_than_asked() {
        let mut q = InFlight::with_capacity(8);
        let r = |seq| DeviceReading {
            seq,
            ..Default::default()
        };
        q.send(r(1), 30);
        q.send(r(2), 10);
        q.send(r(3), 10);
        q.send(r(4), 99);
        let mut out = Vec::new();
        q.arrived(50, 2, &mut out);
        assert_eq!(out.iter().map(|r| r.seq).collect::<Vec<_>>(), [2, 3]);
        out.clear();
        q.arrived(50, 8, &mut out);
        assert_eq!(out.iter().map(|r| r.seq).collect::<Vec<_>>(), [1]);
        assert_eq!(q.len(), 1);
    }

    #[test]
    fn losses_come_at_the_configured_rate() {
        let config = DeviceTimingConfig {
            dropout_percent: 10.0,
            ..Default::default()
        };
        let mut link = DeviceLink::new(&config, 3, Device::EncoderB);
        let lost = (0..20_000)
            .filter(|&n| link.deliver(n as f64 * 1e-3).is_none())
            .count();
        assert!((1800..2200).contains(&lost), "{lost}");
    }
}
