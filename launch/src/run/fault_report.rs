//! The faults of a run: each one's outcome from `faults.json` and the recorder's log, as a
//! table and as `fault_report.json`.

use super::supervisor::Restart;
use crate::common::{table, write_file};
use anyhow::{Context, Result};
use dimu_core::scenario::Scenario;
use dimu_recording::assess::{FaultLog, FaultOutcome, Timeline, assess};
use dimu_recording::log::LogReader;
use dimu_recording::sink::LOG_FILE;
use std::path::Path;

/// The outcome of every fault of the run in `dir`; empty if it had none.
pub fn outcomes(
    dir: &Path,
    scenario: &Scenario,
    restarts: &[Restart],
) -> Result<Vec<FaultOutcome>> {
    let path = dir.join("faults.json");
    let log: FaultLog = match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text)
            .with_context(|| format!("{} is malformed", path.display()))?,
        Err(_) => return Ok(Vec::new()),
    };
    if log.faults.is_empty() {
        return Ok(Vec::new());
    }
    let timeline = read_timeline(dir, scenario.sample_period_s());
    let restarted: Vec<(String, f64)> = restarts
        .iter()
        .map(|r| {
            let sample_s = scenario.timing().sample_s(r.detected_s);
            (r.process.to_string(), sample_s)
        })
        .collect();
    let outcomes = assess(&log, &timeline, &restarted);
    write_file(
        &dir.join("fault_report.json"),
        &serde_json::to_string_pretty(&outcomes)?,
    )?;
    Ok(outcomes)
}

/// Every recorder log of the run (an earlier recorder's parts first), up to the first
/// damage in each.
fn read_timeline(dir: &Path, period_s: f64) -> Timeline {
    let mut timeline = Timeline::new(period_s);
    let parts = (1..)
        .map(|n| dir.join(format!("{LOG_FILE}.part{n}")))
        .take_while(|p| p.exists());
    for path in parts.chain(std::iter::once(dir.join(LOG_FILE))) {
        match LogReader::open(&path) {
            Ok(reader) => {
                for record in reader {
                    match record {
                        Ok(r) => timeline.add(&r),
                        Err(e) => {
                            dimu_runtime::log_line!(
                                "warning: {e} (the fault report uses what came before)"
                            );
                            break;
                        }
                    }
                }
            }
            Err(e) => dimu_runtime::log_line!("warning: {e}"),
        }
    }
    timeline
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |v| format!("{v:.digits$}"))
}

/// The columns after a fault's name and its run's ending.
pub const COLUMNS: [&str; 7] = [
    "first detected by",
    "after ms",
    "response",
    "recovery s",
    "lost",
    "sigma during/after",
    "att. mrad during/after",
];

/// One outcome's cells under [`COLUMNS`].
pub fn cells(o: &FaultOutcome) -> Vec<String> {
    vec![
        o.detected_by
            .clone()
            .unwrap_or_else(|| "NOT DETECTED".into()),
        opt(o.detection_latency_ms, 1),
        o.response.clone(),
        o.recovery_s
            .map_or("not recovered".into(), |r| format!("{r:.2}")),
        o.samples_lost.to_string(),
        format!(
            "{}/{}",
            opt(o.during.worst_sigma_ratio, 1),
            opt(o.after.worst_sigma_ratio, 1)
        ),
        format!(
            "{}/{}",
            opt(o.during.worst_attitude_error_mrad, 2),
            opt(o.after.worst_attitude_error_mrad, 2)
        ),
    ]
}

/// The table of [`FaultOutcome`]s.
pub fn render(outcomes: &[FaultOutcome]) -> String {
    let mut header = vec!["fault".to_string(), "at s".to_string()];
    header.extend(COLUMNS.map(String::from));
    let mut rows = vec![header];
    for o in outcomes {
        let mut row = vec![format!("{} {}", o.target, o.kind), opt(o.injected_s, 2)];
        row.extend(cells(o));
        rows.push(row);
    }
    table(&rows)
}
