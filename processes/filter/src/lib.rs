//! `filter`: runs the 27-state modulation filter on every sensor sample and publishes the
//! estimate with its covariance, NIS and counters. Its deadline is one sample period.
//!
//! A sample the input checks find unusable (or the acquisition flagged suspect) is refused
//! without being looked at; gated innovations are reported; a lifted mean NIS (wrong but
//! plausible data) rewinds the filter to a checkpoint from before it and quarantines the
//! input ([`InnovationGuard`]).

use dimu_core::filter::{FilterSettings, ModulationFilter, StepOutcome};
use dimu_core::guard::InnovationGuard;
use dimu_runtime::faults::{Detection, Findings};
use dimu_runtime::graph::{self, ProcessId, TopicId};
use dimu_runtime::ipc::monotonic_now_ns;
use dimu_runtime::latency::StageTimes;
use dimu_runtime::messages::{EstimateMsg, flags};
use dimu_runtime::pipeline::convert::{fill_estimate, message_to_sample};
use dimu_runtime::pipeline::resume::ResumePoint;
use dimu_runtime::pipeline::{Flow, Progress, run_process, serve};
use std::process::ExitCode;

/// The process body; `main` of the `dimu-filter` binary and of `dimu process filter`.
pub fn run() -> ExitCode {
    run_process(ProcessId::Filter, |ctx| {
        let samples = ctx.subscriber(graph::SENSOR_SAMPLE)?;
        let mut estimates = ctx.fault_publisher(graph::ESTIMATE)?;
        let mut monitor = ctx.monitor(true);
        let mut guard = InnovationGuard::new();
        let settings = FilterSettings::from_scenario(&ctx.scenario);
        // A restarted filter resumes from the last published estimate and covariance; its
        // platform angles re-anchor on the next encoder reading.
        let mut filter = match &ctx.args.resume {
            Some(path) => {
                let (index, x, p) = ResumePoint::read(path)?;
                dimu_runtime::log_line!("filter: resuming from the estimate of sample {index}");
                ModulationFilter::resume(settings, x, p)
            }
            None => ModulationFilter::new(settings),
        };
        let mut estimate = Box::new(EstimateMsg::default());
        let mut latency = ctx.stage_latency(Some(ctx.timing.wall_period_ns));
        let mut progress = Progress::default();
        ctx.ready();
        serve(ctx, &[&samples], |ctx| {
            while let Some(sample) = samples.try_take()? {
                let receive_ns = monotonic_now_ns();
                let index = sample.sample_index;
                let findings = monitor.observe(&sample, receive_ns);
                ctx.report(Some(TopicId::SensorSample), findings, index);
                let report = if !findings.usable() {
                    Err(filter.refuse_unusable(index, "input checks"))
                } else if sample.flags & flags::SUSPECT != 0 {
                    Err(filter.refuse_unusable(index, "flagged suspect by the acquisition"))
                } else if !guard.admits(index) {
                    Err(filter.refuse_unusable(index, "quarantined after an innovation alarm"))
                } else {
                    filter.process(&message_to_sample(&sample))
                };
                let mut own = Findings::default();
                if let Ok(r) = &report {
                    if r.outcome == StepOutcome::Gated {
                        own.insert(Detection::Gated);
                    }
                    if guard.after_step(&mut filter, r).is_some() {
                        own.insert(Detection::InnovationBias);
                    }
                }
                ctx.report(None, own, index);
                fill_estimate(&mut estimate, &filter, &sample, &report);
                let work_done_ns = monotonic_now_ns();
                let published_ns = estimates.publish(*estimate)?;
                let times =
                    StageTimes::for_input(&sample.header, receive_ns, work_done_ns, published_ns);
                progress = ctx.account(
                    &mut latency,
                    times,
                    progress.next(index, samples.lost_samples()),
                );
                if sample.flags & flags::END_OF_RUN != 0 {
                    return Ok(Flow::Finished);
                }
            }
            ctx.check_silence(TopicId::SensorSample, &mut monitor);
            Ok(Flow::Continue)
        })?;
        ctx.write_latency(&latency, "estimate");
        ctx.finish(progress);
        Ok(())
    })
}
