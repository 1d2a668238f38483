//! Record and replay across processes: a pipeline run's `run.mcap` holds every message
//! with a schema, replays bit for bit with the recorded settings, shows what a changed
//! setting does, and still reads when cut in the middle.

use dimu_integration_tests::*;
use dimu_recording::mcap::{MCAP_FILE, read_recording};
use dimu_runtime::graph::TopicId;
use serde_json::Value;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

const LIMIT: Duration = Duration::from_secs(120);

/// 5 s of the paper's scenario at 1 kHz in lockstep (no run spoilt by a late command).
const RUN: [&str; 3] = [
    "run.duration_s=5",
    "pipeline.time_scale=2",
    "pipeline.lockstep=true",
];

/// `dimu replay RECORDING --json`: its JSON and whether it exited 0.
fn replay(recording: &Path, overrides: &[&str]) -> (Value, bool) {
    let (json, status) = replay_status(recording, overrides);
    (json, status == Some(0))
}

/// As [`replay`], with the exit status.
fn replay_status(recording: &Path, overrides: &[&str]) -> (Value, Option<i32>) {
    let mut command = Command::new(dimu_exe());
    command.arg("replay").arg(recording).arg("--json");
    for o in overrides {
        command.args(["--set", o]);
    }
    let output = command.output().expect("running dimu replay");
    let text = String::from_utf8_lossy(&output.stdout);
    let json = serde_json::from_str(&text).unwrap_or_else(|e| {
        panic!(
            "dimu replay printed no JSON ({e}): {text}\n{}",
            String::from_utf8_lossy(&output.stderr)
        )
    });
    (json, output.status.code())
}

/// `dimu simulate --mcap` writes a recording for `dimu replay` (its help says so): replayed,
/// every estimate and attitude is bit for bit, flags included, and replay exits 0.
#[test]
fn a_simulate_recording_replays_bit_for_bit() {
    let dir = fresh_dir("simulate-replay");
    let output = Command::new(dimu_exe())
        .args([
            "simulate",
            "--set",
            "run.duration_s=3",
            "--mcap",
            "--json",
            "--out",
        ])
        .arg(&dir)
        .output()
        .expect("running dimu simulate");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let (json, ok) = replay(&dir.join(MCAP_FILE), &[]);
    assert_eq!(json["estimates_compared"], 3001, "{json}");
    assert_eq!(json["estimates_identical"], 3001, "{json}");
    assert_eq!(
        json["attitudes_identical"], json["attitudes_compared"],
        "{json}"
    );
    assert!(ok, "replay of a simulate recording exits 0: {json}");
}

#[test]
fn a_pipeline_recording_replays_bit_for_bit_and_shows_what_a_changed_gate_does() {
    let dir = fresh_dir("record-replay");
    let (scenario, _) = write_scenario(&dir, &RUN);
    let out = dir.join("run");
    let output = wait_with_limit(start_run(&scenario, &out), LIMIT);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = read_json(&out.join("recorder_summary.json"));
    let samples = summary["final_sample_index"].as_u64().expect("final index") + 1;
    assert_eq!(samples, 5001);

    // Every topic's every message, with its schema; the counts are the run's.
    let mcap = out.join(MCAP_FILE);
    let bytes = std::fs::read(&mcap).unwrap();
    let index = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    let stats = index.stats.expect("statistics");
    for (id, channel) in &index.channels {
        assert!(channel.schema.is_some(), "{} has no schema", channel.topic);
        let count = stats.channel_message_counts.get(id).copied().unwrap_or(0);
        if channel.topic.starts_with("/raw/") {
            assert_eq!(count, samples, "{}", channel.topic);
        } else if channel.topic == "/estimate" {
            assert_eq!(count, 251, "5 s at 50 Hz and the last sample");
        }
    }
    assert_eq!(
        index.channels.len(),
        TopicId::COUNT + 4,
        "a raw channel per topic and four viewable channels"
    );
    let recorded = &summary["files"]["mcap"];
    assert_eq!(recorded["bytes"].as_u64(), Some(bytes.len() as u64));

    // The recorded settings: bit for bit, and the recorder's own fingerprint.
    let (same, ok) = replay(&out, &[]);
    assert!(ok, "{same}");
    assert_eq!(same["estimates_identical"].as_u64(), Some(samples));
    // The attitudes are bit for bit the same up to the first one the pipeline integrated
    // with an earlier estimate because its own came late (a machine stall: timing the
    // replay does not reproduce), and all of them when there was none.
    match same["first_recorded_degraded_attitude"].as_u64() {
        None => {
            assert_eq!(same["identical"], true, "{same}");
            assert_eq!(same["attitudes_identical"].as_u64(), Some(samples));
        }
        Some(degraded) => {
            let first = same["first_attitude_difference"]
                .as_u64()
                .unwrap_or(u64::MAX);
            assert!(first >= degraded, "{same}");
        }
    }
    assert_eq!(
        same["replayed_fingerprint"],
        summary["estimate_fingerprint_hex"]
    );

    // A tighter gate: the estimates move, and the table says by how much.
    let (changed, ok) = replay(&out, &["filter.gate_nis=5"]);
    assert!(ok, "a changed setting is no failure: {changed}");
    assert_eq!(changed["identical"], false);
    assert!(changed["estimates_identical"].as_u64().unwrap() < samples);
    let gated = changed["replayed_counters"][1].as_u64().unwrap();
    assert!(gated > changed["recorded_counters"][1].as_u64().unwrap());
    let moved = changed["final"]["bias_b_z_deg_h"]["max_abs_difference"]
        .as_f64()
        .unwrap();
    assert!(moved > 0.0, "{changed}");

    // The recording as the real-time pipeline's input: its frames handed over again at the
    // sample clock make the same estimates.
    let replayed_run = dir.join("replayed");
    let output = Command::new(dimu_exe())
        .arg("replay")
        .arg(&mcap)
        .args(["--pipeline", "--json", "--out"])
        .arg(&replayed_run)
        .output()
        .expect("running dimu replay --pipeline");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let replayed = read_json(&replayed_run.join("recorder_summary.json"));
    assert_eq!(
        replayed["estimate_fingerprint_hex"],
        summary["estimate_fingerprint_hex"]
    );
    assert_eq!(
        replayed["final_sample_index"],
        summary["final_sample_index"]
    );

    // Cut in the middle (the machine died): every message before the cut, and replay of
    // what is there is still bit for bit.
    let full = read_recording(&mcap).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let part = read_recording(&cut).unwrap();
    let damage = part.damage.expect("reported as cut");
    assert_eq!(damage.file_bytes, bytes.len() as u64 / 2);
    assert!(part.records.len() > full.records.len() / 3);
    assert_eq!(part.records[..], full.records[..part.records.len()]);
    // Exit status 4: incomplete, and consistent over what it holds (issue 27).
    let (partial, status) = replay_status(&cut, &[]);
    assert_eq!(status, Some(4), "{partial}");
    assert_eq!(partial["recording"], "incomplete");
    assert!(partial["damage"].as_str().unwrap().contains("cut short"));
    assert!(partial["samples"].as_u64().unwrap() < samples);

    // One byte flipped inside a chunk: the chunk's check says so, nothing of it is taken for
    // data, and replay exits 5 (damaged) naming it; before, it replayed the flipped byte
    // and blamed the filter ("the first differs at sample ...", exit 1).
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 2] ^= 0x01;
    let damaged = dir.join("flipped.mcap");
    std::fs::write(&damaged, &flipped).unwrap();
    let (report, status) = replay_status(&damaged, &[]);
    assert_eq!(status, Some(5), "{report}");
    assert_eq!(report["recording"], "damaged");
    let said = report["damage"].as_str().unwrap();
    // The chunk is named by its offset (its CRC fails, or zstd's own check refuses its
    // records) and skipped; the other chunks are read.
    assert!(
        said.contains("DAMAGED") && said.contains("the chunk at byte") && said.contains("skipped"),
        "{said}"
    );
    let read = report["samples"].as_u64().unwrap();
    assert!(
        read > samples * 9 / 10 && read < samples,
        "{read} of {samples} samples read"
    );
    // Replay says exactly which samples it could not compare and why: the runs it lists
    // sum to the samples the skipped chunk held, and the chunk's header gives its times.
    assert!(said.contains("messages of "), "{said}");
    let runs = report["not_compared"]
        .as_array()
        .expect("runs not compared");
    let unreplayed: u64 = runs
        .iter()
        .filter(|r| {
            r["why"]
                .as_str()
                .unwrap()
                .contains("no recorded sensor sample")
        })
        .map(|r| r["to_sample"].as_u64().unwrap() - r["from_sample"].as_u64().unwrap() + 1)
        .sum();
    assert_eq!(unreplayed, samples - read, "{runs:?}");

    // The first chunk's length field broken (the summary intact): the walk from record to
    // record would end there, but the summary's chunk index gives the chunk's length, so
    // the file is read whole, every sample compared, and still reported damaged.
    let mut broken = bytes.clone();
    let length_at = |at: usize| u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap());
    let mut chunk = 8; // past the magic: the first chunk among the top-level records
    while bytes[chunk] != 0x06 {
        chunk += 9 + length_at(chunk) as usize;
    }
    broken[chunk + 1..chunk + 9].copy_from_slice(&(1u64 << 40).to_le_bytes());
    let damaged = dir.join("broken-length.mcap");
    std::fs::write(&damaged, &broken).unwrap();
    let (report, status) = replay_status(&damaged, &[]);
    assert_eq!(status, Some(5), "{report}");
    let said = report["damage"].as_str().unwrap();
    assert!(
        said.contains(&format!("the chunk at byte {chunk} has a broken length"))
            && said.contains("chunk index"),
        "{said}"
    );
    assert_eq!(report["samples"].as_u64(), Some(samples), "read whole");

    // An independent implementation (the `mcap` Python package), where it is installed
    // (.ci/run installs it and sets DIMU_REQUIRE_PYTHON_MCAP).
    independent_reader_agrees(&mcap, samples);
}

fn independent_reader_agrees(mcap: &Path, samples: u64) {
    let Some(check) = independent_mcap_check(mcap) else {
        return;
    };
    assert_eq!(check["schema_invalid"], serde_json::json!({}), "{check}");
    assert!(check["schema_valid"]["/tf"].as_u64() > Some(0), "{check}");
    let counts = &check["counts"];
    for topic in [
        "device_frame",
        "truth",
        "sensor_sample",
        "motor_command",
        "estimate",
        "attitude",
    ] {
        assert_eq!(
            counts[format!("/raw/{topic}")].as_u64(),
            Some(samples),
            "{counts}"
        );
    }
}

/// iceoryx2's own tools see a live run through the configuration in its folder: every
/// topic of the graph is listed under the run's prefix.
#[test]
fn iceoryx2_tools_see_a_live_run_through_its_folders_config() {
    let dir = fresh_dir("iox2-config");
    let (scenario, _) = write_scenario(&dir, &["run.duration_s=6", "pipeline.time_scale=2"]);
    let out = dir.join("run");
    let child = start_run(&scenario, &out);
    let config = out.join(dimu_runtime::ipc::TOOL_CONFIG_FILE);
    assert!(
        wait_for_file(&out.join("processes.json"), Duration::from_secs(30)),
        "the run did not start"
    );
    std::thread::sleep(Duration::from_secs(1));
    let prefix = read_json(&out.join("ipc.json"))["prefix"]
        .as_str()
        .unwrap()
        .to_string();
    let seen = dimu_runtime::ipc::services_seen_through(&config).unwrap();
    let output = wait_with_limit(child, LIMIT);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    for topic in dimu_runtime::graph::TopicId::ALL {
        let name = format!("{prefix}/{}", topic.name());
        assert!(seen.contains(&name), "{name} not among {seen:?}");
    }
    // Without the run's configuration, none of them.
    let default = dir.join("default.toml");
    std::fs::write(&default, "").unwrap();
    let unseen = dimu_runtime::ipc::services_seen_through(&default).unwrap();
    assert!(unseen.iter().all(|s| !s.starts_with(&prefix)), "{unseen:?}");
}
