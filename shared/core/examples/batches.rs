//! How often does a consistent filter meet the "mean NEES in its 95 % band for 90 % of the
//! time" criterion with one 50-run batch? Runs `8 x 50` seeds and prints, per disjoint batch,
//! the share of time each check spends in its band.
//!
//! `cargo run --release -p dimu-core --example batches [-- key=value ...]`

use dimu_core::analysis::montecarlo::{summarise, trace_run};
use dimu_core::scenario::Scenario;
use rayon::prelude::*;

const BATCHES: usize = 8;
const RUNS_PER_BATCH: usize = 50;

fn main() {
    let overrides: Vec<String> = std::env::args().skip(1).collect();
    let scenario = Scenario::load(None, &overrides).unwrap_or_else(|e| {
        eprintln!("error: {e}");
        std::process::exit(1)
    });
    let every = (scenario.run.sample_rate_hz / 100.0).round().max(1.0) as usize;
    let traces: Vec<_> = (0..(BATCHES * RUNS_PER_BATCH) as u64)
        .into_par_iter()
        .map(|i| {
            let mut s = scenario.clone();
            s.run.seed += i;
            trace_run(&s, every)
        })
        .collect();
    let pooled = summarise(&traces, 5.0);
    let names: Vec<&str> = pooled.checks.iter().map(|c| c.name.as_str()).collect();
    println!(
        "share of time in band after 5 s, per batch of {RUNS_PER_BATCH} runs: {}",
        names.join(", ")
    );
    let mut passing = 0;
    for (b, batch) in traces.chunks(RUNS_PER_BATCH).enumerate() {
        let summary = summarise(batch, 5.0);
        let shares: Vec<String> = summary
            .checks
            .iter()
            .map(|c| format!("{:5.1}", 100.0 * c.fraction_in_band))
            .collect();
        let all = summary.checks.iter().all(|c| c.fraction_in_band >= 0.9);
        passing += usize::from(all);
        let first = scenario.run.seed + (b * RUNS_PER_BATCH) as u64;
        println!(
            "seeds {first}..{}: {} {}",
            first + RUNS_PER_BATCH as u64 - 1,
            shares.join(" "),
            if all { "all pass" } else { "" }
        );
    }
    println!("{passing} of {BATCHES} batches meet every check; pooled time averages:");
    for c in &pooled.checks {
        println!(
            "  {:24} {:8.3} for {} dof (band of {} runs {:.2}..{:.2})",
            c.name, c.time_average, c.dof, pooled.runs, c.band.0, c.band.1
        );
    }
}
