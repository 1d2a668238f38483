//! `dimu_runtime::latency`: recorded values, allocation-free recording, and the files written
//! (`.hgrm` percentile distribution, `.hlog` interval log, `.json` summary) read back.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Duration;

use dimu_runtime::ipc::monotonic_now_ns;
use dimu_runtime::latency::{
    HIGHEST_TRACKABLE_NS, HLOG_MAX_VALUE_DIVISOR, Metric, StageLatency, StageTimes, SummaryError,
    read_summary,
};
use hdrhistogram::Histogram;
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};

// ---- allocation counting (this thread only, while enabled) ----------------------------------

struct CountingAllocator;

thread_local! {
    static TRACKING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note_allocation() {
    let _ = TRACKING.try_with(|tracking| {
        if tracking.get() {
            ALLOCATIONS.with(|n| n.set(n.get() + 1));
        }
    });
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as ours.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Allocations made by `f` on this thread.
fn allocations_in(f: impl FnOnce()) -> u64 {
    ALLOCATIONS.with(|n| n.set(0));
    TRACKING.with(|t| t.set(true));
    f();
    TRACKING.with(|t| t.set(false));
    ALLOCATIONS.with(|n| n.get())
}

// ---- helpers ---------------------------------------------------------------------------------

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!(
            "dual-imu-{name}-{}-{}",
            std::process::id(),
            monotonic_now_ns()
        ));
        fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

/// Times where input wait = `wait`, work = `work`, end-to-end = `e2e`.
fn times(wait: u64, work: u64, e2e: u64) -> StageTimes {
    let sample = 1_000_000_000;
    let publish_in = sample + 1_000;
    StageTimes {
        input_publish_ns: Some(publish_in),
        receive_ns: publish_in + wait,
        work_done_ns: publish_in + wait + work,
        sample_time_ns: sample,
        output_publish_ns: sample + e2e,
    }
}

/// Minimal standard base64 decoder (the interval log's histogram column).
fn base64_decode(text: &str) -> Vec<u8> {
    fn sextet(c: u8) -> u32 {
        match c {
            b'A'..=b'Z' => u32::from(c - b'A'),
            b'a'..=b'z' => u32::from(c - b'a') + 26,
            b'0'..=b'9' => u32::from(c - b'0') + 52,
            b'+' => 62,
            b'/' => 63,
            _ => panic!("not base64: {c}"),
        }
    }
    let bytes: Vec<u8> = text.bytes().filter(|&c| c != b'=').collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let mut acc = 0_u32;
        for &c in chunk {
            acc = (acc << 6) | sextet(c);
        }
        acc <<= 6 * (4 - chunk.len() as u32);
        let decoded = [(acc >> 16) as u8, (acc >> 8) as u8, acc as u8];
        out.extend_from_slice(&decoded[..chunk.len() - 1]);
    }
    out
}

/// One row of an `.hgrm` table.
#[derive(Debug)]
struct HgrmRow {
    value_us: f64,
    percentile: f64,
    total_count: u64,
    inverse: Option<f64>,
}

/// Parsed `.hgrm`: rows and the footer's mean, max (us) and total count.
#[derive(Debug)]
struct Hgrm {
    rows: Vec<HgrmRow>,
    mean_us: f64,
    max_us: f64,
    total_count: u64,
    buckets: u64,
    sub_buckets: u64,
}

fn footer_numbers(line: &str) -> Vec<String> {
    line.trim_start_matches("#[")
        .trim_end_matches(']')
        .split(',')
        .map(|part| part.split('=').nth(1).unwrap().trim().to_owned())
        .collect()
}

fn parse_hgrm(path: &Path) -> Hgrm {
    let text = fs::read_to_string(path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        "       Value     Percentile TotalCount 1/(1-Percentile)"
    );
    assert_eq!(lines[1], "");
    let mut rows = Vec::new();
    let mut i = 2;
    while !lines[i].starts_with('#') {
        let fields: Vec<&str> = lines[i].split_whitespace().collect();
        assert!(fields.len() == 3 || fields.len() == 4, "{}", lines[i]);
        rows.push(HgrmRow {
            value_us: fields[0].parse().unwrap(),
            percentile: fields[1].parse().unwrap(),
            total_count: fields[2].parse().unwrap(),
            inverse: fields.get(3).map(|f| f.parse().unwrap()),
        });
        i += 1;
    }
    assert!(lines[i].starts_with("#[Mean    = "), "{}", lines[i]);
    assert!(lines[i + 1].starts_with("#[Max     = "), "{}", lines[i + 1]);
    assert!(lines[i + 2].starts_with("#[Buckets = "), "{}", lines[i + 2]);
    assert_eq!(lines.len(), i + 3);
    let mean = footer_numbers(lines[i]);
    let max = footer_numbers(lines[i + 1]);
    let buckets = footer_numbers(lines[i + 2]);
    Hgrm {
        rows,
        mean_us: mean[0].parse().unwrap(),
        max_us: max[0].parse().unwrap(),
        total_count: max[1].parse().unwrap(),
        buckets: buckets[0].parse().unwrap(),
        sub_buckets: buckets[1].parse().unwrap(),
    }
}

/// Interval histograms of an `.hlog`: (start, duration, max column, histogram), plus the
/// StartTime and BaseTime headers.
struct Hlog {
    start_time: Option<Duration>,
    base_time: Option<Duration>,
    intervals: Vec<(Duration, Duration, f64, Histogram<u64>)>,
}

fn read_hlog(path: &Path) -> Hlog {
    let bytes = fs::read(path).unwrap();
    let mut log = Hlog {
        start_time: None,
        base_time: None,
        intervals: Vec::new(),
    };
    for entry in IntervalLogIterator::new(&bytes) {
        match entry.unwrap_or_else(|e| panic!("{}: {e:?}", path.display())) {
            LogEntry::StartTime(t) => log.start_time = Some(t),
            LogEntry::BaseTime(t) => log.base_time = Some(t),
            LogEntry::Interval(ilh) => {
                let raw = base64_decode(ilh.encoded_histogram());
                let h: Histogram<u64> = Deserializer::new().deserialize(&mut &raw[..]).unwrap();
                log.intervals
                    .push((ilh.start_timestamp(), ilh.duration(), ilh.max(), h));
            }
        }
    }
    log
}

// ---- tests -----------------------------------------------------------------------------------

#[test]
fn known_values_give_known_percentiles_and_misses() {
    // end-to-end 1..=10_000 us, deadline 9_000 us: 1_000 misses.
    let mut lat = StageLatency::new(Some(9_000_000), Duration::from_secs(1));
    for k in 1..=10_000_u64 {
        let missed = lat.record(times(k, 2 * k, 1_000 * k));
        assert_eq!(missed, k > 9_000);
    }
    let s = lat.summary();
    assert_eq!(s.samples, 10_000);
    assert_eq!(s.deadline_misses, 1_000);
    assert_eq!(s.deadline_ns, Some(9_000_000));

    let h = lat.histogram(Metric::EndToEnd);
    let e2e = &s.end_to_end;
    assert_eq!(e2e.count, 10_000);
    // Percentiles are the highest value equivalent to the exact one (3 significant digits).
    for (got, exact) in [
        (e2e.p50_ns, 5_000_000),
        (e2e.p90_ns, 9_000_000),
        (e2e.p99_ns, 9_900_000),
        (e2e.p999_ns, 9_990_000),
        (e2e.p9999_ns, 9_999_000),
        (e2e.max_ns, 10_000_000),
    ] {
        assert_eq!(got, h.highest_equivalent(exact), "exact {exact}");
        assert!(got >= exact && got <= exact + exact / 1000);
    }
    assert_eq!(e2e.exact_max_ns, 10_000_000);
    assert!(
        (e2e.mean_ns - 5_000_500.0).abs() < 5_000.0,
        "{}",
        e2e.mean_ns
    );

    // Small values are exact: input wait 1..=10_000 ns.
    assert_eq!(s.input_wait.p50_ns, 5_000 | 3); // 4096..8191 have resolution 4
    assert_eq!(s.input_wait.exact_max_ns, 10_000);
    assert_eq!(s.work.count, 10_000);
    assert_eq!(s.work.exact_max_ns, 20_000);
    assert_eq!((s.input_wait.above_range, s.input_wait.negative), (0, 0));
}

#[test]
fn record_does_not_allocate() {
    let mut lat = StageLatency::new(Some(100_000), Duration::from_secs(3600));
    let mut misses = 0;
    let allocations = allocations_in(|| {
        for k in 0..100_000_u64 {
            // Spread over the whole range, including above it and out-of-order pairs.
            // 1 ns .. 3.3 s
            let e2e = ((k * 7_919) % 100_000 + 1) << (k % 16);
            if lat.record(times(k % 5_000, k % 300_000, e2e)) {
                misses += 1;
            }
            if k % 1000 == 0 {
                lat.record(StageTimes {
                    input_publish_ns: Some(10),
                    receive_ns: 5,
                    work_done_ns: 4,
                    sample_time_ns: 0,
                    output_publish_ns: 20_000_000_000,
                });
                misses += 1;
            }
            // Not due within an hour: must not allocate either.
            assert!(!lat.end_interval_if_due(monotonic_now_ns()));
        }
    });
    assert_eq!(allocations, 0, "StageLatency::record allocated");
    let s = lat.summary();
    assert_eq!(s.samples, 100_100);
    assert_eq!(s.deadline_misses, misses);
    assert_eq!(s.end_to_end.above_range, 100);
    assert_eq!(s.input_wait.negative, 100);
    assert_eq!(s.work.negative, 100);
    assert_eq!(s.end_to_end.max_ns, lat.histogram(Metric::EndToEnd).max());
    assert!(s.end_to_end.max_ns >= HIGHEST_TRACKABLE_NS);
    assert_eq!(s.end_to_end.exact_max_ns, 20_000_000_000);

    // Closing an interval swaps histograms; the next three calls store one small copy per
    // metric, and nothing else allocates.
    let now = monotonic_now_ns();
    assert_eq!(allocations_in(|| lat.end_interval(now)), 0);
    for _ in 0..3 {
        assert_eq!(allocations_in(|| assert!(!lat.end_interval_if_due(now))), 1);
    }
    assert_eq!(allocations_in(|| assert!(!lat.end_interval_if_due(now))), 0);
    assert_eq!(lat.summary().intervals, 1);
}

#[test]
fn files_are_written_and_read_back() {
    let dir = TempDir::new("latency-files");
    let out = dir.0.join("run"); // created by write_files
    let mut lat = StageLatency::new(Some(100_000), Duration::from_millis(1));
    let mut ends = Vec::new();
    for interval in 0..3_u64 {
        for k in 1..=1_000_u64 {
            lat.record(times(k * 10, k * 20, 50_000 + k * 100 * (interval + 1)));
        }
        std::thread::sleep(Duration::from_millis(2));
        let now = monotonic_now_ns();
        assert!(lat.end_interval_if_due(now));
        ends.push(now);
    }
    // An open interval with samples is written too.
    for k in 1..=10_u64 {
        lat.record(times(k, k, 60_000 + k));
    }
    let summary = lat.summary();
    assert_eq!(summary.intervals, 3);

    let files = lat.write_files(&out, "filter", "update").unwrap();
    let names: Vec<String> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "filter_update_input_wait.hgrm",
            "filter_update_input_wait.hlog",
            "filter_update_work.hgrm",
            "filter_update_work.hlog",
            "filter_update_end_to_end.hgrm",
            "filter_update_end_to_end.hlog",
            "filter_update.json",
        ]
    );
    assert!(files.iter().all(|p| p.parent() == Some(out.as_path())));

    for metric in Metric::ALL {
        let h = lat.histogram(metric);
        let m = summary.metric(metric);

        // .hgrm
        let hgrm = parse_hgrm(&out.join(format!("filter_update_{metric}.hgrm")));
        assert_eq!(hgrm.total_count, 3_010);
        assert_eq!(hgrm.buckets, 24);
        assert_eq!(hgrm.sub_buckets, 2048);
        assert_eq!(
            format!("{:.3}", hgrm.max_us),
            format!("{:.3}", m.max_ns as f64 / 1e3)
        );
        assert!((hgrm.mean_us - m.mean_ns / 1000.0).abs() < 0.001);
        let first = &hgrm.rows[0];
        assert_eq!(first.percentile, 0.0);
        assert_eq!(first.inverse, Some(1.0));
        let last = hgrm.rows.last().unwrap();
        assert_eq!(last.percentile, 1.0);
        assert_eq!(last.total_count, 3_010);
        assert_eq!(last.inverse, None);
        assert_eq!(last.value_us, hgrm.max_us);
        assert!(
            hgrm.rows[..hgrm.rows.len() - 1]
                .iter()
                .all(|r| r.inverse.is_some())
        );
        assert!(hgrm.rows.windows(2).all(|w| {
            w[0].value_us <= w[1].value_us
                && w[0].percentile <= w[1].percentile
                && w[0].total_count <= w[1].total_count
        }));
        // The median row agrees with the summary.
        let median = hgrm.rows.iter().find(|r| r.percentile >= 0.5).unwrap();
        assert_eq!(
            format!("{:.3}", median.value_us),
            format!("{:.3}", m.p50_ns as f64 / 1e3)
        );

        // .hlog
        let log = read_hlog(&out.join(format!("filter_update_{metric}.hlog")));
        assert!(log.start_time.is_some());
        assert_eq!(log.start_time, log.base_time);
        assert_eq!(log.intervals.len(), 4, "3 closed + the open one");
        let mut merged = Histogram::<u64>::new_from(h);
        let mut previous_end = Duration::ZERO;
        for (i, (start, duration, max, interval)) in log.intervals.iter().enumerate() {
            assert_eq!(interval.len(), if i < 3 { 1_000 } else { 10 });
            assert!(
                *start + Duration::from_millis(1) >= previous_end,
                "ordered, contiguous"
            );
            previous_end = *start + *duration;
            assert!((max - interval.max() as f64 / HLOG_MAX_VALUE_DIVISOR).abs() < 0.001);
            merged.add(interval).unwrap();
        }
        assert_eq!(merged, *h, "intervals add up to the whole run ({metric})");
        if metric == Metric::EndToEnd {
            // Interval i has end-to-end up to 50 us + 100 us * (i + 1).
            for (i, (_, _, _, interval)) in log.intervals.iter().take(3).enumerate() {
                assert!(interval.equivalent(interval.max(), 50_000 + 100_000 * (i as u64 + 1)));
            }
            let (start, duration, _, _) = &log.intervals[1];
            let expected = Duration::from_nanos(ends[1] - ends[0]);
            assert!(duration.abs_diff(expected) <= Duration::from_millis(1));
            assert!(
                start.as_secs_f64() < 10.0,
                "timestamps relative to BaseTime"
            );
        }
    }

    // .json
    let json = out.join("filter_update.json");
    let back = read_summary(&json).unwrap();
    assert_eq!(back, summary);
    assert_eq!(back.deadline_misses, summary.deadline_misses);
}

#[test]
fn empty_stage_writes_valid_files() {
    let dir = TempDir::new("latency-empty");
    let mut lat = StageLatency::new(None, Duration::from_secs(1));
    let files = lat.write_files(&dir.0, "sim", "truth").unwrap();
    assert_eq!(files.len(), 7);
    let hgrm = parse_hgrm(&dir.0.join("sim_truth_work.hgrm"));
    assert!(hgrm.rows.is_empty());
    assert_eq!((hgrm.total_count, hgrm.max_us), (0, 0.0));
    let log = read_hlog(&dir.0.join("sim_truth_work.hlog"));
    assert!(log.intervals.is_empty());
    let back = read_summary(dir.0.join("sim_truth.json")).unwrap();
    assert_eq!(back, lat.summary());
    assert_eq!(back.deadline_ns, None);
}

#[test]
fn bad_names_and_bad_summaries_are_reported() {
    let dir = TempDir::new("latency-errors");
    let mut lat = StageLatency::new(None, Duration::from_secs(1));
    for (process, stage) in [("", "x"), ("a/b", "x"), ("a", "")] {
        let err = lat.write_files(&dir.0, process, stage).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput);
    }

    let bad = dir.0.join("broken.json");
    fs::write(&bad, "{\"samples\": 3,").unwrap();
    let err = read_summary(&bad).unwrap_err();
    assert!(matches!(err, SummaryError::Malformed { .. }));
    let message = err.to_string();
    assert!(message.contains("broken.json"), "{message}");
    assert!(
        message.starts_with("malformed latency summary"),
        "{message}"
    );

    let missing = dir.0.join("missing.json");
    let err = read_summary(&missing).unwrap_err();
    assert!(matches!(err, SummaryError::Read { .. }));
    assert!(err.to_string().contains("missing.json"));
}

#[test]
fn interval_being_encoded_is_written_whole() {
    let dir = TempDir::new("latency-pending");
    let mut lat = StageLatency::new(None, Duration::from_secs(3600));
    for k in 1..=100_u64 {
        lat.record(times(k, 2 * k, 3 * k));
    }
    let now = monotonic_now_ns();
    lat.end_interval(now);
    // Encode the first metric only; the other two are still waiting.
    assert!(!lat.end_interval_if_due(now));
    for k in 1..=7_u64 {
        lat.record(times(k, k, k));
    }
    lat.write_files(&dir.0, "motor", "command").unwrap();
    for metric in Metric::ALL {
        let log = read_hlog(&dir.0.join(format!("motor_command_{metric}.hlog")));
        let counts: Vec<u64> = log.intervals.iter().map(|i| i.3.len()).collect();
        assert_eq!(counts, [100, 7], "{metric}");
    }
    assert_eq!(
        read_summary(dir.0.join("motor_command.json"))
            .unwrap()
            .intervals,
        1
    );
}

/// Written as the run goes, the interval logs hold every interval, however many (the kept
/// history stops at its capacity and counts the rest as dropped), and the same histograms
/// as the kept ones; the open interval is finished at the end.
#[test]
fn streamed_interval_logs_keep_every_interval() {
    let dir = TempDir::new("latency-stream");
    let (streamed_dir, kept_dir) = (dir.0.join("streamed"), dir.0.join("kept"));
    let mut streamed = StageLatency::with_max_intervals(None, Duration::from_secs(3600), 5);
    streamed
        .stream_intervals_to(&streamed_dir, "filter", "estimate")
        .unwrap();
    let mut kept = StageLatency::with_max_intervals(None, Duration::from_secs(3600), 5);
    let t0 = monotonic_now_ns();
    for interval in 0..12_u64 {
        for k in 1..=(interval + 1) {
            for lat in [&mut streamed, &mut kept] {
                lat.record(times(k, 2 * k, 1_000 * interval + k));
            }
        }
        for lat in [&mut streamed, &mut kept] {
            lat.end_interval(t0 + (interval + 1) * 1_000_000);
            // Three calls encode the closed interval, one metric each.
            for _ in 0..3 {
                assert!(!lat.end_interval_if_due(t0 + (interval + 1) * 1_000_000 + 1));
            }
        }
    }
    for lat in [&mut streamed, &mut kept] {
        lat.record(times(1, 1, 1));
    }
    streamed
        .write_files(&streamed_dir, "filter", "estimate")
        .unwrap();
    kept.write_files(&kept_dir, "filter", "estimate").unwrap();
    let summary = |d: &Path| read_summary(d.join("filter_estimate.json")).unwrap();
    let (s, k) = (summary(&streamed_dir), summary(&kept_dir));
    assert_eq!((s.intervals, s.intervals_dropped), (13, 0));
    assert_eq!((k.intervals, k.intervals_dropped), (5, 7));
    for metric in Metric::ALL {
        let name = format!("filter_estimate_{metric}.hlog");
        let (s, k) = (
            read_hlog(&streamed_dir.join(&name)),
            read_hlog(&kept_dir.join(&name)),
        );
        let counts = |log: &Hlog| log.intervals.iter().map(|i| i.3.len()).collect::<Vec<_>>();
        assert_eq!(
            counts(&s),
            [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 1],
            "{metric}"
        );
        assert_eq!(
            counts(&k),
            [1, 2, 3, 4, 5, 1],
            "the kept history's first five and the open one"
        );
        for (a, b) in s.intervals.iter().zip(&k.intervals).take(5) {
            assert_eq!(a.3, b.3, "{metric}: the same histograms");
        }
    }
}
