//! Cross-process tests: the real `dimu run` with every process as its own OS process, on a
//! short scenario sped up. Each run has its own service prefix and iceoryx2 file prefix
//! (the launcher makes them from its pid and the time), so tests may run in parallel.

use dimu_integration_tests::*;
use serde_json::Value;
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

const LIMIT: Duration = Duration::from_secs(120);

/// 10 s of the paper's scenario at 1 kHz, twice as fast as real time (this 2-core machine
/// sustains about four times with six processes and the recorder, without late commands).
/// In lockstep the run is paced by completion, so no run is spoilt by this shared machine.
const SHORT_RUN: [&str; 3] = [
    "run.duration_s=10",
    "pipeline.time_scale=2",
    "pipeline.lockstep=true",
];

/// The pipeline tests share two cores; run them one at a time so that none of them sees
/// another's load (the twin test runs its two pipelines at once on purpose).
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn exclusive() -> MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn run_to_end(test: &str, extra: &[&str]) -> (std::path::PathBuf, Value, std::process::Output) {
    let dir = fresh_dir(test);
    let mut overrides: Vec<&str> = SHORT_RUN.to_vec();
    overrides.extend_from_slice(extra);
    let (scenario, _) = write_scenario(&dir, &overrides);
    let out = dir.join("run");
    let output = wait_with_limit(start_run(&scenario, &out), LIMIT);
    let summary = read_json(&out.join("summary.json"));
    (out, summary, output)
}

/// Starts a 50 s run at five times real time and returns once it has run for 2 s.
fn start_long_run(test: &str) -> (std::process::Child, std::path::PathBuf) {
    start_run_with(test, &["run.duration_s=50", "pipeline.time_scale=5"])
}

/// Starts a run of `overrides` and returns once it has run for 2 s.
fn start_run_with(test: &str, overrides: &[&str]) -> (std::process::Child, std::path::PathBuf) {
    let dir = fresh_dir(test);
    let (scenario, _) = write_scenario(&dir, overrides);
    let out = dir.join("run");
    let child = start_run(&scenario, &out);
    assert!(
        wait_for_file(&out.join("processes.json"), Duration::from_secs(30)),
        "the run did not start"
    );
    std::thread::sleep(Duration::from_secs(2));
    (child, out)
}

/// The attitude integrated with the compensated rate ends closer to the truth than the raw.
fn assert_compensation_helps(summary: &Value) {
    let error = |key: &str| summary["recorder"][key].as_f64().expect(key);
    let compensated = error("attitude_error_compensated_mrad");
    let raw = error("attitude_error_raw_mrad");
    assert!(
        compensated < raw,
        "attitude error {compensated} mrad compensated, {raw} raw"
    );
}

/// No folder or file of the run that users other than its owner and group may read, write
/// or enter.
fn nothing_for_others(dir: &std::path::Path) {
    use std::os::unix::fs::PermissionsExt;
    for entry in std::fs::read_dir(dir).expect("the run folder") {
        let entry = entry.unwrap();
        let meta = entry.metadata().unwrap();
        let mode = meta.permissions().mode() & 0o777;
        assert_eq!(mode & 0o007, 0, "{} is {mode:o}", entry.path().display());
        assert_eq!(
            mode & 0o020,
            0,
            "{} is {mode:o}: group may write",
            entry.path().display()
        );
        if meta.is_dir() {
            nothing_for_others(&entry.path());
        }
    }
}

fn no_leftovers(out: &std::path::Path, summary: &Value) {
    assert_eq!(
        summary["leftover_shared_memory"],
        Value::Array(vec![]),
        "run files left in /dev/shm"
    );
    for (name, pid) in process_pids(out) {
        assert!(
            !process_alive(pid),
            "process {name} (pid {pid}) is still running"
        );
    }
}

#[test]
fn short_run_matches_the_offline_run_bit_for_bit() {
    let _one = exclusive();
    // Lockstep is paced by completion: however loaded this shared machine is, nothing is
    // late or dropped, so one attempt must do.
    let (out, summary, output) = run_to_end("bitwise", &[]);
    assert!(
        output.status.success(),
        "dimu run failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert_eq!(summary["ending"], "completed");
    // The platform's share: the steal of every core of this machine during the run.
    let steal = summary["steal_ms_per_core"]
        .as_object()
        .expect("steal per core");
    assert_eq!(
        steal.len(),
        std::thread::available_parallelism().unwrap().get()
    );
    assert!(
        steal
            .values()
            .all(|ms| ms.as_f64().is_some_and(|v| v >= 0.0))
    );
    assert_eq!(
        summary["any_sample_dropped"], false,
        "this test needs a run without drops: {summary}"
    );
    assert_eq!(
        summary["identical_to_offline"], true,
        "estimates differ from the offline run"
    );
    assert_eq!(summary["recorder"]["estimates"].as_u64(), Some(10_001));
    assert_eq!(summary["truth"], "simulator");
    nothing_for_others(&out);
    assert_eq!(summary["nis"]["samples"], 10_001, "{}", summary["nis"]);
    // Converges like the offline run: every error estimate inside its 3 sigma at the end.
    let states = summary["recorder"]["final_states"]
        .as_object()
        .expect("final states");
    assert_eq!(states.len(), 27);
    for (name, v) in states {
        let (e, t, s) = (
            v["estimate"].as_f64().unwrap(),
            v["truth"].as_f64().unwrap(),
            v["sigma"].as_f64().unwrap(),
        );
        assert!(
            (e - t).abs() <= 3.0 * s,
            "{name}: estimate {e}, truth {t}, sigma {s}"
        );
    }
    assert_compensation_helps(&summary);
    // A clean run: the filter's health record is there, and holds no event.
    assert_eq!(summary["health"]["recorded"], true, "{}", summary["health"]);
    assert_eq!(summary["health"]["spare"], true);
    assert_eq!(summary["health"]["events"], Value::Array(vec![]));
    // Deadline misses are reported (the default real-time run is where they must be zero).
    assert!(summary["filter_deadline_misses"].is_u64());
    for file in [
        "latency/filter_estimate_end_to_end.hgrm",
        "latency/filter_estimate_end_to_end.hlog",
        "latency/filter_estimate.json",
        "recorder_log.bin",
        "estimates.csv",
        "latency_percentiles.svg",
    ] {
        assert!(out.join(file).exists(), "{file} missing");
    }
    no_leftovers(&out, &summary);
}

/// The asynchronous devices (each on its own clock, stamped with jitter, late, some lost)
/// go through the same alignment in the acquisition process as offline: in lockstep the
/// estimates are the offline run's bit for bit.
#[test]
fn an_asynchronous_run_matches_the_offline_run_bit_for_bit() {
    let _one = exclusive();
    // Lockstep: one attempt, however loaded the machine (nothing is dropped or late).
    let (out, summary, scenario) = {
        let dir = fresh_dir("async_bitwise");
        let (scenario_file, scenario) =
            write_scenario_from(Some(&shipped_scenario("async.toml")), &dir, &SHORT_RUN);
        let out = dir.join("run");
        let output = wait_with_limit(start_run(&scenario_file, &out), LIMIT);
        assert!(
            output.status.success(),
            "dimu run failed: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        let summary = read_json(&out.join("summary.json"));
        (out, summary, scenario)
    };
    assert_eq!(summary["ending"], "completed");
    assert_eq!(
        summary["identical_to_offline"], true,
        "estimates differ from the offline run: {summary}"
    );
    assert_eq!(summary["recorder"]["estimates"].as_u64(), Some(10_001));
    assert_compensation_helps(&summary);
    // The scenario's 0.1 % losses flag samples, and the acquisition says so in the fault
    // report.
    let faults = read_json(&out.join("faults.json"));
    let missing = faults["events"]
        .as_array()
        .expect("fault events")
        .iter()
        .filter(|e| e["by"] == "acquisition" && e["what"] == "device_missing")
        .count();
    assert!(missing > 0, "no device_missing in {faults}");
    // The attitude too: the pipeline bridges the samples whose IMU B parts were lost with
    // IMU A, as the offline run does (dimu_core::attitude_stepper), and ends where it ends.
    let mut offline = dimu_core::offline::OfflineRun::new(&scenario);
    let (mut offline_mrad, mut without_b) = (f64::NAN, 0);
    while let Some(step) = offline.next_step() {
        offline_mrad = step.attitude.compensated_error_rad * 1e3;
        without_b += u32::from(!step.aligned.usable_for_attitude());
    }
    assert!(without_b > 0, "no sample lost IMU B's parts");
    let pipeline_mrad = summary["recorder"]["attitude_error_compensated_mrad"]
        .as_f64()
        .expect("attitude error");
    assert!(
        (pipeline_mrad - offline_mrad).abs() <= 1e-9 * offline_mrad,
        "attitude error {pipeline_mrad} mrad in the pipeline, {offline_mrad} offline \
         ({without_b} samples without IMU B)"
    );
    no_leftovers(&out, &summary);
}

/// IMU B stuck for 2 s from 3 s: the filter's spare logic takes it out and back in, and the
/// run's report has both events (`summary.json` `"health"`, from the filter's
/// `health.json`), with their times and what was found.
#[test]
fn the_filter_s_health_events_reach_the_run_report() {
    use dimu_core::devices::faults::{DeviceFaultKind, DeviceFaultSpec, FaultedPart};
    let _one = exclusive();
    let dir = fresh_dir("health_events");
    let overrides: Vec<String> = SHORT_RUN.iter().map(|s| s.to_string()).collect();
    let mut scenario = dimu_core::scenario::Scenario::load(None, &overrides).unwrap();
    let stuck = DeviceFaultSpec::new(FaultedPart::ImuB, DeviceFaultKind::Stuck, 3.0, 2.0);
    scenario.schedule(stuck.clone());
    let path = dir.join("scenario.toml");
    std::fs::write(&path, scenario.to_toml_string()).expect("writing the scenario");
    let out = dir.join("run");
    let output = wait_with_limit(start_run(&path, &out), LIMIT);
    assert!(
        output.status.success(),
        "dimu run failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(out.join("health.json").exists(), "no health.json");
    let summary = read_json(&out.join("summary.json"));
    let health = &summary["health"];
    assert_eq!(health["recorded"], true, "{health}");
    assert_eq!(health["beyond_capacity"], 0, "{health}");
    let events = health["events"].as_array().expect("health events");
    let seen: Vec<(&str, &str)> = events
        .iter()
        .map(|e| (e["unit"].as_str().unwrap(), e["kind"].as_str().unwrap()))
        .collect();
    assert_eq!(seen, [("imu_b", "out"), ("imu_b", "back")], "{health}");
    let time = |i: usize| events[i]["time_s"].as_f64().unwrap();
    assert!((3.0..3.01).contains(&time(0)), "{health}");
    assert!((5.0..5.5).contains(&time(1)), "{health}");
    assert!(
        events[0]["what"]
            .as_str()
            .is_some_and(|w| w.starts_with("imu_b out: imu_b stuck")),
        "{health}"
    );
    no_leftovers(&out, &summary);
}

#[test]
fn sigterm_mid_run_shuts_down_cleanly_and_keeps_the_record() {
    let _one = exclusive();
    let (child, out) = start_long_run("sigterm");
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let output = wait_with_limit(child, Duration::from_secs(30));
    assert!(
        !output.status.success(),
        "an interrupted run reports failure"
    );
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["ending"], "interrupted (Ctrl-C or SIGTERM)");
    let recorded = summary["recorder"]["estimates"].as_u64().unwrap_or(0);
    assert!(
        recorded > 1000,
        "the recorder kept only {recorded} estimates"
    );
    assert!(out.join("recorder_log.bin").exists());
    assert_every_topic_ended(&summary);
    no_leftovers(&out, &summary);
}

/// Every topic's last message, flagged the end of the run, reached the recorder, and every
/// topic has as many messages as the estimates, counting those the recorder saw go by
/// unrecorded (lost to its queue or dropped: a real-time run on a stalled machine loses
/// some): the run ended on one sample.
fn assert_every_topic_ended(summary: &Value) {
    let topics = summary["recorder"]["topics"].as_object().expect("topics");
    let seen = |t: &Value| {
        ["recorded", "lost", "dropped"]
            .iter()
            .map(|k| t[*k].as_u64().unwrap_or(0))
            .sum::<u64>()
    };
    let estimates = seen(&topics["estimate"]);
    for (name, t) in topics {
        assert_eq!(t["end_of_run"], true, "{name}: {t}");
        assert_eq!(seen(t), estimates, "{name}: {t}");
    }
}

/// A run with no end of its own (a flight) runs until SIGTERM, then ends on its next sample
/// as a timed run does: exit 0, success, the whole report, every topic's end recorded, and
/// in lockstep bit for bit the offline run over the samples it made.
#[test]
fn a_run_until_stopped_ends_well_on_sigterm() {
    let _one = exclusive();
    let (child, out) = start_run_with(
        "until-stopped",
        &[
            "run.duration_s=until_stopped",
            "pipeline.lockstep=true",
            "pipeline.time_scale=5",
        ],
    );
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let output = wait_with_limit(child, Duration::from_secs(60));
    let summary = read_json(&out.join("summary.json"));
    assert!(
        output.status.success(),
        "a run until stopped, stopped, succeeds: {}",
        summary["ending"]
    );
    assert_eq!(summary["success"], true);
    assert!(
        summary["ending"]
            .as_str()
            .is_some_and(|e| e.starts_with("stopped at sample")),
        "{}",
        summary["ending"]
    );
    assert_eq!(summary["scenario"]["duration_s"], "until_stopped");
    let recorded = summary["recorder"]["estimates"].as_u64().unwrap_or(0);
    assert!(recorded > 1000, "only {recorded} estimates before the stop");
    assert_every_topic_ended(&summary);
    assert_eq!(
        summary["identical_to_offline"], true,
        "{}",
        summary["offline_fingerprint"]
    );
    no_leftovers(&out, &summary);
}

/// What a flight needs whatever became of its recording: completed, not failed (a recorder
/// that left makes it degraded), every sample through the filter.
fn assert_flight_complete(summary: &Value, samples: u64) {
    let failures = &summary["verdict_reasons"]["failures"];
    assert_eq!(failures, &Value::Array(vec![]), "{}", summary["ending"]);
    assert_eq!(summary["ending"], "completed");
    assert_eq!(summary["flight_samples_lost"], 0);
    for (stage, s) in summary["stages"].as_object().expect("stages") {
        assert_eq!(s["samples"], samples, "{stage}");
    }
}

/// `recording.max_disk_mb` reached: the recording stops, the flight does not. Every estimate
/// is still counted (and the fingerprint is the offline run's), the files end whole at the
/// stop, and the report says from which sample nothing was recorded.
#[test]
fn a_disk_budget_stops_the_recording_and_not_the_flight() {
    let _one = exclusive();
    let (out, summary, output) = run_to_end("disk-budget", &["recording.max_disk_mb=5"]);
    assert!(output.status.success(), "{}", summary["ending"]);
    assert_flight_complete(&summary, 10_001);
    let stopped = &summary["recording_stopped"];
    assert_eq!(stopped["cause"]["limit"], "budget", "{stopped}");
    let from = stopped["from_sample"].as_u64().expect("from_sample");
    assert!(from > 0 && from < 10_000, "stopped at {from}");
    assert!(stopped["not_recorded"].as_u64().unwrap_or(0) > 0);
    let recorder = &summary["recorder"];
    assert_eq!(recorder["estimates"], 10_001, "counted, recorded or not");
    // Estimates up to the stop: `from` is the sample of the first message not recorded, of
    // any topic, and the recorder takes six topics' queues in turn, so the estimate queue
    // may have been a few samples ahead of that message or behind it when the budget
    // tripped (runs here: from 425, 427 estimates; from 378, 390; from 429, 421).
    let recorded = recorder["topics"]["estimate"]["recorded"].as_u64().unwrap();
    assert!(
        recorded.abs_diff(from) < 32,
        "{recorded} estimates recorded, the first message not recorded of sample {from}"
    );
    assert_eq!(summary["identical_to_offline"], true);
    let mcap = dimu_recording::mcap::read_recording(out.join("run.mcap")).expect("run.mcap");
    assert!(mcap.damage.is_none(), "{:?}", mcap.damage);
    let bytes: u64 = [
        "run.mcap",
        "recorder_log.bin",
        "estimates.csv",
        "sensor_samples.csv",
        "motor_commands.csv",
    ]
    .iter()
    .map(|f| std::fs::metadata(out.join(f)).map_or(0, |m| m.len()))
    .sum();
    assert!(
        bytes < 7_000_000,
        "{bytes} bytes recorded against a 5 MB budget"
    );
    no_leftovers(&out, &summary);
}

/// A tmpfs of `size_mb` mounted on `dir` for a test, unmounted when dropped.
struct SmallDisk(std::path::PathBuf);

impl SmallDisk {
    /// None, with the reason, where this user may not mount (not root, no CAP_SYS_ADMIN).
    fn mount(dir: &std::path::Path, size_mb: u32) -> Result<SmallDisk, String> {
        std::fs::create_dir_all(dir).map_err(|e| e.to_string())?;
        let out = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size_mb}m"), "tmpfs"])
            .arg(dir)
            .output()
            .map_err(|e| format!("mount: {e}"))?;
        if !out.status.success() {
            return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
        }
        Ok(SmallDisk(dir.to_owned()))
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

/// The run folder on a 40 MB tmpfs (the pipeline writes about 14 MB a second): the
/// recording stops while the disk still has room for the end of the run, and the flight
/// completes with every estimate counted and the report and `summary.json` written.
#[test]
fn a_run_on_a_small_disk_completes_its_flight() {
    let _one = exclusive();
    let dir = fresh_dir("small-disk");
    let (scenario, _) = write_scenario(&dir, &SHORT_RUN);
    let disk = match SmallDisk::mount(&dir.join("disk"), 40) {
        Ok(disk) => disk,
        Err(why) => {
            eprintln!("SKIPPED: no tmpfs could be mounted here ({why})");
            return;
        }
    };
    let out = disk.0.join("run");
    let output = wait_with_limit(start_run(&scenario, &out), LIMIT);
    let summary = read_json(&out.join("summary.json"));
    assert!(output.status.success(), "{}", summary["ending"]);
    assert_flight_complete(&summary, 10_001);
    assert_eq!(summary["recording_stopped"]["cause"]["limit"], "free_space");
    assert_eq!(summary["recorder"]["estimates"], 10_001);
    assert_eq!(summary["files_not_written"], Value::Array(vec![]));
    assert_eq!(summary["identical_to_offline"], true);
    no_leftovers(&out, &summary);
}

/// An 8 s lockstep run at 5x whose recorder crashes (SIGKILL) 3 s in; its folder and
/// summary, once its exit status was checked to be `exit_status`.
fn run_with_a_recorder_crash(
    test: &str,
    overrides: &[&str],
    exit_status: i32,
) -> (std::path::PathBuf, Value) {
    let dir = fresh_dir(test);
    let mut all = vec![
        "run.duration_s=8",
        "pipeline.time_scale=5",
        "pipeline.lockstep=true",
    ];
    all.extend_from_slice(overrides);
    let (scenario, _) = write_scenario(&dir, &all);
    let mut text = std::fs::read_to_string(&scenario).unwrap();
    text.push_str("\n[[fault]]\nprocess = \"recorder\"\nkind = \"crash\"\nstart_s = 3\n");
    std::fs::write(&scenario, text).unwrap();
    let out = dir.join("run");
    let output = wait_with_limit(start_run(&scenario, &out), LIMIT);
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(
        output.status.code(),
        Some(exit_status),
        "{} {}",
        summary["ending"],
        summary["verdict_reasons"]
    );
    (out, summary)
}

/// A restarted recorder closes what the killed one left (`run.mcap.part1`, cut inside a
/// chunk) so that every reader opens it: this crate's, Python's `mcap`, `dimu replay`.
#[test]
fn a_restarted_recorder_closes_the_part_its_predecessor_left() {
    let _one = exclusive();
    let (out, summary) = run_with_a_recorder_crash(
        "recorder-restarted",
        &["pipeline.recorder.restart=on-failure"],
        0,
    );
    assert_flight_complete(&summary, 8_001);
    assert_eq!(summary["restarts"][0]["process"], "recorder");
    let part = out.join("run.mcap.part1");
    let recording = dimu_recording::mcap::read_recording(&part).expect("run.mcap.part1");
    assert!(recording.damage.is_none(), "{:?}", recording.damage);
    let estimates = recording
        .records
        .iter()
        .filter(|r| matches!(r, dimu_recording::Record::Estimate(_)))
        .count();
    // The killed recorder's complete chunks: how many depends on where its last chunk was
    // cut and how far its writer was behind (580 and 812 of the 3000 samples before the
    // kill were seen here with the suite loading the machine; usually over 1000).
    assert!(estimates > 0, "no estimates in the first part");
    // What the first recorder holds is not lost: only what neither recorded is.
    let topic = &summary["recorder"]["topics"]["estimate"];
    assert_eq!(topic["in_earlier_parts"], estimates as u64, "{topic}");
    let lost = topic["lost"].as_u64().unwrap();
    let recorded = topic["recorded"].as_u64().unwrap();
    assert_eq!(estimates as u64 + recorded + lost, 8_001, "{topic}");
    if let Some(check) = independent_mcap_check(&part) {
        assert_eq!(
            check["counts"]["/raw/estimate"].as_u64(),
            Some(estimates as u64),
            "{check}"
        );
    }
    no_leftovers(&out, &summary);
}

/// The recorder is off the flight path: killed mid-run and not restarted, the flight goes on
/// to its end, in lockstep too (the clock stops waiting for its credits). The run is then
/// degraded (exit status 3), not completed: its recording ends early.
#[test]
fn the_flight_goes_on_when_the_recorder_dies() {
    let _one = exclusive();
    let (out, summary) =
        run_with_a_recorder_crash("recorder-dies", &["verdict.max_silence_s=1"], 3);
    assert_eq!(summary["verdict"], "degraded");
    let degradations = summary["verdict_reasons"]["degradations"].to_string();
    assert!(
        degradations.contains("the recorder left the run (killed by signal 9"),
        "{degradations}"
    );
    assert_flight_complete(&summary, 8_001);
    let left = &summary["processes_left"]["recorder"];
    let at = left["at_sample"].as_u64().expect("the recorder left");
    assert!((2_500..8_000).contains(&at), "left at {at}");
    no_leftovers(&out, &summary);
}

#[test]
fn a_killed_process_stops_the_run_with_its_name() {
    let _one = exclusive();
    let (child, out) = start_long_run("killed");
    signal_process(&out, "filter", libc::SIGKILL);
    let output = wait_with_limit(child, Duration::from_secs(30));
    assert!(!output.status.success());
    let summary = read_json(&out.join("summary.json"));
    let ending = summary["ending"].as_str().unwrap();
    assert!(
        ending.contains("filter") && ending.contains("SIGKILL"),
        "{ending}"
    );
    assert!(
        summary["recorder"]["estimates"].as_u64().unwrap_or(0) > 1000,
        "what was recorded is kept"
    );
    no_leftovers(&out, &summary);
}

#[test]
fn two_runs_at_once_do_not_collide() {
    let _one = exclusive();
    let runs: Vec<_> = [("twin_a", "run.seed=11"), ("twin_b", "run.seed=12")]
        .into_iter()
        .map(|(test, seed)| {
            let dir = fresh_dir(test);
            let (scenario, _) =
                write_scenario(&dir, &["run.duration_s=5", "pipeline.time_scale=5", seed]);
            let out = dir.join("run");
            (start_run(&scenario, &out), out)
        })
        .collect();
    let mut fingerprints = Vec::new();
    for (child, out) in runs {
        let output = wait_with_limit(child, LIMIT);
        let summary = read_json(&out.join("summary.json"));
        assert!(
            output.status.success(),
            "{} {}",
            summary["verdict_reasons"],
            String::from_utf8_lossy(&output.stderr)
        );
        // Every estimate of this run, and none of the other's, reached this run's recorder.
        let estimate = &summary["recorder"]["topics"]["estimate"];
        let seen = estimate["recorded"].as_u64().unwrap() + estimate["lost"].as_u64().unwrap();
        if summary["flight_samples_lost"] == 0 {
            assert_eq!(seen, 5_001, "each run saw exactly its own samples");
        } else {
            // A loaded machine loses samples upstream of the filter (two 5x runs on two
            // cores), which then publishes fewer estimates; the other run's would add some.
            assert!(seen <= 5_001, "each run saw only its own samples: {seen}");
        }
        assert_eq!(
            summary["recorder"]["final_sample_index"].as_u64(),
            Some(5_000)
        );
        if summary["any_sample_dropped"] == false {
            assert_eq!(summary["identical_to_offline"], true);
        }
        fingerprints.push(summary["offline_fingerprint"].clone());
        no_leftovers(&out, &summary);
    }
    assert_ne!(
        fingerprints[0], fingerprints[1],
        "different seeds, different runs"
    );
}

/// Rows of `estimates.csv`: time and one column's values.
fn csv_column(path: &std::path::Path, column: &str) -> Vec<(f64, f64)> {
    let text = std::fs::read_to_string(path).expect("estimates.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = header.iter().position(|h| *h == column).expect("column");
    lines
        .map(|l| {
            let cells: Vec<f64> = l
                .split(',')
                .map(|c| c.parse().unwrap_or(f64::NAN))
                .collect();
            (cells[0], cells[col])
        })
        .collect()
}

#[test]
fn a_killed_filter_is_restarted_and_resumes_from_its_last_estimate() {
    let _one = exclusive();
    let dir = fresh_dir("restart");
    let (scenario, _) = write_scenario(
        &dir,
        &[
            "run.duration_s=30",
            "pipeline.time_scale=2",
            "pipeline.filter={ core = 1, fifo_priority = 70, restart = \"on-failure\" }",
            // At twice real time a restart of 200 ms is 0.4 s without an estimate (1.3 % of
            // this run); the test is about the resume, so a loaded machine's slower restart
            // is allowed.
            "verdict.max_silence_s=5",
            "verdict.min_estimate_share=0.8",
        ],
    );
    let out = dir.join("run");
    let child = start_run(&scenario, &out);
    assert!(wait_for_file(
        &out.join("processes.json"),
        Duration::from_secs(30)
    ));
    std::thread::sleep(Duration::from_secs(5));
    signal_process(&out, "filter", libc::SIGKILL);
    let output = wait_with_limit(child, LIMIT);
    let summary = read_json(&out.join("summary.json"));
    assert!(
        output.status.success(),
        "{} {}",
        summary["verdict_reasons"],
        String::from_utf8_lossy(&output.stderr)
    );
    assert_eq!(summary["ending"], "completed");
    let restarts = summary["restarts"].as_array().expect("restarts");
    assert_eq!(restarts.len(), 1, "{restarts:?}");
    assert_eq!(restarts[0]["process"], "filter");
    assert!(restarts[0]["exit"].as_str().unwrap().contains("SIGKILL"));
    let resumed = restarts[0]["resumed_from_sample"]
        .as_u64()
        .expect("resumed from an estimate");
    assert!(resumed > 1_000, "resumed from sample {resumed}");
    // Covariance continuous: the first sigma after the gap is the last one before it, not
    // the prior (100 deg/h) again.
    let sigma = csv_column(&out.join("estimates.csv"), "bias_a_x_deg_h_sigma");
    let gap = sigma
        .windows(2)
        .position(|w| w[1].0 - w[0].0 > 0.05)
        .expect("a gap in the estimates");
    let (before, after) = (sigma[gap].1, sigma[gap + 1].1);
    assert!(
        after <= 1.1 * before && after < 0.8 * 100.0,
        "sigma {before} deg/h before the gap, {after} after"
    );
    assert_compensation_helps(&summary);
    no_leftovers(&out, &summary);
}

/// The iceoryx2 root folder and file prefix of the run in `out`, from the configuration
/// it writes for iceoryx2's tools (`config/iceoryx2.toml`).
fn iceoryx_root_and_prefix(out: &std::path::Path) -> (std::path::PathBuf, String) {
    let text = std::fs::read_to_string(out.join("config/iceoryx2.toml")).unwrap();
    let value = |key: &str| {
        text.lines()
            .find_map(|l| l.trim().strip_prefix(key)?.trim().strip_prefix('='))
            .map(|v| v.trim().trim_matches('"').to_string())
            .unwrap_or_else(|| panic!("no {key} in config/iceoryx2.toml"))
    };
    (value("root-path").into(), value("prefix"))
}

/// Issue 28: a restarted filter that cannot rejoin the pipeline (its services removed
/// under the run, as another local user could) is not a success. The run says why: the
/// filter did not run again, and the estimates stopped.
#[test]
fn a_filter_that_cannot_rejoin_fails_the_run_and_says_why() {
    let _one = exclusive();
    let dir = fresh_dir("cannot-rejoin");
    let (scenario, _) = write_scenario(
        &dir,
        &[
            "run.duration_s=8",
            "pipeline.filter.restart=on-failure",
            "verdict.max_silence_s=1",
        ],
    );
    let mut text = std::fs::read_to_string(&scenario).unwrap();
    text.push_str("\n[[fault]]\nprocess = \"filter\"\nkind = \"crash\"\nstart_s = 4\n");
    std::fs::write(&scenario, text).unwrap();
    let out = dir.join("run");
    let child = start_run(&scenario, &out);
    // The recorder's first estimates: every process has its ports and the run is on.
    let estimates = out.join("estimates.csv");
    let started = std::time::Instant::now();
    while std::fs::metadata(&estimates).map_or(true, |m| m.len() == 0) {
        assert!(started.elapsed() < LIMIT, "the run did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    let (root, prefix) = iceoryx_root_and_prefix(&out);
    let mut removed = 0;
    for entry in std::fs::read_dir(root.join("services")).unwrap().flatten() {
        if entry.file_name().to_string_lossy().starts_with(&prefix) {
            std::fs::remove_file(entry.path()).unwrap();
            removed += 1;
        }
    }
    assert!(
        removed > 0,
        "no service files of the run under {}",
        root.display()
    );
    let output = wait_with_limit(child, LIMIT);
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(
        output.status.code(),
        Some(1),
        "{}",
        summary["verdict_reasons"]
    );
    assert_eq!(summary["success"], false);
    assert_eq!(summary["verdict"], "failed");
    let failures = summary["verdict_reasons"]["failures"].to_string();
    assert!(
        failures.contains("estimate was silent for") && failures.contains("filter"),
        "{failures}"
    );
    assert_eq!(summary["restarts"][0]["process"], "filter");
}
