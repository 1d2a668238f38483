//! The interval logs written as the run goes, so that a run of any length keeps no interval
//! in memory and loses none: each closed interval (its three metrics, V2-encoded where the
//! process had slack) goes through a bounded queue to a writer thread on the normal
//! scheduler, which appends it to the stage's three `.hlog` files and flushes them. The
//! real-time thread only hands the record over ([`IntervalStream::offer`], never blocking);
//! a record the queue has no room for (the disk seconds behind) is counted, not waited for.

use super::{HLOG_MAX_VALUE_DIVISOR, IntervalRecord, Metric, with_path};
use crossbeam::channel::{Receiver, Sender, TrySendError, bounded};
use hdrhistogram::Histogram;
use hdrhistogram::serialization::interval_log::IntervalLogWriterBuilder;
use hdrhistogram::serialization::{Deserializer, V2DeflateSerializer};
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime};

/// Intervals the queue holds while the writer is behind: a minute of 1 s intervals.
pub const STREAM_QUEUE_INTERVALS: usize = 64;

/// The writer of one stage's interval logs.
#[derive(Debug)]
pub struct IntervalStream {
    queue: Option<Sender<IntervalRecord>>,
    writer: Option<JoinHandle<io::Result<u64>>>,
    paths: [PathBuf; 3],
}

impl IntervalStream {
    /// Creates `dir/<process>_<stage>_<metric>.hlog` for each metric with its header (errors
    /// name the file) and starts the writer.
    pub fn start(
        dir: &Path,
        process: &str,
        stage: &str,
        interval_ns: u64,
        start_wall: SystemTime,
    ) -> io::Result<IntervalStream> {
        std::fs::create_dir_all(dir).map_err(|e| with_path(e, dir))?;
        let paths = Metric::ALL.map(|m| dir.join(format!("{process}_{stage}_{}.hlog", m.name())));
        let mut files = Vec::with_capacity(3);
        for (metric, path) in Metric::ALL.into_iter().zip(&paths) {
            let file = File::create(path).map_err(|e| with_path(e, path))?;
            let mut w = BufWriter::new(file);
            write_header(&mut w, metric, process, stage, interval_ns, start_wall)
                .and_then(|()| w.flush())
                .map_err(|e| with_path(e, path))?;
            files.push(w);
        }
        let files: [BufWriter<File>; 3] = files.try_into().expect("one file per metric");
        let (queue, records) = bounded(STREAM_QUEUE_INTERVALS);
        let names = paths.clone();
        let writer = std::thread::Builder::new()
            .name(format!("{process}-hlog"))
            .spawn(move || serve(files, &names, records))?;
        Ok(IntervalStream {
            queue: Some(queue),
            writer: Some(writer),
            paths,
        })
    }

    /// Hands `record` to the writer without waiting; false if the queue is full or the
    /// writer has stopped (an error it reports at [`finish`](Self::finish)).
    pub(super) fn offer(&self, record: IntervalRecord) -> bool {
        match self.queue.as_ref().map(|q| q.try_send(record)) {
            Some(Ok(())) => true,
            Some(Err(TrySendError::Full(_) | TrySendError::Disconnected(_))) | None => false,
        }
    }

    /// Hands `record` to the writer, waiting for room (the end of the run: off real time).
    pub(super) fn send(&self, record: IntervalRecord) -> bool {
        self.queue.as_ref().is_some_and(|q| q.send(record).is_ok())
    }

    /// Closes the queue and waits for the writer to write what it holds; returns the
    /// intervals written, or the first write error (naming the file).
    pub fn finish(&mut self) -> io::Result<u64> {
        self.queue = None;
        match self.writer.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(io::Error::other("the interval log writer panicked")),
            None => Ok(0),
        }
    }

    /// The `.hlog` files, in [`Metric::ALL`] order.
    pub fn paths(&self) -> &[PathBuf; 3] {
        &self.paths
    }
}

impl Drop for IntervalStream {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

/// The header as Java's `HistogramLogWriter` writes it: format version, StartTime, BaseTime,
/// legend. (The crate's builder has no legend, hence the line after it.)
pub(super) fn write_header<W: Write>(
    w: &mut W,
    metric: Metric,
    process: &str,
    stage: &str,
    interval_ns: u64,
    start_wall: SystemTime,
) -> io::Result<()> {
    let mut serializer = V2DeflateSerializer::new();
    IntervalLogWriterBuilder::new()
        .add_comment("[Histogram log format version 1.3]")
        .add_comment(&format!(
            "[dual-imu latency: process={process} stage={stage} metric={metric}, \
             values in ns, interval {interval_ns} ns]"
        ))
        .with_start_time(start_wall)
        .with_base_time(start_wall)
        .begin_log_with(w, &mut serializer)?;
    writeln!(
        w,
        "\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\""
    )
}

/// Appends one interval's histogram to a log whose header is written.
pub(super) fn write_interval<W: Write>(
    w: &mut W,
    serializer: &mut V2DeflateSerializer,
    histogram: &Histogram<u64>,
    start_offset_ns: u64,
    duration_ns: u64,
) -> io::Result<()> {
    IntervalLogWriterBuilder::new()
        .with_max_value_divisor(HLOG_MAX_VALUE_DIVISOR)
        .begin_log_with(w, serializer)?
        .write_histogram(
            histogram,
            Duration::from_nanos(start_offset_ns),
            Duration::from_nanos(duration_ns),
            None,
        )
        .map_err(io::Error::other)
}

pub(super) fn decode(encoded: &[u8]) -> io::Result<Histogram<u64>> {
    Deserializer::new()
        .deserialize(&mut &encoded[..])
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))
}

/// The writer thread: off real time, appends each record and flushes, until the queue closes.
fn serve(
    mut files: [BufWriter<File>; 3],
    paths: &[PathBuf; 3],
    records: Receiver<IntervalRecord>,
) -> io::Result<u64> {
    // Spawned by a real-time thread, it would inherit its policy and priority.
    let _ = crate::rt::leave_real_time();
    let mut serializer = V2DeflateSerializer::new();
    let mut written = 0;
    for record in records {
        for (i, w) in files.iter_mut().enumerate() {
            decode(&record.encoded[i])
                .and_then(|h| {
                    write_interval(
                        w,
                        &mut serializer,
                        &h,
                        record.start_offset_ns,
                        record.duration_ns,
                    )
                })
                .and_then(|()| w.flush())
                .map_err(|e| with_path(e, &paths[i]))?;
        }
        written += 1;
    }
    Ok(written)
}
