//! `dimu export RUN`: an older run's `recorder_log.bin` as MCAP, with the same channels as
//! a new run's `run.mcap` (so that it opens in Foxglove and `dimu replay` reads it).

use anyhow::{Context, Result, bail};
use dimu_core::scenario::Scenario;
use dimu_recording::mcap::export_log;
use dimu_recording::sink::LOG_FILE;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ExportArgs {
    /// A run folder, or its `recorder_log.bin` (the `scenario.toml` beside it gives the
    /// settings).
    pub run: PathBuf,
    /// The MCAP file to write (default: `recorder_log.mcap` beside the log).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

pub fn run(args: &ExportArgs) -> Result<()> {
    let log = if args.run.is_dir() {
        args.run.join(LOG_FILE)
    } else {
        args.run.clone()
    };
    if !log.exists() {
        bail!(
            "{} does not exist (export reads a run's {LOG_FILE})",
            log.display()
        );
    }
    let scenario_path = log.with_file_name("scenario.toml");
    let scenario_toml = std::fs::read_to_string(&scenario_path).with_context(|| {
        format!(
            "reading {} (the settings of the run whose log this is)",
            scenario_path.display()
        )
    })?;
    let scenario =
        Scenario::from_toml_str(&scenario_toml, &scenario_path.display().to_string(), &[])?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| log.with_extension("mcap"));
    let (counts, damage) = export_log(&log, &scenario_toml, scenario.run.sample_rate_hz, &out)?;
    println!(
        "Wrote {}: {} messages of the log and {} viewable ones, {:.1} MB.",
        out.display(),
        counts.raw_messages,
        counts.view_messages,
        counts.bytes as f64 / 1e6
    );
    if let Some(damage) = damage {
        println!("The log is damaged; everything before the damage was exported: {damage}");
    }
    Ok(())
}
