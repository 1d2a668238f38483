//! The end-of-run report: latency table, deadline misses, final estimates against the truth,
//! attitude errors, the determinism check against the offline run, and where the files are.

use super::Ending;
use super::supervisor::{ProcessEnd, Restart};
use crate::common::{num, table, write_file};
use crate::estimates_plot::plot_estimate_errors;
use crate::plot::{Series, lines};
use anyhow::{Context, Result};
use dimu_core::fingerprint::{FINGERPRINT_SEED, chain_fingerprint};
use dimu_core::offline::OfflineRun;
use dimu_core::scenario::Scenario;
use dimu_core::verdict::{OtherFindings, RunVerdict, TopicDelivery, Verdict, judge};
use dimu_runtime::graph::ProcessId;
use dimu_runtime::latency::{StageSummary, read_summary};
use dimu_runtime::pipeline::setup::SetupReport;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

pub struct Inputs<'a> {
    pub scenario: &'a Scenario,
    pub dir: &'a Path,
    pub ending: &'a Ending,
    pub exits: &'a [ProcessEnd],
    /// The samples the run's clock made.
    pub run_samples: u64,
    /// What each flight topic delivered to the launcher.
    pub deliveries: &'a [TopicDelivery],
    pub restarts: &'a [Restart],
    pub leftovers: &'a [PathBuf],
    /// The hypervisor's steal per core while the run ran, ms (empty where unreadable).
    pub steal_ms_per_core: &'a [(usize, f64)],
    /// Every process start's real-time setup (`setup/<process>.jsonl`).
    pub setup: &'a [SetupReport],
    /// The launcher's own warnings (idle-state control, leftovers).
    pub launcher_warnings: &'a [String],
    /// This machine's preflight (`dimu doctor` without its measurements).
    pub doctor: &'a Value,
    /// The live view, when the scenario asked for one.
    pub live_view: Option<&'a super::live_view::LiveViewOutcome>,
    /// The wake-up probe alongside the run (`pipeline.probe`).
    pub probe: Option<&'a super::probe::ProbeOutcome>,
    /// The ground link's telemetry process, when the scenario asked for one.
    pub telemetry: Option<&'a super::telemetry::TelemetryOutcome>,
    pub output: super::Output,
}

/// Every warning of the run, `<who>: <what>`: the launcher's, then each process start's
/// (not pinned, no FIFO, no mlock, throttling), once each.
fn warnings(inputs: &Inputs) -> Vec<String> {
    let mut all: Vec<String> = inputs
        .launcher_warnings
        .iter()
        .map(|w| format!("launcher: {w}"))
        .collect();
    for r in inputs.setup {
        for w in &r.warnings {
            let line = format!("{}: {w}", r.process);
            if !all.contains(&line) {
                all.push(line);
            }
        }
    }
    all
}

/// The doctor's checks that did not pass, as `name (status)`.
fn doctor_findings(doctor: &Value) -> Vec<String> {
    doctor["checks"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|c| c["status"] != "pass")
        .map(|c| {
            format!(
                "{} ({})",
                c["name"].as_str().unwrap_or("?"),
                c["status"].as_str().unwrap_or("?")
            )
        })
        .collect()
}

/// What else than the deliveries makes the run failed or degraded: how it ended, its
/// leftovers; a sidecar, the recorder.
fn other_findings(inputs: &Inputs, ending: &str, recorder: Option<&Value>) -> OtherFindings {
    let mut found = OtherFindings::default();
    if !matches!(inputs.ending, Ending::Completed | Ending::Stopped { .. }) {
        found.failures.push(format!("the run {ending}"));
    }
    if !inputs.leftovers.is_empty() {
        found.failures.push(format!(
            "it left {} files in shared memory",
            inputs.leftovers.len()
        ));
    }
    let sidecars = [
        inputs.live_view.and_then(|v| v.warning.as_ref()),
        inputs.telemetry.and_then(|t| t.warning.as_ref()),
    ];
    found
        .degradations
        .extend(sidecars.into_iter().flatten().cloned());
    for p in inputs.exits {
        if let Some(k) = p.left_at_sample {
            found.degradations.push(format!(
                "the {} left the run ({}) at about sample {k}",
                p.name, p.exit
            ));
        }
    }
    if let Some(stopped) = recording_stopped(recorder)
        && stopped["cause"] == "write_failed"
    {
        found.degradations.push(format!(
            "the recording stopped at sample {}: {}",
            stopped["from_sample"],
            stopped["detail"].as_str().unwrap_or("a write failed")
        ));
    }
    found
}

/// The report's first line: how the run ended and its verdict, with the reasons.
fn verdict_line(ending: &str, verdict: &Verdict, ended_well: bool) -> String {
    match verdict.verdict {
        RunVerdict::Completed => format!("Run {ending}."),
        RunVerdict::Degraded => format!(
            "Run {ending}, but DEGRADED: {}.",
            verdict.degradations.join("; ")
        ),
        RunVerdict::Failed if ended_well => {
            format!("Run {ending}, but FAILED: {}.", verdict.failures.join("; "))
        }
        RunVerdict::Failed => format!("Run FAILED: {}.", verdict.failures.join("; ")),
    }
}

/// Prints the report and writes `summary.json`; returns the run's verdict.
pub fn report(inputs: &Inputs) -> Result<RunVerdict> {
    let stages = read_stages(&inputs.dir.join("latency"));
    let recorder = read_recorder_summary(inputs.dir);
    let ended_well = matches!(inputs.ending, Ending::Completed | Ending::Stopped { .. });
    // A full disk does not cost the report: what cannot be written is named, and the report
    // still goes to stdout.
    let mut unwritten: Vec<String> = Vec::new();
    let latency_svg = plot_latency(inputs.dir, &stages)
        .map_err(|e| unwritten.push(format!("{e:#}")))
        .ok();
    let estimates_svg = inputs.dir.join("estimate_errors.svg");
    let csv = inputs.dir.join("estimates.csv");
    if let Err(e) = plot_estimate_errors(
        &csv,
        &estimates_svg,
        "Pipeline: estimate error inside +-3 sigma",
    ) {
        dimu_runtime::log_line!("warning: no estimate plot: {e:#}");
    }

    let ending = match inputs.ending {
        Ending::Completed => "completed".to_string(),
        Ending::ProcessDied { name, detail } => {
            format!("stopped: process {name} {detail} before the end of the run")
        }
        Ending::Interrupted => "interrupted (Ctrl-C or SIGTERM)".to_string(),
        Ending::Stopped { at_sample } => {
            format!(
                "stopped at sample {at_sample} (Ctrl-C or SIGTERM), as a run until stopped ends"
            )
        }
        Ending::Timeout(what) => format!("stopped: {what}"),
    };
    let verdict = judge(
        &inputs.scenario.verdict,
        inputs.run_samples,
        dimu_runtime::graph::ESTIMATE.name(),
        inputs.deliveries,
        other_findings(inputs, &ending, recorder.as_ref()),
    );
    let success = verdict.verdict == RunVerdict::Completed;
    let deadline_keys: Vec<String> = ProcessId::ALL
        .into_iter()
        .filter(|p| p.spec().has_deadline)
        .filter_map(ProcessId::stage_key)
        .collect();
    let filter_misses = stages
        .iter()
        .filter(|(name, _)| deadline_keys.contains(name))
        .map(|(_, s)| s.deadline_misses)
        .reduce(|a, b| a + b);
    let forensics = super::forensics::analyse(
        inputs.scenario,
        inputs.dir,
        filter_misses.unwrap_or(0),
        inputs.probe,
    );
    let timeline_svg = super::forensics::write(inputs.dir, &forensics);
    let (health, health_lines) = super::health::read(inputs.dir);
    let recorder_fingerprint = recorder
        .as_ref()
        .and_then(|r| r.get("estimate_fingerprint"))
        .and_then(Value::as_u64);
    let estimates_recorded = recorder
        .as_ref()
        .and_then(|r| r.get("estimates"))
        .and_then(Value::as_u64)
        .unwrap_or(0);
    // A stopped run is compared over the samples it made (the offline run's first ones: a
    // sample depends only on those before it); a completed one over the whole run.
    let compared_steps = match inputs.ending {
        Ending::Completed if !inputs.scenario.run.until_stopped() => None,
        _ => Some(estimates_recorded),
    };
    let offline = offline_fingerprint(inputs.scenario, compared_steps);
    // Flight-side losses change what the filter saw; the recorder's own are reported apart.
    let flight_lost: u64 = inputs
        .exits
        .iter()
        .filter(|p| p.id.spec().flight)
        .map(|p| p.last_status.lost)
        .sum();
    let estimates_lost = recorder.as_ref().is_none_or(estimates_incomplete);
    let faults = super::fault_report::outcomes(inputs.dir, inputs.scenario, inputs.restarts)
        .unwrap_or_else(|e| {
            dimu_runtime::log_line!("warning: no fault report: {e:#}");
            Vec::new()
        });
    let injected = !faults.is_empty();
    let dropped = flight_lost > 0 || estimates_lost || !inputs.restarts.is_empty() || injected;
    let identical = recorder_fingerprint == Some(offline.0) && estimates_recorded == offline.1;
    let warnings = warnings(inputs);
    let devices = dimu_runtime::pipeline::setup::read_device_lines(inputs.dir);
    // The report sets the estimates against a truth only when the simulator is the source:
    // on devices there is none (on the fake tree the simulator's feed has one, which stays
    // in recorder_summary.json for the tests; the report shows what a flight can know).
    let truth = recorder.as_ref().is_some_and(truth_known)
        && !inputs.scenario.hardware.sensors_on_hardware();
    let summary = json!({
        "command": "run",
        "faults": faults,
        "ending": ending,
        "success": success,
        "verdict": verdict.verdict,
        "verdict_reasons": {"failures": verdict.failures, "degradations": verdict.degradations},
        "delivery": {"run_samples": inputs.run_samples, "topics": inputs.deliveries, "settings": inputs.scenario.verdict},
        "scenario": {"duration_s": duration_json(&inputs.scenario.run), "sample_rate_hz": inputs.scenario.run.sample_rate_hz, "seed": inputs.scenario.run.seed, "time_scale": inputs.scenario.pipeline.time_scale},
        "filter_deadline_ns": stages.iter().find(|(n, _)| n == "filter_estimate").and_then(|(_, s)| s.deadline_ns),
        "filter_deadline_misses": filter_misses,
        "misses_by_cause": forensics.to_json(),
        "health": health,
        "probe": inputs.probe.map(super::probe::ProbeOutcome::to_json),
        "stages": stages.iter().map(|(n, s)| (n.clone(), serde_json::to_value(s).unwrap_or(Value::Null))).collect::<serde_json::Map<_, _>>(),
        "recorder": recorder,
        "truth": if truth { "simulator" } else { "none" },
        "nis": recorder.as_ref().and_then(|r| r.get("nis")).cloned(),
        "recording_stopped": recording_stopped(recorder.as_ref()),
        "restarts": inputs.restarts,
        "any_sample_dropped": dropped,
        "flight_samples_lost": flight_lost,
        "late_motor_commands": inputs.exits.iter().find(|p| p.id.spec().clock).map_or(0, |p| p.last_status.lost),
        "recorder_messages_lost": recorder.as_ref().map_or(0, recorder_losses),
        "offline_fingerprint": offline.0,
        "identical_to_offline": identical,
        "process_exits": inputs.exits.iter().map(|p| (p.name.to_string(), Value::from(p.exit.clone()))).collect::<serde_json::Map<_, _>>(),
        "processes_left": inputs.exits.iter().filter_map(|p| p.left_at_sample.map(|k| (p.name.to_string(), json!({"at_sample": k, "exit": p.exit})))).collect::<serde_json::Map<_, _>>(),
        "leftover_shared_memory": inputs.leftovers,
        "live_view": inputs.live_view,
        "telemetry": inputs.telemetry,
        "steal_ms_per_core": inputs.steal_ms_per_core.iter().map(|(c, ms)| (c.to_string(), Value::from(*ms))).collect::<serde_json::Map<_, _>>(),
        "warnings": warnings,
        "process_setup": inputs.setup,
        "devices": devices,
        "doctor": inputs.doctor,
        "files": {"dir": inputs.dir, "latency_svg": latency_svg, "estimates_svg": estimates_svg, "forensics_timeline_svg": timeline_svg},
    });
    let mut summary = summary;
    summary["files_not_written"] = json!(unwritten);
    if let Err(e) = write_file(
        &inputs.dir.join("summary.json"),
        &serde_json::to_string_pretty(&summary)?,
    ) {
        unwritten.push(format!("{e:#}"));
        summary["files_not_written"] = json!(unwritten);
    }
    match inputs.output {
        super::Output::Json => {
            println!("{}", serde_json::to_string_pretty(&summary)?);
            return Ok(verdict.verdict);
        }
        super::Output::Silent => return Ok(verdict.verdict),
        super::Output::Text => {}
    }

    println!("{}\n", verdict_line(&ending, &verdict, ended_well));
    print_latency(&stages);
    super::forensics::print(&forensics);
    if let Some(p) = inputs.probe {
        println!(
            "The wake-up probe alongside (SCHED_FIFO 1 on the run's cores) woke later than one \
             period {} times: the bare platform's floor during this run.",
            p.late_by_more_than_one_period()
        );
    }
    println!();
    if let Some(r) = &recorder {
        print!("{}", estimates_text(r, truth));
    } else {
        println!(
            "No recorder summary: the recorder did not finish (see {}).",
            inputs.dir.join("logs/recorder.log").display()
        );
    }
    match (dropped, identical) {
        (false, true) => println!(
            "No sample was dropped; the estimates are bit for bit those of the offline run ({estimates_recorded} estimates, fingerprint {:016x}).",
            offline.0
        ),
        (false, false) => println!(
            "No sample was dropped, yet the estimates DIFFER from the offline run (fingerprint {:016x} vs {:016x} offline).",
            recorder_fingerprint.unwrap_or(0),
            offline.0
        ),
        (true, _) if injected => println!(
            "Faults were injected, so the estimates are not compared with the offline run."
        ),
        (true, _) => println!(
            "{flight_lost} samples were lost or late on the flight side (a late motor command \
             changes the truth), so the estimates are not compared with the offline run."
        ),
    }
    if !inputs.steal_ms_per_core.is_empty() {
        let per_core: Vec<String> = inputs
            .steal_ms_per_core
            .iter()
            .map(|(c, ms)| format!("core {c} {ms:.0} ms"))
            .collect();
        println!(
            "Hypervisor steal during the run: {} (time the machine took from this VM; `dimu jitter` measures the stalls it does not count).",
            per_core.join(", ")
        );
    }
    match inputs.live_view {
        Some(super::live_view::LiveViewOutcome {
            warning: Some(w), ..
        }) => println!("WARNING: live view: {w}."),
        Some(v) => println!("The live view served {} (Foxglove WebSocket).", v.url),
        None => {}
    }
    match inputs.telemetry {
        Some(super::telemetry::TelemetryOutcome {
            warning: Some(w), ..
        }) => println!("WARNING: telemetry: {w}."),
        Some(t) => println!(
            "The telemetry published {} at {} Hz (Zenoh; `dimu ground` shows it).",
            t.keys.join(", "),
            t.rate_hz
        ),
        None => {}
    }
    if let Some(losses) = recorder.as_ref().map(recorder_losses).filter(|n| *n > 0) {
        println!("The recorder lost {losses} messages of its own (off the hot path).");
    }
    let in_earlier_parts = recorder
        .as_ref()
        .map_or(0, |r| sum_over_topics(r, "in_earlier_parts"));
    if in_earlier_parts > 0 {
        println!(
            "The recorder was restarted: the earlier recorders' parts (run.mcap.part<N>, \
             closed where they were cut) hold {in_earlier_parts} messages, not counted as lost."
        );
    }
    if let Some(stopped) = recording_stopped(recorder.as_ref()) {
        println!(
            "The recording STOPPED at sample {} (t = {:.3} s): {}. The flight went on; {} \
             messages after it were counted and not recorded, and the files end whole at \
             the stop.",
            stopped["from_sample"],
            stopped["from_sample"].as_f64().unwrap_or(f64::NAN)
                / inputs.scenario.run.sample_rate_hz,
            stopped["detail"].as_str().unwrap_or("?"),
            stopped["not_recorded"]
        );
    }
    for r in inputs.restarts {
        let resumed = r.resumed_from_sample.map_or(String::new(), |k| {
            format!(", resumed from the estimate of sample {k}")
        });
        println!(
            "Process {} {} at {:.2} s and was restarted at {:.2} s{resumed}.",
            r.process, r.exit, r.detected_s, r.restarted_s
        );
    }
    for p in inputs.exits {
        match p.left_at_sample {
            Some(k) => println!(
                "Process {}: {} at about sample {k}, not restarted; the flight went on without \
                 it{}.",
                p.name,
                p.exit,
                if p.id == ProcessId::Recorder {
                    ": nothing was recorded from then on"
                } else {
                    ""
                }
            ),
            None if p.exit != "exited normally" => println!("Process {}: {}.", p.name, p.exit),
            None => {}
        }
    }
    println!();
    for line in &health_lines {
        println!("{line}");
    }
    if !faults.is_empty() {
        println!(
            "\nFaults (sigma: the worst |estimate - truth| / sigma of the 25 error states as \
             published; recovery: from the fault's end to 100 samples in a row estimated \
             inside 3 sigma):\n{}",
            super::fault_report::render(&faults)
        );
    }
    if !devices.is_empty() {
        println!("\nDevices, as the acquisition set them up:");
        for d in &devices {
            println!("  {d}");
        }
    }
    if !warnings.is_empty() {
        println!("\nWarnings (also in summary.json):");
        for w in &warnings {
            println!("  {w}");
        }
    }
    let findings = doctor_findings(inputs.doctor);
    if !findings.is_empty() {
        println!(
            "This machine, as `dimu doctor` sees it (without its measurements): {}.",
            findings.join(", ")
        );
    }
    for e in &unwritten {
        println!("WARNING: not written: {e}.");
    }
    if inputs.leftovers.is_empty() {
        println!("Nothing of the run is left in /dev/shm.");
    } else {
        println!("Left behind: {:?}", inputs.leftovers);
    }
    println!(
        "Files in {}: summary.json, latency/ (.hgrm, .hlog, .json), latency_percentiles.svg, \
         estimate_errors.svg, run.mcap (Foxglove, `dimu replay`), recorder_log.bin, \
         estimates.csv, sensor_samples.csv, motor_commands.csv, logs/, config/iceoryx2.toml \
         (`iox2` from this folder)",
        inputs.dir.display(),
    );
    Ok(verdict.verdict)
}

/// `(process_stage, summary)` for every latency JSON, in a stable order.
fn read_stages(dir: &Path) -> Vec<(String, StageSummary)> {
    let mut stages: Vec<(String, StageSummary)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .filter_map(|e| {
            let name = e.path().file_stem()?.to_string_lossy().into_owned();
            match read_summary(e.path()) {
                Ok(s) => Some((name, s)),
                Err(err) => {
                    dimu_runtime::log_line!("warning: {err}");
                    None
                }
            }
        })
        .collect();
    // In the order data flows: the start order reversed.
    let order: Vec<&str> = ProcessId::ALL.iter().rev().map(|p| p.name()).collect();
    stages.sort_by_key(|(n, _)| {
        order
            .iter()
            .position(|o| n.starts_with(o))
            .unwrap_or(order.len())
    });
    stages
}

fn read_recorder_summary(dir: &Path) -> Option<Value> {
    let text = std::fs::read_to_string(dir.join("recorder_summary.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// Whether the recorder missed any estimate (then the fingerprint cannot be compared).
fn estimates_incomplete(r: &Value) -> bool {
    let estimate = &r["topics"]["estimate"];
    let lost = estimate["lost"].as_u64().unwrap_or(1);
    lost + estimate["dropped"].as_u64().unwrap_or(1) > 0
}

/// The recorder's `recording_stopped` (from which sample, why), with the messages it counted
/// and did not record, all topics; `None` if the recording went to the end.
fn recording_stopped(r: Option<&Value>) -> Option<Value> {
    let r = r?;
    let mut stopped = r.get("recording_stopped").filter(|v| !v.is_null())?.clone();
    stopped["not_recorded"] = Value::from(sum_over_topics(r, "not_recorded"));
    Some(stopped)
}

/// Messages the recorder lost or dropped, all topics (off the hot path).
fn recorder_losses(r: &Value) -> u64 {
    sum_over_topics(r, "lost") + sum_over_topics(r, "dropped")
}

/// The recorder summary's `field` summed over its topics (0 where absent).
fn sum_over_topics(r: &Value, field: &str) -> u64 {
    r["topics"]
        .as_object()
        .map_or(0, |t| t.values().filter_map(|v| v[field].as_u64()).sum())
}

/// `run.duration_s` as the scenario writes it: seconds, or `"until_stopped"`.
fn duration_json(run: &dimu_core::scenario::RunConfig) -> Value {
    if run.until_stopped() {
        Value::from(dimu_core::scenario::RunConfig::UNTIL_STOPPED)
    } else {
        Value::from(run.duration_s)
    }
}

/// The fingerprint and count of the offline run's estimates (one per sample), over its
/// first `steps` samples if given (a run until stopped: always given).
fn offline_fingerprint(scenario: &Scenario, steps: Option<u64>) -> (u64, u64) {
    let steps = steps.unwrap_or(u64::MAX);
    let mut run = OfflineRun::new(scenario);
    let mut fingerprint = FINGERPRINT_SEED;
    let mut count = 0;
    while count < steps
        && let Some(step) = run.next_step()
    {
        fingerprint = chain_fingerprint(fingerprint, step.filter.state().as_slice());
        count += 1;
    }
    (fingerprint, count)
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

fn print_latency(stages: &[(String, StageSummary)]) {
    let mut rows = vec![
        [
            "stage",
            "metric",
            "p50 us",
            "p99 us",
            "p99.9 us",
            "p99.99 us",
            "max us",
            "deadline misses",
        ]
        .map(String::from)
        .to_vec(),
    ];
    for (name, s) in stages {
        for (metric, m) in [
            ("input wait", &s.input_wait),
            ("work", &s.work),
            ("end to end", &s.end_to_end),
        ] {
            if m.count == 0 {
                continue;
            }
            let misses = if metric == "end to end" {
                s.deadline_ns.map_or("-".into(), |d| {
                    format!("{} (deadline {} us)", s.deadline_misses, us(d))
                })
            } else {
                String::new()
            };
            rows.push(vec![
                name.clone(),
                metric.into(),
                us(m.p50_ns),
                us(m.p99_ns),
                us(m.p999_ns),
                us(m.p9999_ns),
                us(m.exact_max_ns),
                misses,
            ]);
        }
    }
    println!("Latency per process and stage (end to end: sample time to publish):");
    print!("{}", table(&rows));
    println!();
}

/// Whether the recorder had a truth to set the final estimates against (the simulator
/// published one).
fn truth_known(r: &Value) -> bool {
    r.get("final_states")
        .and_then(Value::as_object)
        .is_some_and(|states| states.values().any(|v| v["truth"].is_number()))
}

/// The final estimates: against the truth where there is one; otherwise each state's
/// estimate with its sigma, and the mean NIS over the run against its band, which is what a
/// flight on real devices can know of the filter.
fn estimates_text(r: &Value, truth: bool) -> String {
    let mut text = String::new();
    if let Some(states) = r.get("final_states").and_then(Value::as_object) {
        let header: &[&str] = if truth {
            &["state", "estimate", "truth", "3 sigma", "inside"]
        } else {
            &["state", "estimate", "sigma", "3 sigma"]
        };
        let mut rows = vec![header.iter().map(|h| h.to_string()).collect::<Vec<_>>()];
        for (name, v) in states {
            let get = |k: &str| v.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
            let (e, t, s) = (get("estimate"), get("truth"), get("sigma"));
            if name.starts_with("phi_") {
                continue;
            }
            rows.push(if truth {
                let inside = if (e - t).abs() <= 3.0 * s {
                    "yes"
                } else {
                    "NO"
                };
                vec![name.clone(), num(e), num(t), num(3.0 * s), inside.into()]
            } else {
                vec![name.clone(), num(e), num(s), num(3.0 * s)]
            });
        }
        text += if truth {
            "Final estimates against the truth:\n"
        } else {
            "Final estimates (no truth: the devices are real; each state's estimate and its sigma as the filter knows them):\n"
        };
        text += &table(&rows);
    }
    if let Some(nis) = r.get("nis").filter(|n| n.is_object()) {
        let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
        text += &format!(
            "\nMean NIS over the run: {:.3} over {} samples; a consistent filter's mean lies in {:.3}..{:.3} (95 %): {}.\n",
            f(&nis["mean"]),
            nis["samples"],
            f(&nis["band_95"][0]),
            f(&nis["band_95"][1]),
            if nis["inside"] == true {
                "inside"
            } else {
                "OUTSIDE"
            }
        );
    }
    let get = |k: &str| r.get(k).and_then(Value::as_f64);
    match (
        get("attitude_error_compensated_mrad"),
        get("attitude_error_raw_mrad"),
    ) {
        (Some(c), Some(raw)) => {
            text += &format!(
                "\nAttitude error at the end: {c:.4} mrad compensated, {raw:.4} mrad raw.\n"
            );
        }
        _ if !truth => {
            text += "\nNo attitude error: it needs a truth; the attitude itself is in run.mcap (/tf, /raw/attitude).\n";
        }
        _ => {}
    }
    text
}

/// End-to-end percentile curves of every stage, from the `.hgrm` files.
fn plot_latency(dir: &Path, stages: &[(String, StageSummary)]) -> Result<PathBuf> {
    let mut curves: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
    for (name, _) in stages {
        let path = dir.join("latency").join(format!("{name}_end_to_end.hgrm"));
        let Ok(text) = std::fs::read_to_string(&path) else {
            continue;
        };
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for line in text.lines().filter(|l| !l.trim_start().starts_with('#')) {
            let cols: Vec<f64> = line
                .split_whitespace()
                .filter_map(|c| c.parse().ok())
                .collect();
            if cols.len() == 4 && cols[1] < 1.0 {
                x.push(-(1.0 - cols[1]).log10());
                y.push(cols[0]);
            }
        }
        curves.push((name.clone(), x, y));
    }
    let series: Vec<Series> = curves
        .iter()
        .map(|(n, x, y)| Series { name: n, x, y })
        .collect();
    let path = dir.join("latency_percentiles.svg");
    lines(
        &path,
        "End-to-end latency percentiles (x: number of nines, 1 = p90, 4 = p99.99)",
        "percentile [nines]",
        "latency [us]",
        &series,
        None,
        true,
    )
    .with_context(|| format!("plotting {}", path.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn recorder(truth: Option<f64>) -> Value {
        json!({
            "final_states": {
                "bias_a_x_deg_h": {"estimate": 10.0, "sigma": 2.0, "truth": truth},
                "phi_a": {"estimate": 0.1, "sigma": 0.0, "truth": truth},
            },
            "nis": {"mean": 3.01, "samples": 1000, "band_95": [2.85, 3.16], "inside": true},
        })
    }

    #[test]
    fn without_a_truth_the_report_shows_sigmas_and_the_nis_instead() {
        let text = estimates_text(&recorder(None), false);
        assert!(
            !text.contains("truth\n") && !text.contains(" truth "),
            "{text}"
        );
        assert!(text.contains("no truth"), "{text}");
        assert!(
            text.contains("bias_a_x_deg_h") && text.contains("2.0000"),
            "{text}"
        );
        assert!(
            text.contains("Mean NIS over the run: 3.010 over 1000 samples"),
            "{text}"
        );
        assert!(text.contains("inside"), "{text}");
        assert!(text.contains("No attitude error"), "{text}");
        assert!(!text.contains("phi_a"), "{text}");
    }

    #[test]
    fn with_a_truth_the_estimates_are_set_against_it() {
        let text = estimates_text(&recorder(Some(11.0)), true);
        assert!(text.contains("Final estimates against the truth"), "{text}");
        assert!(text.contains("11.0000") && text.contains("yes"), "{text}");
        assert!(!text.contains("No attitude error"), "{text}");
    }
}
