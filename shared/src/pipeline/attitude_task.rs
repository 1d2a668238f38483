//! The attitude process's core: pair each sensor sample with the estimate the filter made
//! from it, and integrate IMU B compensated with that estimate (and raw). Pairing by sample
//! index makes the result independent of arrival order, hence equal to the offline run's.
//! When the filter is away, the sample is integrated with the last good estimate instead
//! and flagged degraded.

use crate::messages::{AttitudeMsg, EstimateMsg, SensorSampleMsg, flags};
use crate::offline::AttitudeTracks;
use crate::pipeline::convert::message_to_sample;
use crate::scenario::Scenario;
use crate::state::{GyroErrors, StateVector};
use crate::units::RAD_PER_DEG;
use nalgebra::UnitQuaternion;

const RING: usize = 256;

pub struct AttitudeTask {
    dt_s: f64,
    samples: Box<[Option<SensorSampleMsg>; RING]>,
    estimates: Box<[Option<(u64, GyroErrors)>; RING]>,
    next: u64,
    previous: Option<SensorSampleMsg>,
    tracks: AttitudeTracks,
    last_good: GyroErrors,
    last_good_index: u64,
}

impl AttitudeTask {
    pub fn new(scenario: &Scenario) -> AttitudeTask {
        let [x, y, z] = scenario
            .motion
            .initial_attitude_xyz_deg
            .map(|d| d * RAD_PER_DEG);
        AttitudeTask {
            dt_s: scenario.sample_period_s(),
            samples: Box::new([None; RING]),
            estimates: Box::new([None; RING]),
            next: 0,
            previous: None,
            tracks: AttitudeTracks::new(UnitQuaternion::from_euler_angles(x, y, z)),
            last_good: GyroErrors::ZERO,
            last_good_index: 0,
        }
    }

    pub fn on_sample(&mut self, sample: &SensorSampleMsg) {
        self.samples[sample.sample_index as usize % RING] = Some(*sample);
    }

    pub fn on_estimate(&mut self, estimate: &EstimateMsg) {
        let errors = GyroErrors::from_state(&StateVector::from_column_slice(&estimate.state));
        self.estimates[estimate.sample_index as usize % RING] =
            Some((estimate.sample_index, errors));
    }

    /// The sample waiting for its estimate, if any.
    pub fn waiting_sample(&self) -> Option<&SensorSampleMsg> {
        self.samples[self.next as usize % RING]
            .as_ref()
            .filter(|s| s.sample_index == self.next)
    }

    /// Integrates the next sample if both it and its estimate are here.
    pub fn next_output(&mut self) -> Option<AttitudeMsg> {
        let sample = *self.waiting_sample()?;
        let (index, errors) = self.estimates[self.next as usize % RING]?;
        if index != self.next {
            return None;
        }
        self.last_good = errors;
        self.last_good_index = index;
        Some(self.integrate(sample, errors, 0))
    }

    /// Integrates the next sample with the last good estimate (the filter is late or away).
    pub fn next_output_degraded(&mut self) -> Option<AttitudeMsg> {
        let sample = *self.waiting_sample()?;
        Some(self.integrate(sample, self.last_good, flags::DEGRADED))
    }

    fn integrate(
        &mut self,
        sample: SensorSampleMsg,
        errors: GyroErrors,
        flag_bits: u32,
    ) -> AttitudeMsg {
        if let Some(previous) = &self.previous {
            if previous.sample_index + 1 == sample.sample_index {
                self.tracks.step(
                    &message_to_sample(previous),
                    &message_to_sample(&sample),
                    &errors,
                    self.dt_s,
                );
            } else {
                self.tracks.compensated.break_sequence();
                self.tracks.raw.break_sequence();
            }
        }
        self.samples[self.next as usize % RING] = None;
        self.previous = Some(sample);
        self.next = sample.sample_index + 1;
        let q = |u: UnitQuaternion<f64>| {
            let q = u.quaternion();
            [q.w, q.i, q.j, q.k]
        };
        let mut out = AttitudeMsg {
            sample_index: sample.sample_index,
            time_s: sample.time_s,
            compensated_wxyz: q(self.tracks.compensated.attitude()),
            raw_wxyz: q(self.tracks.raw.attitude()),
            estimate_index: self.last_good_index,
            flags: flag_bits | (sample.flags & flags::END_OF_RUN),
            ..Default::default()
        };
        out.header.sample_time_ns = sample.header.sample_time_ns;
        out
    }
}
