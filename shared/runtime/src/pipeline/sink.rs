//! The runner of a process that takes every message of its inputs and answers none (the
//! recorder): it waits on them, lets the sink drain them, grants the lockstep clock its
//! credits, beats, and ends the run when the sink is done, on a shutdown or on SIGINT/SIGTERM.

use super::context::{ProcessContext, Progress};
use crate::faults::Findings;
use crate::graph::{ProcessId, TopicId};
use crate::ipc::{BoxError, WaitOutcome, Waiter, WakeSource, monotonic_now_ns};
use std::rc::Rc;
use std::time::Duration;

/// Where a sink reports what its checks found: on `input` (None: its own checks) at a
/// sample index.
pub type Report<'a> = &'a mut dyn FnMut(Option<TopicId>, Findings, u64);

/// What a sink may do inside a drain: report what its checks found, and beat while it waits
/// (a lockstep recorder waits on its writer, for seconds on a loaded machine).
pub struct Drain<'a> {
    ctx: &'a mut ProcessContext,
    /// The counters of the last step: a beat inside a drain repeats them.
    progress: Progress,
}

impl Drain<'_> {
    /// What the sink's checks found on `input` (None: its own) at `sample_index`.
    pub fn report(&mut self, input: Option<TopicId>, findings: Findings, sample_index: u64) {
        self.ctx.report(input, findings, sample_index);
    }

    /// A heartbeat (at most one a period) and the control commands, mid-drain.
    pub fn beat(&mut self) {
        self.ctx.runner_step(self.progress);
    }
}

/// Why a run ended before the sink said it was done.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunEnd {
    /// SIGINT or SIGTERM.
    Terminated,
    /// The launcher's shutdown command.
    ShutDown,
}

/// A process that takes every message of its inputs. The inputs are held apart from the
/// sink's state (the runner waits on them while the sink changes).
pub trait Sink {
    const PROCESS: ProcessId;
    /// The subscribers the sink takes from.
    type Inputs;
    /// How the sink's run ended: its own reasons and a [`RunEnd`].
    type Stop: From<RunEnd>;
    /// How long one wait on the inputs lasts before the runner beats and reads control.
    const WAIT: Duration = Duration::from_millis(100);

    /// What the runner waits on.
    fn wake_sources(inputs: &Self::Inputs) -> Vec<&dyn WakeSource>;
    /// Takes every message waiting in `inputs`.
    fn drain(&mut self, inputs: &Self::Inputs, drain: &mut Drain<'_>) -> Result<(), BoxError>;
    /// Checks the inputs for silence at `now_ns` (monotonic).
    fn check_silence(&mut self, now_ns: u64, report: Report<'_>);
    /// The sample every input has been taken up to (the sink's lockstep credit).
    fn taken_up_to(&self) -> Option<u64>;
    /// The sink's counters, for its heartbeats.
    fn progress(&self, inputs: &Self::Inputs) -> Progress;
    /// Whether the sink is done, and why.
    fn done(&mut self) -> Option<Self::Stop>;
    /// The run is over (after a last drain): completes what the sink keeps and returns its
    /// final counters, calling `beat` at least every 100 ms meanwhile (finishing a
    /// recording may take seconds: the heartbeats go on, so it is not taken for hung).
    fn finish(
        self,
        inputs: &Self::Inputs,
        stop: Self::Stop,
        beat: &mut dyn FnMut(),
    ) -> Result<Progress, BoxError>;
}

pub(crate) fn serve_sink<S: Sink>(
    ctx: &mut ProcessContext,
    inputs: S::Inputs,
    mut sink: S,
) -> Result<(), BoxError> {
    // The waiter gets its own handle on the node, so that the context stays free for the
    // heartbeats and control commands while it waits.
    let node = Rc::clone(&ctx.node);
    let waiter = Waiter::new(&node, ctx.wake_mode())?;
    let attached = waiter.attach(&S::wake_sources(&inputs))?;
    ctx.ready();
    let stop = loop {
        match attached.wait(S::WAIT)? {
            WaitOutcome::Terminate => break S::Stop::from(RunEnd::Terminated),
            WaitOutcome::Ready => {
                let progress = sink.progress(&inputs);
                sink.drain(&inputs, &mut Drain { ctx, progress })?
            }
            WaitOutcome::Timeout => ctx.poll_control(),
        }
        if let Some(index) = sink.taken_up_to() {
            ctx.grant_credit(index);
        }
        ctx.runner_step(sink.progress(&inputs));
        sink.check_silence(monotonic_now_ns(), &mut |input, found, index| {
            ctx.report(input, found, index)
        });
        if let Some(stop) = sink.done() {
            break stop;
        }
        if ctx.shutdown_requested() {
            break S::Stop::from(if ctx.node.termination_requested() {
                RunEnd::Terminated
            } else {
                RunEnd::ShutDown
            });
        }
    };
    // Whatever is still in the inputs' queues.
    let progress = sink.progress(&inputs);
    sink.drain(&inputs, &mut Drain { ctx, progress })?;
    let last = sink.progress(&inputs);
    let progress = sink.finish(&inputs, stop, &mut || ctx.runner_step(last))?;
    ctx.finish(progress);
    Ok(())
}
