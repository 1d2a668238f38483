//! The SVG timeline of a run's worst misses: per miss, each core a row, each process's work
//! on it a bar in its colour, each hop's wake-up lateness a thin light bar above, the
//! deadline a red line: the stall and what it did downstream.

use super::forensics::Miss;
use crate::plot::{TimelineBar, TimelinePanel, timeline as draw};
use dimu_runtime::graph::ProcessId;
use std::path::Path;

/// Draws `misses` into `path`.
pub fn timeline(path: &Path, misses: &[&Miss], deadline_ns: u64) -> anyhow::Result<()> {
    let series: Vec<&str> = ProcessId::ALL.iter().rev().map(|p| p.name()).collect();
    let deadline_us = deadline_ns as f64 / 1e3;
    let panels: Vec<TimelinePanel> = misses
        .iter()
        .map(|m| {
            let mut cores: Vec<usize> = m.timeline.iter().filter_map(|b| b.core).collect();
            cores.sort_unstable();
            cores.dedup();
            let rel = |t: u64| (t as f64 - m.sample_time_ns as f64) / 1e3;
            let bars = m
                .timeline
                .iter()
                .filter_map(|b| {
                    Some(TimelineBar {
                        row: cores.iter().position(|c| Some(*c) == b.core)?,
                        x0: rel(b.start_ns),
                        x1: rel(b.end_ns),
                        series: series.iter().position(|s| *s == b.process)?,
                        thin: b.lateness,
                    })
                })
                .collect();
            let end = m.end_to_end_us.max(deadline_us);
            let who = m.process.as_deref().unwrap_or("-");
            let holder = m
                .holder
                .as_deref()
                .map_or(String::new(), |h| format!(", held by {h}"));
            let probe = m
                .probe_late_us
                .map_or(String::new(), |p| format!("; probe late {p:.0} us"));
            TimelinePanel {
                caption: format!(
                    "sample {}: {:.0} us end to end; first cause {} in {who}{holder} ({:.0} us over \
                     baseline){probe}",
                    m.sample_index,
                    m.end_to_end_us,
                    m.cause.name(),
                    m.excess_us
                ),
                rows: cores.iter().map(|c| format!("core {c}")).collect(),
                bars,
                marker_x: deadline_us,
                x_range: (-0.2 * deadline_us)..(end + 0.2 * deadline_us),
            }
        })
        .collect();
    draw(
        path,
        "Worst deadline misses: each hop's work on its core (thin: its wake-up lateness)",
        "time after the sample's instant [us] (red: the deadline)",
        &series,
        &panels,
    )
}
