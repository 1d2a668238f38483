//! `dimu doctor`: a preflight that says, for this machine, whether a run of the scenario
//! can meet its deadline and what to change. The shell gathers the [`facts::Facts`] (the
//! kernel's files under `--root`, this process's limits, a short steal and wake-up jitter
//! measurement on the scenario's real-time cores); pure [`checks`] turn them into pass /
//! warn / fail with the value seen and the fix. Exit status 0 when no check fails (a run
//! can meet its deadline), 1 otherwise.
//!
//! Every `dimu run` records the same checks, without the measurements, in its
//! `summary.json` (`"doctor"`, from [`record_for_run`]).

pub mod checks;
pub mod facts;
#[cfg(test)]
mod tests;

use anyhow::Result;
use checks::{Check, Needs, Status};
use clap::Args;
use dimu_core::scenario::Scenario;
use dimu_runtime::placement::load_scenario;
use dimu_runtime::platform::StealReading;
use facts::{CoreJitter, Facts, Jitter, Steal, under};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Args)]
pub struct DoctorArgs {
    /// Scenario file (TOML); the embedded paper scenario when omitted.
    pub scenario: Option<PathBuf>,
    /// Override one scenario value, e.g. `--set pipeline.hold_cpu_dma_latency=true`
    /// (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Read every /proc and /sys path under DIR instead of / (a fake tree for tests; the
    /// limits and the measurements are still this machine's).
    #[arg(long, value_name = "DIR", default_value = "/")]
    pub root: PathBuf,
    /// Seconds of wake-up jitter measurement, on all the scenario's real-time cores at once
    /// (0: none; the steal is then measured over half a second).
    #[arg(long, default_value_t = 2.0)]
    pub jitter_s: f64,
}

/// Runs the doctor; `Ok(false)` (exit status 1) when a check fails.
pub fn run(args: &DoctorArgs) -> Result<bool> {
    if !(args.jitter_s.is_finite() && (0.0..=600.0).contains(&args.jitter_s)) {
        anyhow::bail!(
            "--jitter-s must be between 0 and 600 seconds, not {}",
            args.jitter_s
        );
    }
    let scenario = load_scenario(args.scenario.as_deref(), &args.overrides)?;
    let needs = Needs::of(&scenario);
    let mut facts = gather(&args.root, &needs);
    measure(&mut facts, &needs, args.jitter_s)?;
    let checks = checks::all(&facts, &needs);
    let ready = checks::ready(&checks);
    let name = args
        .scenario
        .as_ref()
        .map_or("the default scenario".to_string(), |p| {
            p.display().to_string()
        });
    if args.json {
        let out = json!({
            "command": "doctor",
            "scenario": name,
            "root": args.root,
            "ready": ready,
            "deadline_us": needs.period_ns as f64 / 1e3,
            "real_time_cores": needs.rt_cores,
            "checks": checks,
        });
        print_out(&format!("{}\n", serde_json::to_string_pretty(&out)?));
    } else {
        print_out(&render(&name, &args.root, &needs, &checks));
    }
    Ok(ready)
}

/// Writes to stdout; a reader that went away (`dimu doctor | head`) is not an error of the
/// doctor's, and the exit status still says whether the machine is ready.
fn print_out(text: &str) {
    use std::io::Write;
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
}

/// The files under `root` and this process's limits, for the scenario's cores.
pub fn gather(root: &Path, needs: &Needs) -> Facts {
    Facts {
        root: root.to_path_buf(),
        files: facts::gather_files(root, &needs.cores),
        live: facts::gather_live(root),
        steal: None,
        jitter: None,
    }
}

fn read_steal(root: &Path) -> Option<StealReading> {
    StealReading::parse(&std::fs::read_to_string(under(root, "/proc/stat")).ok()?)
}

/// Measures the hypervisor's steal and, for `jitter_s` > 0, the wake-up lateness on the
/// scenario's real-time cores (those the launcher may use), at its highest priority and
/// its period.
fn measure(facts: &mut Facts, needs: &Needs, jitter_s: f64) -> Result<()> {
    let before = read_steal(&facts.root);
    let started = Instant::now();
    if jitter_s > 0.0 {
        let mut cores: Vec<usize> = if needs.rt_cores.is_empty() {
            needs.cores.clone()
        } else {
            needs.rt_cores.clone()
        };
        let allowed = dimu_runtime::rt::placeable_cores().unwrap_or_default();
        cores.retain(|c| allowed.contains(c));
        if cores.is_empty() {
            cores = facts.live.affinity.clone();
        }
        let period_ns = needs.period_ns.max(1);
        let count = ((jitter_s * 1e9 / period_ns as f64) as u64).max(1);
        let results = crate::jitter::measure(&cores, needs.max_fifo_priority, period_ns, count)?;
        let mut warnings: Vec<String> = results.iter().flat_map(|r| r.warnings.clone()).collect();
        warnings.dedup();
        facts.jitter = Some(Jitter {
            seconds: jitter_s,
            period_ns,
            fifo_priority: needs.max_fifo_priority,
            cores: results
                .iter()
                .map(|r| {
                    let s = r.latency.summary().end_to_end;
                    CoreJitter {
                        core: r.core,
                        wakeups: s.count,
                        p99_ns: s.p99_ns,
                        max_ns: s.exact_max_ns,
                        late: r.latency.deadline_misses(),
                    }
                })
                .collect(),
            warnings,
        });
    } else {
        std::thread::sleep(Duration::from_millis(500));
    }
    if let (Some(before), Some(after)) = (before, read_steal(&facts.root)) {
        facts.steal = Some(Steal {
            seconds: started.elapsed().as_secs_f64(),
            per_core_ms: after.per_core_ms_since(&before),
        });
    }
    Ok(())
}

/// The checks of this machine for `scenario` without the measurements, for a run's
/// `summary.json`.
pub fn record_for_run(scenario: &Scenario) -> Value {
    let needs = Needs::of(scenario);
    let facts = gather(Path::new("/"), &needs);
    let checks = checks::all(&facts, &needs);
    json!({
        "ready": checks::ready(&checks),
        "measured": false,
        "checks": checks,
    })
}

/// The report as a table: one row per check, its fix on the line below.
pub fn render(scenario: &str, root: &Path, needs: &Needs, checks: &[Check]) -> String {
    let name_width = checks
        .iter()
        .map(|c| c.name.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let mut out = format!(
        "Preflight of {scenario} on this machine{}: deadline {} us (one sample period), \
         real-time cores {}.\n\n",
        if root == Path::new("/") {
            String::new()
        } else {
            format!(" (files under {})", root.display())
        },
        needs.period_ns as f64 / 1e3,
        if needs.rt_cores.is_empty() {
            "none".to_string()
        } else {
            dimu_runtime::platform::format_cpu_list(&needs.rt_cores)
        }
    );
    out.push_str(&format!("{:<name_width$}  status  value\n", "check"));
    out.push_str(&format!("{}  ------  -----\n", "-".repeat(name_width)));
    for c in checks {
        out.push_str(&format!(
            "{:<name_width$}  {:<6}  {}\n",
            c.name,
            c.status.label(),
            c.value
        ));
        if !c.fix.is_empty() {
            out.push_str(&format!("{:<name_width$}          fix: {}\n", "", c.fix));
        }
    }
    let count = |s: Status| checks.iter().filter(|c| c.status == s).count();
    let (fails, warns) = (count(Status::Fail), count(Status::Warn));
    out.push('\n');
    if fails == 0 {
        out.push_str(&format!(
            "Ready: nothing keeps a run from meeting its deadline ({warns} warning{}).\n",
            if warns == 1 { "" } else { "s" }
        ));
    } else {
        out.push_str(&format!(
            "Not ready: {fails} check{} fail{} ({warns} warning{}); exit status 1.\n",
            if fails == 1 { "" } else { "s" },
            if fails == 1 { "s" } else { "" },
            if warns == 1 { "" } else { "s" }
        ));
    }
    out
}
