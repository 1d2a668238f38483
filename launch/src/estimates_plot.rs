//! The estimate-error plot, drawn from an `estimates.csv` (as `simulate` and the recorder
//! write it: `time_s`, then `<state>,<state>_sigma,<state>_true` for every state).

use crate::plot::{EnvelopePanel, envelope_grid};
use anyhow::{Context, Result, bail};
use dimu_core::state::STATES;
use std::path::Path;

/// Draws every error state's error (estimate - truth) inside its +-3 sigma envelope.
pub fn plot_estimate_errors(csv: &Path, svg: &Path, title: &str) -> Result<()> {
    let text =
        std::fs::read_to_string(csv).with_context(|| format!("reading {}", csv.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name);
    let Some(time_col) = column("time_s") else {
        bail!("{}: no time_s column", csv.display())
    };
    let mut states = Vec::new();
    for s in STATES.iter().skip(2) {
        let sigma = format!("{}_sigma", s.name);
        let truth = format!("{}_true", s.name);
        match (column(s.name), column(&sigma), column(&truth)) {
            (Some(e), Some(sg), Some(t)) => states.push((s, e, sg, t)),
            _ => bail!("{}: columns of {} missing", csv.display(), s.name),
        }
    }
    let mut time_s = Vec::new();
    let mut errors = vec![Vec::new(); states.len()];
    let mut sigma3 = vec![Vec::new(); states.len()];
    for (row, line) in lines.enumerate() {
        let cells: Vec<f64> = line
            .split(',')
            .map(|c| c.parse().unwrap_or(f64::NAN))
            .collect();
        if cells.len() != header.len() {
            bail!(
                "{}: row {} has {} cells, the header {}",
                csv.display(),
                row + 2,
                cells.len(),
                header.len()
            );
        }
        time_s.push(cells[time_col]);
        for (i, (_, e, sg, t)) in states.iter().enumerate() {
            errors[i].push(cells[*e] - cells[*t]);
            sigma3[i].push(3.0 * cells[*sg]);
        }
    }
    let panels: Vec<EnvelopePanel> = states
        .iter()
        .enumerate()
        .map(|(i, (s, ..))| EnvelopePanel {
            name: s.name,
            unit: s.unit,
            error: &errors[i],
            sigma3: &sigma3[i],
        })
        .collect();
    envelope_grid(svg, title, &time_s, &panels)
}
