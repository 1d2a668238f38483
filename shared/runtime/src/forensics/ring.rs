//! The last N samples' hop records, preallocated, plus the missed ones apart so that a long
//! run keeps every miss.

use super::counters::{ThreadCounters, ThreadCounts};
use super::record::HopRecord;

/// Misses kept apart from the ring (later ones are counted only).
const MAX_MISSED: usize = 4096;

/// A preallocated ring of hop records, filled once per sample without allocating.
#[derive(Debug)]
pub struct HopRing {
    records: Vec<HopRecord>,
    next: usize,
    filled: bool,
    missed: Vec<HopRecord>,
    missed_dropped: u64,
    counters: ThreadCounters,
    last: ThreadCounts,
}

impl HopRing {
    /// A ring of `capacity` records (0: forensics off), its memory touched now so that no
    /// sample takes a page fault. Opens the calling thread's counters: make it on the thread
    /// that handles the samples.
    pub fn new(capacity: usize) -> HopRing {
        let counters = ThreadCounters::open();
        let last = counters.read();
        HopRing {
            records: vec![HopRecord::default(); capacity],
            next: 0,
            filled: false,
            missed: Vec::with_capacity(if capacity > 0 { MAX_MISSED } else { 0 }),
            missed_dropped: 0,
            counters,
            last,
        }
    }

    /// Whether it records anything.
    pub fn enabled(&self) -> bool {
        !self.records.is_empty()
    }

    /// Stores `record` with the thread's time on a CPU, run delay and involuntary switches
    /// since the
    /// previous one (read now: call it after publishing).
    #[inline]
    pub fn push(&mut self, mut record: HopRecord) {
        if self.records.is_empty() {
            return;
        }
        let now = self.counters.read();
        record.run_delay_ns = now.run_delay_ns.saturating_sub(self.last.run_delay_ns);
        record.on_cpu_ns = now.on_cpu_ns.saturating_sub(self.last.on_cpu_ns);
        record.involuntary_switches = now
            .involuntary_switches
            .saturating_sub(self.last.involuntary_switches);
        self.last = now;
        self.records[self.next] = record;
        self.next += 1;
        if self.next == self.records.len() {
            self.next = 0;
            self.filled = true;
        }
        if record.missed != 0 {
            if self.missed.len() < self.missed.capacity() {
                self.missed.push(record);
            } else {
                self.missed_dropped += 1;
            }
        }
    }

    /// Every record kept, oldest first: the ring, then the misses it no longer holds.
    pub fn records(&self) -> Vec<HopRecord> {
        let mut out: Vec<HopRecord> = if self.filled {
            self.records[self.next..]
                .iter()
                .chain(&self.records[..self.next])
                .copied()
                .collect()
        } else {
            self.records[..self.next].to_vec()
        };
        let oldest = out.first().map_or(u64::MAX, |r| r.sample_index);
        let older_misses = self.missed.iter().filter(|m| m.sample_index < oldest);
        let mut all: Vec<HopRecord> = older_misses.copied().collect();
        all.append(&mut out);
        all
    }

    /// Misses not kept because the first 4096 were.
    pub fn missed_dropped(&self) -> u64 {
        self.missed_dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(sample_index: u64, missed: bool) -> HopRecord {
        HopRecord {
            sample_index,
            missed: u64::from(missed),
            ..HopRecord::default()
        }
    }

    #[test]
    fn keeps_the_last_samples_and_every_miss() {
        let mut ring = HopRing::new(3);
        for k in 0..7 {
            ring.push(record(k, k == 1));
        }
        let kept: Vec<u64> = ring.records().iter().map(|r| r.sample_index).collect();
        assert_eq!(kept, vec![1, 4, 5, 6]);
        assert_eq!(ring.missed_dropped(), 0);
    }

    #[test]
    fn a_ring_of_zero_records_nothing() {
        let mut ring = HopRing::new(0);
        ring.push(record(0, true));
        assert!(!ring.enabled());
        assert!(ring.records().is_empty());
    }
}
