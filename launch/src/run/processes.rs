//! The pipeline's processes: which ones, how the launcher starts them.
//!
//! Every process runs the `dimu` executable itself (`dimu process <name> ...`, shown as
//! `dimu-<name>` in `ps`): one artifact to deploy, and no chance of a stale binary of another
//! build speaking a different message layout. The per-process binaries in `processes/` run
//! the same code for standalone deployment.

use std::process::ExitCode;

/// Start order: consumers before producers, so nothing is published before it is heard.
pub const PROCESSES: [&str; 6] = dimu_runtime::faults::PROCESS_NAMES;

/// Runs the process `name` in this OS process (the hidden `dimu process` subcommand).
pub fn run_process_by_name(name: &str) -> ExitCode {
    match name {
        "sim" => dimu_sim::run(),
        "acquisition" => dimu_acquisition::run(),
        "motor" => dimu_motor::run(),
        "filter" => dimu_filter::run(),
        "attitude" => dimu_attitude::run(),
        "recorder" => dimu_recorder::run(),
        other => {
            dimu_runtime::log_line!(
                "error: no pipeline process is called `{other}` (known: {})",
                PROCESSES.join(", ")
            );
            ExitCode::FAILURE
        }
    }
}
