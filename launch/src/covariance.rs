//! `dimu covariance`: the paper's Fig. 5, the filter's sigma at the end of the run of IMU A's
//! bias and scale-factor estimates over a grid of gyro noise x encoder noise.

use crate::common::{ScenarioArgs, progress, table, write_file};
use crate::plot::heatmap;
use anyhow::{Result, bail};
use clap::Args;
use dimu_core::analysis::covariance::sigma_grid;
use serde_json::json;
use std::fmt::Write as _;
use std::time::Instant;

#[derive(Debug, Clone, Args)]
pub struct CovarianceArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Gyro angle random walk values, deg/sqrt(h).
    #[arg(long, value_delimiter = ',', default_values_t = [0.05, 0.1, 0.2, 0.3, 0.5, 1.0])]
    pub arw_deg_sqrt_h: Vec<f64>,
    /// Encoder noise values, arcsec.
    #[arg(long, value_delimiter = ',', default_values_t = [1.0, 5.0, 10.0, 20.0, 50.0, 100.0])]
    pub encoder_noise_arcsec: Vec<f64>,
}

pub fn run(args: &CovarianceArgs) -> Result<()> {
    for (name, values) in [
        ("--arw-deg-sqrt-h", &args.arw_deg_sqrt_h),
        ("--encoder-noise-arcsec", &args.encoder_noise_arcsec),
    ] {
        if values.is_empty() || values.iter().any(|v| !v.is_finite() || *v <= 0.0) {
            bail!("{name} needs one or more positive values, got {values:?}");
        }
    }
    let scenario = args.scenario.load()?;
    scenario.require_end("`dimu covariance`")?;
    let dir = args.scenario.output_dir("covariance", &scenario)?;
    let (arw, enc) = (&args.arw_deg_sqrt_h, &args.encoder_noise_arcsec);
    let bar = progress(
        (arw.len() * enc.len()) as u64,
        "covariance",
        args.scenario.json,
    );
    let started = Instant::now();
    let grid = sigma_grid(&scenario, arw, enc, || bar.inc(1));
    let elapsed_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();

    let mut csv = String::from(
        "arw_deg_sqrt_h,encoder_noise_arcsec,bias_a_x_deg_h_sigma,bias_a_y_deg_h_sigma,bias_a_z_deg_h_sigma,bias_a_rms_deg_h_sigma,sf_a_x_ppm_sigma,sf_a_y_ppm_sigma,sf_a_z_ppm_sigma,sf_a_rms_ppm_sigma\n",
    );
    for cell in grid.iter().flatten() {
        let b = cell.bias_a_deg_h;
        let s = cell.sf_a_ppm;
        writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{}",
            cell.arw_deg_sqrt_h,
            cell.encoder_noise_arcsec,
            b[0],
            b[1],
            b[2],
            cell.bias_a_rms_deg_h(),
            s[0],
            s[1],
            s[2],
            cell.sf_a_rms_ppm()
        )
        .expect("write to String");
    }
    let csv_path = dir.join("sigma_grid.csv");
    write_file(&csv_path, &csv)?;
    let bias: Vec<Vec<f64>> = grid
        .iter()
        .map(|row| row.iter().map(|c| c.bias_a_rms_deg_h()).collect())
        .collect();
    let sf: Vec<Vec<f64>> = grid
        .iter()
        .map(|row| row.iter().map(|c| c.sf_a_rms_ppm()).collect())
        .collect();
    let t = scenario.run.duration_s;
    let bias_svg = dir.join("bias_a_sigma.svg");
    heatmap(
        &bias_svg,
        &format!("IMU A bias sigma at {t} s (RMS of axes)"),
        "gyro ARW [deg/sqrt(h)]",
        arw,
        "encoder noise [arcsec]",
        enc,
        &bias,
        "sigma [deg/h]",
    )?;
    let sf_svg = dir.join("sf_a_sigma.svg");
    heatmap(
        &sf_svg,
        &format!("IMU A scale-factor sigma at {t} s (RMS of axes)"),
        "gyro ARW [deg/sqrt(h)]",
        arw,
        "encoder noise [arcsec]",
        enc,
        &sf,
        "sigma [ppm]",
    )?;

    if args.scenario.json {
        let cells: Vec<serde_json::Value> = grid
            .iter()
            .flatten()
            .map(|c| json!({"arw_deg_sqrt_h": c.arw_deg_sqrt_h, "encoder_noise_arcsec": c.encoder_noise_arcsec, "bias_a_deg_h_sigma": c.bias_a_deg_h, "sf_a_ppm_sigma": c.sf_a_ppm}))
            .collect();
        let out = json!({"command": "covariance", "time_s": t, "elapsed_s": elapsed_s, "cells": cells, "files": {"csv": csv_path, "bias_svg": bias_svg, "sf_svg": sf_svg}});
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    for (title, values) in [
        ("IMU A bias sigma [deg/h]", &bias),
        ("IMU A scale-factor sigma [ppm]", &sf),
    ] {
        println!(
            "{title} at {t} s, RMS over axes; rows: encoder noise [arcsec], columns: gyro ARW [deg/sqrt(h)]"
        );
        let mut rows = vec![
            std::iter::once("enc \\ arw".to_string())
                .chain(arw.iter().map(|a| a.to_string()))
                .collect::<Vec<_>>(),
        ];
        for (i, row) in values.iter().enumerate() {
            rows.push(
                std::iter::once(enc[i].to_string())
                    .chain(row.iter().map(|v| format!("{v:.2}")))
                    .collect(),
            );
        }
        print!("{}", table(&rows));
        println!();
    }
    println!(
        "{} cells in {:.1} s. Files: {}, {}, {}",
        arw.len() * enc.len(),
        elapsed_s,
        csv_path.display(),
        bias_svg.display(),
        sf_svg.display()
    );
    Ok(())
}
