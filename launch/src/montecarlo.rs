//! `dimu montecarlo`: N seeded runs on all cores; NEES (whole state and per block) and NIS
//! against their 95 % chi-square bands, and the Monte Carlo spread against the filter's
//! sigma.

use crate::common::{ScenarioArgs, num, progress, table, write_file};
use crate::plot::{Series, lines};
use anyhow::{Result, bail};
use clap::Args;
use dimu_core::analysis::montecarlo::monte_carlo;
use dimu_core::state::STATES;
use serde_json::json;
use std::fmt::Write as _;
use std::time::Instant;

#[derive(Debug, Clone, Args)]
pub struct MonteCarloArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Number of runs (seeds: the scenario's seed and the following ones).
    #[arg(long, default_value_t = 100)]
    pub runs: usize,
    /// Time after which the bands are checked, s.
    #[arg(long, default_value_t = 5.0)]
    pub settle_s: f64,
}

pub fn run(args: &MonteCarloArgs) -> Result<()> {
    if args.runs < 2 {
        bail!(
            "--runs {} is too few: a Monte Carlo study needs at least two runs",
            args.runs
        );
    }
    let scenario = args.scenario.load()?;
    scenario.require_end("`dimu montecarlo`")?;
    let dir = args.scenario.output_dir("montecarlo", &scenario)?;
    let bar = progress(args.runs as u64, "montecarlo", args.scenario.json);
    let started = Instant::now();
    let summary = monte_carlo(&scenario, args.runs, args.settle_s, || bar.inc(1));
    let elapsed_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();

    let mut csv = String::from("time_s");
    for c in &summary.checks {
        write!(csv, ",mean_{}", c.name).expect("write to String");
    }
    csv.push('\n');
    for (k, t) in summary.time_s.iter().enumerate() {
        write!(csv, "{t}").expect("write to String");
        for c in &summary.checks {
            write!(csv, ",{}", c.mean[k]).expect("write to String");
        }
        csv.push('\n');
    }
    let nees_csv = dir.join("nees_nis.csv");
    write_file(&nees_csv, &csv)?;

    let mut spread_csv = String::from("state,mc_std,filter_sigma,ratio,mean_error\n");
    for (s, sp) in STATES.iter().zip(&summary.final_spread) {
        let k = s.to_display.abs();
        writeln!(
            spread_csv,
            "{},{},{},{},{}",
            s.name,
            sp.sample_std * k,
            sp.filter_sigma * k,
            sp.sample_std / sp.filter_sigma,
            sp.mean_error * s.to_display
        )
        .expect("write to String");
    }
    let spread_path = dir.join("spread_vs_sigma.csv");
    write_file(&spread_path, &spread_csv)?;

    let mut svgs = Vec::new();
    for c in &summary.checks {
        let path = dir.join(format!("{}.svg", c.name));
        lines(
            &path,
            &format!(
                "Mean {} over {} runs ({} dof) and its 95 % band",
                c.name, summary.runs, c.dof
            ),
            "time [s]",
            &format!("mean {}", c.name),
            &[Series {
                name: &c.name,
                x: &summary.time_s,
                y: &c.mean,
            }],
            Some(c.band),
            false,
        )?;
        svgs.push(path);
    }

    let all_pass = summary.checks.iter().all(|c| c.fraction_in_band >= 0.9);
    if args.scenario.json {
        let checks: serde_json::Map<String, serde_json::Value> = summary
            .checks
            .iter()
            .map(|c| {
                (c.name.clone(), json!({"dof": c.dof, "band": [c.band.0, c.band.1], "time_average": c.time_average, "fraction_in_band": c.fraction_in_band}))
            })
            .collect();
        let spread: serde_json::Map<String, serde_json::Value> = STATES
            .iter()
            .zip(&summary.final_spread)
            .map(|(s, sp)| (s.name.to_string(), json!({"mc_std": sp.sample_std * s.to_display.abs(), "filter_sigma": sp.filter_sigma * s.to_display.abs(), "ratio": sp.sample_std / sp.filter_sigma})))
            .collect();
        let out = json!({
            "command": "montecarlo",
            "runs": summary.runs,
            "first_seed": scenario.run.seed,
            "settle_s": summary.settle_time_s,
            "elapsed_s": elapsed_s,
            "checks": checks,
            "all_in_band_90_percent": all_pass,
            "final_spread": spread,
            "mean_final_attitude_error_compensated_mrad": summary.mean_final_attitude_error_compensated_rad * 1e3,
            "mean_final_attitude_error_raw_mrad": summary.mean_final_attitude_error_raw_rad * 1e3,
            "samples_refused_or_gated": summary.refused_or_gated,
            "files": {"nees_nis_csv": nees_csv, "spread_csv": spread_path, "svg": svgs},
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "{} runs of {} s at {} Hz (seeds {}..{}), {:.1} s on all cores.\n",
        summary.runs,
        scenario.run.duration_s,
        scenario.run.sample_rate_hz,
        scenario.run.seed,
        scenario.run.seed + summary.runs as u64 - 1,
        elapsed_s
    );
    let mut rows = vec![vec![
        "check".to_string(),
        "dof".into(),
        "95 % band of the mean".into(),
        "time average".into(),
        "in band".into(),
    ]];
    for c in &summary.checks {
        rows.push(vec![
            c.name.clone(),
            c.dof.to_string(),
            format!("{:.2} .. {:.2}", c.band.0, c.band.1),
            format!("{:.3}", c.time_average),
            format!("{:.1} %", 100.0 * c.fraction_in_band),
        ]);
    }
    println!("After the first {} s:", summary.settle_time_s);
    print!("{}", table(&rows));
    println!("\nSpread of the errors at the end against the filter's sigma:");
    let mut rows = vec![vec![
        "state".to_string(),
        "MC std".into(),
        "filter sigma".into(),
        "ratio".into(),
    ]];
    for (s, sp) in STATES.iter().zip(&summary.final_spread) {
        let k = s.to_display.abs();
        rows.push(vec![
            s.name.to_string(),
            num(sp.sample_std * k),
            num(sp.filter_sigma * k),
            format!("{:.2}", sp.sample_std / sp.filter_sigma),
        ]);
    }
    print!("{}", table(&rows));
    println!(
        "\nMean attitude error at the end: {:.4} mrad compensated, {:.4} mrad raw. Samples refused or gated: {}.",
        summary.mean_final_attitude_error_compensated_rad * 1e3,
        summary.mean_final_attitude_error_raw_rad * 1e3,
        summary.refused_or_gated
    );
    println!("Files in {}", dir.display());
    Ok(())
}
