//! `attitude`: compensates IMU B with the filter's estimate of the same sample and
//! integrates the attitude (and the raw one beside it). If the estimate is more than a few
//! periods late, or is rejected (implausible, stuck, or a jump its covariance forbids), it
//! goes on with the last good estimate and flags itself degraded.

pub mod task;

use dimu_core::scenario::Scenario;
use dimu_runtime::faults::{Detection, Findings, JumpReference};
use dimu_runtime::graph::{self, ProcessId};
use dimu_runtime::messages::{AttitudeMsg, EstimateMsg, SensorSampleMsg, flags};
use dimu_runtime::pipeline::credits::LOCKSTEP_PATIENCE;
use dimu_runtime::pipeline::run_join_stage;
use dimu_runtime::pipeline::stage::JoinStage;
use std::process::ExitCode;
use task::AttitudeTask;

/// Periods a sample may wait for its estimate before it is integrated degraded.
const ESTIMATE_PATIENCE_PERIODS: u64 = 20;
/// An error state moving more than this many sigmas from one estimate to the next is a jump.
const ESTIMATE_JUMP_SIGMAS: f64 = 10.0;

/// The process body; `main` of the `dimu-attitude` binary and of `dimu process attitude`.
pub fn run() -> ExitCode {
    run_join_stage(|setup| {
        // In lockstep nothing is dropped and every estimate comes, however loaded the
        // machine: a sample waits for its own (up to the lockstep's patience), so that the
        // run never depends on timing.
        let patience_ns = if setup.scenario.pipeline.lockstep {
            LOCKSTEP_PATIENCE.as_nanos() as u64
        } else {
            setup.timing.wall_periods_ns(ESTIMATE_PATIENCE_PERIODS)
        };
        Ok(Attitude::new(setup.scenario, patience_ns))
    })
}

pub struct Attitude {
    task: AttitudeTask,
    /// What of the last estimate accepted the next is checked against for a jump (its
    /// state and variances: 432 B kept, not the 6 KB estimate).
    accepted: Option<JumpReference>,
    /// How long a sample waits for its estimate, wall-clock ns.
    patience_ns: u64,
    /// `pipeline.lockstep`: patience counts from each sample's arrival.
    lockstep: bool,
    degraded: u64,
}

impl Attitude {
    /// The stage for `scenario`; a sample waits `patience_ns` of wall-clock time for its
    /// estimate.
    pub fn new(scenario: &Scenario, patience_ns: u64) -> Attitude {
        Attitude {
            task: AttitudeTask::new(scenario),
            accepted: None,
            patience_ns,
            lockstep: scenario.pipeline.lockstep,
            degraded: 0,
        }
    }
}

impl JoinStage for Attitude {
    type First = SensorSampleMsg;
    type Second = EstimateMsg;
    type Output = AttitudeMsg;
    const PROCESS: ProcessId = ProcessId::Attitude;
    const FIRST: graph::Topic<SensorSampleMsg> = graph::SENSOR_SAMPLE;
    const SECOND: graph::Topic<EstimateMsg> = graph::ESTIMATE;
    const OUTPUT: graph::Topic<AttitudeMsg> = graph::ATTITUDE;

    /// Pairing by index over the nominal period: only the values matter here. The task
    /// does not use values the checks found unusable, nor the parts the acquisition flagged
    /// missing (IMU A may then bridge IMU B's, as offline).
    fn take_first(&mut self, sample: &SensorSampleMsg, checks: Findings, received_ns: u64) {
        // Patience counts from the sample's time, or in lockstep (where the clock may be far
        // behind its deadlines and only completion paces the run) from its arrival.
        let waiting_since_ns = if self.lockstep {
            received_ns
        } else {
            sample.header.sample_time_ns
        };
        self.task
            .on_sample(sample, checks.values_usable(), waiting_since_ns);
    }

    fn take_second(&mut self, estimate: &EstimateMsg, mut checks: Findings) -> Findings {
        if estimate.flags & flags::REFUSED != 0 {
            // A refused sample leaves the state as it was: not a stuck estimate.
            checks.remove(Detection::Stuck);
        }
        if checks.usable()
            && self
                .accepted
                .as_ref()
                .is_some_and(|a| a.jumped(estimate, ESTIMATE_JUMP_SIGMAS))
        {
            checks.insert(Detection::EstimateJump);
        }
        if checks.usable() && !checks.contains(Detection::EstimateJump) {
            self.task.on_estimate(estimate);
            self.accepted = Some(JumpReference::of(estimate));
        } else {
            self.task.on_rejected_estimate(estimate.sample_index);
        }
        checks
    }

    /// The next sample with its estimate; one that waited past its patience goes out
    /// degraded with the last good estimate; samples that never come are skipped.
    fn next_output(&mut self, now_ns: u64, output: &mut AttitudeMsg) -> bool {
        self.task.skip_missing(now_ns, self.patience_ns);
        let next = self.task.next_output().or_else(|| {
            // Counted from when the sample began to wait (its arrival in lockstep, where the
            // clock may run far behind its deadlines), as `skip_missing` counts it.
            let overdue = self
                .task
                .waiting_since_ns()
                .is_some_and(|since| now_ns.saturating_sub(since) > self.patience_ns);
            if !overdue {
                return None;
            }
            self.degraded += 1;
            self.task.next_output_degraded()
        });
        next.map(|attitude| *output = attitude).is_some()
    }

    fn degraded(&self) -> u64 {
        self.degraded
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lockstep_attitude() -> Attitude {
        let scenario = Scenario::load(None, &["pipeline.lockstep=true".into()]).unwrap();
        Attitude::new(&scenario, LOCKSTEP_PATIENCE.as_nanos() as u64)
    }

    /// In lockstep a sample waits for its estimate for the patience from its arrival: a run
    /// that fell behind its deadlines (a loaded machine slows lockstep, it never drops) must
    /// not send its samples out degraded the moment they arrive.
    #[test]
    fn in_lockstep_a_late_clock_does_not_degrade_the_attitude() {
        let mut attitude = lockstep_attitude();
        let patience_ns = LOCKSTEP_PATIENCE.as_nanos() as u64;
        let sample_time_ns = 1_000_000_000;
        // The sample arrives 10 s after its sample time: the clock is that far behind.
        let arrival_ns = sample_time_ns + 10 * patience_ns;
        let mut sample = SensorSampleMsg {
            sample_index: 0,
            ..Default::default()
        };
        sample.header.sample_time_ns = sample_time_ns;
        attitude.take_first(&sample, Findings::default(), arrival_ns);
        let mut out = AttitudeMsg::default();
        assert!(
            !attitude.next_output(arrival_ns + 1_000_000, &mut out),
            "went out before its estimate, within the patience"
        );
        assert_eq!(attitude.degraded(), 0);
        // Past the patience from its arrival it goes out degraded.
        assert!(attitude.next_output(arrival_ns + patience_ns + 1, &mut out));
        assert_eq!(attitude.degraded(), 1);
        assert_ne!(out.flags & flags::DEGRADED, 0);
    }
}
