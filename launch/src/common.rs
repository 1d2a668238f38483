//! What every subcommand shares: the scenario arguments, the output folder, progress bars
//! and plain-text tables.

use anyhow::{Context, Result};
use clap::Args;
use dimu_core::scenario::Scenario;
use dimu_runtime::placement::load_scenario;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Args)]
pub struct ScenarioArgs {
    /// Scenario file (TOML, datasheet units); the embedded paper scenario when omitted.
    pub scenario: Option<PathBuf>,
    /// Override one scenario value, e.g. `--set gyro.arw_deg_sqrt_h=0.5` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Folder for the CSV, SVG and JSON files.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print one machine-readable JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
}

impl ScenarioArgs {
    pub fn load(&self) -> Result<Scenario> {
        Ok(load_scenario(self.scenario.as_deref(), &self.overrides)?)
    }

    /// Creates the output folder (default `runs/<command>`) and records the scenario in it.
    pub fn output_dir(&self, command: &str, scenario: &Scenario) -> Result<PathBuf> {
        let dir = self
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs").join(command));
        self.output_dir_at(dir, scenario)
    }

    /// Creates `dir` and records the scenario in it as `scenario.toml`.
    pub fn output_dir_at(&self, dir: PathBuf, scenario: &Scenario) -> Result<PathBuf> {
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("creating output folder {}", dir.display()))?;
        write_file(&dir.join("scenario.toml"), &scenario.to_toml_string())?;
        Ok(dir)
    }
}

pub fn write_file(path: &Path, text: &str) -> Result<()> {
    // Beside it, then renamed over it: a full disk leaves the old file or none, never a
    // truncated one (an empty `summary.json` that no reader can parse).
    let mut staged = path.as_os_str().to_owned();
    staged.push(".partial");
    let staged = std::path::PathBuf::from(staged);
    let written = std::fs::write(&staged, text)
        .and_then(|()| std::fs::rename(&staged, path))
        .with_context(|| format!("writing {}", path.display()));
    if written.is_err() {
        let _ = std::fs::remove_file(&staged);
    }
    written
}

/// A progress bar on stderr; hidden when stderr is not a terminal or JSON is requested.
pub fn progress(total: u64, what: &str, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{msg:>12} [{bar:40}] {pos}/{len} ({elapsed}, {eta} left)")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

/// Renders rows as an aligned text table; the first row is the header.
pub fn table(rows: &[Vec<String>]) -> String {
    let columns = rows.iter().map(Vec::len).max().unwrap_or(0);
    let widths: Vec<usize> = (0..columns)
        .map(|c| {
            rows.iter()
                .filter_map(|r| r.get(c))
                .map(|s| s.chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut out = String::new();
    for (i, row) in rows.iter().enumerate() {
        let line: Vec<String> = row
            .iter()
            .enumerate()
            .map(|(c, cell)| format!("{cell:>width$}", width = widths[c]))
            .collect();
        out.push_str(line.join("  ").trim_end());
        out.push('\n');
        if i == 0 {
            out.push_str(&"-".repeat(widths.iter().sum::<usize>() + 2 * columns.saturating_sub(1)));
            out.push('\n');
        }
    }
    out
}

/// Formats a number with a sensible number of significant digits for a table.
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.3e}")
    } else {
        format!("{v:.4}")
    }
}
