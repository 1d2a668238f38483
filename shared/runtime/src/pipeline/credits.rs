//! Lockstep paced by completion: with `pipeline.lockstep`, every process downstream of the
//! run's clock grants a credit for each sample it has taken (`credit/<process>`), and the
//! clock (the sim) produces sample `k` only once every one of them has taken sample
//! `k - LOCKSTEP_CREDITS`. No queue of the pipeline can then hold more than
//! [`LOCKSTEP_CREDITS`] samples of a topic, far below the shortest subscriber queue, so a
//! loaded machine only slows a lockstep run: no sample is dropped, and the run stays bit for
//! bit the offline run, the recorder included. The real-time mode grants nothing and waits
//! for nothing.
//!
//! The processes that grant are read off the graph ([`creditors`]): every process but the
//! clock, the recorder included; the sidecars (live view, telemetry) are observers and may
//! lose samples in their own queues without changing the run.

use crate::graph::{PROCESSES, ProcessId, control_topic};
use crate::ipc::{IpcError, IpcNode, TopicPublisher, TopicSubscriber, WakeSource};
use crate::messages::CreditMsg;
use std::cell::Cell;
use std::time::Duration;

/// Samples the clock may run ahead of the slowest process in lockstep. A window rather than
/// one sample keeps the pipeline's stages working in parallel; a test holds it under the
/// shortest subscriber queue.
pub const LOCKSTEP_CREDITS: u64 = 32;

/// How long a lockstep run waits for a credit, a motor command or an estimate before it goes
/// on without it (a process that died, or a fault that swallows a topic): far beyond the
/// platform's stalls (up to 180 ms seen here), below nothing else. A run that goes on this
/// way says so in its log; it is no longer lockstep's promise.
pub const LOCKSTEP_PATIENCE: Duration = Duration::from_secs(2);

/// The topic a process grants its credits on: `credit/<process>`.
pub fn credit_topic(process: ProcessId) -> String {
    format!("{}/{}", control_topic::CREDIT, process.name())
}

/// The processes the clock waits for in lockstep: every process of the graph but the clock.
pub fn creditors() -> impl Iterator<Item = ProcessId> {
    PROCESSES.iter().filter(|p| !p.clock).map(|p| p.id)
}

/// A process's side: grants a credit when it has taken a sample not granted before.
pub struct CreditGrant {
    publisher: TopicPublisher<CreditMsg>,
    granted: Option<u64>,
}

impl CreditGrant {
    pub fn new(node: &IpcNode, process: ProcessId) -> Result<CreditGrant, IpcError> {
        Ok(CreditGrant {
            publisher: TopicPublisher::new(node, &credit_topic(process), &super::pipeline_qos())?,
            granted: None,
        })
    }

    /// Every sample up to `sample_index` has been taken.
    pub fn grant(&mut self, sample_index: u64) -> Result<(), IpcError> {
        if self.granted.is_some_and(|g| g >= sample_index) {
            return Ok(());
        }
        self.granted = Some(sample_index);
        let mut credit = self.publisher.loan()?;
        credit.sample_index = sample_index;
        self.publisher.send(credit).map(|_| ())
    }
}

/// The clock's side: the credits of every [`creditors`] process.
pub struct CreditLedger {
    subscribers: Vec<(ProcessId, TopicSubscriber<CreditMsg>)>,
    taken: Vec<Cell<Option<u64>>>,
    /// Given up on after [`LOCKSTEP_PATIENCE`] without its credit (it died: the recorder,
    /// off the flight path, is not restarted by default): not waited for again until it
    /// grants a credit (a restarted process does).
    absent: Vec<Cell<bool>>,
}

impl CreditLedger {
    pub fn new(node: &IpcNode) -> Result<CreditLedger, IpcError> {
        let subscribers = creditors()
            .map(|p| {
                TopicSubscriber::new(node, &credit_topic(p), &super::pipeline_qos()).map(|s| (p, s))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let taken = vec![Cell::new(None); subscribers.len()];
        let absent = vec![Cell::new(false); subscribers.len()];
        Ok(CreditLedger {
            subscribers,
            taken,
            absent,
        })
    }

    /// Reads the credits granted since the last call.
    pub fn poll(&self) -> Result<(), IpcError> {
        for (((_, subscriber), taken), absent) in
            self.subscribers.iter().zip(&self.taken).zip(&self.absent)
        {
            while let Some(credit) = subscriber.take()? {
                let index = credit.sample_index;
                taken.set(Some(taken.get().map_or(index, |t| t.max(index))));
                absent.set(false);
            }
        }
        Ok(())
    }

    /// Whether sample `index` may be produced: every process not given up on has taken
    /// sample `index - LOCKSTEP_CREDITS`.
    pub fn may_produce(&self, index: u64) -> bool {
        let taken: Vec<_> = self
            .taken
            .iter()
            .zip(&self.absent)
            .filter(|(_, absent)| !absent.get())
            .map(|(t, _)| t.get())
            .collect();
        may_produce(&taken, index)
    }

    /// Gives up on the processes behind at sample `index`: they are not waited for again
    /// until they grant a credit (a process that died; a restarted one grants again).
    /// Returns their names.
    pub fn give_up_on_behind(&self, index: u64) -> Vec<&'static str> {
        let behind: Vec<usize> = self.behind_at(index).map(|(i, _)| i).collect();
        for &i in &behind {
            self.absent[i].set(true);
        }
        behind
            .iter()
            .map(|&i| self.subscribers[i].0.name())
            .collect()
    }

    /// The processes not given up on that have not yet taken what sample `index` waits for.
    fn behind_at(&self, index: u64) -> impl Iterator<Item = (usize, Option<u64>)> + '_ {
        self.taken
            .iter()
            .enumerate()
            .filter(|(i, _)| !self.absent[*i].get())
            .map(|(i, t)| (i, t.get()))
            .filter(move |(_, t)| !may_produce(&[*t], index))
    }

    /// What the clock sleeps on while it waits for credits.
    pub fn wake_sources(&self) -> Vec<&dyn WakeSource> {
        self.subscribers
            .iter()
            .map(|(_, s)| s as &dyn WakeSource)
            .collect()
    }
}

fn may_produce(taken: &[Option<u64>], index: u64) -> bool {
    let Some(needed) = index.checked_sub(LOCKSTEP_CREDITS) else {
        return true;
    };
    taken.iter().all(|t| t.is_some_and(|t| t >= needed))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::TopicId;

    #[test]
    fn the_clock_may_run_ahead_by_the_window_only() {
        assert!(may_produce(&[None, None], LOCKSTEP_CREDITS - 1));
        assert!(!may_produce(&[None, Some(100)], LOCKSTEP_CREDITS));
        assert!(may_produce(&[Some(0), Some(100)], LOCKSTEP_CREDITS));
        assert!(!may_produce(&[Some(0), Some(100)], LOCKSTEP_CREDITS + 1));
    }

    /// Within the window no subscriber queue of the pipeline can overflow: the window, plus
    /// a sample in flight either side, fits the shortest queue.
    #[test]
    fn the_window_fits_every_queue() {
        let shortest = super::super::pipeline_qos().subscriber_buffer as u64;
        assert!(LOCKSTEP_CREDITS + 2 <= shortest);
    }

    /// Every process that reads a topic grants credits, the recorder included; the clock
    /// does not wait for itself.
    #[test]
    fn every_reader_but_the_clock_grants() {
        let creditors: Vec<_> = creditors().collect();
        for p in &PROCESSES {
            assert_eq!(creditors.contains(&p.id), !p.clock, "{}", p.name);
        }
        assert!(creditors.contains(&ProcessId::Recorder));
        let readers_of = |t: TopicId| PROCESSES.iter().filter(move |p| p.inputs.contains(&t));
        for t in TopicId::ALL {
            for p in readers_of(t).filter(|p| !p.clock) {
                assert!(creditors.contains(&p.id), "{} reads {}", p.name, t.name());
            }
        }
    }
}
