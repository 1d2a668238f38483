//! `dimu`: the command-line front end of the dual rotating-IMU attitude system.

mod common;
mod covariance;
mod montecarlo;
mod plot;
mod simulate;

use clap::{Parser, Subcommand};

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
    Simulate(common::ScenarioArgs),
    /// N runs on all cores: NEES and NIS against their 95 % bands, spread against sigma.
    Montecarlo(montecarlo::MonteCarloArgs),
    /// The paper's Fig. 5: end-of-run sigma of IMU A's bias and scale factor over a grid
    /// of gyro noise x encoder noise.
    Covariance(covariance::CovarianceArgs),
}

fn main() {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Simulate(args) => simulate::run(args),
        Command::Montecarlo(args) => montecarlo::run(args),
        Command::Covariance(args) => covariance::run(args),
    };
    if let Err(error) = result {
        eprintln!("error: {error:#}");
        std::process::exit(1);
    }
}
