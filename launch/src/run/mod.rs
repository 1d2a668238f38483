//! `dimu run`: the real-time pipeline. Starts every process as its own OS process (pinned
//! and prioritised as the scenario places it), waits until all are ready, runs the scenario,
//! supervises, shuts everything down cleanly, and reports latencies and estimates.

mod fault_desk;
pub mod fault_report;
mod live_view;
mod processes;
mod report;
mod supervisor;

use crate::common::{self, ScenarioArgs};
use anyhow::{Context, Result};
use dimu_core::scenario::Scenario;
use dimu_runtime::ipc::{IpcNode, RunFiles, ServiceNames, leftover_run_files};
use dimu_runtime::platform::StealReading;
use std::path::{Path, PathBuf};

pub use processes::run_process_by_name;

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    Completed,
    /// A process exited (or was killed) before the end of the run.
    ProcessDied {
        name: &'static str,
        detail: String,
    },
    /// Ctrl-C or SIGTERM.
    Interrupted,
    /// A process did not become ready or finish in time.
    Timeout(String),
}

/// What a run prints at its end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// The tables.
    Text,
    /// One JSON object.
    Json,
    /// Nothing (the files are written all the same).
    Silent,
}

pub fn run(args: &ScenarioArgs) -> Result<bool> {
    let scenario = args.load()?;
    let default_out = PathBuf::from("runs").join(format!("run-{}", run_id()));
    let dir = args.output_dir_at(args.out.clone().unwrap_or(default_out), &scenario)?;
    let output = if args.json {
        Output::Json
    } else {
        Output::Text
    };
    execute(&scenario, &dir, output)
}

/// Runs the pipeline on `scenario` with its files in `dir` (which holds `scenario.toml`);
/// returns whether it succeeded.
pub fn execute(scenario: &Scenario, dir: &Path, output: Output) -> Result<bool> {
    let names = ServiceNames::new(&format!("dimu/{}", run_id()))?;
    common::write_file(
        &dir.join("ipc.json"),
        &serde_json::json!({ "prefix": names.prefix(), "launcher_pid": std::process::id() })
            .to_string(),
    )?;
    // Dropped last: removes whatever the run left in /dev/shm, even after an error.
    let files = RunFiles::new(&names);
    let node =
        IpcNode::new("launcher", names.clone()).context("creating the launcher's IPC node")?;
    let quiet = output != Output::Text;
    let mut supervisor = supervisor::Supervisor::new(&node, scenario, dir, &names, quiet)?;
    let live_view = live_view::LiveView::start(scenario.pipeline.live_view_port, dir);
    let steal_before = StealReading::now();
    let ending = supervisor.run();
    let steal_ms_per_core = StealReading::now()
        .zip(steal_before)
        .map(|(after, before)| after.per_core_ms_since(&before))
        .unwrap_or_default();
    supervisor.finish_faults();
    let exits = supervisor.shut_down();
    // Whatever became of the motor process, its drives end at rest.
    safe_motor_drives(scenario);
    let restarts = supervisor.restarts().to_vec();
    // Before the run's files are removed: it is one of their users.
    let live_view = live_view.map(live_view::LiveView::stop);
    if let Some(w) = live_view.as_ref().and_then(|v| v.warning.as_ref())
        && output != Output::Text
    {
        dimu_runtime::log_line!("launcher: warning: live view: {w}");
    }
    drop(supervisor);
    drop(node);
    drop(files);
    let leftovers = leftover_run_files(&names);
    report::report(&report::Inputs {
        scenario,
        dir,
        ending: &ending,
        exits: &exits,
        restarts: &restarts,
        leftovers: &leftovers,
        steal_ms_per_core: &steal_ms_per_core,
        live_view: live_view.as_ref(),
        output,
    })
}

/// Puts the scenario's PWM motor drives at rest and disables them (the motor process does
/// so itself when it ends; this is for when it could not: killed, hung, failed).
pub fn safe_motor_drives(scenario: &Scenario) {
    for problem in dimu_drivers::scenario::disable_motor_drives(&scenario.hardware) {
        dimu_runtime::log_line!(
            "launcher: warning: a motor drive could not be disabled: {problem}"
        );
    }
}

/// Unique per run on this machine: seconds, pid, and a counter for runs of one process.
fn run_id() -> String {
    static RUNS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    format!("{}-{}-{n}", unix_time_s(), std::process::id())
}

fn unix_time_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}
