//! The acquisition's alignment against the timing trap, and against missing and late
//! readings (`dimu_core::devices::align`, `docs/timing.md`).
//!
//! The trap: the filter compares the two triads' rates over the same interval, rotated with
//! the interval's midpoint angle, so a reading paired with the wrong instant looks like a
//! gyro error. With the asynchronous scenario's timing and otherwise perfect sensors, naive
//! nearest-sample pairing estimates a false bias far beyond 0.05 deg/h, while the aligned
//! acquisition keeps every bias within 0.05 deg/h and every scale factor within 1 ppm.

use dimu_core::analysis::timing_trap::{
    PERFECT_SENSORS, aligned_final_error, naive_final_error, worst_bias_and_scale,
};
use dimu_core::devices::align::Aligned;
use dimu_core::devices::{Device, DeviceReading};
use dimu_core::fingerprint::{FINGERPRINT_SEED, chain_fingerprint};
use dimu_core::offline::OfflineRun;
use dimu_core::scenario::Scenario;
use dimu_core::state::{STATES, StateVector};
use std::path::PathBuf;

fn async_scenario(overrides: &[&str]) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios/async.toml");
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Scenario::load(Some(&path), &overrides).unwrap()
}

/// The asynchronous timing with perfect sensors; the filter assumes the usual noise.
fn perfect_sensors() -> Scenario {
    async_scenario(PERFECT_SENSORS)
}

#[test]
fn the_trap_is_avoided_where_naive_pairing_falls_in() {
    let scenario = perfect_sensors();
    let (naive_bias, naive_scale) = worst_bias_and_scale(&naive_final_error(&scenario));
    let (bias, scale) = worst_bias_and_scale(&aligned_final_error(&scenario));
    println!(
        "perfect sensors, async timing, 50 s: naive pairing {naive_bias:.3} deg/h, \
         {naive_scale:.1} ppm; aligned {bias:.4} deg/h, {scale:.3} ppm"
    );
    assert!(naive_bias > 1.0, "naive pairing: {naive_bias} deg/h");
    assert!(bias < 0.05, "aligned: worst bias error {bias} deg/h");
    assert!(scale < 1.0, "aligned: worst scale-factor error {scale} ppm");
}

/// The async scenario with no losses but those a test makes, 20 s.
fn lossless() -> Scenario {
    let mut overrides = vec!["run.duration_s=20".to_string()];
    for d in ["imu_a", "imu_b", "encoder_a", "encoder_b"] {
        overrides.push(format!("devices.{d}.dropout_percent=0"));
    }
    let overrides: Vec<&str> = overrides.iter().map(String::as_str).collect();
    async_scenario(&overrides)
}

struct Outcome {
    /// Final estimate minus truth, and the final sigma.
    error: StateVector,
    sigma: StateVector,
    flagged: Vec<(u64, Aligned)>,
    future: u64,
    refused: u64,
}

fn run_with(transport: impl FnMut(u64, &mut Vec<DeviceReading>)) -> Outcome {
    let mut transport = transport;
    let mut run = OfflineRun::new(&lossless());
    let mut flagged = Vec::new();
    let mut error = StateVector::zeros();
    let mut sigma = StateVector::zeros();
    while let Some(step) = run.next_step_with(&mut transport) {
        if !step.aligned.usable() {
            flagged.push((step.sample.index, *step.aligned));
        }
        error = step.state_error();
        sigma = step.filter.covariance().diagonal().map(f64::sqrt);
    }
    Outcome {
        error,
        sigma,
        flagged,
        future: run.aligner().counters().future_timestamps,
        refused: run.filter().counters().refused,
    }
}

/// The estimate is not made wrong: every error state within half its sigma of the clean
/// run's error (the samples lost cost a little information, no more; a held or guessed
/// reading would move it by many sigma: 50 ms of a held encoder angle is 30 mrad), and
/// inside 3 sigma.
fn assert_not_wrong(faulty: &Outcome, clean: &Outcome) {
    for (i, state) in STATES.iter().enumerate().skip(2) {
        let shift = (faulty.error[i] - clean.error[i]).abs() / clean.sigma[i];
        assert!(shift < 0.5, "{}: moved {shift:.3} sigma", state.name);
        assert!(
            faulty.error[i].abs() < 3.0 * faulty.sigma[i],
            "{}",
            state.name
        );
    }
}

#[test]
fn a_lost_imu_a_reading_flags_its_samples_and_nothing_else() {
    let clean = run_with(|_, _| {});
    assert!(clean.flagged.iter().all(|(k, _)| *k < 4), "only the start");
    let lost = run_with(|_, readings| {
        readings.retain(|r| !(r.device == Device::ImuA && r.seq == 5000));
    });
    let new: Vec<_> = lost.flagged.iter().filter(|(k, _)| *k >= 4).collect();
    assert!(
        (1..=4).contains(&new.len()),
        "{} samples flagged",
        new.len()
    );
    for (k, aligned) in &new {
        assert!((4998..=5003).contains(k), "sample {k}");
        assert!(aligned.missing.contains(Device::ImuA));
        assert!(!aligned.missing.contains(Device::ImuB));
    }
    assert_eq!(lost.refused, clean.refused + new.len() as u64);
    assert_not_wrong(&lost, &clean);
}

#[test]
fn an_encoder_stream_that_stalls_for_50_ms_flags_the_stall_and_is_taken_back_after() {
    let clean = run_with(|_, _| {});
    let (from_ns, to_ns) = (10_000_000_000, 10_050_000_000);
    let mut held = Vec::new();
    let stalled = run_with(|_, readings| {
        let now_ns = readings.iter().map(|r| r.timestamp_ns).max().unwrap_or(0);
        readings.retain(|r| {
            let stall = r.device == Device::EncoderB && (from_ns..to_ns).contains(&r.timestamp_ns);
            if stall {
                held.push(*r);
            }
            !stall
        });
        if now_ns >= to_ns {
            // The stalled readings arrive all at once, late.
            readings.append(&mut held);
        }
    });
    let new: Vec<_> = stalled.flagged.iter().filter(|(k, _)| *k >= 4).collect();
    // 50 ms at 1 kHz, give or take the alignment's reach at either end.
    assert!(
        (48..=54).contains(&new.len()),
        "{} samples flagged",
        new.len()
    );
    assert!(
        new.iter()
            .all(|(_, a)| a.missing.contains(Device::EncoderB))
    );
    assert!(new.iter().all(|(k, _)| (9_998..=10_052).contains(k)));
    assert_eq!(stalled.future, 0, "late readings are not from the future");
    assert_not_wrong(&stalled, &clean);
}

#[test]
fn a_reading_stamped_in_the_future_is_refused_and_its_samples_flagged() {
    let clean = run_with(|_, _| {});
    let future = run_with(|_, readings| {
        for r in readings.iter_mut() {
            if r.device == Device::ImuA && r.seq == 7000 {
                r.timestamp_ns += 5_000_000;
            }
        }
    });
    assert_eq!(future.future, 1);
    let new: Vec<_> = future.flagged.iter().filter(|(k, _)| *k >= 4).collect();
    assert!(
        (1..=4).contains(&new.len()),
        "{} samples flagged",
        new.len()
    );
    assert!(new.iter().all(|(_, a)| a.missing.contains(Device::ImuA)));
    assert_not_wrong(&future, &clean);
}

/// The synchronous default scenario gives the estimates it always gave, bit for bit.
#[test]
fn the_default_scenario_keeps_its_fingerprint() {
    let mut run = OfflineRun::new(&Scenario::default());
    let mut fingerprint = FINGERPRINT_SEED;
    while let Some(step) = run.next_step() {
        assert!(step.aligned.usable());
        assert_eq!(step.sample.encoder_variance_scale, [1.0, 1.0]);
        fingerprint = chain_fingerprint(fingerprint, step.filter.state().as_slice());
    }
    assert_eq!(format!("{fingerprint:016x}"), "94f966a74ace60ce");
}

/// The aligned sample times follow IMU B's true instants through its drift and the
/// timestamps' jitter.
#[test]
fn aligned_times_track_the_master_clock() {
    let mut run = OfflineRun::new(&lossless());
    let mut worst_s: f64 = 0.0;
    while let Some(step) = run.next_step() {
        if step.truth.time_s > 1.0 {
            worst_s = worst_s.max((step.sample.time_s - step.truth.time_s).abs());
        }
    }
    assert!(worst_s < 2e-6, "aligned time off by {worst_s} s");
}

/// While IMU B is missing the attitude holds the body rate, and afterwards it resumes from
/// the new sample's angles: 2 s without IMU B cost the attitude no more than holding the
/// recent body rate for 2 s can (the integral of how far the true rate moves from it, with
/// 5 % for the held rate's noise and the rotations' order), far below the platform's own
/// turn over those 2 s, which a held encoder angle would leave in.
///
/// With the spare on, the attitude goes on with IMU A instead, and the 2 s cost it what
/// integrating A does: a few mrad at most.
#[test]
fn two_seconds_without_imu_b_cost_no_more_than_holding_the_body_rate() {
    let with_spare_rad = cost_of_two_seconds_without_imu_b(true);
    assert!(
        with_spare_rad < 5e-3,
        "{with_spare_rad} rad with IMU A carrying the attitude"
    );
    cost_of_two_seconds_without_imu_b(false);
}

fn cost_of_two_seconds_without_imu_b(spare: bool) -> f64 {
    use dimu_core::motion::{BodyMotion, ModulationProfile};
    let mut s = Scenario::load(None, &["run.duration_s=30".into()]).unwrap();
    s.filter.redundancy = spare;
    let (from_ns, to_ns) = (20_000_000_000i64, 22_000_000_000i64);
    let mut run = OfflineRun::new(&s);
    let (mut before_rad, mut after_rad, mut held) = (0.0, 0.0_f64, 0);
    while let Some(step) = run.next_step_with(|_, readings| {
        readings
            .retain(|r| !(r.device == Device::ImuB && (from_ns..to_ns).contains(&r.timestamp_ns)))
    }) {
        let t = step.truth.time_s;
        if !step.aligned.usable_for_attitude() {
            held += 1;
        }
        if t < 20.0 {
            before_rad = step.attitude.compensated_error_rad;
        } else if t > 22.01 {
            after_rad = after_rad.max(step.attitude.compensated_error_rad);
        }
    }
    assert!((2000..=2003).contains(&held), "{held} samples held");
    // The rate held is the mean over the 60 intervals before the last 4 (attitude.rs).
    let motion = BodyMotion::from_scenario(&s);
    let held_rate = (4..64)
        .map(|back| motion.body_rate_rad_s(20.0 - (back as f64 + 0.5) * 1e-3))
        .sum::<dimu_core::frames::Vec3>()
        / 60.0;
    let bound_rad: f64 = (0..2000)
        .map(|i| (motion.body_rate_rad_s(20.0 + i as f64 * 1e-3) - held_rate).norm() * 1e-3)
        .sum();
    let profile = ModulationProfile::from_scenario(&s);
    let platform_turn_rad = (profile.at(22.0).angle_rad - profile.at(20.0).angle_rad).abs();
    let cost_rad = after_rad - before_rad;
    println!(
        "2 s without IMU B (spare {spare}): attitude cost {:.1} mrad; holding the body rate can \
         cost {:.1} mrad; the platform turned {:.0} mrad",
        cost_rad * 1e3,
        bound_rad * 1e3,
        platform_turn_rad * 1e3
    );
    assert!(
        cost_rad <= bound_rad + 1e-3,
        "{cost_rad} rad > bound {bound_rad} rad"
    );
    assert!(bound_rad < platform_turn_rad / 2.0);
    cost_rad
}
