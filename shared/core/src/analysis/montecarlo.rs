//! Monte Carlo consistency: NEES (whole state and per block) and NIS against their 95 %
//! chi-square bands, and the spread of the errors against the filter's sigma.

use super::chi_square::mean_band_95;
use crate::filter::StepOutcome;
use crate::offline::{OfflineRun, StepView};
use crate::scenario::Scenario;
use crate::state::{BLOCKS, Block, STATE_COUNT, StateMatrix, StateVector};
use rayon::prelude::*;

pub const BLOCK_COUNT: usize = BLOCKS.len();

/// One run's consistency trace, sampled every `every` samples.
#[derive(Debug, Clone)]
pub struct RunTrace {
    pub time_s: Vec<f64>,
    pub nees: Vec<f64>,
    pub nees_blocks: Vec<[f64; BLOCK_COUNT]>,
    pub nis: Vec<f64>,
    /// Errors and variances at the same times, for the spread-versus-sigma check.
    pub errors: Vec<StateVector>,
    pub variances: Vec<StateVector>,
    pub final_attitude_error_compensated_rad: f64,
    pub final_attitude_error_raw_rad: f64,
    pub refused_or_gated: u64,
}

/// `e^T P^-1 e`, or NaN if P is not positive definite.
pub fn nees(error: &StateVector, covariance: &StateMatrix, block: &Block) -> f64 {
    let e = error.rows(block.start, block.len).into_owned();
    let p = covariance
        .view((block.start, block.start), (block.len, block.len))
        .into_owned();
    match p.cholesky() {
        Some(chol) => chol
            .l()
            .solve_lower_triangular(&e)
            .map_or(f64::NAN, |w| w.norm_squared()),
        None => f64::NAN,
    }
}

const WHOLE: Block = Block {
    name: "state",
    start: 0,
    len: STATE_COUNT,
};

/// Runs one scenario and records its consistency trace every `every` samples.
pub fn trace_run(scenario: &Scenario, every: usize) -> RunTrace {
    let mut run = OfflineRun::new(scenario);
    let capacity = run.sample_count() / every + 1;
    let mut trace = RunTrace {
        time_s: Vec::with_capacity(capacity),
        nees: Vec::with_capacity(capacity),
        nees_blocks: Vec::with_capacity(capacity),
        nis: Vec::with_capacity(capacity),
        errors: Vec::with_capacity(capacity),
        variances: Vec::with_capacity(capacity),
        final_attitude_error_compensated_rad: 0.0,
        final_attitude_error_raw_rad: 0.0,
        refused_or_gated: 0,
    };
    while let Some(step) = run.next_step() {
        trace.final_attitude_error_compensated_rad = step.attitude.compensated_error_rad;
        trace.final_attitude_error_raw_rad = step.attitude.raw_error_rad;
        if step.sample.index == 0 || !(step.sample.index as usize).is_multiple_of(every) {
            continue;
        }
        record(&mut trace, &step);
    }
    let c = run.filter().counters();
    trace.refused_or_gated = c.refused + c.gated;
    trace
}

/// Records one step. A refused sample leaves the estimate at an earlier sample's time, so
/// its NEES is not this sample's: NaN, left out of the means; the NIS counts only where an
/// update was tried.
fn record(trace: &mut RunTrace, step: &StepView<'_>) {
    let e = step.state_error();
    let p = step.filter.covariance();
    trace.time_s.push(step.sample.time_s);
    let (nees_now, nis_now) = match step.report {
        Ok(r) => {
            let tried = matches!(r.outcome, StepOutcome::Updated | StepOutcome::Gated);
            (true, if tried { r.nis } else { f64::NAN })
        }
        Err(_) => (false, f64::NAN),
    };
    let nees_of = |block: &Block| {
        if nees_now {
            nees(&e, p, block)
        } else {
            f64::NAN
        }
    };
    trace.nees.push(nees_of(&WHOLE));
    trace
        .nees_blocks
        .push(std::array::from_fn(|i| nees_of(&BLOCKS[i])));
    trace.nis.push(nis_now);
    trace.errors.push(e);
    trace.variances.push(p.diagonal());
}

/// A mean statistic over time and how often it sat inside its band.
#[derive(Debug, Clone)]
pub struct BandCheck {
    pub name: String,
    pub dof: usize,
    pub band: (f64, f64),
    pub mean: Vec<f64>,
    /// Share of the time steps after the settling time whose mean lies in the band.
    pub fraction_in_band: f64,
    /// Mean of the mean statistic after the settling time (expected: dof).
    pub time_average: f64,
}

#[derive(Debug, Clone)]
pub struct MonteCarloSummary {
    pub runs: usize,
    pub settle_time_s: f64,
    pub time_s: Vec<f64>,
    /// Whole state, then each block, then NIS.
    pub checks: Vec<BandCheck>,
    /// Per state at the last time: Monte Carlo standard deviation of the error, RMS of the
    /// filter's sigma, and the mean error.
    pub final_spread: Vec<StateSpread>,
    pub mean_final_attitude_error_compensated_rad: f64,
    pub mean_final_attitude_error_raw_rad: f64,
    pub refused_or_gated: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateSpread {
    pub sample_std: f64,
    pub filter_sigma: f64,
    pub mean_error: f64,
}

/// Runs `runs` seeds (the scenario's seed, seed + 1, ...) on all cores.
pub fn monte_carlo(
    scenario: &Scenario,
    runs: usize,
    settle_time_s: f64,
    on_run_done: impl Fn() + Sync,
) -> MonteCarloSummary {
    assert!(runs >= 2, "a Monte Carlo study needs at least two runs");
    let every = ((scenario.run.sample_rate_hz / 100.0).round() as usize).max(1);
    let traces: Vec<RunTrace> = (0..runs as u64)
        .into_par_iter()
        .map(|i| {
            let mut s = scenario.clone();
            s.run.seed = scenario.run.seed.wrapping_add(i);
            let trace = trace_run(&s, every);
            on_run_done();
            trace
        })
        .collect();
    summarise(&traces, settle_time_s)
}

/// Combines run traces into band checks and spreads.
pub fn summarise(traces: &[RunTrace], settle_time_s: f64) -> MonteCarloSummary {
    let runs = traces.len();
    let time_s = traces[0].time_s.clone();
    let steps = time_s.len();
    // The mean over the runs that have a value at that time (a refused sample has none).
    let mean_of = |f: &dyn Fn(&RunTrace, usize) -> f64| -> Vec<f64> {
        (0..steps)
            .map(|k| {
                let (sum, n) = traces
                    .iter()
                    .map(|t| f(t, k))
                    .filter(|v| !v.is_nan())
                    .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
                if n == 0 { f64::NAN } else { sum / n as f64 }
            })
            .collect()
    };
    let check = |name: &str, dof: usize, mean: Vec<f64>| {
        let band = mean_band_95(dof, runs);
        let settled: Vec<f64> = time_s
            .iter()
            .zip(&mean)
            .filter(|(t, m)| **t >= settle_time_s && !m.is_nan())
            .map(|(_, m)| *m)
            .collect();
        let inside = settled
            .iter()
            .filter(|m| **m >= band.0 && **m <= band.1)
            .count();
        BandCheck {
            name: name.to_string(),
            dof,
            band,
            fraction_in_band: inside as f64 / settled.len().max(1) as f64,
            time_average: settled.iter().sum::<f64>() / settled.len().max(1) as f64,
            mean,
        }
    };
    let mut checks = vec![check("nees_state", STATE_COUNT, mean_of(&|t, k| t.nees[k]))];
    for (i, block) in BLOCKS.iter().enumerate() {
        checks.push(check(
            &format!("nees_{}", block.name),
            block.len,
            mean_of(&|t, k| t.nees_blocks[k][i]),
        ));
    }
    checks.push(check("nis", 3, mean_of(&|t, k| t.nis[k])));
    let last = steps - 1;
    let final_spread = (0..STATE_COUNT)
        .map(|i| {
            let errors: Vec<f64> = traces.iter().map(|t| t.errors[last][i]).collect();
            let mean_error = errors.iter().sum::<f64>() / runs as f64;
            let variance =
                errors.iter().map(|e| (e - mean_error).powi(2)).sum::<f64>() / (runs - 1) as f64;
            let mean_p = traces.iter().map(|t| t.variances[last][i]).sum::<f64>() / runs as f64;
            StateSpread {
                sample_std: variance.sqrt(),
                filter_sigma: mean_p.sqrt(),
                mean_error,
            }
        })
        .collect();
    let mean = |f: &dyn Fn(&RunTrace) -> f64| traces.iter().map(f).sum::<f64>() / runs as f64;
    MonteCarloSummary {
        runs,
        settle_time_s,
        checks,
        final_spread,
        mean_final_attitude_error_compensated_rad: mean(&|t| {
            t.final_attitude_error_compensated_rad
        }),
        mean_final_attitude_error_raw_rad: mean(&|t| t.final_attitude_error_raw_rad),
        refused_or_gated: traces.iter().map(|t| t.refused_or_gated).sum(),
        time_s,
    }
}
