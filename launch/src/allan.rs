//! `dimu allan`: characterise a unit before flight. The overlapping Allan deviation of each
//! axis of both triads, at rest, with its 68 % interval; the angle random walk and the bias
//! floor fitted from it (`dimu_core::analysis::allan`), written as the scenario's `[gyro]`
//! fields, a table, `allan.csv`, `allan.json` and `allan.svg`.
//!
//! The record is either a static recording of the devices (`--recording`: the sensor
//! samples of a `run.mcap` or `recorder_log.bin`, the platforms held still) or the
//! simulator's devices with the scenario's errors, every motion and the platforms stopped.

use crate::common::{ScenarioArgs, progress, table, write_file};
use crate::plot::{self, Series};
use anyhow::{Context, Result, bail};
use clap::Args;
use dimu_core::analysis::allan::{
    AllanPoint, ArwFit, BiasFloor, bias_floor, fit_arw, octave_clusters, overlapping_adev,
};
use dimu_core::devices::{Device, Quantity};
use dimu_core::scenario::Scenario;
use dimu_core::simulator::Simulator;
use dimu_core::units::{RAD_PER_DEG, rad_s_to_deg_h};
use serde_json::json;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Args)]
pub struct AllanArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Length of the simulated static record, s (an hour by default).
    #[arg(long, default_value_t = 3600.0)]
    pub duration_s: f64,
    /// A static recording of the devices (a run folder, `run.mcap` or `recorder_log.bin`)
    /// instead of the simulator: its sensor samples' rates, at its scenario's rate.
    #[arg(long, value_name = "PATH")]
    pub recording: Option<PathBuf>,
    /// Also write the rates analysed, `rates_imu_a.f64` and `rates_imu_b.f64` (x, y, z per
    /// sample, little-endian f64, rad/s), for another tool to check against.
    #[arg(long)]
    pub write_rates: bool,
}

/// One triad's record: rates per axis at one sample period.
struct Record {
    imu: &'static str,
    dt_s: f64,
    axes: [Vec<f64>; 3],
}

/// One axis analysed.
struct AxisResult {
    imu: &'static str,
    axis: &'static str,
    points: Vec<AllanPoint>,
    arw: Option<ArwFit>,
    floor: Option<BiasFloor>,
}

/// rad/sqrt(s) to deg/sqrt(h): sqrt(h) is 60 sqrt(s).
fn arw_deg_sqrt_h(rad_sqrt_s: f64) -> f64 {
    rad_sqrt_s / RAD_PER_DEG * 60.0
}

pub fn run(args: &AllanArgs) -> Result<()> {
    let (records, source, scenario) = match &args.recording {
        Some(path) => recorded(path)?,
        None => {
            if !(args.duration_s.is_finite() && args.duration_s > 0.0) {
                bail!("--duration-s {} is not a positive length", args.duration_s);
            }
            let scenario = at_rest(args.scenario.load()?, args.duration_s);
            let records = simulated(&scenario, args.scenario.json);
            (records, "the simulator, at rest".to_string(), scenario)
        }
    };
    let dir = args.scenario.output_dir("allan", &scenario)?;
    if args.write_rates {
        for r in &records {
            write_rates(&dir.join(format!("rates_{}.f64", r.imu)), r)?;
        }
    }
    let results: Vec<AxisResult> = records
        .iter()
        .flat_map(|r| {
            let clusters = octave_clusters(r.axes[0].len());
            ["x", "y", "z"]
                .into_iter()
                .zip(&r.axes)
                .map(move |(axis, rates)| {
                    let points = overlapping_adev(rates, r.dt_s, &clusters);
                    AxisResult {
                        imu: r.imu,
                        axis,
                        arw: fit_arw(&points),
                        floor: bias_floor(&points),
                        points,
                    }
                })
        })
        .collect();
    if results.iter().any(|a| a.points.is_empty()) {
        bail!("the record is too short for an Allan deviation: give at least 4 samples");
    }
    let gyro_toml = gyro_section(&results, &scenario);
    let json = serde_json::to_string_pretty(&summary(&results, &source, &gyro_toml))?;
    write_outputs(&dir, &results, &source, &json)?;
    if args.scenario.json {
        println!("{json}");
        return Ok(());
    }
    println!(
        "Allan deviation of {source}, {} per axis:",
        duration_text(&records)
    );
    let mut rows = vec![vec![
        "axis".into(),
        "ARW deg/sqrt(h)".into(),
        "fitted over tau s".into(),
        "floor deg/h".into(),
        "at tau s".into(),
    ]];
    for a in &results {
        rows.push(vec![
            format!("{} {}", a.imu, a.axis),
            a.arw.map_or("-".into(), |f| {
                format!("{:.4}", arw_deg_sqrt_h(f.coefficient))
            }),
            a.arw.map_or("-".into(), |f| {
                format!("{}..{}", f.tau_range_s.0, f.tau_range_s.1)
            }),
            a.floor.map_or("-".into(), |f| floor_text(&f)),
            a.floor.map_or("-".into(), |f| format!("{}", f.tau_s)),
        ]);
    }
    println!("{}", table(&rows));
    println!("\nAs the scenario's fields (the mean of the six axes):\n{gyro_toml}");
    println!(
        "Files in {}: allan.csv, allan.json, allan.svg",
        dir.display()
    );
    Ok(())
}

/// The scenario with no body motion and both platforms still, for `duration_s`.
fn at_rest(mut s: Scenario, duration_s: f64) -> Scenario {
    s.run.duration_s = duration_s;
    s.motion.body_rate_amplitude_rad_s = [0.0; 3];
    s.platform.amplitude_deg = 0.0;
    s
}

/// Both triads' rates from the simulator, each at its own device rate.
fn simulated(scenario: &Scenario, quiet: bool) -> Vec<Record> {
    let mut sim = Simulator::new(scenario);
    let ticks = sim.tick_count();
    let bar = progress(ticks, "allan", quiet);
    let mut records = [Device::ImuA, Device::ImuB].map(|d| {
        let rate_hz = scenario.devices.of(d).rate_hz(scenario.run.sample_rate_hz);
        // Sized once: an hour is 3.6 million rates per axis.
        let expected = (ticks as f64 * rate_hz / scenario.run.sample_rate_hz).ceil() as usize;
        Record {
            imu: if d == Device::ImuA { "imu_a" } else { "imu_b" },
            dt_s: 1.0 / rate_hz,
            axes: std::array::from_fn(|_| Vec::with_capacity(expected + 1)),
        }
    });
    let mut readings = Vec::new();
    while sim.next_tick(&mut readings).is_some() {
        bar.inc(1);
        for r in &readings {
            let record = match r.device {
                Device::ImuA => &mut records[0],
                Device::ImuB => &mut records[1],
                _ => continue,
            };
            // A delta angle over its period is the mean rate.
            let per = if r.quantity == Quantity::DeltaAngle {
                1.0 / record.dt_s
            } else {
                1.0
            };
            for (axis, rates) in record.axes.iter_mut().enumerate() {
                rates.push(r.value(axis) * per);
            }
        }
    }
    bar.finish_and_clear();
    records.into()
}

/// Both triads' rates from a recording's sensor samples.
fn recorded(path: &Path) -> Result<(Vec<Record>, String, Scenario)> {
    let loaded = crate::replay::load::load(path)?;
    let scenario = Scenario::from_toml_str(&loaded.scenario_toml, "the recorded scenario", &[])
        .with_context(|| format!("the scenario recorded in {}", path.display()))?;
    if let Some(damage) = &loaded.damage {
        eprintln!("warning: {damage}: analysing the samples before it");
    }
    let dt_s = 1.0 / scenario.run.sample_rate_hz;
    let mut records = ["imu_a", "imu_b"].map(|imu| Record {
        imu,
        dt_s,
        axes: Default::default(),
    });
    for s in &loaded.samples {
        for (record, rates) in records.iter_mut().zip([s.gyro_a_rad_s, s.gyro_b_rad_s]) {
            for (axis, rate) in record.axes.iter_mut().zip(rates) {
                axis.push(rate);
            }
        }
    }
    let source = format!("the recording {}", loaded.path.display());
    Ok((records.into(), source, scenario))
}

fn write_rates(path: &Path, r: &Record) -> Result<()> {
    let mut bytes = Vec::with_capacity(r.axes[0].len() * 24);
    for k in 0..r.axes[0].len() {
        for axis in &r.axes {
            bytes.extend_from_slice(&axis[k].to_le_bytes());
        }
    }
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

fn duration_text(records: &[Record]) -> String {
    records
        .iter()
        .map(|r| format!("{} {} s", r.imu, r.axes[0].len() as f64 * r.dt_s))
        .collect::<Vec<_>>()
        .join(", ")
}

fn floor_text(f: &BiasFloor) -> String {
    let b = rad_s_to_deg_h(f.bias_instability);
    if f.reached {
        format!("{b:.3}")
    } else {
        format!("< {b:.3}")
    }
}

/// The `[gyro]` fields the record gives: the mean ARW of the axes and, where the curve
/// reached a floor on every axis, the bias instability and its tau (as the Gauss-Markov
/// correlation time, an approximation: the scenario's drift model is first order).
fn gyro_section(results: &[AxisResult], scenario: &Scenario) -> String {
    let arws: Vec<f64> = results
        .iter()
        .filter_map(|a| a.arw.map(|f| arw_deg_sqrt_h(f.coefficient)))
        .collect();
    let mut out = String::from("[gyro]\n");
    let mean = arws.iter().sum::<f64>() / arws.len().max(1) as f64;
    let _ = writeln!(
        out,
        "arw_deg_sqrt_h = {mean:.4}    # scenario: {}",
        scenario.gyro.arw_deg_sqrt_h
    );
    let floors: Vec<&BiasFloor> = results.iter().filter_map(|a| a.floor.as_ref()).collect();
    if !floors.is_empty() && floors.iter().all(|f| f.reached) {
        let b = floors
            .iter()
            .map(|f| rad_s_to_deg_h(f.bias_instability))
            .sum::<f64>()
            / floors.len() as f64;
        let tau = floors.iter().map(|f| f.tau_s).sum::<f64>() / floors.len() as f64;
        let _ = writeln!(out, "bias_instability_deg_h = {b:.4}");
        let _ = writeln!(out, "bias_correlation_time_s = {tau:.1}");
    } else {
        let bound = floors
            .iter()
            .map(|f| rad_s_to_deg_h(f.bias_instability))
            .fold(0.0, f64::max);
        let _ = writeln!(
            out,
            "# bias_instability_deg_h: no floor within the record on every axis (below \
             {bound:.4} deg/h); record longer to fit it"
        );
    }
    out
}

fn summary(results: &[AxisResult], source: &str, gyro_toml: &str) -> serde_json::Value {
    json!({
        "command": "allan",
        "source": source,
        "gyro_toml": gyro_toml,
        "axes": results.iter().map(|a| json!({
            "imu": a.imu,
            "axis": a.axis,
            "arw_deg_sqrt_h": a.arw.map(|f| arw_deg_sqrt_h(f.coefficient)),
            "arw_fit_tau_s": a.arw.map(|f| [f.tau_range_s.0, f.tau_range_s.1]),
            "bias_instability_deg_h": a.floor.map(|f| rad_s_to_deg_h(f.bias_instability)),
            "floor_tau_s": a.floor.map(|f| f.tau_s),
            "floor_reached": a.floor.map(|f| f.reached),
            "points": a.points.iter().map(|p| json!({
                "cluster": p.cluster,
                "tau_s": p.tau_s,
                "adev_rad_s": p.adev,
                "low_rad_s": p.low,
                "high_rad_s": p.high,
                "edf": p.edf,
            })).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    })
}

/// `allan.csv`, `allan.json` (the summary, `json`) and `allan.svg`.
fn write_outputs(dir: &Path, results: &[AxisResult], source: &str, json: &str) -> Result<()> {
    let mut csv = String::from("imu,axis,tau_s,adev_deg_h,low_deg_h,high_deg_h,edf\n");
    for a in results {
        for p in &a.points {
            let _ = writeln!(
                csv,
                "{},{},{},{},{},{},{:.1}",
                a.imu,
                a.axis,
                p.tau_s,
                rad_s_to_deg_h(p.adev),
                rad_s_to_deg_h(p.low),
                rad_s_to_deg_h(p.high),
                p.edf
            );
        }
    }
    write_file(&dir.join("allan.csv"), &csv)?;
    write_file(&dir.join("allan.json"), json)?;
    let names: Vec<String> = results
        .iter()
        .map(|a| format!("{} {}", a.imu, a.axis))
        .collect();
    let taus: Vec<Vec<f64>> = results
        .iter()
        .map(|a| a.points.iter().map(|p| p.tau_s).collect())
        .collect();
    let devs: Vec<Vec<f64>> = results
        .iter()
        .map(|a| a.points.iter().map(|p| rad_s_to_deg_h(p.adev)).collect())
        .collect();
    let series: Vec<Series> = (0..results.len())
        .map(|i| Series {
            name: &names[i],
            x: &taus[i],
            y: &devs[i],
        })
        .collect();
    plot::log_log(
        &dir.join("allan.svg"),
        &format!("Overlapping Allan deviation ({source})"),
        "tau (s)",
        "Allan deviation (deg/h)",
        &series,
    )
}
