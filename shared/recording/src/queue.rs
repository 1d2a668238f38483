//! The hand-over from the receiving thread to the writer thread: a bounded channel that never
//! blocks the receiver (a full queue drops the record and counts it), and the writer thread
//! that owns the [`RunRecorder`].

use super::error::RecorderError;
use super::record::{PerTopic, Record};
use super::sink::RunRecorder;
use super::summary::{InputStats, RunSummary, StopReason};
use crossbeam::channel::{self, RecvTimeoutError, SendTimeoutError, Sender};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The writer flushes its files at least this often, so a crash loses little.
const FLUSH_PERIOD: Duration = Duration::from_millis(500);
/// How often [`RecordQueue::finish_beating`] beats while it waits for the writer.
pub const BEAT_PERIOD: Duration = Duration::from_millis(100);

enum Item {
    Record(Record),
    /// The receiving side is done: finish the files and write the summary.
    Finish(Box<InputStats>),
}

/// The receiving end's handle on the writer thread.
#[derive(Debug)]
pub struct RecordQueue {
    tx: Option<Sender<Item>>,
    writer: Option<JoinHandle<Result<RunSummary, RecorderError>>>,
    dropped: PerTopic<u64>,
    closed: bool,
}

impl std::fmt::Debug for Item {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Item::Record(r) => write!(f, "Record({:?})", r.kind()),
            Item::Finish(_) => write!(f, "Finish"),
        }
    }
}

impl RecordQueue {
    /// Starts the writer thread with `recorder` and a queue of `capacity` records (allocated
    /// up front: about 320 bytes each).
    pub fn start(recorder: RunRecorder, capacity: usize) -> Result<RecordQueue, RecorderError> {
        let (tx, rx) = channel::bounded::<Item>(capacity.max(1));
        let writer = std::thread::Builder::new()
            .name("recorder-writer".into())
            .spawn(move || {
                let mut recorder = recorder;
                let mut flushed = Instant::now();
                loop {
                    match rx.recv_timeout(FLUSH_PERIOD) {
                        Ok(Item::Record(r)) => recorder.record(&r),
                        Ok(Item::Finish(input)) => return recorder.finish(&input),
                        Err(RecvTimeoutError::Timeout) => {}
                        // Dropped without `finish` (the receiving side failed): keep what came.
                        Err(RecvTimeoutError::Disconnected) => {
                            return recorder.finish(&InputStats {
                                stop_reason: StopReason::Aborted,
                                topics: PerTopic::default(),
                            });
                        }
                    }
                    if flushed.elapsed() >= FLUSH_PERIOD {
                        recorder.flush_or_stop();
                        flushed = Instant::now();
                    }
                }
            })
            .map_err(RecorderError::Spawn)?;
        Ok(RecordQueue {
            tx: Some(tx),
            writer: Some(writer),
            dropped: PerTopic::default(),
            closed: false,
        })
    }

    /// Queues `record` without blocking; false if it was dropped (queue full, or the writer
    /// thread has stopped: see [`is_closed`](Self::is_closed)).
    pub fn push(&mut self, record: Record) -> bool {
        self.push_waiting(record, Duration::ZERO, &mut || {})
    }

    /// Queues `record`, waiting up to `patience` for room (a lockstep run, where the writer
    /// sets the pace and nothing may be dropped) and calling `beat` every [`BEAT_PERIOD`]
    /// meanwhile: a recorder waiting on its writer is busy, not hung (the launcher's
    /// watchdog took one drain of such waits for a lost heartbeat). False if it was dropped
    /// all the same.
    pub fn push_waiting(
        &mut self,
        record: Record,
        patience: Duration,
        beat: &mut dyn FnMut(),
    ) -> bool {
        let kind = record.kind();
        let Some(tx) = &self.tx else { return false };
        let give_up = Instant::now() + patience;
        let mut item = Item::Record(record);
        loop {
            let slice = give_up
                .saturating_duration_since(Instant::now())
                .min(BEAT_PERIOD);
            match tx.send_timeout(item, slice) {
                Ok(()) => return true,
                Err(SendTimeoutError::Timeout(back)) if Instant::now() < give_up => {
                    item = back;
                    beat();
                }
                Err(SendTimeoutError::Timeout(_)) => {
                    self.dropped[kind] += 1;
                    return false;
                }
                Err(SendTimeoutError::Disconnected(_)) => {
                    self.closed = true;
                    self.dropped[kind] += 1;
                    return false;
                }
            }
        }
    }

    /// Records dropped per topic.
    pub fn dropped(&self) -> &PerTopic<u64> {
        &self.dropped
    }

    /// True once the writer thread has stopped (it failed): [`finish`](Self::finish) returns
    /// its error.
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// Lets the writer write everything queued, finish the files and the summary, and waits
    /// for it. The queue's own drop counts go into `input`.
    pub fn finish(self, input: InputStats) -> Result<RunSummary, RecorderError> {
        self.finish_beating(input, &mut || {})
    }

    /// [`finish`](Self::finish), calling `beat` every [`BEAT_PERIOD`] while the writer
    /// catches up: a writer seconds behind (a 5x run's 100 MB) must not look hung.
    pub fn finish_beating(
        mut self,
        mut input: InputStats,
        beat: &mut dyn FnMut(),
    ) -> Result<RunSummary, RecorderError> {
        for (topic, dropped) in input.topics.0.iter_mut().zip(self.dropped.0) {
            topic.dropped = dropped;
        }
        if let Some(tx) = self.tx.take() {
            // Waits for room; fails only if the writer already stopped, and then joining it
            // below reports why.
            let mut item = Item::Finish(Box::new(input));
            while let Err(SendTimeoutError::Timeout(back)) = tx.send_timeout(item, BEAT_PERIOD) {
                item = back;
                beat();
            }
        }
        while self.writer.as_ref().is_some_and(|w| !w.is_finished()) {
            std::thread::sleep(BEAT_PERIOD);
            beat();
        }
        self.join()
    }

    fn join(&mut self) -> Result<RunSummary, RecorderError> {
        self.tx = None;
        match self.writer.take() {
            Some(handle) => handle
                .join()
                .map_err(|_| RecorderError::Writer("panicked"))?,
            None => Err(RecorderError::Writer("was already joined")),
        }
    }
}

impl Drop for RecordQueue {
    /// Without [`finish`](RecordQueue::finish) the writer still flushes what it got and writes
    /// a summary (stop reason `aborted`); this waits for it.
    fn drop(&mut self) {
        if self.writer.is_some() {
            let _ = self.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sink::{RecorderOptions, SUMMARY_FILE, read_summary};
    use dimu_runtime::graph::TopicId;
    use dimu_runtime::messages::{EstimateMsg, TruthMsg};

    fn temp_dir(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("dimu-recorder-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_full_queue_drops_and_counts_and_finish_keeps_everything_queued() {
        let dir = temp_dir("queue");
        let recorder = RunRecorder::create(&dir, RecorderOptions::default()).unwrap();
        let mut queue = RecordQueue::start(recorder, 4).unwrap();
        let mut accepted = 0;
        for i in 0..10_000 {
            accepted += queue.push(
                TruthMsg {
                    sample_index: i,
                    ..Default::default()
                }
                .into(),
            ) as u64;
        }
        assert!(
            queue.push(EstimateMsg::default().into()) || queue.dropped()[TopicId::Estimate] == 1
        );
        let dropped_truth = queue.dropped()[TopicId::Truth];
        assert_eq!(accepted + dropped_truth, 10_000);
        let summary = queue
            .finish(InputStats {
                stop_reason: StopReason::Terminate,
                topics: PerTopic::default(),
            })
            .unwrap();
        assert_eq!(summary.topics["truth"].recorded, accepted);
        assert_eq!(summary.topics["truth"].dropped, dropped_truth);
        assert_eq!(
            read_summary(&dir.join(SUMMARY_FILE)).unwrap().stop_reason,
            StopReason::Terminate
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn dropping_the_queue_still_writes_the_summary() {
        let dir = temp_dir("abort");
        let mut queue = RecordQueue::start(
            RunRecorder::create(&dir, RecorderOptions::default()).unwrap(),
            16,
        )
        .unwrap();
        assert!(queue.push(TruthMsg::default().into()));
        drop(queue);
        let summary = read_summary(&dir.join(SUMMARY_FILE)).unwrap();
        assert_eq!(
            (summary.stop_reason, summary.topics["truth"].recorded),
            (StopReason::Aborted, 1)
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
