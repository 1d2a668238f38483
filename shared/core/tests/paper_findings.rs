//! The paper's two findings (model.md section 6).

use dimu_core::analysis::covariance::sigma_grid;
use dimu_core::offline::OfflineRun;
use dimu_core::scenario::Scenario;
use dimu_core::state::{STATE_COUNT, STATES};
use dimu_core::units::arcsec_to_rad;

struct RunEnd {
    estimate: [f64; STATE_COUNT],
    sigma: [f64; STATE_COUNT],
    attitude_error_rad: f64,
}

fn run_to_end(overrides: &[&str]) -> RunEnd {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let scenario = Scenario::load(None, &overrides).unwrap();
    let mut run = OfflineRun::new(&scenario);
    let mut attitude_error_rad = 0.0;
    while let Some(step) = run.next_step() {
        attitude_error_rad = step.attitude.compensated_error_rad;
    }
    let x = run.filter().state();
    let p = run.filter().covariance();
    RunEnd {
        estimate: std::array::from_fn(|i| x[i]),
        sigma: std::array::from_fn(|i| p[(i, i)].sqrt()),
        attitude_error_rad,
    }
}

/// A constant encoder error `dphi0` acts like a misalignment. With `phi_m = phi + dphi0`,
/// `C_b^pA(phi) = C_b^pA(-dphi0) C_b^pA(phi_m)`, so triad A sees an extra misalignment with
/// `C(1,3) = +dphi0`, `C(3,1) = -dphi0`: both `alpha_x^y` and `alpha_z^y` shift by
/// `-dphi0`; likewise `beta_y^x` and `beta_z^x` by `-dphi0_B`. (The paper prints the opposite
/// sign, which corresponds to `phi_m = phi - dphi0`.) The filter absorbs it there, every
/// other estimate stays put, and the attitude is unharmed.
#[test]
fn constant_encoder_error_is_absorbed_by_the_misalignments() {
    let dphi_a = 200.0;
    let dphi_b = -150.0;
    let base = ["run.seed=3"];
    let with_error = [
        "run.seed=3",
        "encoder.constant_error_arcsec=[200.0, -150.0]",
    ];
    let clean = run_to_end(&base);
    let shifted = run_to_end(&with_error);
    let expected_shift = |name: &str| match name {
        "mis_a_xy_mrad" | "mis_a_zy_mrad" => -arcsec_to_rad(dphi_a),
        "mis_b_yx_mrad" | "mis_b_zx_mrad" => -arcsec_to_rad(dphi_b),
        _ => 0.0,
    };
    for (i, state) in STATES.iter().enumerate().skip(2) {
        let name = state.name;
        // Displayed-angle shift: the state holds C's element, the name the paper's angle.
        let shift = (shifted.estimate[i] - clean.estimate[i]) * state.to_display.signum();
        let expected = expected_shift(name);
        // The prior pulls the named states back by (sigma_post / sigma_prior)^2, about 3 %.
        let tolerance = 0.2 * shifted.sigma[i] + 0.05 * expected.abs();
        assert!(
            (shift - expected).abs() < tolerance,
            "{name}: estimate moved by {shift:.3e}, expected {expected:.3e} (tolerance {tolerance:.1e})"
        );
    }
    assert!(
        shifted.attitude_error_rad < 1.1 * clean.attitude_error_rad,
        "attitude error {} rad with the encoder error, {} without",
        shifted.attitude_error_rad,
        clean.attitude_error_rad
    );
}

/// Random encoder noise at realistic levels matters far less than gyro noise (Fig. 5): on
/// the covariance grid, going from a good to a poor encoder (1 to 50 arcsec) changes the
/// end-of-run sigma of IMU A's bias and scale-factor estimates by less than a tenth of what
/// going from a good to a poor gyro (0.1 to 0.5 deg/sqrt(h)) does.
#[test]
fn gyro_noise_dominates_encoder_noise_on_the_covariance_grid() {
    let base = Scenario::load(None, &["run.duration_s=50".to_string()]).unwrap();
    let grid = sigma_grid(&base, &[0.1, 0.5], &[1.0, 50.0], || {});
    let good_gyro_good_encoder = &grid[0][0];
    let poor_gyro_good_encoder = &grid[0][1];
    let good_gyro_poor_encoder = &grid[1][0];
    let gyro_effect =
        poor_gyro_good_encoder.bias_a_rms_deg_h() - good_gyro_good_encoder.bias_a_rms_deg_h();
    let encoder_effect =
        good_gyro_poor_encoder.bias_a_rms_deg_h() - good_gyro_good_encoder.bias_a_rms_deg_h();
    assert!(gyro_effect > 0.0 && encoder_effect >= 0.0);
    assert!(
        encoder_effect < 0.1 * gyro_effect,
        "bias sigma: encoder adds {encoder_effect} deg/h, gyro {gyro_effect} deg/h"
    );
    let gyro_effect = poor_gyro_good_encoder.sf_a_rms_ppm() - good_gyro_good_encoder.sf_a_rms_ppm();
    let encoder_effect =
        good_gyro_poor_encoder.sf_a_rms_ppm() - good_gyro_good_encoder.sf_a_rms_ppm();
    assert!(
        encoder_effect < 0.1 * gyro_effect,
        "sf sigma: encoder adds {encoder_effect} ppm, gyro {gyro_effect} ppm"
    );
    // Both in the paper's ranges (Fig. 5: bias 0..25 deg/h, scale factor 20..160 ppm at 50 s)
    // for the good gyro.
    assert!(good_gyro_good_encoder.bias_a_rms_deg_h() < 25.0);
    assert!((20.0..160.0).contains(&good_gyro_good_encoder.sf_a_rms_ppm()));
}
