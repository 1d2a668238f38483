//! `attitude`: compensates IMU B with the filter's estimate of the same sample and
//! integrates the attitude (and the raw one beside it). If the estimate is more than a few
//! periods late, or is rejected (implausible, stuck, or a jump its covariance forbids), it
//! goes on with the last good estimate and flags itself degraded.

use dimu_runtime::faults::{Detection, estimate_jumped};
use dimu_runtime::graph::{self, ProcessId, TopicId};
use dimu_runtime::ipc::monotonic_now_ns;
use dimu_runtime::latency::StageTimes;
use dimu_runtime::messages::{EstimateMsg, flags};
use dimu_runtime::pipeline::attitude_task::AttitudeTask;
use dimu_runtime::pipeline::{Flow, Progress, run_process, serve};
use std::process::ExitCode;

/// Periods a sample may wait for its estimate before it is integrated degraded.
const ESTIMATE_PATIENCE_PERIODS: u64 = 20;
/// An error state moving more than this many sigmas from one estimate to the next is a jump.
const ESTIMATE_JUMP_SIGMAS: f64 = 10.0;

/// The process body; `main` of the `dimu-attitude` binary and of `dimu process attitude`.
pub fn run() -> ExitCode {
    run_process(ProcessId::Attitude, |ctx| {
        let samples = ctx.subscriber(graph::SENSOR_SAMPLE)?;
        let estimates = ctx.subscriber(graph::ESTIMATE)?;
        let mut attitudes = ctx.fault_publisher(graph::ATTITUDE)?;
        let mut sample_monitor = ctx.monitor(true);
        let mut estimate_monitor = ctx.monitor(true);
        let mut accepted: Option<Box<EstimateMsg>> = None;
        let mut task = AttitudeTask::new(&ctx.scenario);
        let patience_ns = ESTIMATE_PATIENCE_PERIODS * ctx.timing.wall_period_ns;
        let mut latency = ctx.stage_latency();
        let mut progress = Progress::default();
        let mut degraded = 0;
        ctx.ready();
        serve(ctx, &[&samples, &estimates], |ctx| {
            let mut last_input_publish_ns = 0;
            while let Some(sample) = samples.try_take()? {
                let findings = sample_monitor.observe(&sample, monotonic_now_ns());
                ctx.report(Some(TopicId::SensorSample), findings, sample.sample_index);
                // Pairing by index over the nominal period: only the values matter here.
                if findings.values_usable() {
                    task.on_sample(&sample);
                } else {
                    task.on_unusable_sample(&sample);
                }
            }
            while let Some(estimate) = estimates.try_take()? {
                last_input_publish_ns = estimate.header.publish_time_ns;
                let mut findings = estimate_monitor.observe(&estimate, monotonic_now_ns());
                if estimate.flags & flags::REFUSED != 0 {
                    // A refused sample leaves the state as it was: not a stuck estimate.
                    findings.remove(Detection::Stuck);
                }
                if findings.usable()
                    && accepted
                        .as_ref()
                        .is_some_and(|a| estimate_jumped(a, &estimate, ESTIMATE_JUMP_SIGMAS))
                {
                    findings.insert(Detection::EstimateJump);
                }
                ctx.report(Some(TopicId::Estimate), findings, estimate.sample_index);
                if findings.usable() && !findings.contains(Detection::EstimateJump) {
                    task.on_estimate(&estimate);
                    **accepted.get_or_insert_with(Box::default) = estimate;
                } else {
                    task.on_rejected_estimate(estimate.sample_index);
                }
            }
            let receive_ns = monotonic_now_ns();
            task.skip_missing(receive_ns, patience_ns);
            loop {
                let output = match task.next_output() {
                    Some(out) => Some(out),
                    None => match task.waiting_sample() {
                        Some(s)
                            if receive_ns.saturating_sub(s.header.sample_time_ns) > patience_ns =>
                        {
                            degraded += 1;
                            task.next_output_degraded()
                        }
                        _ => None,
                    },
                };
                let Some(out) = output else { break };
                let work_done_ns = monotonic_now_ns();
                let published_ns = attitudes.publish(out)?;
                let input = (last_input_publish_ns > 0).then_some(last_input_publish_ns);
                let times = StageTimes {
                    input_publish_ns: input,
                    receive_ns,
                    work_done_ns,
                    sample_time_ns: out.header.sample_time_ns,
                    output_publish_ns: published_ns,
                };
                let lost = samples.lost_samples() + estimates.lost_samples() + degraded;
                progress =
                    ctx.end_sample(&mut latency, times, progress.next(out.sample_index, lost));
                if out.flags & flags::END_OF_RUN != 0 {
                    return Ok(Flow::Finished);
                }
                task.skip_missing(receive_ns, patience_ns);
            }
            ctx.check_silence(TopicId::SensorSample, &mut sample_monitor);
            ctx.check_silence(TopicId::Estimate, &mut estimate_monitor);
            Ok(Flow::Continue)
        })?;
        ctx.write_latency(&latency);
        ctx.finish(progress);
        Ok(())
    })
}
