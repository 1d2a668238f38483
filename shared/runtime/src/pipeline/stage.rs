//! The generic runner of a stage that answers each sample of one input topic with one sample
//! of one output topic (acquisition, motor, filter), in the spirit of copper-rs's tasks: the
//! stage holds only its domain decision ([`Stage::answer`]); the runner owns subscribing,
//! the input checks and their reports, latency stamps, accounting and heartbeats, the end of
//! the run and the silence checks.

use super::context::{Flow, ProcessContext, Progress, run_process, serve};
use crate::faults::{FaultPayload, Findings};
use crate::graph::{ProcessId, Topic};
use crate::ipc::{BoxError, Message, monotonic_now_ns};
use crate::latency::StageTimes;
use crate::messages::{DataMessage, flags};
use std::process::ExitCode;

/// A process that answers every input sample with one output sample.
pub trait Stage {
    type Input: FaultPayload;
    type Output: FaultPayload + Default;
    /// The process this stage is (its placement, deadline and latency files).
    const PROCESS: ProcessId;
    const INPUT: Topic<Self::Input>;
    const OUTPUT: Topic<Self::Output>;

    /// Answers `input` into `output` (preallocated, holding the previous answer). `checks`
    /// is what the input checks found on it; the stage decides what an unusable input gets.
    /// Returns the stage's own findings (reported against no input).
    fn answer(
        &mut self,
        input: &Self::Input,
        checks: Findings,
        output: &mut Self::Output,
    ) -> Findings;
}

/// Runs a stage as its process: `make` builds it from the run context (scenario, arguments),
/// then the runner serves its input until the end of the run.
pub fn run_stage<S: Stage>(make: impl FnOnce(&ProcessContext) -> Result<S, BoxError>) -> ExitCode {
    run_process(S::PROCESS, |ctx| {
        let stage = make(ctx)?;
        serve_stage(ctx, stage)
    })
}

fn serve_stage<S: Stage>(ctx: &mut ProcessContext, mut stage: S) -> Result<(), BoxError> {
    let inputs = ctx.subscriber(S::INPUT)?;
    let mut outputs = ctx.fault_publisher(S::OUTPUT)?;
    let mut monitor = ctx.monitor(true);
    // Boxed: an output may be large (the estimate is 6 KB), and it is reused.
    let mut output = Box::<S::Output>::default();
    let mut latency = ctx.stage_latency();
    let mut progress = Progress::default();
    ctx.ready();
    serve(ctx, &[&inputs], |ctx| {
        while let Some(input) = inputs.try_take()? {
            let receive_ns = monotonic_now_ns();
            let index = input.sample_index();
            let checks = monitor.observe(&input, receive_ns);
            ctx.report(Some(S::INPUT.id), checks, index);
            let own = stage.answer(&input, checks, &mut output);
            ctx.report(None, own, index);
            let work_done_ns = monotonic_now_ns();
            let published_ns = outputs.publish(*output)?;
            let times =
                StageTimes::for_input(input.header(), receive_ns, work_done_ns, published_ns);
            let next = progress.next(index, inputs.lost_samples());
            progress = ctx.end_sample(&mut latency, times, next);
            if input.flags() & flags::END_OF_RUN != 0 {
                return Ok(Flow::Finished);
            }
        }
        ctx.check_silence(S::INPUT.id, &mut monitor);
        Ok(Flow::Continue)
    })?;
    ctx.write_latency(&latency);
    ctx.finish(progress);
    Ok(())
}
