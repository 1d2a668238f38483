//! Fault tests: the real `dimu run`, one fault per run, for every fault kind. Topic kinds are
//! injected into `sensor_sample` (at the acquisition, its publisher), process kinds into the
//! `filter` process, both from 5 s of sample time for 1 s. Each run must complete, the fault
//! must be detected (except a hog, see its test), nothing the filter refused may reach its
//! state, and the estimates must return inside their envelope after the fault.
//!
//! 12 s of the scenario at five times real time: about 3 s of wall-clock time per run.

use dimu_core::scenario::Scenario;
use dimu_core::state::STATE_COUNT;
use dimu_integration_tests::*;
use dimu_recording::{Record, read_log};
use dimu_runtime::faults::{FaultKind, FaultSpec};
use dimu_runtime::graph::{ProcessId, TopicId};
use dimu_runtime::messages::{EstimateMsg, flags};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

const LIMIT: Duration = Duration::from_secs(120);

const FAULT_START_S: f64 = 5.0;
const FAULT_DURATION_S: f64 = 1.0;

/// Every process but `sim` is restarted if it fails: the sim is the run's clock and truth.
/// The faults silence topics on purpose (a second of fault, its detection, a restart at
/// five times real time): these tests judge detection, response and recovery, so the
/// run's verdict allows the silence ([`dimu_core::verdict`]).
const OVERRIDES: [&str; 9] = [
    "verdict.max_silence_s=30",
    "verdict.min_estimate_share=0.5",
    "run.duration_s=12",
    "pipeline.time_scale=5",
    "pipeline.filter.restart=on-failure",
    "pipeline.attitude.restart=on-failure",
    "pipeline.motor.restart=on-failure",
    "pipeline.acquisition.restart=on-failure",
    "pipeline.recorder.restart=on-failure",
];

/// The pipeline pins its processes to cores 0 and 1: one run at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn exclusive() -> MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The last `max` characters of a process's output, for failure messages.
fn tail(bytes: &[u8], max: usize) -> String {
    let text = String::from_utf8_lossy(bytes);
    let start = text.len().saturating_sub(max);
    let start = (start..text.len())
        .find(|&i| text.is_char_boundary(i))
        .unwrap_or(text.len());
    text[start..].to_string()
}

/// Runs the scenario with `fault` as its one `[[fault]]`; returns the run's folder and its
/// `summary.json`. Asserts that the run exited 0 and completed (every test here needs that;
/// only a crash of `sim` may end a run early, and it is not tested).
fn run_with_fault(test: &str, fault: FaultSpec) -> (PathBuf, Value) {
    fault.validate().expect("a valid fault spec");
    let dir = fresh_dir(test);
    let overrides: Vec<String> = OVERRIDES.iter().map(|s| s.to_string()).collect();
    let mut scenario = Scenario::load(None, &overrides).expect("valid test scenario");
    scenario.schedule(fault.clone());
    let path = dir.join("scenario.toml");
    std::fs::write(&path, scenario.to_toml_string()).expect("writing the scenario");
    let out = dir.join("run");
    let started = std::time::Instant::now();
    let output = wait_with_limit(start_run(&path, &out), LIMIT);
    eprintln!(
        "{test}: {} {} ran {:.1} s, files in {}",
        fault.target(),
        fault.kind.name(),
        started.elapsed().as_secs_f64(),
        out.display()
    );
    let summary_path = out.join("summary.json");
    assert!(
        summary_path.exists(),
        "{} {}: no summary.json; dimu run exited {}, stderr:\n{}",
        fault.target(),
        fault.kind.name(),
        output.status,
        tail(&output.stderr, 4000)
    );
    let summary = read_json(&summary_path);
    assert!(
        output.status.success() && summary["ending"] == "completed",
        "{} {}: the run must complete and exit 0; it exited {} with ending {}, process exits \
         {}, fault outcome {}; stderr:\n{}",
        fault.target(),
        fault.kind.name(),
        output.status,
        summary["ending"],
        summary["process_exits"],
        summary["faults"],
        tail(&output.stderr, 4000)
    );
    // Whatever the fault did, what a viewer reads keeps to Foxglove's published schemas
    // (issue 27: every fault's recording, checked by an independent reader).
    if let Some(check) = independent_mcap_check(&out.join("run.mcap")) {
        assert_eq!(
            check["schema_invalid"],
            serde_json::json!({}),
            "{} {}: {check}",
            fault.target(),
            fault.kind.name()
        );
    }
    (out, summary)
}

/// The run's one fault outcome, checked to be the fault that was asked for.
fn outcome<'a>(summary: &'a Value, kind: FaultKind, target: &str) -> &'a Value {
    let faults = summary["faults"]
        .as_array()
        .unwrap_or_else(|| panic!("summary.json has no \"faults\" array: {summary}"));
    assert_eq!(
        faults.len(),
        1,
        "one fault was scheduled, the summary has {}: {}",
        faults.len(),
        summary["faults"]
    );
    let outcome = &faults[0];
    assert_eq!(outcome["kind"], kind.name(), "the fault's kind: {outcome}");
    assert_eq!(outcome["target"], target, "the fault's target: {outcome}");
    assert!(
        outcome["injected_s"].is_number(),
        "{target} {}: the fault was never injected: {outcome:#}",
        kind.name()
    );
    outcome
}

fn assert_detected(outcome: &Value) {
    assert!(
        !outcome["detected_by"].is_null(),
        "{} {}: injected at {} s, cleared at {} s, but nothing detected it (detections {}, \
         response {}): {outcome:#}",
        outcome["target"],
        outcome["kind"],
        outcome["injected_s"],
        outcome["cleared_s"],
        outcome["detections"],
        outcome["response"]
    );
}

fn assert_recovered(outcome: &Value) {
    assert!(
        !outcome["recovery_s"].is_null(),
        "{} {}: the estimates never returned inside their {:.2} sigma envelope after the \
         fault ended at {} s (worst sigma ratio after it {}, at the end {}; {} samples lost; \
         response {}): {outcome:#}",
        outcome["target"],
        outcome["kind"],
        outcome["envelope_sigmas"].as_f64().unwrap_or(f64::NAN),
        outcome["cleared_s"],
        outcome["after"]["worst_sigma_ratio"],
        outcome["at_end"]["worst_sigma_ratio"],
        outcome["samples_lost"],
        outcome["response"]
    );
}

/// Whether every filter step from `previous` to `e` was a refusal (by the filter's step
/// counters, which every published estimate carries): then no step between them may have
/// changed the error states, whether or not the recorder logged the estimates in between.
fn only_refusals_between(previous: &EstimateMsg, e: &EstimateMsg) -> bool {
    (e.updated, e.gated, e.reanchored) == (previous.updated, previous.gated, previous.reanchored)
        && e.refused > previous.refused
}

/// Nothing refused reaches the filter state: every estimate flagged REFUSED has error states
/// (indices 2.. of the state) bit-identical to the estimate published just before it.
///
/// "Just before" is in publication order, which is the order of the recorder's log (one
/// publisher, one subscriber, FIFO), not sample-index order: under `reorder` the filter sees
/// sample i+1 before i, and the estimate of a refused sample i carries the state after i+1.
/// The recorder may lose estimates when it falls behind; a refused estimate is compared with
/// the previous logged one if the step counters show that only refusals came in between, and
/// the check fails if it cannot be made. Returns how many refused estimates were checked.
fn assert_refusals_leave_the_state(out: &Path, what: &str) -> usize {
    let log_path = out.join("recorder_log.bin");
    let log = read_log(&log_path);
    assert!(
        log.error.is_none(),
        "{what}: reading {}: {:?}",
        log_path.display(),
        log.error
    );
    let estimates: Vec<&EstimateMsg> = log
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Estimate(e) => Some(&**e),
            _ => None,
        })
        .collect();
    assert!(!estimates.is_empty(), "{what}: no estimates in the log");
    let mut checked = 0;
    let mut changed = Vec::new();
    let mut unpaired = Vec::new();
    for pair in estimates.windows(2) {
        let (previous, e) = (pair[0], pair[1]);
        if e.flags & flags::REFUSED == 0 {
            continue;
        }
        if !only_refusals_between(previous, e) {
            unpaired.push((e.sample_index, previous.sample_index));
            continue;
        }
        checked += 1;
        let differs: Vec<usize> = (2..STATE_COUNT)
            .filter(|&i| e.state[i].to_bits() != previous.state[i].to_bits())
            .collect();
        if !differs.is_empty() {
            changed.push((e.sample_index, previous.sample_index, differs));
        }
    }
    if estimates[0].flags & flags::REFUSED != 0 {
        unpaired.push((estimates[0].sample_index, u64::MAX));
    }
    assert!(
        changed.is_empty(),
        "{what}: {} of {checked} refused estimates changed the error states; first (sample, \
         previous sample, states that differ): {:?}",
        changed.len(),
        &changed[..changed.len().min(5)]
    );
    assert!(
        unpaired.is_empty(),
        "{what}: {} refused estimates cannot be checked: the recorder lost the estimate \
         published before each, and a filter update came in between; first (sample, previous \
         logged sample): {:?}",
        unpaired.len(),
        &unpaired[..unpaired.len().min(5)]
    );
    checked
}

/// A topic fault on `sensor_sample`: completed, detected, refusals harmless, recovered.
fn topic_fault(kind: FaultKind) {
    let _one = exclusive();
    let fault = FaultSpec::on_topic(TopicId::SensorSample, kind, FAULT_START_S, FAULT_DURATION_S);
    let target = fault.target();
    let (out, summary) = run_with_fault(&format!("sensor_sample-{}", kind.name()), fault);
    let outcome = outcome(&summary, kind, &target);
    eprintln!("outcome: {outcome}");
    assert_detected(outcome);
    let checked = assert_refusals_leave_the_state(&out, &format!("{target} {}", kind.name()));
    eprintln!("{checked} refused estimates checked against their predecessors");
    assert_recovered(outcome);
}

/// A process fault on `filter`: completed, detected (unless `detection` is false),
/// recovered.
fn filter_fault(kind: FaultKind, detection: bool) -> (PathBuf, Value) {
    let _one = exclusive();
    let fault = FaultSpec::on_process(ProcessId::Filter, kind, FAULT_START_S, FAULT_DURATION_S);
    let target = fault.target();
    let (out, summary) = run_with_fault(&format!("filter-{}", kind.name()), fault);
    let outcome = outcome(&summary, kind, &target).clone();
    eprintln!("outcome: {outcome}");
    if detection {
        assert_detected(&outcome);
    }
    assert_recovered(&outcome);
    (out, summary)
}

#[test]
fn sensor_sample_off() {
    topic_fault(FaultKind::Off);
}

#[test]
fn sensor_sample_stuck() {
    topic_fault(FaultKind::Stuck);
}

#[test]
fn sensor_sample_garbage() {
    topic_fault(FaultKind::Garbage);
}

#[test]
fn sensor_sample_wrong() {
    topic_fault(FaultKind::Wrong);
}

#[test]
fn sensor_sample_slow() {
    topic_fault(FaultKind::Slow);
}

#[test]
fn sensor_sample_delayed() {
    topic_fault(FaultKind::Delayed);
}

#[test]
fn sensor_sample_intermittent() {
    topic_fault(FaultKind::Intermittent);
}

#[test]
fn sensor_sample_time_backward() {
    topic_fault(FaultKind::TimeBackward);
}

#[test]
fn sensor_sample_time_forward() {
    topic_fault(FaultKind::TimeForward);
}

#[test]
fn sensor_sample_reorder() {
    topic_fault(FaultKind::Reorder);
}

#[test]
fn filter_crash() {
    let (_, summary) = filter_fault(FaultKind::Crash, true);
    assert!(
        summary["faults"][0]["response"]
            .as_str()
            .is_some_and(|r| r.contains("filter restarted")),
        "a crashed filter is restarted (restart = on-failure): {}",
        summary["faults"][0]
    );
}

#[test]
fn filter_hang() {
    filter_fault(FaultKind::Hang, true);
}

/// A busy thread on the filter's core: the filter runs SCHED_FIFO above it and may not be
/// delayed at all, so nothing need detect it; the run must still complete and the estimates
/// be inside their envelope after it.
#[test]
fn filter_hog() {
    filter_fault(FaultKind::Hog, false);
}

#[test]
fn filter_slow_loop() {
    filter_fault(FaultKind::SlowLoop, true);
}

/// Issue 27: garbled attitudes (NaN, non-unit quaternions) never reach a viewer as a
/// rotation. Every `/tf` and `/log` message of the recording keeps to Foxglove's published
/// schema (checked by the `jsonschema` package), the garbled frames were left out, and the
/// log says so.
#[test]
fn garbled_attitudes_keep_the_view_to_foxglove_schemas() {
    let _one = exclusive();
    let fault = FaultSpec::on_topic(
        TopicId::Attitude,
        FaultKind::Garbage,
        FAULT_START_S,
        FAULT_DURATION_S,
    );
    let target = fault.target();
    let (out, summary) = run_with_fault("attitude-garbage", fault);
    outcome(&summary, FaultKind::Garbage, &target);
    // `run_with_fault` checked the schemas; here what the view left out and said.
    let Some(check) = independent_mcap_check(&out.join("run.mcap")) else {
        return;
    };
    let valid = |topic: &str| check["schema_valid"][topic].as_u64().unwrap_or(0);
    // The log says that frames were left out, whatever else the run flagged.
    assert!(valid("/tf") > 0 && valid("/log") > 0, "{check}");
    let frames = |child: &str| check["frames"][child].as_u64().unwrap_or(0);
    assert!(
        frames("body") > 0 && frames("body") < frames("body_truth"),
        "the garbled attitudes' frames are left out, the others drawn: {check}"
    );
}

/// Every kind has its test above: a kind added to the library needs one here too.
#[test]
fn every_kind_is_tested() {
    let tested = [
        "off",
        "stuck",
        "garbage",
        "wrong",
        "slow",
        "delayed",
        "intermittent",
        "time_backward",
        "time_forward",
        "reorder",
        "crash",
        "hang",
        "hog",
        "slow_loop",
    ];
    let kinds: Vec<&str> = FaultKind::TOPIC_KINDS
        .into_iter()
        .chain(FaultKind::PROCESS_KINDS)
        .map(FaultKind::name)
        .collect();
    assert_eq!(kinds, tested, "fault kinds without a test here");
}
