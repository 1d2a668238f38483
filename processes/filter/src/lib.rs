//! `filter`: runs the 27-state modulation filter on every sensor sample and publishes the
//! estimate with its covariance, NIS and counters. Its deadline is one sample period.

use dual_imu::filter::{FilterSettings, ModulationFilter};
use dual_imu::ipc::monotonic_now_ns;
use dual_imu::latency::StageTimes;
use dual_imu::messages::{EstimateMsg, SensorSampleMsg, flags, topic};
use dual_imu::pipeline::convert::{fill_estimate, message_to_sample};
use dual_imu::pipeline::resume::ResumePoint;
use dual_imu::pipeline::{Flow, Progress, run_process, serve};
use std::process::ExitCode;

/// The process body; `main` of the `dimu-filter` binary and of `dimu process filter`.
pub fn run() -> ExitCode {
    run_process("filter", |ctx| {
        let samples = ctx.subscriber::<SensorSampleMsg>(topic::SENSOR_SAMPLE)?;
        let mut estimates = ctx.publisher::<EstimateMsg>(topic::ESTIMATE)?;
        let settings = FilterSettings::from_scenario(&ctx.scenario);
        // A restarted filter resumes from the last published estimate and covariance; its
        // platform angles re-anchor on the next encoder reading.
        let mut filter = match &ctx.args.resume {
            Some(path) => {
                let (index, x, p) = ResumePoint::read(path)?;
                eprintln!("filter: resuming from the estimate of sample {index}");
                ModulationFilter::resume(settings, x, p)
            }
            None => ModulationFilter::new(settings),
        };
        let mut estimate = Box::new(EstimateMsg::default());
        let mut latency = ctx.stage_latency(Some(ctx.wall_period_ns()));
        let mut progress = Progress::default();
        ctx.ready();
        serve(ctx, &[&samples], |ctx| {
            while let Some(sample) = samples.try_take()? {
                let receive_ns = monotonic_now_ns();
                let report = filter.process(&message_to_sample(&sample));
                fill_estimate(&mut estimate, &filter, &sample, &report);
                let work_done_ns = monotonic_now_ns();
                let published_ns = estimates.publish(*estimate)?;
                let times =
                    StageTimes::for_input(&sample.header, receive_ns, work_done_ns, published_ns);
                progress = ctx.account(
                    &mut latency,
                    times,
                    progress.next(sample.sample_index, samples.lost_samples()),
                );
                if sample.flags & flags::END_OF_RUN != 0 {
                    return Ok(Flow::Finished);
                }
            }
            Ok(Flow::Continue)
        })?;
        ctx.write_latency(&latency, "estimate");
        ctx.finish(progress);
        Ok(())
    })
}
