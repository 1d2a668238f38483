//! `attitude`: compensates IMU B with the filter's estimate of the same sample and
//! integrates the attitude (and the raw one beside it). If the estimate is more than a few
//! periods late, it goes on with the last good estimate and flags itself degraded.

use dual_imu::ipc::monotonic_now_ns;
use dual_imu::latency::StageTimes;
use dual_imu::messages::{AttitudeMsg, EstimateMsg, SensorSampleMsg, flags, topic};
use dual_imu::pipeline::attitude_task::AttitudeTask;
use dual_imu::pipeline::{Flow, Progress, run_process, serve};
use std::process::ExitCode;

/// Periods a sample may wait for its estimate before it is integrated degraded.
const ESTIMATE_PATIENCE_PERIODS: u64 = 20;

/// The process body; `main` of the `dimu-attitude` binary and of `dimu process attitude`.
pub fn run() -> ExitCode {
    run_process("attitude", |ctx| {
        let samples = ctx.subscriber::<SensorSampleMsg>(topic::SENSOR_SAMPLE)?;
        let estimates = ctx.subscriber::<EstimateMsg>(topic::ESTIMATE)?;
        let mut attitudes = ctx.publisher::<AttitudeMsg>(topic::ATTITUDE)?;
        let mut task = AttitudeTask::new(&ctx.scenario);
        let patience_ns = ESTIMATE_PATIENCE_PERIODS * ctx.wall_period_ns();
        let mut latency = ctx.stage_latency(None);
        let mut progress = Progress::default();
        let mut degraded = 0;
        ctx.ready();
        serve(ctx, &[&samples, &estimates], |ctx| {
            let mut last_input_publish_ns = 0;
            while let Some(sample) = samples.try_take()? {
                task.on_sample(&sample);
            }
            while let Some(estimate) = estimates.try_take()? {
                last_input_publish_ns = estimate.header.publish_time_ns;
                task.on_estimate(&estimate);
            }
            let receive_ns = monotonic_now_ns();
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
                progress = ctx.account(&mut latency, times, progress.next(out.sample_index, lost));
                if out.flags & flags::END_OF_RUN != 0 {
                    return Ok(Flow::Finished);
                }
            }
            Ok(Flow::Continue)
        })?;
        ctx.write_latency(&latency, "attitude");
        ctx.finish(progress);
        Ok(())
    })
}
