//! Covariance study (the paper's Fig. 5): the filter's sigma at the end of the run of IMU A's
//! bias and scale-factor estimates over a grid of gyro noise x encoder noise.

use crate::offline::OfflineRun;
use crate::scenario::Scenario;
use crate::state::{EPS_A, STATES, state_index};
use rayon::prelude::*;

/// The end-of-run sigma of IMU A's biases (deg/h) and scale factors (ppm), per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndSigma {
    pub arw_deg_sqrt_h: f64,
    pub encoder_noise_arcsec: f64,
    pub bias_a_deg_h: [f64; 3],
    pub sf_a_ppm: [f64; 3],
}

impl EndSigma {
    /// Root mean square over the three axes.
    pub fn bias_a_rms_deg_h(&self) -> f64 {
        rms(&self.bias_a_deg_h)
    }

    pub fn sf_a_rms_ppm(&self) -> f64 {
        rms(&self.sf_a_ppm)
    }
}

fn rms(v: &[f64; 3]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / 3.0).sqrt()
}

/// Runs the scenario with the given gyro and encoder noise (the filter assumes the same) and
/// reads the filter's sigma at the last sample.
pub fn end_sigma(base: &Scenario, arw_deg_sqrt_h: f64, encoder_noise_arcsec: f64) -> EndSigma {
    let mut s = base.clone();
    s.gyro.arw_deg_sqrt_h = arw_deg_sqrt_h;
    s.encoder.noise_arcsec = encoder_noise_arcsec;
    s.filter.gyro_arw_deg_sqrt_h = None;
    s.filter.encoder_noise_arcsec = None;
    let mut run = OfflineRun::new(&s);
    while run.next_step().is_some() {}
    let p = run.filter().covariance();
    let sigma = |i: usize| p[(i, i)].sqrt() * STATES[i].to_display.abs();
    let sf = ["sf_a_x_ppm", "sf_a_y_ppm", "sf_a_z_ppm"]
        .map(|n| sigma(state_index(n).expect("state exists")));
    EndSigma {
        arw_deg_sqrt_h,
        encoder_noise_arcsec,
        bias_a_deg_h: [0, 1, 2].map(|i| sigma(EPS_A + i)),
        sf_a_ppm: sf,
    }
}

/// The grid, row-major: `result[i][j]` is encoder noise `i`, gyro noise `j`.
pub fn sigma_grid(
    base: &Scenario,
    arw_deg_sqrt_h: &[f64],
    encoder_noise_arcsec: &[f64],
    on_cell_done: impl Fn() + Sync,
) -> Vec<Vec<EndSigma>> {
    let cells: Vec<(usize, usize)> = (0..encoder_noise_arcsec.len())
        .flat_map(|i| (0..arw_deg_sqrt_h.len()).map(move |j| (i, j)))
        .collect();
    let results: Vec<EndSigma> = cells
        .par_iter()
        .map(|&(i, j)| {
            let r = end_sigma(base, arw_deg_sqrt_h[j], encoder_noise_arcsec[i]);
            on_cell_done();
            r
        })
        .collect();
    results
        .chunks(arw_deg_sqrt_h.len())
        .map(|row| row.to_vec())
        .collect()
}
