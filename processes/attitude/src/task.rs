//! The attitude process's core: pair each sensor sample with the estimate the filter made
//! from it, and integrate the attitude with it through the core's
//! [`AttitudeStepper`], which decides, as it does for the offline run, which unit carries
//! each interval: IMU B compensated with that estimate (and raw), IMU A where the filter's
//! spare logic says so or where IMU B's parts are missing or unusable and A is in, else the
//! body rate held. Pairing by sample index makes the result independent of arrival order,
//! hence equal to the offline run's. When the filter is away, or its estimate was rejected,
//! the sample is integrated with the last good estimate instead and flagged degraded; a
//! sample whose IMU B values are not used is flagged degraded too; a sample that never comes
//! is skipped once a later one is overdue.

use dimu_core::attitude_stepper::{AttitudeInput, AttitudeStepper, AttitudeTracks};
use dimu_core::devices::Device;
use dimu_core::devices::align::DeviceSet;
use dimu_core::health::spare::AttitudeSource;
use dimu_core::scenario::Scenario;
use dimu_core::state::{GyroErrors, StateVector};
use dimu_core::units::RAD_PER_DEG;
use dimu_runtime::messages::{AttitudeMsg, EstimateMsg, SensorSampleMsg, flags};
use dimu_runtime::pipeline::convert::{attitude_decision, message_to_sample};
use nalgebra::UnitQuaternion;

const RING: usize = 256;

/// A sample index, its estimate's errors (None if the estimate was rejected), the filter's
/// spare logic's choice of unit for it, and whether IMU A was in.
type EstimateSlot = (u64, Option<GyroErrors>, AttitudeSource, bool);

/// A sample waiting for its estimate, with which of its parts the attitude may use.
#[derive(Debug, Clone, Copy)]
struct Pending {
    sample: SensorSampleMsg,
    b_usable: bool,
    a_usable: bool,
    /// Since when it waits for its estimate, monotonic ns (what patience is counted from).
    waiting_since_ns: u64,
}

/// IMU A's parts, as a set of the acquisition's missing devices.
const IMU_A_PARTS: u32 = (1 << Device::ImuA as u32) | (1 << Device::EncoderA as u32);

pub struct AttitudeTask {
    samples: Box<[Option<Pending>; RING]>,
    estimates: Box<[Option<EstimateSlot>; RING]>,
    /// The highest sample index seen.
    newest_index: u64,
    next: u64,
    stepper: AttitudeStepper,
    last_good: GyroErrors,
    last_good_index: u64,
    /// Whether IMU A was in at the last good estimate.
    last_good_a_in: bool,
}

impl AttitudeTask {
    pub fn new(scenario: &Scenario) -> AttitudeTask {
        let [x, y, z] = scenario
            .motion
            .initial_attitude_xyz_deg
            .map(|d| d * RAD_PER_DEG);
        AttitudeTask {
            samples: Box::new([None; RING]),
            estimates: Box::new([None; RING]),
            newest_index: 0,
            next: 0,
            stepper: AttitudeStepper::new(
                UnitQuaternion::from_euler_angles(x, y, z),
                scenario.sample_period_s(),
            ),
            last_good: GyroErrors::ZERO,
            last_good_index: 0,
            last_good_a_in: false,
        }
    }

    /// A sample, with whether its values may be used at all (`values_usable`: the input
    /// checks found them finite, in range and fresh); the parts the acquisition flagged
    /// missing are not used either.
    pub fn on_sample(
        &mut self,
        sample: &SensorSampleMsg,
        values_usable: bool,
        waiting_since_ns: u64,
    ) {
        let needs_b = DeviceSet::ATTITUDE_NEEDS.0 as u32;
        let pending = Pending {
            sample: *sample,
            b_usable: values_usable && sample.missing_devices & needs_b == 0,
            a_usable: values_usable && sample.missing_devices & IMU_A_PARTS == 0,
            waiting_since_ns,
        };
        self.newest_index = self.newest_index.max(sample.sample_index);
        self.samples[sample.sample_index as usize % RING] = Some(pending);
    }

    /// The attitude tracks so far.
    pub fn tracks(&self) -> &AttitudeTracks {
        self.stepper.tracks()
    }

    pub fn on_estimate(&mut self, estimate: &EstimateMsg) {
        let errors = GyroErrors::from_state(&StateVector::from_column_slice(&estimate.state));
        let (source, a_in) = attitude_decision(estimate.flags);
        self.estimates[estimate.sample_index as usize % RING] =
            Some((estimate.sample_index, Some(errors), source, a_in));
    }

    /// The estimate of `sample_index` was rejected: its sample goes on with the last good
    /// one, at once rather than after the patience, on IMU B (its flags are not trusted
    /// either; IMU A may bridge as it could at the last good estimate).
    pub fn on_rejected_estimate(&mut self, sample_index: u64) {
        self.estimates[sample_index as usize % RING] = Some((
            sample_index,
            None,
            AttitudeSource::ImuB,
            self.last_good_a_in,
        ));
    }

    /// If the next sample never came but a later one has waited longer than `patience_ns`
    /// (at monotonic `now_ns`), moves on to the earliest later one. True if it skipped.
    pub fn skip_missing(&mut self, now_ns: u64, patience_ns: u64) -> bool {
        if self.waiting_sample().is_some() || self.newest_index <= self.next {
            return false;
        }
        let later = self
            .samples
            .iter()
            .flatten()
            .filter(|p| p.sample.sample_index > self.next)
            .min_by_key(|p| p.sample.sample_index);
        match later {
            Some(p) if now_ns.saturating_sub(p.waiting_since_ns) > patience_ns => {
                self.next = p.sample.sample_index;
                true
            }
            _ => false,
        }
    }

    /// Since when the sample waiting for its estimate has waited, if one does (monotonic ns).
    pub fn waiting_since_ns(&self) -> Option<u64> {
        self.waiting().map(|p| p.waiting_since_ns)
    }

    /// The sample waiting for its estimate, if any.
    pub fn waiting_sample(&self) -> Option<&SensorSampleMsg> {
        self.waiting().map(|p| &p.sample)
    }

    fn waiting(&self) -> Option<&Pending> {
        self.samples[self.next as usize % RING]
            .as_ref()
            .filter(|p| p.sample.sample_index == self.next)
    }

    /// Integrates the next sample if both it and its estimate are here.
    pub fn next_output(&mut self) -> Option<AttitudeMsg> {
        let pending = *self.waiting()?;
        let (index, errors, source, a_in) = self.estimates[self.next as usize % RING]?;
        if index != self.next {
            return None;
        }
        let Some(errors) = errors else {
            let (last_good, a_in) = (self.last_good, self.last_good_a_in);
            return Some(self.integrate(
                pending,
                last_good,
                flags::DEGRADED,
                AttitudeSource::ImuB,
                a_in,
            ));
        };
        self.last_good = errors;
        self.last_good_index = index;
        self.last_good_a_in = a_in;
        Some(self.integrate(pending, errors, 0, source, a_in))
    }

    /// Integrates the next sample with the last good estimate (the filter is late or away):
    /// on IMU B, IMU A bridging as it could at the last good estimate.
    pub fn next_output_degraded(&mut self) -> Option<AttitudeMsg> {
        let pending = *self.waiting()?;
        let (last_good, a_in) = (self.last_good, self.last_good_a_in);
        Some(self.integrate(
            pending,
            last_good,
            flags::DEGRADED,
            AttitudeSource::ImuB,
            a_in,
        ))
    }

    fn integrate(
        &mut self,
        pending: Pending,
        errors: GyroErrors,
        flag_bits: u32,
        source: AttitudeSource,
        imu_a_in: bool,
    ) -> AttitudeMsg {
        let sample = pending.sample;
        self.stepper.step(&AttitudeInput {
            sample: &message_to_sample(&sample),
            b_usable: pending.b_usable,
            a_usable: pending.a_usable,
            estimate: &errors,
            source,
            imu_a_in,
        });
        self.samples[self.next as usize % RING] = None;
        self.next = sample.sample_index + 1;
        let q = |u: UnitQuaternion<f64>| {
            let q = u.quaternion();
            [q.w, q.i, q.j, q.k]
        };
        let tracks = self.stepper.tracks();
        // Degraded: a stale estimate, or IMU B's values not used for this sample.
        let not_b = if pending.b_usable { 0 } else { flags::DEGRADED };
        let mut out = AttitudeMsg {
            sample_index: sample.sample_index,
            time_s: sample.time_s,
            compensated_wxyz: q(tracks.compensated.attitude()),
            raw_wxyz: q(tracks.raw.attitude()),
            estimate_index: self.last_good_index,
            flags: flag_bits | not_b | (sample.flags & flags::END_OF_RUN),
            ..Default::default()
        };
        out.header.sample_time_ns = sample.header.sample_time_ns;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_core::attitude::attitude_error_rad;
    use dimu_core::offline::OfflineRun;
    use dimu_runtime::pipeline::convert::{aligned_to_message, attitude_flags, fill_estimate};
    use nalgebra::Quaternion;

    fn attitude(wxyz: [f64; 4]) -> UnitQuaternion<f64> {
        let [w, i, j, k] = wxyz;
        UnitQuaternion::new_unchecked(Quaternion::new(w, i, j, k))
    }

    /// What the pipeline's attitude makes of the offline run's samples and estimates when
    /// IMU B's readings are lost in transport for 2 s (20 s to 22 s of 30 s): each sample as
    /// the acquisition publishes it (missing parts flagged), each estimate as the filter
    /// does (the spare's decision in its flags). With `bridge` false the estimates carry no
    /// attitude decision, as before the pipeline bridged (IMU A never in): the rate is held.
    /// Returns the attitude error at the end, pipeline and offline, rad, after checking
    /// every sample's attitude against the offline one's where `bridge`.
    fn two_seconds_without_imu_b(bridge: bool) -> (f64, f64) {
        let scenario = Scenario::load(None, &["run.duration_s=30".into()]).unwrap();
        let (from_ns, to_ns) = (20_000_000_000i64, 22_000_000_000i64);
        let mut run = OfflineRun::new(&scenario);
        let mut task = AttitudeTask::new(&scenario);
        let mut estimate = Box::<EstimateMsg>::default();
        let (mut pipeline_rad, mut offline_rad, mut missing) = (0.0, 0.0, 0);
        while let Some(step) = run.next_step_with(|_, readings| {
            readings.retain(|r| {
                !(r.device == Device::ImuB && (from_ns..to_ns).contains(&r.timestamp_ns))
            })
        }) {
            let suspect = if step.aligned.usable() {
                0
            } else {
                flags::SUSPECT
            };
            let sample = aligned_to_message(step.aligned, 0, suspect);
            missing += u32::from(sample.missing_devices != 0);
            task.on_sample(&sample, true, sample.header.sample_time_ns);
            fill_estimate(&mut estimate, step.filter, &sample, step.report);
            if bridge {
                estimate.flags |= attitude_flags(step.attitude_from, step.imu_a_in);
            }
            task.on_estimate(&estimate);
            let out = task
                .next_output()
                .expect("sample and estimate are both here");
            assert_eq!(out.sample_index, step.sample.index);
            assert_eq!(
                out.flags & flags::DEGRADED != 0,
                !step.aligned.usable_for_attitude()
            );
            let pipeline = attitude(out.compensated_wxyz);
            if bridge {
                assert_eq!(
                    pipeline,
                    step.attitude.compensated.attitude(),
                    "sample {}",
                    step.sample.index
                );
                assert_eq!(attitude(out.raw_wxyz), step.attitude.raw.attitude());
            }
            pipeline_rad = attitude_error_rad(&pipeline, &step.truth.attitude);
            offline_rad = step.attitude.compensated_error_rad;
        }
        assert!(
            (2000..=2003).contains(&missing),
            "{missing} samples missing"
        );
        (pipeline_rad, offline_rad)
    }

    /// The pipeline's attitude bridges IMU B's missing readings with IMU A exactly as the
    /// offline run does (bit for bit, every sample), where holding the body rate over the
    /// same 2 s ends two orders of magnitude further off.
    #[test]
    fn a_missing_imu_b_is_bridged_with_imu_a_as_offline() {
        let (bridged_rad, offline_rad) = two_seconds_without_imu_b(true);
        let (held_rad, _) = two_seconds_without_imu_b(false);
        println!(
            "2 s without IMU B, attitude error at 30 s: pipeline {:.4} mrad bridged with A, \
             {:.4} mrad holding the rate; offline {:.4} mrad",
            bridged_rad * 1e3,
            held_rad * 1e3,
            offline_rad * 1e3
        );
        assert_eq!(bridged_rad, offline_rad);
        assert!(bridged_rad < 5e-3, "{bridged_rad} rad");
        assert!(held_rad > 20.0 * bridged_rad, "{held_rad} rad held");
    }
}
