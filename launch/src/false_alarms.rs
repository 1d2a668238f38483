//! `dimu false-alarms`: clean flights of hours, offline, several seeds on all cores; every
//! health event the spare raises counted, and the false-alarm rate per flight hour with its
//! 95 % upper bound (`dimu_core::analysis::false_alarms`).

use crate::common::{ScenarioArgs, progress, table, write_file};
use anyhow::{Result, bail};
use clap::Args;
use dimu_core::analysis::false_alarms::{CleanFlight, clean_flights, event_rate};
use serde_json::json;
use std::time::Instant;

#[derive(Debug, Clone, Args)]
pub struct FalseAlarmsArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Length of each flight, hours (instead of the scenario's `run.duration_s`).
    #[arg(long)]
    pub hours: Option<f64>,
    /// Number of flights (seeds: the scenario's seed and the following ones).
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
}

pub fn run(args: &FalseAlarmsArgs) -> Result<bool> {
    let mut scenario = args.scenario.load()?;
    if !scenario.faults.is_empty() {
        bail!(
            "the scenario has {} [[fault]] tables: a false-alarm count needs clean flights",
            scenario.faults.len()
        );
    }
    if let Some(hours) = args.hours {
        if !(hours.is_finite() && hours > 0.0) {
            bail!("--hours {hours} is not a positive number of hours");
        }
        scenario.run.duration_s = hours * 3600.0;
    }
    scenario.require_end("`dimu false-alarms`")?;
    if args.seeds == 0 {
        bail!("--seeds 0: no flight to count alarms in");
    }
    let dir = args.scenario.output_dir("false-alarms", &scenario)?;
    let bar = progress(args.seeds, "flights", args.scenario.json);
    let started = Instant::now();
    let flights = clean_flights(&scenario, args.seeds, || bar.inc(1));
    let elapsed_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();

    let hours: f64 = flights.iter().map(|f| f.duration_s / 3600.0).sum();
    let alarms = event_rate(
        flights.iter().map(|f| f.alarms().count() as u64).sum(),
        hours,
    );
    let blaming = event_rate(
        flights.iter().map(|f| f.blaming().count() as u64).sum(),
        hours,
    );
    let report = json!({
        "command": "false-alarms",
        "flights": flights.iter().map(flight_json).collect::<Vec<_>>(),
        "flight_hours": hours,
        "alarms": rate_json(&alarms),
        "alarms_blaming_a_unit": rate_json(&blaming),
        "elapsed_s": elapsed_s,
    });
    let path = dir.join("false_alarms.json");
    write_file(&path, &serde_json::to_string_pretty(&report)?)?;
    if args.scenario.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(true);
    }
    println!(
        "{} clean flights of {:.2} h at {} Hz (seeds {}..{}), {:.0} s on all cores.\n",
        flights.len(),
        scenario.run.duration_s / 3600.0,
        scenario.run.sample_rate_hz,
        scenario.run.seed,
        scenario.run.seed + args.seeds - 1,
        elapsed_s
    );
    let mut rows = vec![vec![
        "seed".to_string(),
        "alarms".into(),
        "blaming a unit".into(),
        "samples refused".into(),
        "first alarm".into(),
    ]];
    for f in &flights {
        rows.push(vec![
            f.seed.to_string(),
            f.alarms().count().to_string(),
            f.blaming().count().to_string(),
            f.refused_samples.to_string(),
            f.alarms().next().map_or("-".into(), |e| {
                format!("{:.1} s: {}", e.time_s, e.describe())
            }),
        ]);
    }
    print!("{}", table(&rows));
    for (what, r) in [("Alarms", &alarms), ("Alarms blaming a unit", &blaming)] {
        println!(
            "{what}: {} in {:.2} flight hours, {:.3} per hour (95 % upper bound {:.3} per hour).",
            r.events, r.hours, r.per_hour, r.upper_95_per_hour
        );
    }
    println!("Every event in {}", path.display());
    Ok(true)
}

fn flight_json(f: &CleanFlight) -> serde_json::Value {
    json!({
        "seed": f.seed,
        "duration_s": f.duration_s,
        "alarms": f.alarms().count(),
        "blaming_a_unit": f.blaming().count(),
        "samples_refused": f.refused_samples,
        "events_dropped": f.events_dropped,
        "events": f.events.iter().map(|e| json!({
            "time_s": e.time_s,
            "unit": e.unit.name(),
            "kind": e.what.kind(),
            "what": e.describe(),
        })).collect::<Vec<_>>(),
    })
}

fn rate_json(r: &dimu_core::analysis::false_alarms::EventRate) -> serde_json::Value {
    json!({
        "events": r.events,
        "per_hour": r.per_hour,
        "upper_95_per_hour": r.upper_95_per_hour,
    })
}
