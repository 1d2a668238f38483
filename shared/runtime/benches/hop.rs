//! One hop: one-way latency of the pipeline's `SensorSampleMsg` between two OS processes, over
//! our iceoryx2 topic (busy-poll and event-driven; copied in and out, and, as the pipeline
//! does, written and read in place, also with the 6 KB `EstimateMsg`), plain iceoryx2 (the "iceoryx2 alone"
//! reference, and the same with a futex in place of iceoryx2's socket as the wake-up), a Unix
//! domain socket and a pipe, plus a crossbeam channel between two threads as the in-process
//! baseline; each with both ends on one core and on two cores.
//!
//! ```text
//! cargo bench -p dimu-runtime --bench hop                      # table
//! cargo bench -p dimu-runtime --bench hop -- --json            # one JSON object on stdout
//! cargo bench -p dimu-runtime --bench hop -- --samples 5000 --only uds,iox-hop-event
//! ```
//!
//! Method: the sender sends one message every `--period-us` (absolute deadlines,
//! `rt::sleep_until_ns`), stamping `header.sample_time_ns = monotonic_now_ns()` right before
//! handing it to the transport; the receiver takes `monotonic_now_ns()` right after it has the
//! message copied out and records the difference (CLOCK_MONOTONIC is one clock for all
//! processes) in an HdrHistogram. The first `--warmup` messages are not recorded. Both ends ask
//! for `SCHED_FIFO` (same priority), their core and `mlockall` through `dimu_runtime::rt::apply`.
//! The cases run round-robin in `--rounds` rounds (fresh processes each time) and the rounds'
//! histograms are merged, so a burst of other load on the machine spreads over all cases.
//! `lost` counts measured messages that never arrived (a full subscriber queue drops the
//! oldest: the receiver did not run for `64 x period`).
//!
//! The second process is this binary itself, re-executed with a hidden `--hop-role`; the parent
//! only orchestrates (it is not real-time and not pinned). All iceoryx2 services live under one
//! `ServiceNames::unique` prefix, removed by a `RunFiles` guard and checked at the end.

#[path = "hop/ends.rs"]
mod ends;
#[path = "hop/semaphore_service.rs"]
mod semaphore_service;

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use dimu_runtime::ipc::{RunFiles, ServiceNames, leftover_run_files};
use dimu_runtime::messages::SensorSampleMsg;
use dimu_runtime::platform::StealReading;
use ends::{BoxResult, EndConfig, Transport};
use hdrhistogram::Histogram;
use hdrhistogram::serialization::Deserializer;
use serde_json::{Value, json};

const USAGE: &str = "\
usage: hop [--samples N] [--warmup N] [--period-us US] [--rounds R] [--fifo-priority P]
           [--no-mlock] [--same-core C] [--cores TX,RX] [--only KEY,KEY...] [--json]

  --samples N        measured messages per case, over all rounds (default 20000)
  --warmup N         messages sent first in every round and not recorded (default 500)
  --period-us US     send period in microseconds (default 100)
  --rounds R         run the cases round-robin R times, fresh processes each time, and merge
                     the histograms (default 8)
  --fifo-priority P  SCHED_FIFO priority of both ends, 0 for the normal scheduler (default 80)
  --no-mlock         do not mlockall
  --same-core C      core of the same-core placement (default 0)
  --cores TX,RX      cores of the cross-core placement (default 0,1)
  --only KEYS        transports to run: iox-raw-busy, iox-hop-busy, iox-raw-event,
                     iox-hop-event, iox-hop-event-inplace, iox-hop-event-6k,
                     iox-hop-event-6k-inplace, iox-raw-sem, uds, pipe, crossbeam
                     (default all)
  --json             print one JSON object instead of the table";

const BUSY_SAME_CORE_REASON: &str = "not run: a busy-polling receiver never blocks, so with both \
     ends SCHED_FIFO at one priority on one core the sender only gets the core when the \
     receiver is preempted (RT throttling / fair server), i.e. livelock or starvation, not a \
     latency";

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = if args.iter().any(|a| a == "--hop-role") {
        child_main(&args)
    } else {
        parent_main(&args)
    };
    if let Err(e) = result {
        if args.iter().any(|a| a == "--hop-role") {
            println!("HOP ERROR {e:?}");
        } else {
            eprintln!("hop: {e}");
        }
        std::process::exit(1);
    }
}

// ------------------------------------------------------------------------------------------
// Options

#[derive(Debug, Clone)]
struct Options {
    samples: u64,
    warmup: u64,
    period_us: u64,
    rounds: u32,
    fifo_priority: i32,
    lock_memory: bool,
    same_core: usize,
    cross: (usize, usize),
    only: Option<Vec<Transport>>,
    json: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            samples: 20_000,
            warmup: 500,
            period_us: 100,
            rounds: 8,
            fifo_priority: 80,
            lock_memory: true,
            same_core: 0,
            cross: (0, 1),
            only: None,
            json: false,
        }
    }
}

fn parse_options(args: &[String]) -> BoxResult<Options> {
    let mut o = Options::default();
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        let mut value = || {
            it.next()
                .cloned()
                .ok_or_else(|| format!("{arg} needs a value\n{USAGE}"))
        };
        match arg.as_str() {
            "--samples" => o.samples = value()?.parse()?,
            "--warmup" => o.warmup = value()?.parse()?,
            "--period-us" => o.period_us = value()?.parse()?,
            "--rounds" => o.rounds = value()?.parse()?,
            "--fifo-priority" => o.fifo_priority = value()?.parse()?,
            "--no-mlock" => o.lock_memory = false,
            "--same-core" => o.same_core = value()?.parse()?,
            "--cores" => {
                let v = value()?;
                let (a, b) = v.split_once(',').ok_or("--cores wants TX,RX")?;
                o.cross = (a.trim().parse()?, b.trim().parse()?);
            }
            "--only" => {
                let list = value()?
                    .split(',')
                    .map(|k| {
                        Transport::from_key(k.trim())
                            .ok_or_else(|| format!("unknown transport {k:?}\n{USAGE}"))
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                o.only = Some(list);
            }
            "--json" => o.json = true,
            // `cargo bench` passes `--bench` to harness-less benches.
            "--bench" => {}
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            other => return Err(format!("unknown argument {other:?}\n{USAGE}").into()),
        }
    }
    if o.period_us == 0 || o.rounds == 0 || o.samples < u64::from(o.rounds) {
        return Err(
            "--period-us and --rounds must be at least 1, --samples at least --rounds".into(),
        );
    }
    if o.cross.0 == o.cross.1 {
        return Err("--cores must name two different cores".into());
    }
    Ok(o)
}

// ------------------------------------------------------------------------------------------
// Child side

fn child_main(args: &[String]) -> BoxResult<()> {
    let get = |name: &str| -> BoxResult<&str> {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .map(String::as_str)
            .ok_or_else(|| format!("child argument {name} missing").into())
    };
    let fifo: i32 = get("--fifo")?.parse()?;
    let cfg = EndConfig {
        transport: Transport::from_key(get("--transport")?).ok_or("unknown transport")?,
        prefix: get("--prefix")?.to_owned(),
        topic: get("--topic")?.to_owned(),
        samples: get("--samples")?.parse()?,
        warmup: get("--warmup")?.parse()?,
        period_ns: get("--period-ns")?.parse()?,
        fifo_priority: (fifo > 0).then_some(fifo),
        lock_memory: get("--mlock")? == "1",
    };
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let tx_core: usize = get("--tx-core")?.parse()?;
    let rx_core: usize = get("--rx-core")?.parse()?;
    match get("--hop-role")? {
        "tx" => ends::run_tx(&cfg, tx_core),
        "rx" => ends::run_rx(&cfg, rx_core),
        "inproc" => ends::run_inproc(&cfg, tx_core, rx_core),
        other => Err(format!("unknown role {other:?}").into()),
    }
}

// ------------------------------------------------------------------------------------------
// Parent side: the cases

#[derive(Debug, Clone, Copy)]
struct Case {
    transport: Transport,
    tx_core: usize,
    rx_core: usize,
}

impl Case {
    fn same_core(&self) -> bool {
        self.tx_core == self.rx_core
    }

    fn placement(&self) -> String {
        if self.same_core() {
            format!("same core {}", self.tx_core)
        } else {
            format!("cores {} -> {}", self.tx_core, self.rx_core)
        }
    }
}

#[derive(Debug)]
enum Status {
    Ok(Value),
    Skipped(&'static str),
    Failed(String),
}

/// One case over all its rounds: the receivers' histograms merged.
struct CaseRun {
    case: Case,
    skipped: Option<&'static str>,
    failed: Option<String>,
    histogram: Histogram<u64>,
    rounds: u32,
    lost: u64,
    lost_incl_warmup: u64,
    negative: u64,
    min_ns: u64,
    max_ns: u64,
    sum_ns: u64,
    /// `HOP RT` lines of the ends: those of the first round, and any later one with warnings.
    rt: Vec<Value>,
}

impl CaseRun {
    fn new(case: Case) -> Self {
        Self {
            case,
            skipped: (case.transport.busy_polls() && case.same_core())
                .then_some(BUSY_SAME_CORE_REASON),
            failed: None,
            histogram: Histogram::new_with_bounds(1, 10_000_000_000, 3)
                .expect("constant histogram bounds are valid"),
            rounds: 0,
            lost: 0,
            lost_incl_warmup: 0,
            negative: 0,
            min_ns: u64::MAX,
            max_ns: 0,
            sum_ns: 0,
            rt: Vec::new(),
        }
    }

    /// Adds one round's `HOP RESULT`.
    fn merge(&mut self, result: &Value, rt: Vec<Value>) -> BoxResult<()> {
        let hex = result["histogram"]
            .as_str()
            .ok_or("result without histogram")?;
        let bytes = (0..hex.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(hex.get(i..i + 2).unwrap_or("x"), 16))
            .collect::<Result<Vec<u8>, _>>()?;
        let round: Histogram<u64> = Deserializer::new().deserialize(&mut bytes.as_slice())?;
        self.histogram.add(&round)?;
        let field = |k: &str| result[k].as_u64().unwrap_or(0);
        self.lost += field("lost");
        self.lost_incl_warmup += field("lost_incl_warmup");
        self.negative += field("negative");
        if !round.is_empty() {
            self.min_ns = self.min_ns.min(field("min_ns"));
            self.max_ns = self.max_ns.max(field("max_ns"));
        }
        self.sum_ns = self.sum_ns.saturating_add(field("sum_ns"));
        if self.rounds == 0 {
            self.rt = rt;
        } else {
            self.rt.extend(
                rt.into_iter()
                    .filter(|r| r["warnings"].as_array().is_some_and(|w| !w.is_empty())),
            );
        }
        self.rounds += 1;
        Ok(())
    }

    fn status(&self) -> Status {
        if let Some(reason) = self.skipped {
            return Status::Skipped(reason);
        }
        if let Some(e) = &self.failed {
            return Status::Failed(e.clone());
        }
        let h = &self.histogram;
        let count = h.len();
        let us = |ns: u64| ns as f64 / 1000.0;
        let q = |quantile: f64| us(h.value_at_quantile(quantile));
        Status::Ok(json!({
            "count": count,
            "rounds": self.rounds,
            "lost": self.lost,
            "lost_incl_warmup": self.lost_incl_warmup,
            "negative": self.negative,
            "min_us": if count == 0 { 0.0 } else { us(self.min_ns) },
            "mean_us": if count == 0 { 0.0 } else { round_ns(self.sum_ns as f64 / count as f64 / 1000.0) },
            "p50_us": q(0.5),
            "p90_us": q(0.9),
            "p99_us": q(0.99),
            "p99_9_us": q(0.999),
            "p99_99_us": q(0.9999),
            "max_us": us(self.max_ns),
        }))
    }
}

/// Microseconds rounded to whole nanoseconds.
fn round_ns(us: f64) -> f64 {
    (us * 1000.0).round() / 1000.0
}

fn parent_main(args: &[String]) -> BoxResult<()> {
    let opts = parse_options(args)?;
    let exe = std::env::current_exe()?;
    let names = ServiceNames::unique("dimu_hop")?;
    let files = RunFiles::new(&names);

    let transports: Vec<Transport> = opts.only.clone().unwrap_or_else(|| Transport::ALL.to_vec());
    let mut runs = Vec::new();
    for &transport in &transports {
        for (tx_core, rx_core) in [(opts.same_core, opts.same_core), opts.cross] {
            runs.push(CaseRun::new(Case {
                transport,
                tx_core,
                rx_core,
            }));
        }
    }
    for run in runs.iter().filter(|r| r.skipped.is_some()) {
        eprintln!(
            "{} ({}): skipped, both ends busy on one core",
            run.case.transport.label(),
            run.case.placement()
        );
    }

    let load_before = load_average();
    let steal_before = StealReading::now();
    let started = Instant::now();
    // Round-robin over the cases, so that whatever else the machine does in the meantime is
    // spread over all of them instead of spoiling one.
    let total = runs.len();
    for round in 0..opts.rounds {
        let samples = opts.samples / u64::from(opts.rounds)
            + u64::from(u64::from(round) < opts.samples % u64::from(opts.rounds));
        for (n, run) in runs.iter_mut().enumerate() {
            if run.skipped.is_some() || run.failed.is_some() {
                continue;
            }
            let case = run.case;
            let cfg = EndConfig {
                transport: case.transport,
                prefix: names.prefix().to_owned(),
                topic: format!(
                    "hop_{}_{}_{}_r{round}",
                    case.transport.key(),
                    case.tx_core,
                    case.rx_core
                ),
                samples,
                warmup: opts.warmup,
                period_ns: opts.period_us * 1000,
                fifo_priority: (opts.fifo_priority > 0).then_some(opts.fifo_priority),
                lock_memory: opts.lock_memory,
            };
            let (result, rt) = run_case(&exe, &cfg, case);
            let merged = result.and_then(|v| {
                run.merge(&v, rt)
                    .map(|()| v["count"].as_u64().unwrap_or(0))
                    .map_err(|e| e.to_string())
            });
            let label = format!(
                "round {}/{} [{}/{}] {} ({})",
                round + 1,
                opts.rounds,
                n + 1,
                total,
                case.transport.label(),
                case.placement()
            );
            match merged {
                Ok(count) => eprintln!("{label}: {count} samples"),
                Err(e) => {
                    eprintln!("{label}: FAILED: {e}");
                    run.failed = Some(format!("round {}: {e}", round + 1));
                }
            }
        }
    }
    let elapsed = started.elapsed();
    let environment = Environment {
        load_before,
        load_after: load_average(),
        steal_ms: StealReading::now()
            .zip(steal_before)
            .map(|(after, before)| after.total_ms_since(&before).round() as u64),
    };

    // Every child has exited: the guard removes what the run left, then nothing may be left.
    let before_cleanup = leftover_run_files(&names).len();
    drop(files);
    let leftovers = leftover_run_files(&names);

    let report = Report {
        opts: &opts,
        outcomes: &runs,
        elapsed,
        environment,
        prefix: names.prefix(),
        before_cleanup,
        leftovers: leftovers.iter().map(|p| p.display().to_string()).collect(),
    };
    if opts.json {
        println!("{}", serde_json::to_string_pretty(&report.json())?);
    } else {
        report.print_table();
    }
    if !leftovers.is_empty() {
        return Err(format!("files left behind: {leftovers:?}").into());
    }
    Ok(())
}

/// A line from a child, or the end of its output.
enum Line {
    Text(&'static str, String),
    Closed(&'static str),
}

fn spawn_end(
    exe: &std::path::Path,
    role: &str,
    cfg: &EndConfig,
    case: Case,
    stdin: Stdio,
    lines: &mpsc::Sender<Line>,
    side: &'static str,
) -> BoxResult<Child> {
    let mut child = Command::new(exe)
        .args(["--hop-role", role])
        .args(["--transport", cfg.transport.key()])
        .args(["--prefix", &cfg.prefix, "--topic", &cfg.topic])
        .args(["--samples", &cfg.samples.to_string()])
        .args(["--warmup", &cfg.warmup.to_string()])
        .args(["--period-ns", &cfg.period_ns.to_string()])
        .args(["--fifo", &cfg.fifo_priority.unwrap_or(0).to_string()])
        .args(["--mlock", if cfg.lock_memory { "1" } else { "0" }])
        .args(["--tx-core", &case.tx_core.to_string()])
        .args(["--rx-core", &case.rx_core.to_string()])
        .stdin(stdin)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()?;
    let stdout = child.stdout.take().ok_or("child stdout missing")?;
    let lines = lines.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if lines.send(Line::Text(side, line)).is_err() {
                return;
            }
        }
        let _ = lines.send(Line::Closed(side));
    });
    Ok(child)
}

/// Runs one round of `case`: the receiver's `HOP RESULT`, and the `HOP RT` lines of the ends.
fn run_case(
    exe: &std::path::Path,
    cfg: &EndConfig,
    case: Case,
) -> (Result<Value, String>, Vec<Value>) {
    let mut rt = Vec::new();
    let mut children: Vec<Child> = Vec::new();
    let result = drive_case(exe, cfg, case, &mut rt, &mut children).map_err(|e| e.to_string());
    // Normally both have exited already; after a failure they are stopped here.
    for mut child in children {
        if !matches!(child.try_wait(), Ok(Some(_))) {
            let _ = child.kill();
        }
        let _ = child.wait();
    }
    (result, rt)
}

fn drive_case(
    exe: &std::path::Path,
    cfg: &EndConfig,
    case: Case,
    rt: &mut Vec<Value>,
    children: &mut Vec<Child>,
) -> BoxResult<Value> {
    let (line_tx, lines) = mpsc::channel();
    let run_time = Duration::from_nanos((cfg.samples + cfg.warmup) * cfg.period_ns);
    let deadline = Instant::now() + run_time + Duration::from_secs(30);
    let mut result = None;
    let mut open = BTreeSet::new();

    // Handles one line; returns true when it was the receiver's READY.
    let handle = |line: Line,
                  open: &mut BTreeSet<&'static str>,
                  rt: &mut Vec<Value>,
                  result: &mut Option<Value>|
     -> BoxResult<bool> {
        match line {
            Line::Closed(side) => {
                open.remove(side);
                Ok(false)
            }
            Line::Text(side, text) => {
                if text == "HOP READY" {
                    Ok(true)
                } else if let Some(json) = text.strip_prefix("HOP RT ") {
                    rt.push(serde_json::from_str(json)?);
                    Ok(false)
                } else if let Some(json) = text.strip_prefix("HOP RESULT ") {
                    *result = Some(serde_json::from_str(json)?);
                    Ok(false)
                } else if let Some(e) = text.strip_prefix("HOP ERROR ") {
                    Err(format!("{side}: {e}").into())
                } else {
                    eprintln!("    {side}: {text}");
                    Ok(false)
                }
            }
        }
    };
    let next = |lines: &mpsc::Receiver<Line>| -> BoxResult<Line> {
        let left = deadline.saturating_duration_since(Instant::now());
        lines
            .recv_timeout(left)
            .map_err(|_| "timed out waiting for the child processes".into())
    };

    if case.transport == Transport::Crossbeam {
        children.push(spawn_end(
            exe,
            "inproc",
            cfg,
            case,
            Stdio::null(),
            &line_tx,
            "inproc",
        )?);
        open.insert("inproc");
    } else {
        let (rx_stdin, tx_stdin) = match case.transport.fd_kind() {
            Some(kind) => {
                let (rx_end, tx_end) = ends::fd_pair(kind)?;
                (Stdio::from(rx_end), Stdio::from(tx_end))
            }
            None => (Stdio::null(), Stdio::null()),
        };
        children.push(spawn_end(exe, "rx", cfg, case, rx_stdin, &line_tx, "rx")?);
        open.insert("rx");
        // The receiver must be subscribed before the first message is sent.
        loop {
            let line = next(&lines)?;
            if matches!(line, Line::Closed("rx")) {
                return Err("receiver exited before it was ready".into());
            }
            if handle(line, &mut open, rt, &mut result)? {
                break;
            }
        }
        // The parent's copy of the sender's end goes with `tx_stdin` into the spawned command.
        children.push(spawn_end(exe, "tx", cfg, case, tx_stdin, &line_tx, "tx")?);
        open.insert("tx");
    }
    drop(line_tx);
    while !open.is_empty() {
        let line = next(&lines)?;
        handle(line, &mut open, rt, &mut result)?;
    }
    for child in children.iter_mut() {
        let status = child.wait()?;
        if !status.success() {
            return Err(format!("a child process failed: {status}").into());
        }
    }
    let result = result.ok_or("the receiver reported no result")?;
    if result["stalled"].as_bool() == Some(true) {
        return Err(format!(
            "the receiver stalled: no message for 5 s after {} of {}",
            result["received"],
            cfg.warmup + cfg.samples
        )
        .into());
    }
    Ok(result)
}

// ------------------------------------------------------------------------------------------
// Report

/// What else ran on the machine: the benchmark shares its two cores with whatever is there.
struct Environment {
    /// `/proc/loadavg`, first three fields.
    load_before: String,
    load_after: String,
    /// Time the hypervisor ran something else on our vCPUs during the run, all CPUs summed.
    steal_ms: Option<u64>,
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

struct Report<'a> {
    opts: &'a Options,
    outcomes: &'a [CaseRun],
    elapsed: Duration,
    environment: Environment,
    prefix: &'a str,
    before_cleanup: usize,
    leftovers: Vec<String>,
}

const PERCENTILES: [(&str, &str); 6] = [
    ("p50", "p50_us"),
    ("p90", "p90_us"),
    ("p99", "p99_us"),
    ("p99.9", "p99_9_us"),
    ("p99.99", "p99_99_us"),
    ("max", "max_us"),
];

impl Report<'_> {
    fn result(&self, transport: Transport, same_core: bool) -> Option<Value> {
        self.outcomes.iter().find_map(|o| match o.status() {
            Status::Ok(v) if o.case.transport == transport && o.case.same_core() == same_core => {
                Some(v)
            }
            _ => None,
        })
    }

    /// `(label, a, b)` pairs compared at p50, p99 and p99.9: `a` minus `b` in microseconds.
    fn comparisons(&self) -> Vec<Value> {
        let mut out = Vec::new();
        let pairs = [
            (
                "busy-poll hop over iceoryx2 alone",
                Transport::HopBusy,
                Transport::RawBusy,
            ),
            (
                "event hop over iceoryx2 alone",
                Transport::HopEvent,
                Transport::RawEvent,
            ),
            (
                "event hop against unix socket",
                Transport::HopEvent,
                Transport::Uds,
            ),
            (
                "event hop against pipe",
                Transport::HopEvent,
                Transport::Pipe,
            ),
            (
                "in place against copied, 136 B sample",
                Transport::HopEventInPlace,
                Transport::HopEvent,
            ),
            (
                "in place against copied, 6 KB estimate",
                Transport::HopEventEstimateInPlace,
                Transport::HopEventEstimate,
            ),
            (
                "futex wake-up against unix socket",
                Transport::RawSemaphoreEvent,
                Transport::Uds,
            ),
        ];
        for (label, a, b) in pairs {
            for same_core in [true, false] {
                let (Some(ra), Some(rb)) = (self.result(a, same_core), self.result(b, same_core))
                else {
                    continue;
                };
                let delta = |key: &str| {
                    round_ns(
                        ra[key].as_f64().unwrap_or(f64::NAN) - rb[key].as_f64().unwrap_or(f64::NAN),
                    )
                };
                out.push(json!({
                    "what": label,
                    "a": a.key(),
                    "b": b.key(),
                    "placement": if same_core { "same core" } else { "cross-core" },
                    "delta_p50_us": delta("p50_us"),
                    "delta_p99_us": delta("p99_us"),
                    "delta_p99_9_us": delta("p99_9_us"),
                }));
            }
        }
        out
    }

    fn rt_summary(&self) -> (BTreeSet<String>, BTreeSet<String>) {
        let mut applied = BTreeSet::new();
        let mut warnings = BTreeSet::new();
        for o in self.outcomes {
            for rt in &o.rt {
                if let Some(a) = rt["applied"].as_str() {
                    // The core differs per end; what matters here is FIFO and mlock.
                    let rest: Vec<&str> =
                        a.split(", ").filter(|p| !p.starts_with("core")).collect();
                    applied.insert(rest.join(", "));
                }
                for w in rt["warnings"].as_array().into_iter().flatten() {
                    if let Some(w) = w.as_str() {
                        warnings.insert(w.to_owned());
                    }
                }
            }
        }
        (applied, warnings)
    }

    fn json(&self) -> Value {
        let (applied, warnings) = self.rt_summary();
        let results: Vec<Value> = self
            .outcomes
            .iter()
            .map(|o| {
                let mut v = json!({
                    "transport": o.case.transport.key(),
                    "label": o.case.transport.label(),
                    "placement": if o.case.same_core() { "same-core" } else { "cross-core" },
                    "tx_core": o.case.tx_core,
                    "rx_core": o.case.rx_core,
                    "rt": o.rt,
                });
                match &o.status() {
                    Status::Ok(r) => {
                        v["status"] = "ok".into();
                        if let Value::Object(map) = r {
                            for (k, x) in map {
                                if k != "rt" {
                                    v[k] = x.clone();
                                }
                            }
                        }
                    }
                    Status::Skipped(reason) => {
                        v["status"] = "skipped".into();
                        v["reason"] = (*reason).into();
                    }
                    Status::Failed(e) => {
                        v["status"] = "failed".into();
                        v["reason"] = e.clone().into();
                    }
                }
                v
            })
            .collect();
        json!({
            "bench": "hop",
            "message": "SensorSampleMsg",
            "message_bytes": size_of::<SensorSampleMsg>(),
            "estimate_bytes": size_of::<dimu_runtime::messages::EstimateMsg>(),
            "samples": self.opts.samples,
            "warmup": self.opts.warmup,
            "period_us": self.opts.period_us,
            "rounds": self.opts.rounds,
            "fifo_priority_requested": self.opts.fifo_priority,
            "mlock_requested": self.opts.lock_memory,
            "rt_applied": applied,
            "rt_warnings": warnings,
            "unit": "us",
            "results": results,
            "comparisons": self.comparisons(),
            "service_prefix": self.prefix,
            "run_files_before_cleanup": self.before_cleanup,
            "run_files_left": self.leftovers,
            "elapsed_s": self.elapsed.as_secs_f64(),
            "load_average_before": self.environment.load_before,
            "load_average_after": self.environment.load_after,
            "steal_ms": self.environment.steal_ms,
        })
    }

    fn print_table(&self) {
        let o = self.opts;
        println!(
            "One hop: {} B SensorSampleMsg (the 6 KB cases: {} B EstimateMsg), one-way latency \
             in us (sender's monotonic_now_ns before the send call to the receiver's once it \
             holds the message), {} samples per case in {} rounds (+{} warm-up each), one every \
             {} us",
            size_of::<SensorSampleMsg>(),
            size_of::<dimu_runtime::messages::EstimateMsg>(),
            o.samples,
            o.rounds,
            o.warmup,
            o.period_us
        );
        let mut header: Vec<String> = vec!["transport".into(), "placement".into()];
        header.extend(PERCENTILES.iter().map(|(h, _)| (*h).to_owned()));
        header.extend(["n".to_owned(), "lost".to_owned()]);
        let mut rows: Vec<Vec<String>> = Vec::new();
        let mut notes = Vec::new();
        for out in self.outcomes {
            let mut row = vec![out.case.transport.label().to_owned(), out.case.placement()];
            match &out.status() {
                Status::Ok(r) => {
                    row.extend(
                        PERCENTILES
                            .iter()
                            .map(|(_, k)| format!("{:.2}", r[*k].as_f64().unwrap_or(f64::NAN))),
                    );
                    row.push(r["count"].to_string());
                    row.push(r["lost"].to_string());
                }
                Status::Skipped(reason) => {
                    notes.push(format!(
                        "* {} ({}): {reason}.",
                        out.case.transport.label(),
                        out.case.placement()
                    ));
                    row.push("skipped *".into());
                }
                Status::Failed(e) => {
                    row.push(format!("FAILED: {e}"));
                }
            }
            rows.push(row);
        }
        // Numeric columns right-aligned, the text columns and notes left-aligned.
        let columns = header.len();
        let width: Vec<usize> = (0..columns)
            .map(|c| {
                rows.iter()
                    .filter(|r| r.len() == columns)
                    .map(|r| r[c].len())
                    .chain([header[c].len()])
                    .max()
                    .unwrap_or(0)
            })
            .collect();
        let line = |cells: &[String]| {
            let mut s = String::new();
            for (c, cell) in cells.iter().enumerate() {
                if c > 0 {
                    s.push_str("  ");
                }
                if cells.len() < columns && c == cells.len() - 1 {
                    s.push_str(cell);
                } else if c < 2 {
                    s.push_str(&format!("{cell:<w$}", w = width[c]));
                } else {
                    s.push_str(&format!("{cell:>w$}", w = width[c]));
                }
            }
            s.trim_end().to_owned()
        };
        println!();
        println!("{}", line(&header));
        println!(
            "{}",
            "-".repeat(width.iter().sum::<usize>() + 2 * (columns - 1))
        );
        for row in &rows {
            println!("{}", line(row));
        }
        println!();
        for note in &notes {
            println!("{note}");
        }
        println!(
            "\"iceoryx2 alone\": plain iceoryx2 publisher/subscriber (event: plus notifier and a \
             listener blocking in timed_wait) with the services set up as dimu_runtime::ipc does, \
             without its wrapper; semaphore event: the same with the listener woken through \
             a futex in shared memory (sem_wait) instead of iceoryx2's Unix datagram socket. \
             \"our hop\": TopicPublisher::send_copy -> Waiter::wait + \
             TopicSubscriber::take_copy (copied in and out); in place: loan, fill, send -> \
             Waiter::wait + take (read where it lies). unix socket / pipe: write(2) of the message's bytes -> \
             blocking read(2). n: measured messages; lost: measured messages that never arrived."
        );
        println!();

        println!("Comparisons (a - b, us; negative: a is faster):");
        for c in self.comparisons() {
            println!(
                "  {:<34} {:<10}  p50 {:+7.2}  p99 {:+7.2}  p99.9 {:+7.2}",
                c["what"].as_str().unwrap_or(""),
                c["placement"].as_str().unwrap_or(""),
                c["delta_p50_us"].as_f64().unwrap_or(f64::NAN),
                c["delta_p99_us"].as_f64().unwrap_or(f64::NAN),
                c["delta_p99_9_us"].as_f64().unwrap_or(f64::NAN),
            );
        }

        let (applied, warnings) = self.rt_summary();
        println!();
        println!(
            "Real-time: requested SCHED_FIFO {} and {}; applied: {}",
            o.fifo_priority,
            if o.lock_memory {
                "mlockall"
            } else {
                "no mlockall"
            },
            applied.into_iter().collect::<Vec<_>>().join(" | ")
        );
        for w in &warnings {
            println!("  warning: {w}");
        }
        println!(
            "Machine: load average {} before, {} after; hypervisor steal during the run: {}",
            self.environment.load_before,
            self.environment.load_after,
            self.environment
                .steal_ms
                .map_or("unknown".to_owned(), |ms| format!("{ms} ms")),
        );
        println!(
            "iceoryx2 prefix {}: {} run files before cleanup, {} left after it ({:.1} s total)",
            self.prefix,
            self.before_cleanup,
            self.leftovers.len(),
            self.elapsed.as_secs_f64()
        );
    }
}
