//! Per-stage latency accounting for the real-time pipeline.
//!
//! Every pipeline process keeps one [`StageLatency`] per processing stage and records, for each
//! sample it handles, three durations (all in nanoseconds of
//! [`monotonic_now_ns`]):
//!
//! * [`Metric::InputWait`]: receive time minus the input message's `publish_time_ns` (how long
//!   the sample sat in iceoryx2 before the process took it);
//! * [`Metric::Work`]: how long the processing took (work done minus receive time);
//! * [`Metric::EndToEnd`]: the output's publish time minus the sample's `sample_time_ns`.
//!
//! A stage may have a deadline on the end-to-end latency; every sample over it is counted in
//! [`StageLatency::deadline_misses`]. Nothing is dropped: values above the histograms' range
//! (10 s) are recorded at the top of the range and counted ([`MetricSummary::above_range`]),
//! and "negative" durations (a timestamp pair out of order, which the shared monotonic clock
//! should never produce) are recorded as 0 and counted ([`MetricSummary::negative`]).
//!
//! # Real-time use
//!
//! All histograms are created up front with fixed bounds ([`LOWEST_DISCERNIBLE_NS`] ..
//! [`HIGHEST_TRACKABLE_NS`], [`SIGNIFICANT_DIGITS`] digits, no auto-resize), so
//! [`StageLatency::record`] never allocates, never fails and takes a few tens of nanoseconds.
//! Interval snapshots for the interval log are taken by
//! [`StageLatency::end_interval_if_due`], which the process calls once per sample where it has
//! slack (after publishing, before waiting for the next sample). Closing an interval only swaps
//! histograms; the closed interval is then encoded one metric per call, over the next three
//! calls (each about 10–20 µs and one small allocation, once per interval). Writing files
//! ([`StageLatency::write_files`]) happens once, at shutdown.
//!
//! # Files
//!
//! For a `process` and `stage`, [`StageLatency::write_files`] writes into a directory:
//!
//! * `<process>_<stage>_<metric>.hgrm`: the whole-run percentile distribution in the text
//!   format of HdrHistogram's `outputPercentileDistribution` (Java reference implementation,
//!   5 ticks per half distance, values in microseconds: scaling ratio 1000), which
//!   HdrHistogram's online plotter and the usual scripts read (see
//!   [`write_percentile_distribution`]);
//! * `<process>_<stage>_<metric>.hlog`: an HdrHistogram interval log (format version 1.3, one
//!   V2 + DEFLATE compressed histogram per interval, timestamps relative to `BaseTime`, the
//!   `Interval_Max` column in milliseconds as Java's `HistogramLogWriter` does), readable with
//!   Java's `HistogramLogReader`/`HistogramLogProcessor` and with
//!   [`hdrhistogram::serialization::interval_log::IntervalLogIterator`];
//! * `<process>_<stage>.json`: the [`StageSummary`], read back with [`read_summary`].
//!
//! `<metric>` is [`Metric::name`]: `input_wait`, `work`, `end_to_end`.

use std::fmt;
use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use hdrhistogram::Histogram;
use hdrhistogram::serialization::{Serializer, V2DeflateSerializer, V2Serializer};
use serde::{Deserialize, Serialize};

use crate::ipc::monotonic_now_ns;

mod stream;
pub use stream::{IntervalStream, STREAM_QUEUE_INTERVALS};

/// Lowest value the histograms distinguish from 0: 1 ns.
pub const LOWEST_DISCERNIBLE_NS: u64 = 1;
/// Highest value the histograms track: 10 s. Larger values are recorded as this bound and
/// counted in [`MetricSummary::above_range`].
pub const HIGHEST_TRACKABLE_NS: u64 = 10_000_000_000;
/// Significant decimal digits kept by the histograms (relative error at most 0.1 %).
pub const SIGNIFICANT_DIGITS: u8 = 3;
/// Default capacity of the interval history: one hour of 1 s intervals.
pub const DEFAULT_MAX_INTERVALS: usize = 3600;
/// Percentile ticks per half distance in `.hgrm` files (HdrHistogram's default).
pub const HGRM_TICKS_PER_HALF_DISTANCE: u32 = 5;
/// Divisor applied to values in `.hgrm` files: nanoseconds to microseconds.
pub const HGRM_VALUE_SCALING_RATIO: f64 = 1000.0;
/// Divisor applied to the `Interval_Max` column of `.hlog` files: nanoseconds to milliseconds,
/// the default of Java's `HistogramLogWriter`.
pub const HLOG_MAX_VALUE_DIVISOR: f64 = 1_000_000.0;

/// The three latencies recorded per stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// Receive time minus the input's publish time.
    InputWait,
    /// Processing time: work done minus receive time.
    Work,
    /// Output publish time minus the sample time.
    EndToEnd,
}

impl Metric {
    /// All metrics, in file and summary order.
    pub const ALL: [Metric; 3] = [Metric::InputWait, Metric::Work, Metric::EndToEnd];

    /// Name used in file names: `input_wait`, `work`, `end_to_end`.
    pub fn name(self) -> &'static str {
        match self {
            Metric::InputWait => "input_wait",
            Metric::Work => "work",
            Metric::EndToEnd => "end_to_end",
        }
    }

    fn index(self) -> usize {
        match self {
            Metric::InputWait => 0,
            Metric::Work => 1,
            Metric::EndToEnd => 2,
        }
    }
}

impl fmt::Display for Metric {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The timestamps of one sample through one stage, all nanoseconds of
/// [`monotonic_now_ns`].
///
/// Typical use in a process: take `receive_ns = monotonic_now_ns()` when the input sample is
/// taken, process it, take `work_done_ns`, publish, and take `output_publish_ns` (the value the
/// publisher stamped, or `monotonic_now_ns()` right after publishing).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageTimes {
    /// `publish_time_ns` of the input message; `None` for a source stage that has no input
    /// (then no input wait is recorded).
    pub input_publish_ns: Option<u64>,
    /// When the process took the input (or, for a source, began the work).
    pub receive_ns: u64,
    /// When the processing finished.
    pub work_done_ns: u64,
    /// `sample_time_ns` of the sample the output describes.
    pub sample_time_ns: u64,
    /// When the output was published (or, for a sink, handled).
    pub output_publish_ns: u64,
}

impl StageTimes {
    /// The times of a stage that received a message with header `input` and published its
    /// output at `output_publish_ns`.
    pub fn for_input(
        input: &crate::ipc::Header,
        receive_ns: u64,
        work_done_ns: u64,
        output_publish_ns: u64,
    ) -> StageTimes {
        StageTimes {
            input_publish_ns: Some(input.publish_time_ns),
            receive_ns,
            work_done_ns,
            sample_time_ns: input.sample_time_ns,
            output_publish_ns,
        }
    }
}

/// Whole-run and current-interval histograms of one metric, plus what did not fit.
#[derive(Debug)]
struct MetricHistograms {
    total: Histogram<u64>,
    interval: Histogram<u64>,
    /// The last closed interval while it waits to be encoded; empty otherwise.
    closed: Histogram<u64>,
    above_range: u64,
    negative: u64,
    exact_max_ns: u64,
}

impl MetricHistograms {
    fn new() -> Self {
        Self {
            total: new_histogram(),
            interval: new_histogram(),
            closed: new_histogram(),
            above_range: 0,
            negative: 0,
            exact_max_ns: 0,
        }
    }

    /// Records `to - from`, or 0 (counted) when `to < from`. Returns the recorded value.
    #[inline]
    fn record_span(&mut self, from_ns: u64, to_ns: u64) -> u64 {
        let value = match to_ns.checked_sub(from_ns) {
            Some(v) => v,
            None => {
                self.negative += 1;
                0
            }
        };
        self.record_value(value);
        value
    }

    #[inline]
    fn record_value(&mut self, value: u64) {
        if value > HIGHEST_TRACKABLE_NS {
            self.above_range += 1;
        }
        if value > self.exact_max_ns {
            self.exact_max_ns = value;
        }
        // The counts array reaches somewhat above HIGHEST_TRACKABLE_NS (to the end of its
        // last bucket); clamp to the documented bound so `above_range` says exactly what
        // happened. Fixed bounds, no auto-resize: never resizes, so never allocates.
        let value = value.min(HIGHEST_TRACKABLE_NS);
        self.total.saturating_record(value);
        self.interval.saturating_record(value);
    }

    fn summary(&self) -> MetricSummary {
        let h = &self.total;
        MetricSummary {
            count: h.len(),
            p50_ns: h.value_at_quantile(0.5),
            p90_ns: h.value_at_quantile(0.9),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            p9999_ns: h.value_at_quantile(0.9999),
            max_ns: h.max(),
            exact_max_ns: self.exact_max_ns,
            mean_ns: round_millis(h.mean()),
            stdev_ns: round_millis(h.stdev()),
            above_range: self.above_range,
            negative: self.negative,
        }
    }
}

/// A histogram with the fixed bounds used for every latency.
fn new_histogram() -> Histogram<u64> {
    let mut h = Histogram::new_with_bounds(
        LOWEST_DISCERNIBLE_NS,
        HIGHEST_TRACKABLE_NS,
        SIGNIFICANT_DIGITS,
    )
    .expect("constant histogram bounds are valid");
    // `new_with_bounds` already disables auto-resize; make it explicit, `record` relies on it.
    h.auto(false);
    h
}

/// Rounds to 0.001 (so the value prints short and parses back exactly from JSON).
fn round_millis(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// One finished interval: V2-encoded histograms, one per metric in [`Metric::ALL`] order.
#[derive(Debug)]
struct IntervalRecord {
    /// Start, nanoseconds after the [`StageLatency`] was created.
    start_offset_ns: u64,
    duration_ns: u64,
    encoded: [Box<[u8]>; 3],
}

/// A closed interval whose histograms (each metric's `closed`) are being encoded, one metric
/// per step; metrics before `next` are done.
#[derive(Debug)]
struct PendingInterval {
    record: IntervalRecord,
    next: usize,
    /// False when the history is full: the histograms are only cleared.
    store: bool,
}

/// Latency accounting for one (process, stage).
///
/// See the [module documentation](self) for what is recorded and the real-time rules.
///
/// ```
/// use std::time::Duration;
/// use dimu_runtime::latency::{StageLatency, StageTimes};
///
/// // Deadline: one 1 ms sample period sped up 10x.
/// let mut lat = StageLatency::new(Some(100_000), Duration::from_secs(1));
/// let missed = lat.record(StageTimes {
///     input_publish_ns: Some(1_000),
///     receive_ns: 6_000,
///     work_done_ns: 56_000,
///     sample_time_ns: 0,
///     output_publish_ns: 60_000,
/// });
/// assert!(!missed);
/// assert_eq!(lat.summary().end_to_end.count, 1);
/// ```
pub struct StageLatency {
    metrics: [MetricHistograms; 3],
    deadline_ns: Option<u64>,
    deadline_misses: u64,
    samples: u64,
    interval_ns: u64,
    start_ns: u64,
    start_wall: SystemTime,
    interval_start_ns: u64,
    intervals: Vec<IntervalRecord>,
    pending: Option<PendingInterval>,
    max_intervals: usize,
    intervals_dropped: u64,
    /// Where closed intervals go when the logs are written as the run goes
    /// ([`StageLatency::stream_intervals_to`]); none: they are kept (up to `max_intervals`).
    stream: Option<IntervalStream>,
    intervals_streamed: u64,
    /// At the end of the run: hand the last intervals over waiting, not dropping.
    ending: bool,
    serializer: V2Serializer,
    scratch: Vec<u8>,
}

impl fmt::Debug for StageLatency {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("StageLatency")
            .field("samples", &self.samples)
            .field("deadline_ns", &self.deadline_ns)
            .field("deadline_misses", &self.deadline_misses)
            .field("interval_ns", &self.interval_ns)
            .field("intervals", &self.intervals())
            .field("intervals_dropped", &self.intervals_dropped)
            .finish_non_exhaustive()
    }
}

impl StageLatency {
    /// Creates the accounting with an end-to-end deadline (`None`: no deadline) and an interval
    /// length for the interval log, keeping up to [`DEFAULT_MAX_INTERVALS`] intervals.
    ///
    /// Allocates everything up front (about 0.2 MB per histogram, six histograms); the clock of
    /// the first interval starts now.
    pub fn new(deadline_ns: Option<u64>, interval: Duration) -> Self {
        Self::with_max_intervals(deadline_ns, interval, DEFAULT_MAX_INTERVALS)
    }

    /// Like [`new`](Self::new), keeping up to `max_intervals` intervals; later ones are still
    /// part of the whole-run histograms but only counted in [`StageSummary::intervals_dropped`].
    pub fn with_max_intervals(
        deadline_ns: Option<u64>,
        interval: Duration,
        max_intervals: usize,
    ) -> Self {
        let interval_ns = u64::try_from(interval.as_nanos())
            .unwrap_or(u64::MAX)
            .max(1);
        // Warm the encoder: its buffer grows to the size needed for a histogram whose max is at
        // the top of the range, and `scratch` holds the largest possible encoding (40-byte
        // header, at most 9 bytes per count), so interval snapshots only allocate the stored
        // copy.
        let mut serializer = V2Serializer::new();
        let mut full = new_histogram();
        let mut scratch = Vec::with_capacity(40 + 9 * full.distinct_values());
        full.saturating_record(HIGHEST_TRACKABLE_NS);
        serializer
            .serialize(&full, &mut scratch)
            .expect("V2 encoding into a Vec cannot fail");
        scratch.clear();
        let start_ns = monotonic_now_ns();
        Self {
            metrics: [
                MetricHistograms::new(),
                MetricHistograms::new(),
                MetricHistograms::new(),
            ],
            deadline_ns,
            deadline_misses: 0,
            samples: 0,
            interval_ns,
            start_ns,
            start_wall: SystemTime::now(),
            interval_start_ns: start_ns,
            intervals: Vec::with_capacity(max_intervals),
            pending: None,
            max_intervals,
            intervals_dropped: 0,
            stream: None,
            intervals_streamed: 0,
            ending: false,
            serializer,
            scratch,
        }
    }

    /// Records one sample through the stage; returns `true` if its end-to-end latency missed
    /// the deadline (`end_to_end > deadline_ns`).
    ///
    /// Never allocates and never fails; see the [module documentation](self) for how
    /// out-of-range and out-of-order timestamps are counted.
    #[inline]
    pub fn record(&mut self, times: StageTimes) -> bool {
        let [input_wait, work, end_to_end] = &mut self.metrics;
        if let Some(input_publish_ns) = times.input_publish_ns {
            input_wait.record_span(input_publish_ns, times.receive_ns);
        }
        work.record_span(times.receive_ns, times.work_done_ns);
        let e2e = end_to_end.record_span(times.sample_time_ns, times.output_publish_ns);
        self.samples += 1;
        let missed = self.deadline_ns.is_some_and(|deadline| e2e > deadline);
        if missed {
            self.deadline_misses += 1;
        }
        missed
    }

    /// Call once per sample, where the process has slack: closes the current interval if it
    /// has lasted at least the interval length at `now_ns` (monotonic ns) and returns `true`;
    /// otherwise does one step of encoding the last closed interval, if any, and returns
    /// `false`.
    ///
    /// Closing costs about as much as a [`record`](Self::record) (the interval histograms are
    /// swapped, not copied); each of the three following calls encodes one metric's closed
    /// histogram (time proportional to the number of histogram buckets up to its largest value,
    /// about 10–20 µs), allocates its stored copy (a few kB) and clears it. Nothing else
    /// allocates.
    pub fn end_interval_if_due(&mut self, now_ns: u64) -> bool {
        if now_ns.saturating_sub(self.interval_start_ns) >= self.interval_ns {
            self.end_interval(now_ns);
            true
        } else {
            self.encode_step();
            false
        }
    }

    /// Closes the current interval at `now_ns` (monotonic ns) and starts the next one; the
    /// closed interval is encoded by the following calls of
    /// [`end_interval_if_due`](Self::end_interval_if_due) (see there for the cost).
    ///
    /// If the previous closed interval is still being encoded (intervals closed in quick
    /// succession), that is finished first. When the history is full the interval is counted in
    /// [`StageSummary::intervals_dropped`] instead of stored.
    pub fn end_interval(&mut self, now_ns: u64) {
        while self.encode_step() {}
        let start = self.interval_start_ns;
        let now_ns = now_ns.max(start);
        let store = self.stream.is_some() || self.intervals.len() < self.max_intervals;
        if !store {
            self.intervals_dropped += 1;
        }
        for m in &mut self.metrics {
            // `closed` is empty here: the encoding above cleared it.
            std::mem::swap(&mut m.interval, &mut m.closed);
        }
        self.pending = Some(PendingInterval {
            record: IntervalRecord {
                start_offset_ns: start - self.start_ns,
                duration_ns: now_ns - start,
                encoded: Default::default(),
            },
            next: 0,
            store,
        });
        self.interval_start_ns = now_ns;
    }

    /// Encodes (if stored) and clears the next metric of the pending interval; returns whether
    /// there was one.
    fn encode_step(&mut self) -> bool {
        let Some(pending) = &mut self.pending else {
            return false;
        };
        let index = pending.next;
        let closed = &mut self.metrics[index].closed;
        if pending.store {
            self.scratch.clear();
            self.serializer
                .serialize(closed, &mut self.scratch)
                .expect("V2 encoding into a Vec cannot fail");
            pending.record.encoded[index] = Box::from(&self.scratch[..]);
        }
        closed.reset();
        pending.next += 1;
        if pending.next == Metric::ALL.len()
            && let Some(done) = self.pending.take()
            && done.store
        {
            self.keep(done.record);
        }
        true
    }

    /// A finished interval: to the stream if there is one (counted as dropped if it has no
    /// room), else into the history.
    fn keep(&mut self, record: IntervalRecord) {
        match &self.stream {
            Some(stream) => {
                let taken = if self.ending {
                    stream.send(record)
                } else {
                    stream.offer(record)
                };
                if taken {
                    self.intervals_streamed += 1;
                } else {
                    self.intervals_dropped += 1;
                }
            }
            None => self.intervals.push(record),
        }
    }

    /// From now on, writes each closed interval to `dir/<process>_<stage>_<metric>.hlog` as
    /// the run goes ([`IntervalStream`]) instead of keeping it: memory stays flat over a run
    /// of any length and no interval is lost to a full history. Creates the files (errors
    /// name them); [`write_files`](Self::write_files) then finishes them.
    pub fn stream_intervals_to(
        &mut self,
        dir: &Path,
        process: &str,
        stage: &str,
    ) -> io::Result<()> {
        check_name("process", process)?;
        check_name("stage", stage)?;
        self.stream = Some(IntervalStream::start(
            dir,
            process,
            stage,
            self.interval_ns,
            self.start_wall,
        )?);
        Ok(())
    }

    /// Hands the stream the intervals still in hand (the one being encoded, and the open one
    /// if it has samples) and waits for the writer; the error names the file.
    fn finish_stream(&mut self, now_ns: u64) -> io::Result<()> {
        if self.stream.is_none() {
            return Ok(());
        }
        self.ending = true;
        while self.encode_step() {}
        if !self.metrics[Metric::EndToEnd.index()].interval.is_empty() {
            self.end_interval(now_ns);
            while self.encode_step() {}
        }
        match &mut self.stream {
            Some(stream) => stream.finish().map(|_| ()),
            None => Ok(()),
        }
    }

    /// Whole-run histogram of `metric` (values in ns).
    pub fn histogram(&self, metric: Metric) -> &Histogram<u64> {
        &self.metrics[metric.index()].total
    }

    /// Samples recorded so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// The end-to-end deadline, if any.
    pub fn deadline_ns(&self) -> Option<u64> {
        self.deadline_ns
    }

    /// Samples whose end-to-end latency exceeded the deadline.
    pub fn deadline_misses(&self) -> u64 {
        self.deadline_misses
    }

    /// Interval length of the interval log, ns.
    pub fn interval_ns(&self) -> u64 {
        self.interval_ns
    }

    /// Closed intervals kept for the interval log so far (including one still being
    /// encoded).
    pub fn intervals(&self) -> usize {
        self.intervals.len()
            + self.intervals_streamed as usize
            + usize::from(self.pending.as_ref().is_some_and(|p| p.store))
    }

    /// Percentiles and counts of the whole run so far.
    pub fn summary(&self) -> StageSummary {
        let [input_wait, work, end_to_end] = self.metrics.each_ref().map(|m| m.summary());
        StageSummary {
            samples: self.samples,
            deadline_ns: self.deadline_ns,
            deadline_misses: self.deadline_misses,
            input_wait,
            work,
            end_to_end,
            interval_ns: self.interval_ns,
            intervals: self.intervals() as u64,
            intervals_dropped: self.intervals_dropped,
        }
    }

    /// Writes the `.hgrm`, `.hlog` and `.json` files of this stage into `dir` (created if
    /// missing) and returns their paths: for each metric in [`Metric::ALL`] order its `.hgrm`
    /// then its `.hlog`, then the `.json`. See the [module documentation](self) for the
    /// formats.
    ///
    /// The interval logs hold every finished interval plus the current one if it has samples
    /// (ending now); where they were written as the run went ([`Self::stream_intervals_to`])
    /// they are finished, not rewritten. `process` and `stage` must be non-empty and must not
    /// contain `/`, `\` or NUL. Errors name the file.
    pub fn write_files(
        &mut self,
        dir: &Path,
        process: &str,
        stage: &str,
    ) -> io::Result<Vec<PathBuf>> {
        check_name("process", process)?;
        check_name("stage", stage)?;
        fs::create_dir_all(dir).map_err(|e| with_path(e, dir))?;
        let now_ns = monotonic_now_ns();
        self.finish_stream(now_ns)?;
        let mut written = Vec::with_capacity(2 * Metric::ALL.len() + 1);
        for metric in Metric::ALL {
            let base = format!("{process}_{stage}_{}", metric.name());

            let hgrm = dir.join(format!("{base}.hgrm"));
            write_file(&hgrm, |w| {
                write_percentile_distribution(
                    self.histogram(metric),
                    w,
                    HGRM_TICKS_PER_HALF_DISTANCE,
                    HGRM_VALUE_SCALING_RATIO,
                )
            })?;
            written.push(hgrm);

            match &self.stream {
                Some(stream) => written.push(stream.paths()[metric.index()].clone()),
                None => {
                    let hlog = dir.join(format!("{base}.hlog"));
                    write_file(&hlog, |w| {
                        self.write_interval_log(w, metric, process, stage, now_ns)
                    })?;
                    written.push(hlog);
                }
            }
        }
        let json = dir.join(format!("{process}_{stage}.json"));
        write_file(&json, |w| {
            serde_json::to_writer_pretty(&mut *w, &self.summary()).map_err(io::Error::other)?;
            w.write_all(b"\n")
        })?;
        written.push(json);
        Ok(written)
    }

    fn write_interval_log<W: Write>(
        &self,
        w: &mut W,
        metric: Metric,
        process: &str,
        stage: &str,
        now_ns: u64,
    ) -> io::Result<()> {
        stream::write_header(w, metric, process, stage, self.interval_ns, self.start_wall)?;
        let mut serializer = V2DeflateSerializer::new();
        let index = metric.index();
        let mut write = |h: &Histogram<u64>, start: u64, duration: u64| {
            stream::write_interval(w, &mut serializer, h, start, duration)
        };
        for record in &self.intervals {
            let h = stream::decode(&record.encoded[index])?;
            write(&h, record.start_offset_ns, record.duration_ns)?;
        }
        if let Some(pending) = self.pending.as_ref().filter(|p| p.store) {
            let (start, duration) = (pending.record.start_offset_ns, pending.record.duration_ns);
            if index < pending.next {
                let h = stream::decode(&pending.record.encoded[index])?;
                write(&h, start, duration)?;
            } else {
                write(&self.metrics[index].closed, start, duration)?;
            }
        }
        let open = &self.metrics[index].interval;
        if !open.is_empty() {
            write(
                open,
                self.interval_start_ns - self.start_ns,
                now_ns.saturating_sub(self.interval_start_ns),
            )?;
        }
        Ok(())
    }
}

/// Statistics of one metric over the whole run. Values in ns, at the histogram's resolution
/// (each value is the highest value equivalent to the recorded ones, at most 0.1 % high),
/// except `exact_max_ns`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MetricSummary {
    /// Values recorded.
    pub count: u64,
    /// Median.
    pub p50_ns: u64,
    /// 90th percentile.
    pub p90_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// 99.9th percentile.
    pub p999_ns: u64,
    /// 99.99th percentile.
    pub p9999_ns: u64,
    /// Largest value at histogram resolution (the `#[Max = ...]` of the `.hgrm`, in ns).
    pub max_ns: u64,
    /// Largest value exactly as recorded, including values above the histogram's range.
    pub exact_max_ns: u64,
    /// Mean (rounded to 0.001 ns).
    pub mean_ns: f64,
    /// Standard deviation (rounded to 0.001 ns).
    pub stdev_ns: f64,
    /// Values above [`HIGHEST_TRACKABLE_NS`], recorded as that bound.
    pub above_range: u64,
    /// Timestamp pairs out of order (end before start), recorded as 0.
    pub negative: u64,
}

/// Summary of one (process, stage): the `.json` file [`StageLatency::write_files`] writes.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StageSummary {
    /// Samples recorded.
    pub samples: u64,
    /// End-to-end deadline, if the stage has one.
    pub deadline_ns: Option<u64>,
    /// Samples whose end-to-end latency exceeded the deadline.
    pub deadline_misses: u64,
    /// Receive time minus the input's publish time.
    pub input_wait: MetricSummary,
    /// Processing time.
    pub work: MetricSummary,
    /// Output publish time minus sample time.
    pub end_to_end: MetricSummary,
    /// Interval length of the interval logs, ns.
    pub interval_ns: u64,
    /// Closed intervals stored for the interval logs (the `.hlog` files also hold the interval
    /// still open at writing, if it has samples).
    pub intervals: u64,
    /// Finished intervals not stored because the history was full.
    pub intervals_dropped: u64,
}

impl StageSummary {
    /// The summary of `metric`.
    pub fn metric(&self, metric: Metric) -> &MetricSummary {
        match metric {
            Metric::InputWait => &self.input_wait,
            Metric::Work => &self.work,
            Metric::EndToEnd => &self.end_to_end,
        }
    }
}

/// Why a summary file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SummaryError {
    /// The file could not be read.
    #[error("cannot read latency summary {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: io::Error,
    },
    /// The file is not a valid summary.
    #[error("malformed latency summary {}: {source}", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong, with line and column.
        source: serde_json::Error,
    },
}

/// Reads a `<process>_<stage>.json` written by [`StageLatency::write_files`].
pub fn read_summary(path: impl AsRef<Path>) -> Result<StageSummary, SummaryError> {
    let path = path.as_ref();
    let text = fs::read_to_string(path).map_err(|source| SummaryError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| SummaryError::Malformed {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes `h` as HdrHistogram's percentile distribution text, exactly as the Java reference
/// implementation's `AbstractHistogram.outputPercentileDistribution(out,
/// percentileTicksPerHalfDistance, outputValueUnitScalingRatio)` does (plain text, not CSV):
///
/// ```text
///        Value     Percentile TotalCount 1/(1-Percentile)
///
///       12.007 0.000000000000          1           1.00
///      ...
///      100.031 1.000000000000         10
/// #[Mean    =       50.015, StdDeviation   =       28.734]
/// #[Max     =      100.031, Total count    =           10]
/// #[Buckets =           24, SubBuckets     =         2048]
/// ```
///
/// Values are divided by `value_unit_scaling_ratio` and printed with as many decimals as the
/// histogram has significant digits; the percentile column is the iteration level
/// (`0.5` = median) and the last row, at 100 %, has no `1/(1-Percentile)` column. An empty
/// histogram gets the header and footer only, like Java's.
pub fn write_percentile_distribution<W: Write>(
    h: &Histogram<u64>,
    out: &mut W,
    ticks_per_half_distance: u32,
    value_unit_scaling_ratio: f64,
) -> io::Result<()> {
    let digits = usize::from(h.sigfig());
    let scale = value_unit_scaling_ratio;
    writeln!(
        out,
        "{:>12} {:>14} {:>10} {:>14}\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    )?;
    if !h.is_empty() {
        let mut total_to_value = 0_u64;
        for v in h.iter_quantiles(ticks_per_half_distance.max(1)) {
            total_to_value += v.count_since_last_iteration();
            let value = v.value_iterated_to() as f64 / scale;
            let level = v.quantile_iterated_to();
            if level < 1.0 {
                writeln!(
                    out,
                    "{value:12.digits$} {level:2.12} {total_to_value:10} {:14.2}",
                    1.0 / (1.0 - level)
                )?;
            } else {
                writeln!(out, "{value:12.digits$} {level:2.12} {total_to_value:10}")?;
            }
        }
    }
    writeln!(
        out,
        "#[Mean    = {:12.digits$}, StdDeviation   = {:12.digits$}]",
        h.mean() / scale,
        h.stdev() / scale
    )?;
    writeln!(
        out,
        "#[Max     = {:12.digits$}, Total count    = {:12}]",
        h.max() as f64 / scale,
        h.len()
    )?;
    writeln!(
        out,
        "#[Buckets = {:12}, SubBuckets     = {:12}]",
        h.buckets(),
        sub_bucket_count(h)
    )
}

/// HdrHistogram's `subBucketCount`: the counts array holds `(buckets + 1) * subBucketCount / 2`
/// entries.
fn sub_bucket_count(h: &Histogram<u64>) -> usize {
    2 * h.distinct_values() / (usize::from(h.buckets()) + 1)
}

fn check_name(what: &str, name: &str) -> io::Result<()> {
    if name.is_empty() || name.contains(['/', '\\', '\0']) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("invalid {what} name {name:?} for latency file names"),
        ));
    }
    Ok(())
}

fn with_path(e: io::Error, path: &Path) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

fn write_file(
    path: &Path,
    body: impl FnOnce(&mut BufWriter<File>) -> io::Result<()>,
) -> io::Result<()> {
    let file = File::create(path).map_err(|e| with_path(e, path))?;
    let mut w = BufWriter::new(file);
    body(&mut w)
        .and_then(|()| w.flush())
        .map_err(|e| with_path(e, path))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn times(
        sample: u64,
        publish_in: u64,
        receive: u64,
        done: u64,
        publish_out: u64,
    ) -> StageTimes {
        StageTimes {
            input_publish_ns: Some(publish_in),
            receive_ns: receive,
            work_done_ns: done,
            sample_time_ns: sample,
            output_publish_ns: publish_out,
        }
    }

    #[test]
    fn records_the_three_spans() {
        let mut lat = StageLatency::new(None, Duration::from_secs(1));
        assert!(!lat.record(times(1_000, 1_500, 2_000, 5_000, 6_000)));
        let s = lat.summary();
        assert_eq!(s.samples, 1);
        assert_eq!(s.input_wait.count, 1);
        assert_eq!(s.input_wait.exact_max_ns, 500);
        assert_eq!(s.work.exact_max_ns, 3_000);
        assert_eq!(s.end_to_end.exact_max_ns, 5_000);
        // 3 significant digits: values up to 2048 are exact.
        assert_eq!(s.input_wait.p50_ns, 500);
        assert!(
            lat.histogram(Metric::EndToEnd)
                .equivalent(s.end_to_end.max_ns, 5_000)
        );
        assert_eq!(s.deadline_misses, 0);
    }

    #[test]
    fn source_stage_records_no_input_wait() {
        let mut lat = StageLatency::new(Some(10), Duration::from_secs(1));
        lat.record(StageTimes {
            input_publish_ns: None,
            receive_ns: 0,
            work_done_ns: 5,
            sample_time_ns: 0,
            output_publish_ns: 7,
        });
        let s = lat.summary();
        assert_eq!(s.input_wait.count, 0);
        assert_eq!(s.work.count, 1);
        assert_eq!(s.end_to_end.count, 1);
    }

    #[test]
    fn deadline_misses_are_counted_strictly_above_deadline() {
        let mut lat = StageLatency::new(Some(100_000), Duration::from_secs(1));
        assert!(!lat.record(times(0, 0, 0, 0, 100_000)));
        assert!(lat.record(times(0, 0, 0, 0, 100_001)));
        assert!(lat.record(times(0, 0, 0, 0, 5_000_000)));
        assert_eq!(lat.deadline_misses(), 2);
        assert_eq!(lat.summary().deadline_misses, 2);
        assert_eq!(lat.summary().deadline_ns, Some(100_000));
    }

    #[test]
    fn out_of_range_and_negative_spans_are_counted() {
        let mut lat = StageLatency::new(None, Duration::from_secs(1));
        lat.record(times(0, 10, 5, 3, 20_000_000_000));
        let s = lat.summary();
        assert_eq!(s.input_wait.negative, 1);
        assert_eq!(s.work.negative, 1);
        assert_eq!(s.input_wait.exact_max_ns, 0);
        assert_eq!(s.end_to_end.above_range, 1);
        assert_eq!(s.end_to_end.exact_max_ns, 20_000_000_000);
        assert!(s.end_to_end.max_ns >= HIGHEST_TRACKABLE_NS);
        assert!(s.end_to_end.max_ns < 11_000_000_000);
        assert_eq!(s.end_to_end.count, 1);
    }

    #[test]
    fn intervals_snapshot_and_reset() {
        let mut lat = StageLatency::with_max_intervals(None, Duration::from_millis(10), 2);
        let t0 = lat.interval_start_ns;
        lat.record(times(0, 0, 0, 1_000, 1_000));
        assert!(!lat.end_interval_if_due(t0 + 9_999_999));
        assert!(lat.end_interval_if_due(t0 + 10_000_000));
        assert_eq!(lat.intervals(), 1);
        assert!(lat.metrics.iter().all(|m| m.interval.is_empty()));
        assert_eq!(lat.metrics[Metric::Work.index()].closed.len(), 1);
        // Encoded one metric per call.
        for done in 1..=3 {
            assert!(!lat.end_interval_if_due(t0 + 10_000_001));
            assert_eq!(lat.pending.as_ref().map_or(3, |p| p.next), done);
        }
        assert!(lat.pending.is_none());
        assert!(lat.metrics.iter().all(|m| m.closed.is_empty()));
        assert_eq!(lat.histogram(Metric::Work).len(), 1);
        lat.end_interval(t0 + 20_000_000);
        lat.end_interval(t0 + 30_000_000);
        assert_eq!(lat.intervals(), 2);
        assert!(!lat.end_interval_if_due(t0 + 30_000_001));
        let s = lat.summary();
        assert_eq!((s.intervals, s.intervals_dropped), (2, 1));
        let first = &lat.intervals[0];
        assert_eq!(first.duration_ns, 10_000_000);
        let h: Histogram<u64> = stream::decode(&first.encoded[Metric::Work.index()]).unwrap();
        assert_eq!(h.len(), 1);
        assert!(h.equivalent(h.max(), 1_000));
    }

    #[test]
    fn percentile_distribution_of_empty_histogram_is_header_and_footer() {
        let mut out = Vec::new();
        write_percentile_distribution(&new_histogram(), &mut out, 5, 1000.0).unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines[0],
            "       Value     Percentile TotalCount 1/(1-Percentile)"
        );
        assert_eq!(lines[1], "");
        assert_eq!(
            lines[2],
            "#[Mean    =        0.000, StdDeviation   =        0.000]"
        );
        assert_eq!(
            lines[3],
            "#[Max     =        0.000, Total count    =            0]"
        );
        assert_eq!(
            lines[4],
            "#[Buckets =           24, SubBuckets     =         2048]"
        );
        assert_eq!(lines.len(), 5);
    }

    #[test]
    fn percentile_distribution_rows() {
        let mut h = new_histogram();
        for v in 1..=4_u64 {
            h.record(v * 1_000).unwrap();
        }
        let mut out = Vec::new();
        write_percentile_distribution(&h, &mut out, 1, 1000.0).unwrap();
        let text = String::from_utf8(out).unwrap();
        let rows: Vec<&str> = text
            .lines()
            .skip(2)
            .take_while(|l| !l.starts_with('#'))
            .collect();
        assert_eq!(
            rows[0],
            "       1.000 0.000000000000          1           1.00"
        );
        assert_eq!(
            rows[1],
            "       2.000 0.500000000000          2           2.00"
        );
        let last = rows.last().unwrap();
        assert_eq!(*last, "       4.001 1.000000000000          4");
    }
}
