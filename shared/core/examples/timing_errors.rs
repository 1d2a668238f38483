//! What each timing error does to the estimate, alone and together, with perfect sensors
//! (no gyro or encoder errors, no noise; the filter assumes the usual noise): the worst
//! bias and scale-factor error at the end of a 50 s run, through naive nearest-sample
//! pairing and through the aligned acquisition. The table in `docs/timing.md` is this
//! example's output:
//!
//! ```text
//! cargo run --release -p dimu-core --example timing_errors
//! ```

use dimu_core::analysis::timing_trap::{
    PERFECT_SENSORS, aligned_final_error, naive_final_error, worst_bias_and_scale,
};
use dimu_core::scenario::Scenario;

/// The perfect sensors, aligned 2 periods late (async.toml's delay).
const DELAY: &str = "acquisition.alignment_delay_samples=2";

const ALL: &str = "devices.imu_a.*,devices.imu_b.*,devices.encoder_a.*,devices.encoder_b.*";

fn main() {
    let cases: &[(&str, &[&str])] = &[
        ("synchronous (none)", &[]),
        ("IMU A 370 us out of phase", &["devices.imu_a.phase_us=370"]),
        (
            "IMU clocks 50 ppm apart",
            &[
                "devices.imu_a.clock_drift_ppm=25",
                "devices.imu_b.clock_drift_ppm=-25",
            ],
        ),
        (
            "encoders at 2 kHz, out of phase",
            &[
                "devices.encoder_a.rate_multiple=2",
                "devices.encoder_a.phase_us=110",
                "devices.encoder_b.rate_multiple=2",
                "devices.encoder_b.phase_us=330",
            ],
        ),
        ("timestamp jitter 20 us", &["*.timestamp_jitter_us=20"]),
        (
            "latency 60 us +- 20 us",
            &["*.latency_us=60", "*.latency_jitter_us=20"],
        ),
        ("0.1 % dropouts", &["*.dropout_percent=0.1"]),
    ];
    println!(
        "| timing error | naive: worst bias deg/h | naive: worst scale ppm | aligned: worst bias deg/h | aligned: worst scale ppm |"
    );
    println!("|---|---|---|---|---|");
    for (name, overrides) in cases {
        let scenario = scenario(&expand(overrides));
        report(name, &scenario);
    }
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/async.toml");
    let overrides: Vec<String> = PERFECT_SENSORS.iter().map(|s| s.to_string()).collect();
    let all = Scenario::load(Some(std::path::Path::new(path)), &overrides).unwrap();
    report("all of them (async.toml)", &all);
    let mut fast = overrides.clone();
    fast.push("run.sample_rate_hz=4000".into());
    let all_4k = Scenario::load(Some(std::path::Path::new(path)), &fast).unwrap();
    report("all of them at 4 kHz", &all_4k);
}

/// `*.field=value` applies to every device.
fn expand(overrides: &[&str]) -> Vec<String> {
    overrides
        .iter()
        .flat_map(|o| match o.strip_prefix("*.") {
            Some(rest) => ALL
                .split(',')
                .map(|d| format!("{}{rest}", d.trim_end_matches('*')))
                .collect::<Vec<_>>(),
            None => vec![o.to_string()],
        })
        .collect()
}

fn scenario(extra: &[String]) -> Scenario {
    let mut overrides: Vec<String> = PERFECT_SENSORS.iter().map(|s| s.to_string()).collect();
    overrides.push(DELAY.to_string());
    overrides.extend_from_slice(extra);
    Scenario::load(None, &overrides).unwrap()
}

fn report(name: &str, scenario: &Scenario) {
    let (naive_bias, naive_scale) = worst_bias_and_scale(&naive_final_error(scenario));
    let (bias, scale) = worst_bias_and_scale(&aligned_final_error(scenario));
    println!("| {name} | {naive_bias:.3} | {naive_scale:.1} | {bias:.4} | {scale:.3} |");
}
