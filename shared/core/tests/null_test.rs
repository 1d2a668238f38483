//! Null test (model.md section 7): no sensor errors and no noise. Any drift of an estimate
//! away from zero is a mismatch between the simulator and the filter model (sign, timing
//! or frame), so every estimate must stay at zero for the whole 50 s run at 1 kHz.

use dimu_core::offline::OfflineRun;
use dimu_core::scenario::Scenario;
use dimu_core::state::STATES;

fn null_scenario() -> Scenario {
    let overrides = [
        "gyro.arw_deg_sqrt_h=0",
        "gyro.bias_deg_h=0",
        "gyro.scale_factor_ppm=0",
        "gyro.misalignment_mrad=0",
        "mounting.delta_mrad=0",
        "encoder.noise_arcsec=0",
        "encoder.resolution_bits=0",
    ];
    Scenario::load(None, &overrides.map(String::from)).unwrap()
}

#[test]
fn estimates_and_attitude_stay_at_zero_without_errors_or_noise() {
    let scenario = null_scenario();
    assert_eq!(scenario.sample_count(), 50_000);
    let mut run = OfflineRun::new(&scenario);
    let mut worst = [0.0f64; 27];
    let mut worst_attitude_rad = 0.0f64;
    let mut steps = 0;
    while let Some(step) = run.next_step() {
        let report = step.report.as_ref().expect("no sample is refused");
        assert!(report.nis.is_finite());
        let x = step.filter.state();
        for i in 2..27 {
            worst[i] = worst[i].max((x[i] * STATES[i].to_display).abs());
        }
        worst_attitude_rad = worst_attitude_rad.max(step.attitude.compensated_error_rad);
        steps += 1;
    }
    assert_eq!(steps, 50_001);
    for (i, state) in STATES.iter().enumerate().skip(2) {
        let limit = match &state.name[..3] {
            "bia" => 0.01, // deg/h
            "sf_" => 0.1,  // ppm
            _ => 1e-4,     // mrad: misalignments and delta, 0.1 microradian
        };
        assert!(
            worst[i] < limit,
            "{} reached {} (limit {limit})",
            state.name,
            worst[i]
        );
    }
    assert!(
        worst_attitude_rad < 10e-6,
        "compensated attitude error reached {worst_attitude_rad} rad"
    );
    assert_eq!(run.filter().counters().gated, 0);
}
