//! `dimu simulate`: one run of the scenario; estimates with their sigma and truth, attitude
//! error compensated and raw, as CSV and SVG.

use crate::common::{ScenarioArgs, num, progress, table};
use crate::estimates_plot::plot_estimate_errors;
use crate::plot::{Series, lines};
use anyhow::{Context, Result};
use dimu_core::fingerprint::{FINGERPRINT_SEED, chain_fingerprint};
use dimu_core::offline::OfflineRun;
use dimu_core::state::{STATE_COUNT, STATES};
use dimu_recording::mcap::{MCAP_FILE, OfflineRecorder, RecordingInfo};
use dimu_runtime::health_record::HealthRecord;
use serde_json::json;
use std::fmt::Write as _;
use std::io::Write as _;
use std::time::Instant;

/// Rows written to the CSV per second of run.
const RECORD_RATE_HZ: f64 = 100.0;

#[derive(clap::Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Also record the run as `run.mcap` in the output folder (for Foxglove and `dimu replay`).
    #[arg(long)]
    pub mcap: bool,
}

pub fn run(simulate: &SimulateArgs) -> Result<()> {
    let args = &simulate.scenario;
    let scenario = args.load()?;
    scenario.require_end("`dimu simulate`")?;
    let dir = args.output_dir("simulate", &scenario)?;
    let every = ((scenario.run.sample_rate_hz / RECORD_RATE_HZ).round() as usize).max(1);
    let mut run = OfflineRun::new(&scenario);
    let bar = progress(run.sample_count() as u64, "simulate", args.json);

    let csv_path = dir.join("estimates.csv");
    let file = std::fs::File::create(&csv_path)
        .with_context(|| format!("creating {}", csv_path.display()))?;
    let mut csv = std::io::BufWriter::new(file);
    let mut header = String::from("time_s");
    for s in &STATES {
        write!(header, ",{0},{0}_sigma,{0}_true", s.name).expect("write to String");
    }
    header.push_str(",attitude_error_compensated_mrad,attitude_error_raw_mrad,nis");
    writeln!(csv, "{header}")?;

    let mut time_s = Vec::new();
    let mut attitude_compensated_mrad = Vec::new();
    let mut attitude_raw_mrad = Vec::new();
    let mut final_estimate = [0.0; STATE_COUNT];
    let mut final_sigma = [0.0; STATE_COUNT];
    let mut final_truth = [0.0; STATE_COUNT];
    let mut final_attitude = (0.0, 0.0);
    let mut refusals = Vec::new();
    let mut fingerprint = FINGERPRINT_SEED;
    let mcap_path = dir.join(MCAP_FILE);
    let mut mcap = match simulate.mcap {
        true => Some(OfflineRecorder::create(
            &mcap_path,
            &RecordingInfo::new("simulate", &scenario),
        )?),
        false => None,
    };
    let started = Instant::now();
    while let Some(step) = run.next_step() {
        fingerprint = chain_fingerprint(fingerprint, step.filter.state().as_slice());
        let index = step.sample.index as usize;
        if let Some(mcap) = &mut mcap {
            mcap.record(&step, index + 1 == run_len(&scenario))?;
        }
        if let Err(refusal) = step.report {
            refusals.push(refusal.to_string());
        }
        final_attitude = (
            step.attitude.compensated_error_rad * 1e3,
            step.attitude.raw_error_rad * 1e3,
        );
        let last = index + 1 == run_len(&scenario);
        if !index.is_multiple_of(every) && !last {
            continue;
        }
        if index.is_multiple_of(10_000) {
            bar.set_position(index as u64);
        }
        let x = step.filter.state();
        let p = step.filter.covariance();
        let truth = step.true_state();
        let mut row = format!("{}", step.sample.time_s);
        for (i, s) in STATES.iter().enumerate() {
            let k = s.to_display;
            let sigma = p[(i, i)].sqrt() * k.abs();
            final_estimate[i] = x[i] * k;
            final_sigma[i] = sigma;
            final_truth[i] = truth[i] * k;
            write!(row, ",{},{},{}", x[i] * k, sigma, truth[i] * k).expect("write to String");
        }
        let nis = step.report.as_ref().map_or(f64::NAN, |r| r.nis);
        write!(row, ",{},{},{}", final_attitude.0, final_attitude.1, nis).expect("write to String");
        writeln!(csv, "{row}")?;
        time_s.push(step.sample.time_s);
        attitude_compensated_mrad.push(final_attitude.0);
        attitude_raw_mrad.push(final_attitude.1);
    }
    let mcap_counts = mcap.map(OfflineRecorder::finish).transpose()?;
    let elapsed_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    csv.flush()?;

    let envelope_path = dir.join("estimate_errors.svg");
    let title = "Estimate error (estimate - truth) inside +-3 sigma";
    plot_estimate_errors(&csv_path, &envelope_path, title)?;
    let attitude_path = dir.join("attitude_error.svg");
    lines(
        &attitude_path,
        "Attitude error, IMU B compensated vs raw",
        "time [s]",
        "attitude error [mrad]",
        &[
            Series {
                name: "compensated",
                x: &time_s,
                y: &attitude_compensated_mrad,
            },
            Series {
                name: "raw",
                x: &time_s,
                y: &attitude_raw_mrad,
            },
        ],
        None,
        true,
    )?;

    let counters = run.filter().counters();
    let health = HealthRecord::of(run.spare());
    let alignment = *run.aligner().counters();
    let fingerprint = format!("{fingerprint:016x}");
    let inside_3_sigma = (2..STATE_COUNT)
        .filter(|&i| (final_estimate[i] - final_truth[i]).abs() <= 3.0 * final_sigma[i])
        .count();
    if args.json {
        let states: serde_json::Map<String, serde_json::Value> = STATES
            .iter()
            .enumerate()
            .map(|(i, s)| (s.name.to_string(), json!({"estimate": final_estimate[i], "sigma": final_sigma[i], "truth": final_truth[i]})))
            .collect();
        let out = json!({
            "command": "simulate",
            "duration_s": scenario.run.duration_s,
            "sample_rate_hz": scenario.run.sample_rate_hz,
            "seed": scenario.run.seed,
            "elapsed_s": elapsed_s,
            "final": states,
            "error_states_inside_3_sigma": inside_3_sigma,
            "attitude_error_compensated_mrad": final_attitude.0,
            "attitude_error_raw_mrad": final_attitude.1,
            "samples_updated": counters.updated,
            "samples_gated": counters.gated,
            "samples_reanchored": counters.reanchored,
            "samples_refused": counters.refused,
            "estimate_fingerprint": fingerprint,
            "health": health,
            "alignment": {
                "samples": alignment.samples,
                "flagged": alignment.flagged,
                "missing": {"imu_a": alignment.missing[0], "imu_b": alignment.missing[1], "encoder_a": alignment.missing[2], "encoder_b": alignment.missing[3]},
                "future_timestamps": alignment.future_timestamps,
                "implausible_timestamps": alignment.implausible_timestamps,
                "max_age_s": alignment.max_age_s,
            },
            "files": {"csv": csv_path, "estimate_errors_svg": envelope_path, "attitude_svg": attitude_path, "mcap": mcap_counts.map(|_| &mcap_path)},
            "mcap": mcap_counts,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    let mut rows = vec![vec![
        "state".to_string(),
        "estimate".into(),
        "truth".into(),
        "error".into(),
        "3 sigma".into(),
        "inside".into(),
    ]];
    for i in 2..STATE_COUNT {
        let error = final_estimate[i] - final_truth[i];
        rows.push(vec![
            STATES[i].name.to_string(),
            num(final_estimate[i]),
            num(final_truth[i]),
            num(error),
            num(3.0 * final_sigma[i]),
            if error.abs() <= 3.0 * final_sigma[i] {
                "yes".into()
            } else {
                "NO".into()
            },
        ]);
    }
    println!(
        "Final estimates at t = {} s ({} samples at {} Hz, seed {}):\n",
        scenario.run.duration_s,
        run_len(&scenario),
        scenario.run.sample_rate_hz,
        scenario.run.seed
    );
    print!("{}", table(&rows));
    println!("\n{inside_3_sigma} of 25 error states inside their 3 sigma.");
    println!(
        "Attitude error at the end: {:.4} mrad compensated, {:.4} mrad raw ({:.1} times smaller).",
        final_attitude.0,
        final_attitude.1,
        final_attitude.1 / final_attitude.0
    );
    println!(
        "Samples: {} updated, {} gated, {} re-anchored, {} refused. Run took {:.3} s.",
        counters.updated, counters.gated, counters.reanchored, counters.refused, elapsed_s
    );
    if alignment.flagged + alignment.future_timestamps + alignment.implausible_timestamps > 0 {
        println!(
            "Acquisition: {} samples flagged for missing readings (IMU A {}, IMU B {}, encoder A {}, encoder B {}); {} readings refused for a future timestamp, {} for one off their clock; samples made up to {:.3} ms after their interval.",
            alignment.flagged,
            alignment.missing[0],
            alignment.missing[1],
            alignment.missing[2],
            alignment.missing[3],
            alignment.future_timestamps,
            alignment.implausible_timestamps,
            alignment.max_age_s * 1e3
        );
    }
    for line in crate::run::health::lines(&health) {
        println!("{line}");
    }
    println!("Estimate fingerprint: {fingerprint}.");
    for r in refusals.iter().take(5) {
        println!("  refused: {r}");
    }
    println!(
        "Files: {}, {}, {}",
        csv_path.display(),
        envelope_path.display(),
        attitude_path.display()
    );
    if let Some(counts) = mcap_counts {
        println!(
            "Recording: {} ({} messages, {:.1} MB).",
            mcap_path.display(),
            counts.raw_messages + counts.view_messages,
            counts.bytes as f64 / 1e6
        );
    }
    Ok(())
}

fn run_len(s: &dimu_core::scenario::Scenario) -> usize {
    s.sample_count() + 1
}
