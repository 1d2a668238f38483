//! `dimu run`: the real-time pipeline. Starts every process as its own OS process (pinned
//! and prioritised as the scenario places it), waits until all are ready, runs the scenario,
//! supervises, shuts everything down cleanly, and reports latencies and estimates.

mod delivery;
mod fault_desk;
pub mod fault_report;
mod forensics;
mod forensics_plot;
pub mod health;
mod live_view;
mod ports;
mod probe;
mod processes;
mod report;
mod sidecar;
mod supervisor;
mod telemetry;

use crate::common::{self, ScenarioArgs};
use anyhow::{Context, Result};
use dimu_core::scenario::Scenario;
use dimu_core::verdict::RunVerdict;
use dimu_runtime::idle::CpuDmaLatencyHold;
use dimu_runtime::ipc::{
    IpcNode, RunFiles, ServiceNames, leftover_run_files, remove_stale_runs, restrict_run_files,
    write_tool_config,
};
use dimu_runtime::pipeline::setup::read_setup_reports;
use dimu_runtime::placement::check_cores as check_placement_cores;
use dimu_runtime::platform::StealReading;
use dimu_runtime::rt::placeable_cores;
use std::path::{Path, PathBuf};

pub use processes::run_process_by_name;
pub use sidecar::beside_dimu;

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    Completed,
    /// A process exited (or was killed) before the end of the run.
    ProcessDied {
        name: &'static str,
        detail: String,
    },
    /// Ctrl-C or SIGTERM before the run's set end (or before it started).
    Interrupted,
    /// A run until stopped was stopped (Ctrl-C, SIGTERM, systemd's stop) and ended on its
    /// last sample as a timed run ends; the signal came at about `at_sample`.
    Stopped {
        at_sample: u64,
    },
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

pub fn run(args: &ScenarioArgs) -> Result<RunVerdict> {
    private_umask();
    let scenario = args.load()?;
    // Before anything is created: a core the launcher may not use, or a port taken, is refused.
    check_cores(&scenario)?;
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
/// returns its verdict ([`dimu_core::verdict`]).
pub fn execute(scenario: &Scenario, dir: &Path, output: Output) -> Result<RunVerdict> {
    private_umask();
    check_cores(scenario)?;
    let mut warnings = Vec::new();
    sweep_stale_runs(&mut warnings);
    // Owned by this launcher: its pid is in every file name of the run, so that a start
    // after this one was killed can tell them from a live run's.
    let names = ServiceNames::owned_by_this_process(&format!("dimu/{}", run_id()))?;
    common::write_file(
        &dir.join("ipc.json"),
        &serde_json::json!({
            "prefix": names.prefix(),
            "launcher_pid": std::process::id(),
            "ipc_dir": names.ipc_dir(),
        })
        .to_string(),
    )?;
    // For iceoryx2's own tools: `cd <run> && iox2 service list`.
    write_tool_config(&names, dir).context("writing the run's iceoryx2 configuration")?;
    // A mixed setup's simulated sensing devices, before the processes that read and feed them.
    if let Some(roots) = dimu_drivers::simulated::lay(scenario, dir)
        .context("laying the simulated devices of [hardware] simulated in the run folder")?
    {
        dimu_runtime::log_line!(
            "launcher: simulated devices {} under {}",
            scenario
                .hardware
                .simulated
                .iter()
                .map(|d| d.name())
                .collect::<Vec<_>>()
                .join(", "),
            roots.sys.parent().unwrap_or(&roots.sys).display()
        );
    }
    // Dropped last: removes whatever the run left in /dev/shm, even after an error.
    let files = RunFiles::new(&names);
    let node =
        IpcNode::new("launcher", names.clone()).context("creating the launcher's IPC node")?;
    // iceoryx2 creates the run's node counter with mode 0666 whatever the umask: owner only.
    if let Err(e) = restrict_run_files(&names) {
        warnings.push(format!(
            "could not restrict the run's files in /dev/shm to their owner: {e}"
        ));
    }
    // Idle-state control: held for the whole run, released when dropped at its end.
    let _cpu_dma_latency = scenario
        .pipeline
        .hold_cpu_dma_latency
        .then(|| CpuDmaLatencyHold::system(0))
        .and_then(|hold| match hold {
            Ok(hold) => Some(hold),
            Err(e) => {
                warnings.push(format!(
                    "pipeline.hold_cpu_dma_latency: {e}: idle states stay as they are"
                ));
                None
            }
        });
    for w in &warnings {
        dimu_runtime::log_line!("launcher: warning: {w}");
    }
    // This machine's preflight as the doctor sees it, without its measurements.
    let doctor = crate::doctor::record_for_run(scenario);
    let quiet = output != Output::Text;
    // Before the pipeline's processes: its subscriptions exist by the time they publish (it
    // is not waited for; what is published before it subscribes is not queued for it).
    let telemetry = telemetry::Telemetry::start(&scenario.telemetry, dir);
    let mut supervisor = supervisor::Supervisor::new(&node, scenario, dir, &names, quiet)?;
    let live_view = live_view::LiveView::start(scenario.pipeline.live_view_port, dir);
    let steal_before = StealReading::now();
    let run_probe = probe::RunProbe::start(scenario);
    let ending = supervisor.run();
    let probe = run_probe.map(|p| p.stop(scenario.timing().wall_period_ns));
    let steal_ms_per_core = StealReading::now()
        .zip(steal_before)
        .map(|(after, before)| after.per_core_ms_since(&before))
        .unwrap_or_default();
    supervisor.finish_faults();
    let exits = supervisor.shut_down();
    let (run_samples, deliveries) = supervisor.deliveries();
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
    let telemetry = telemetry.map(|t| t.stop(&scenario.telemetry));
    if let Some(w) = telemetry.as_ref().and_then(|t| t.warning.as_ref())
        && output != Output::Text
    {
        dimu_runtime::log_line!("launcher: warning: telemetry: {w}");
    }
    drop(supervisor);
    drop(node);
    drop(files);
    let leftovers = leftover_run_files(&names);
    let (setup, problems) = read_setup_reports(dir);
    warnings.extend(
        problems
            .into_iter()
            .map(|p| format!("setup report unreadable: {p}")),
    );
    report::report(&report::Inputs {
        scenario,
        dir,
        ending: &ending,
        exits: &exits,
        run_samples,
        deliveries: &deliveries,
        restarts: &restarts,
        leftovers: &leftovers,
        steal_ms_per_core: &steal_ms_per_core,
        setup: &setup,
        launcher_warnings: &warnings,
        doctor: &doctor,
        live_view: live_view.as_ref(),
        probe: probe.as_ref(),
        telemetry: telemetry.as_ref(),
        output,
    })
}

/// Folders of the run 0750 and files 0640 at most, whatever the umask the launcher was
/// started with: its group may read a run (the group of the folder it is made in; a setgid
/// `runs/` gives every run that folder's group), nobody else may read or write one.
fn private_umask() {
    // SAFETY: umask(2) only swaps the process's file mode mask.
    unsafe {
        let old = libc::umask(0o027);
        libc::umask(old | 0o027);
    }
}

/// Refuses a placement on a core that is not there or that the launcher may not use, a
/// port of the run that is taken ([`ports`]), and TLS files of the ground link it cannot read.
fn check_cores(scenario: &Scenario) -> Result<()> {
    let allowed = placeable_cores().context("reading the launcher's CPU affinity")?;
    check_placement_cores(scenario, &allowed)?;
    ports::check_ports(scenario)?;
    telemetry::check_tls_files(&scenario.telemetry)?;
    Ok(())
}

/// Removes what the runs of killed launchers left in /dev/shm and the private IPC folder.
fn sweep_stale_runs(warnings: &mut Vec<String>) {
    let sweep = remove_stale_runs();
    for (prefix, pid) in &sweep.removed_runs {
        dimu_runtime::log_line!(
            "launcher: removed the leftovers of a run whose launcher (pid {pid}) is gone ({prefix}*)"
        );
    }
    for (prefix, pid) in &sweep.still_in_use {
        warnings.push(format!(
            "a run whose launcher (pid {pid}) is gone still has a live process; its files ({prefix}*) are kept"
        ));
    }
    warnings.extend(sweep.problems);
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
