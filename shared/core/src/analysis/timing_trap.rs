//! What timing does to the estimate: a run's final estimate error through the acquisition's
//! alignment, and through the naive pairing it replaces (each IMU B sample on the nominal
//! clock, paired with the other devices' readings stamped nearest its end), so that each
//! timing error's effect can be measured both ways (`docs/timing.md`).

use crate::devices::transport::seconds_to_ns;
use crate::devices::{Device, DeviceReading};
use crate::filter::{FilterSettings, ModulationFilter};
use crate::motor::MotorController;
use crate::offline::{OfflineRun, true_state};
use crate::sample::SensorSample;
use crate::scenario::Scenario;
use crate::simulator::{Simulator, TruthSample};
use crate::state::{STATES, StateVector};
use crate::units::{rad_s_to_deg_h, ratio_to_ppm};
use std::collections::VecDeque;

/// Overrides that make every sensor perfect (no gyro or encoder errors, no noise) while the
/// filter assumes the usual noise: what is left of an estimate error is the timing's.
pub const PERFECT_SENSORS: &[&str] = &[
    "gyro.arw_deg_sqrt_h=0",
    "gyro.bias_deg_h=0",
    "gyro.scale_factor_ppm=0",
    "gyro.misalignment_mrad=0",
    "mounting.delta_mrad=0",
    "encoder.noise_arcsec=0",
    "encoder.resolution_bits=0",
    "filter.gyro_arw_deg_sqrt_h=0.3",
    "filter.encoder_noise_arcsec=20",
];

/// The worst bias error (deg/h) and scale-factor error (ppm) in an estimate error.
pub fn worst_bias_and_scale(error: &StateVector) -> (f64, f64) {
    let mut bias: f64 = 0.0;
    let mut scale: f64 = 0.0;
    for (i, state) in STATES.iter().enumerate().skip(2) {
        if state.name.starts_with("bias") {
            bias = bias.max(rad_s_to_deg_h(error[i]).abs());
        } else if state.name.starts_with("sf") {
            scale = scale.max(ratio_to_ppm(error[i]).abs());
        }
    }
    (bias, scale)
}

/// The final estimate minus truth of a run through the aligned acquisition.
pub fn aligned_final_error(scenario: &Scenario) -> StateVector {
    let mut run = OfflineRun::new(scenario);
    let mut error = StateVector::zeros();
    while let Some(step) = run.next_step() {
        error = step.state_error();
    }
    error
}

/// Readings kept per device for the naive pairing's search.
const NAIVE_KEPT: usize = 64;

/// The final estimate minus truth of a run through naive pairing: IMU B's sample `k` at
/// `k` nominal periods, IMU A's reading and each encoder's reading stamped nearest that
/// instant, made as late as the aligned acquisition makes it.
pub fn naive_final_error(scenario: &Scenario) -> StateVector {
    let mut sim = Simulator::new(scenario);
    let mut motor = MotorController::from_scenario(scenario);
    let mut filter = ModulationFilter::new(FilterSettings::from_scenario(scenario));
    let period_s = scenario.sample_period_s();
    let delay = scenario.acquisition.alignment_delay_samples as u64;
    let mut kept: [VecDeque<DeviceReading>; 4] = Default::default();
    let mut truths: VecDeque<TruthSample> = VecDeque::new();
    let mut readings = Vec::new();
    let mut error = StateVector::zeros();
    while let Some(truth) = sim.next_tick(&mut readings) {
        for r in &readings {
            let queue = &mut kept[r.device as usize];
            queue.push_back(*r);
            if queue.len() > NAIVE_KEPT {
                queue.pop_front();
            }
        }
        truths.push_back(truth);
        let Some(k) = truth.index.checked_sub(delay) else {
            continue;
        };
        let truth_k = truths.pop_front().expect("one truth per tick");
        let end_ns = seconds_to_ns(k as f64 * period_s);
        let nearest = |device: Device| {
            kept[device as usize]
                .iter()
                .min_by_key(|r| (r.timestamp_ns - end_ns).abs())
                .map(|r| r.values())
        };
        let master = kept[Device::ImuB as usize]
            .iter()
            .find(|r| r.seq == k)
            .map(|r| r.values());
        let gyros = if k == 0 {
            Some((Default::default(), Default::default()))
        } else {
            nearest(Device::ImuA).zip(master)
        };
        let encoders = nearest(Device::EncoderA).zip(nearest(Device::EncoderB));
        let (Some((gyro_a_rad_s, gyro_b_rad_s)), Some((ea, eb))) = (gyros, encoders) else {
            filter.refuse_unusable(k, "a reading is missing");
            sim.submit_command(motor.open_loop(k));
            continue;
        };
        let sample = SensorSample {
            index: k,
            time_s: k as f64 * period_s,
            gyro_a_rad_s,
            gyro_b_rad_s,
            encoder_a_rad: ea.x,
            encoder_b_rad: eb.x,
            ..SensorSample::default()
        };
        sim.submit_command(motor.command(k, ea.x, eb.x));
        // A refusal leaves the estimate as it was; the error is measured all the same.
        let _ = filter.process(&sample);
        error = filter.state() - true_state(&truth_k);
    }
    error
}
