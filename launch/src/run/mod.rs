//! `dimu run`: the real-time pipeline. Starts every process as its own OS process (pinned
//! and prioritised as the scenario places it), waits until all are ready, runs the scenario,
//! supervises, shuts everything down cleanly, and reports latencies and estimates.

mod fault_report;
mod faults;
mod processes;
mod report;
mod supervisor;

use crate::common::ScenarioArgs;
use anyhow::{Context, Result};
use dual_imu::ipc::{IpcNode, RunFiles, ServiceNames, leftover_run_files};
use std::path::PathBuf;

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

pub fn run(args: &ScenarioArgs) -> Result<bool> {
    let scenario = args.load()?;
    let run_id = format!("{}-{}", unix_time_s(), std::process::id());
    let default_out = PathBuf::from("runs").join(format!("run-{run_id}"));
    let dir = args.output_dir_at(args.out.clone().unwrap_or(default_out), &scenario)?;
    let names = ServiceNames::new(&format!("dimu/{run_id}"))?;
    // Dropped last: removes whatever the run left in /dev/shm, even after an error.
    let files = RunFiles::new(&names);
    let node =
        IpcNode::new("launcher", names.clone()).context("creating the launcher's IPC node")?;
    let mut supervisor = supervisor::Supervisor::new(&node, &scenario, &dir, &names, args.json)?;
    let ending = supervisor.run();
    supervisor.finish_faults();
    let exits = supervisor.shut_down();
    let restarts = supervisor.restarts().to_vec();
    drop(supervisor);
    drop(node);
    drop(files);
    let leftovers = leftover_run_files(&names);
    report::report(&report::Inputs {
        scenario: &scenario,
        dir: &dir,
        ending: &ending,
        exits: &exits,
        restarts: &restarts,
        leftovers: &leftovers,
        json: args.json,
    })
}

fn unix_time_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}
