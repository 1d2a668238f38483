//! The pipeline's processes: which ones, how the launcher starts them.
//!
//! Every process runs the `dimu` executable itself (`dimu process <name> ...`, shown as
//! `dimu-<name>` in `ps`): one artifact to deploy, and no chance of a stale binary of another
//! build speaking a different message layout. The per-process binaries in `processes/` run
//! the same code for standalone deployment.

use dimu_runtime::graph::ProcessId;
use std::process::ExitCode;

/// Runs the process `name` in this OS process (the hidden `dimu process` subcommand).
pub fn run_process_by_name(name: &str) -> ExitCode {
    let Some(process) = ProcessId::from_name(name) else {
        dimu_runtime::log_line!(
            "error: no pipeline process is called `{name}` (known: {})",
            ProcessId::names()
        );
        return ExitCode::FAILURE;
    };
    // One arm per process of the graph: a new process without its body does not compile.
    match process {
        ProcessId::Sim => dimu_sim::run(),
        ProcessId::Acquisition => dimu_acquisition::run(),
        ProcessId::Motor => dimu_motor::run(),
        ProcessId::Filter => dimu_filter::run(),
        ProcessId::Attitude => dimu_attitude::run(),
        ProcessId::Recorder => dimu_recorder::run(),
    }
}
