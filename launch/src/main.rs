//! `dimu`: the command-line front end of the dual rotating-IMU attitude system.

mod allan;
mod campaign;
mod common;
mod covariance;
mod deploy;
mod doctor;
mod estimates_plot;
mod export;
mod false_alarms;
mod ground;
mod inject;
mod jitter;
mod montecarlo;
mod plot;
mod replay;
mod run;
mod simulate;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "dimu",
    version,
    about = "Dual rotating-IMU attitude system: offline analysis and the real-time pipeline"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// One run of the scenario in one process: estimates, sigmas, truth, attitude error.
    Simulate(simulate::SimulateArgs),
    /// N runs on all cores: NEES and NIS against their 95 % bands, spread against sigma.
    Montecarlo(montecarlo::MonteCarloArgs),
    /// Clean flights of hours on all cores: every health event the spare raises, and the
    /// false-alarm rate per flight hour with its 95 % upper bound.
    FalseAlarms(false_alarms::FalseAlarmsArgs),
    /// The paper's Fig. 5: end-of-run sigma of IMU A's bias and scale factor over a grid
    /// of gyro noise x encoder noise.
    Covariance(covariance::CovarianceArgs),
    /// The real-time pipeline: every process as its own OS process, pinned as the scenario
    /// places it, with latency histograms and a report at the end.
    Run(common::ScenarioArgs),
    /// Every topic fault on every topic and every process fault on every process, each in a
    /// sped-up run of the scenario, and a table of detection, response and recovery.
    Campaign(campaign::CampaignArgs),
    /// The filter and attitude on a recording's sensor samples, against the recorded
    /// estimates: bit for bit with the recorded settings, a table of differences with
    /// `--set` changes.
    Replay(replay::ReplayArgs),
    /// An older run's `recorder_log.bin` as MCAP (the channels of a new run's `run.mcap`).
    Export(export::ExportArgs),
    /// Injects one fault into a live run: `dimu inject RUN_DIR topic=estimate kind=stuck`.
    Inject(inject::InjectArgs),
    /// The platform's own wake-up jitter on one core (like cyclictest): the floor under
    /// every deadline.
    Jitter(jitter::JitterArgs),
    /// Characterises the gyros before flight: the overlapping Allan deviation of every axis
    /// at rest (the simulator's, or a static recording's with `--recording`), the angle
    /// random walk and bias floor fitted, written as the scenario's `[gyro]` fields.
    Allan(allan::AllanArgs),
    /// Preflight: whether this machine can run the scenario within its deadline, each
    /// check with pass / warn / fail, the value seen and the fix (exit status 1 on a fail).
    Doctor(doctor::DoctorArgs),
    /// Writes what deploys the pipeline as a service: `dimu deploy systemd SCENARIO --out DIR`.
    Deploy(deploy::DeployArgs),
    /// The pipeline's graph: every process with its inputs, outputs, deadline, restart,
    /// heartbeat patience and default placement, and every topic with its message and
    /// publisher (Markdown, as in the README).
    Graph,
    /// The ground station: subscribes to a running pipeline's telemetry over Zenoh and shows
    /// it live (a table redrawn in the terminal; `--csv FILE` for every message). Runs
    /// `dimu-ground` from the folder of `dimu`; `dimu ground --help` lists its options.
    #[command(disable_help_flag = true)]
    Ground {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Runs one pipeline process (the launcher starts them this way).
    #[command(hide = true)]
    Process {
        name: String,
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Process { .. }) {
        end_quietly_on_a_closed_stdout();
    }
    let result = match &cli.command {
        Command::Simulate(args) => simulate::run(args).map(|()| true),
        Command::Montecarlo(args) => montecarlo::run(args).map(|()| true),
        Command::Covariance(args) => covariance::run(args).map(|()| true),
        Command::FalseAlarms(args) => false_alarms::run(args),
        Command::Run(args) => {
            // 0 completed, 1 failed, 3 degraded (dimu_core::verdict::RunVerdict::exit_status).
            return match run::run(args) {
                Ok(verdict) => ExitCode::from(verdict.exit_status()),
                Err(error) => {
                    eprintln!("error: {error:#}");
                    ExitCode::FAILURE
                }
            };
        }
        Command::Jitter(args) => jitter::run(args).map(|()| true),
        Command::Allan(args) => allan::run(args).map(|()| true),
        Command::Campaign(args) => campaign::run(args),
        Command::Inject(args) => inject::run(args).map(|()| true),
        Command::Replay(args) => {
            // 0 bit for bit, 1 differs, 4 incomplete, 5 damaged (replay::status).
            return match replay::run(args) {
                Ok(status) => ExitCode::from(status),
                Err(error) => {
                    eprintln!("error: {error:#}");
                    ExitCode::FAILURE
                }
            };
        }
        Command::Export(args) => export::run(args).map(|()| true),
        Command::Doctor(args) => doctor::run(args),
        Command::Deploy(args) => deploy::run(args).map(|()| true),
        Command::Ground { args } => ground::run(args),
        Command::Graph => {
            print!("{}", dimu_runtime::graph::markdown_table());
            Ok(true)
        }
        // The process reads its own arguments after `process <name>`.
        Command::Process { name, .. } => return run::run_process_by_name(name),
    };
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}

/// `dimu replay ... | head` ends the command as it ends `cat`: by SIGPIPE's default action,
/// quietly, instead of a panic in `println!` (Rust ignores SIGPIPE, so a write to a closed
/// pipe fails with EPIPE). Not for the pipeline's processes, whose sockets must not kill them.
fn end_quietly_on_a_closed_stdout() {
    // SAFETY: restoring a signal's default disposition before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
