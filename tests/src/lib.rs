//! Helpers for the cross-process integration tests: find (or build) the `dimu` executable,
//! write a scenario, start `dimu run` and read what it wrote.

use dimu_core::scenario::Scenario;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The `dimu` executable of this build profile, brought up to date once per test binary
/// (cargo does not rebuild another package's binary for these tests: a stale `dimu` from an
/// earlier build would otherwise be run), with every other binary of the workspace beside it
/// (the launcher starts `dimu-live-view` and `dimu-telemetry` from there).
///
/// They are built with the feature resolution of `cargo test --workspace` (every member,
/// its tests and dev-dependencies), so that in the README's test command every library is
/// compiled once: building only `-p dimu-launch` would unify features differently
/// (`serde_json`'s, `tokio`'s, ...) and compile the whole pipeline, and Zenoh, a second time.
pub fn dimu_exe() -> PathBuf {
    static BUILT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            // target/<profile>/deps/<test binary> -> target/<profile>/dimu
            let test_exe = std::env::current_exe().expect("test executable path");
            let profile_dir = test_exe
                .parent()
                .and_then(Path::parent)
                .expect("target/<profile>");
            let release = profile_dir.file_name().is_some_and(|n| n == "release");
            let mut build = Command::new(env!("CARGO"));
            build.args(["build", "--workspace", "--bins", "--tests"]);
            if release {
                build.arg("--release");
            }
            let status = build.status().expect("running cargo build for dimu");
            assert!(
                status.success(),
                "cargo build of the workspace's binaries failed"
            );
            profile_dir.join("dimu")
        })
        .clone()
}

/// `dimu-ground` of this build profile, with `dimu-telemetry` beside `dimu` (the launcher
/// starts it when a scenario enables `[telemetry]`); [`dimu_exe`] builds them.
pub fn ground_exe() -> PathBuf {
    dimu_exe().with_file_name("dimu-ground")
}

/// A TCP port of the loopback that is free now (the kernel's pick for port 0; another
/// program could take it before it is used, which the kernel's round-robin makes unlikely).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind(("127.0.0.1", 0))
        .and_then(|l| l.local_addr())
        .expect("a free port of the loopback")
        .port()
}

/// A fresh folder for one test's run (`dimu-it-<test>-<pid>-<n>` in the temp folder). The
/// folders of earlier test processes that are gone are removed first, once per process: a
/// run folder holds up to a few hundred MB, and a failed test's stays for inspection only
/// until the next run.
pub fn fresh_dir(test: &str) -> PathBuf {
    static SWEPT: std::sync::Once = std::sync::Once::new();
    SWEPT.call_once(remove_dirs_of_finished_tests);
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("dimu-it-{test}-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("creating the test folder");
    dir
}

fn remove_dirs_of_finished_tests() {
    let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix("dimu-it-") else {
            continue;
        };
        // <test>-<pid>-<n>: the pid is the second field from the end.
        let pid = rest.rsplit('-').nth(1).and_then(|p| p.parse::<u32>().ok());
        if pid.is_some_and(|pid| pid != std::process::id() && !process_alive(pid)) {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

/// The default scenario with `overrides`, written to `dir/scenario.toml`.
pub fn write_scenario(dir: &Path, overrides: &[&str]) -> (PathBuf, Scenario) {
    write_scenario_from(None, dir, overrides)
}

/// The repository's scenario file `name` (in `shared/scenarios/`).
pub fn shipped_scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/scenarios")
        .join(name)
}

/// What a test run's verdict allows unless the test sets `verdict.*` itself: the tests run
/// sped up on a shared machine, where a stall of 200 ms is a second of sample time at five
/// times real time, and most of them are about something else than the delivery. The
/// verdict's own tests set theirs ([`dimu_core::verdict`]).
pub const TEST_VERDICT: [&str; 2] = ["verdict.max_silence_s=10", "verdict.min_estimate_share=0.5"];

/// `overrides` after [`TEST_VERDICT`] (unless they set `verdict.*` themselves).
pub fn with_test_verdict<S: AsRef<str>>(overrides: &[S]) -> Vec<String> {
    let overrides: Vec<String> = overrides.iter().map(|s| s.as_ref().to_string()).collect();
    if overrides.iter().any(|o| o.starts_with("verdict.")) {
        return overrides;
    }
    TEST_VERDICT
        .iter()
        .map(|s| s.to_string())
        .chain(overrides)
        .collect()
}

/// As [`write_scenario`], from the scenario file `base` (the embedded default if None).
pub fn write_scenario_from(
    base: Option<&Path>,
    dir: &Path,
    overrides: &[&str],
) -> (PathBuf, Scenario) {
    let overrides = with_test_verdict(overrides);
    let scenario = Scenario::load(base, &overrides).expect("valid test scenario");
    let path = dir.join("scenario.toml");
    std::fs::write(&path, scenario.to_toml_string()).expect("writing the scenario");
    (path, scenario)
}

/// Starts `dimu run SCENARIO --out OUT --json`, stdout and stderr captured.
pub fn start_run(scenario: &Path, out: &Path) -> Child {
    Command::new(dimu_exe())
        .arg("run")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting dimu run")
}

/// Waits for the run with a limit; kills it and panics past the limit.
pub fn wait_with_limit(child: Child, limit: Duration) -> Output {
    let pid = child.id();
    let started = Instant::now();
    let waiter = std::thread::spawn(move || child.wait_with_output());
    while !waiter.is_finished() {
        if started.elapsed() > limit {
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
            panic!("dimu run did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    waiter
        .join()
        .expect("waiter thread")
        .expect("waiting for dimu run")
}

/// Waits for a run with a sidecar (`"telemetry"`, `"live_view"`) under `sidecar` in its
/// summary: asserts that the run succeeded and that the sidecar reported no warning, and
/// returns the summary.
pub fn summary_of_run_with_sidecar(
    run: Child,
    out: &Path,
    limit: Duration,
    sidecar: &str,
) -> Value {
    let output = wait_with_limit(run, limit);
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(
        summary["success"],
        true,
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert_eq!(
        summary[sidecar]["warning"],
        Value::Null,
        "{}",
        summary[sidecar]
    );
    summary
}

pub fn read_json(path: &Path) -> Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

/// The run's `summary.json`; where there is none, panics with the end of the run's stderr
/// (what the launcher said instead of a report).
pub fn summary_of(out: &Path, run: &Output) -> Value {
    let path = out.join("summary.json");
    if !path.exists() {
        let stderr = String::from_utf8_lossy(&run.stderr);
        let lines: Vec<&str> = stderr.lines().collect();
        let tail = lines[lines.len().saturating_sub(40)..].join("\n");
        panic!(
            "{} missing; the run exited {:?}; its stderr ends:\n{tail}",
            path.display(),
            run.status
        );
    }
    read_json(&path)
}

/// Pids of the run's processes, from `processes.json`.
pub fn process_pids(out: &Path) -> Vec<(String, u32)> {
    let v = read_json(&out.join("processes.json"));
    v.as_object()
        .expect("object")
        .iter()
        .map(|(k, v)| (k.clone(), v.as_u64().expect("pid") as u32))
        .collect()
}

/// Sends `signal` to the run's process `name` (its pid from `processes.json`).
pub fn signal_process(out: &Path, name: &str, signal: libc::c_int) {
    let pid = process_pids(out)
        .into_iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("no pid of {name} in processes.json"))
        .1;
    // SAFETY: kill(2) on a process of the run under test.
    unsafe { libc::kill(pid as libc::pid_t, signal) };
}

/// Whether a process with this pid still exists (and is not a zombie of ours).
pub fn process_alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat
            .split_whitespace()
            .nth(2)
            .is_some_and(|state| state != "Z"),
        Err(_) => false,
    }
}

/// Waits until `path` exists, up to `limit`.
pub fn wait_for_file(path: &Path, limit: Duration) -> bool {
    let started = Instant::now();
    while started.elapsed() < limit {
        if path.exists() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

/// The MCAP file at `mcap` as the `mcap` Python package reads it (an implementation
/// independent of the Rust crate that wrote it: `tests/mcap_check.py`): `counts`, messages
/// per channel, and `schema_valid` / `schema_invalid`, its `foxglove.*` messages checked by
/// the `jsonschema` package against Foxglove's published schemas. None, with a note, where
/// a package or python3 is missing, unless `DIMU_REQUIRE_PYTHON_MCAP` is set (`.ci/run`
/// installs the packages and sets it); a file that package cannot read fails the test.
pub fn independent_mcap_check(mcap: &Path) -> Option<Value> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("mcap_check.py");
    let output = Command::new("python3").arg(&script).arg(mcap).output();
    let required = std::env::var_os("DIMU_REQUIRE_PYTHON_MCAP").is_some();
    match output {
        Ok(o) if o.status.success() => {
            Some(serde_json::from_slice(&o.stdout).expect("the script's JSON"))
        }
        Ok(o) if o.status.code() == Some(3) && !required => {
            eprintln!(
                "skipped the independent reader: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            None
        }
        Ok(o) => panic!(
            "the independent reader failed on {}: {}",
            mcap.display(),
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) if !required => {
            eprintln!("skipped the independent reader: no python3 ({e})");
            None
        }
        Err(e) => panic!("python3 is required here: {e}"),
    }
}
