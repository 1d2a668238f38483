//! The generic runners of the pipeline's stages, in the spirit of copper-rs's tasks: a stage
//! holds only its domain decision; its runner owns subscribing, the input checks and their
//! reports, latency stamps, accounting and heartbeats, the end of the run and the silence
//! checks. Three shapes here, two beside ([`super::device_source`], [`super::sink`]); a
//! process picks one in [`super::runner`]:
//!
//! * [`Stage`]: answers each sample of one input with one output (acquisition, motor, filter);
//! * [`JoinStage`]: joins two inputs and answers when it can (attitude);
//! * [`PacedSource`]: paced by the sample clock, waits for its command and produces the
//!   sample (the sim, the hardware's stand-in).

use super::context::{Flow, ProcessContext, Progress, serve};
use super::credits::{CreditLedger, LOCKSTEP_PATIENCE};
use crate::faults::{FaultPayload, Findings};
use crate::forensics::HopRecord;
use crate::graph::{self, ProcessId, Topic};
use crate::ipc::{BoxError, Message, Waiter, WakeMode, monotonic_now_ns};
use crate::latency::StageTimes;
use crate::messages::{DataMessage, flags};
use crate::rt::sleep_until_ns;
use std::time::Duration;

/// A process that answers every input sample with one output sample.
pub trait Stage {
    type Input: FaultPayload;
    type Output: FaultPayload + Default;
    /// The process this stage is (its placement, deadline and latency files).
    const PROCESS: ProcessId;
    const INPUT: Topic<Self::Input>;
    const OUTPUT: Topic<Self::Output>;

    /// Answers `input` (read in place, in shared memory) into `output` (a slot loaned in
    /// shared memory, holding the message's default: write every field the answer has).
    /// `checks` is what the input checks found on it; the stage decides what an unusable
    /// input gets. Returns the stage's own findings (reported against no input).
    fn answer(
        &mut self,
        input: &Self::Input,
        checks: Findings,
        output: &mut Self::Output,
    ) -> Findings;

    /// Whether the last answer is to go out: false while the stage has nothing to answer
    /// yet (the acquisition during its alignment delay). Such an input still counts as
    /// progress, with no latency of its own.
    fn has_output(&self) -> bool {
        true
    }

    /// Once the process has left real time at the end of its run (after its latency and
    /// forensics files, before it reports itself finished): for files of the stage's own in
    /// the run folder `run_dir`, such as the filter's health record. Nothing by default.
    fn after_run(&self, run_dir: &std::path::Path) {
        let _ = run_dir;
    }
}

/// Serves `stage` until the end of the run (its process's runner, [`super::runner::Runner::stage`]).
pub(crate) fn serve_stage<S: Stage>(
    ctx: &mut ProcessContext,
    mut stage: S,
) -> Result<(), BoxError> {
    const {
        assert!(
            graph::reads(S::PROCESS, S::INPUT.id) && graph::writes(S::PROCESS, S::OUTPUT.id),
            "a stage's input and output must be in its process's row of graph::PROCESSES"
        )
    };
    let inputs = ctx.subscriber(S::INPUT)?;
    let mut outputs = ctx.fault_publisher(S::OUTPUT)?;
    let mut monitor = ctx.monitor(true);
    let mut latency = ctx.stage_latency();
    let mut progress = Progress::default();
    ctx.ready();
    serve(ctx, &[&inputs], |ctx| {
        // Zero copy: the input is read where the publisher wrote it and the answer written
        // where its consumers will read it.
        while let Some(input) = inputs.take()? {
            let receive_ns = monotonic_now_ns();
            let index = input.sample_index();
            let checks = monitor.observe(&*input, receive_ns);
            ctx.report(Some(S::INPUT.id), checks, index);
            let mut output = outputs.loan()?;
            let own = stage.answer(&input, checks, &mut output);
            ctx.report(None, own, index);
            if !stage.has_output() {
                progress = progress.next(index, inputs.lost_samples());
                ctx.runner_step(progress);
                ctx.grant_credit(index);
                continue;
            }
            let work_done_ns = monotonic_now_ns();
            let published_ns = outputs.send(output)?;
            let times =
                StageTimes::for_input(input.header(), receive_ns, work_done_ns, published_ns);
            let next = progress.next(index, inputs.lost_samples());
            progress = ctx.end_sample(&mut latency, times, next);
            ctx.grant_credit(index);
            if input.flags() & flags::END_OF_RUN != 0 {
                return Ok(Flow::Finished);
            }
        }
        ctx.check_silence(S::INPUT.id, &mut monitor);
        Ok(Flow::Continue)
    })?;
    ctx.end_run(latency, progress, |run_dir| stage.after_run(run_dir));
    Ok(())
}

/// A process that joins two inputs and answers whenever it can, with any number of outputs
/// per wake-up (the attitude: a sensor sample and the estimate the filter made of it).
pub trait JoinStage {
    type First: FaultPayload;
    type Second: FaultPayload;
    type Output: FaultPayload + Default;
    const PROCESS: ProcessId;
    const FIRST: Topic<Self::First>;
    const SECOND: Topic<Self::Second>;
    const OUTPUT: Topic<Self::Output>;

    /// Takes one message of the first input, with what the input checks found on it and
    /// when it was received (monotonic ns).
    fn take_first(&mut self, message: &Self::First, checks: Findings, received_ns: u64);
    /// Takes one message of the second input; returns the findings to report on it (the
    /// checks', with what the stage itself found).
    fn take_second(&mut self, message: &Self::Second, checks: Findings) -> Findings;
    /// Writes the next output due at `now_ns` (monotonic ns) into `output` (a slot loaned
    /// in shared memory, holding the message's default); false if none is due.
    fn next_output(&mut self, now_ns: u64, output: &mut Self::Output) -> bool;
    /// Outputs made so far without their second input (counted with the inputs' losses).
    fn degraded(&self) -> u64;
}

pub(crate) fn serve_join_stage<S: JoinStage>(
    ctx: &mut ProcessContext,
    mut stage: S,
) -> Result<(), BoxError> {
    const {
        assert!(
            graph::reads(S::PROCESS, S::FIRST.id)
                && graph::reads(S::PROCESS, S::SECOND.id)
                && graph::writes(S::PROCESS, S::OUTPUT.id),
            "a join stage's inputs and output must be in its process's row of graph::PROCESSES"
        )
    };
    let first = ctx.subscriber(S::FIRST)?;
    let second = ctx.subscriber(S::SECOND)?;
    let mut outputs = ctx.fault_publisher(S::OUTPUT)?;
    let mut first_monitor = ctx.monitor(true);
    let mut second_monitor = ctx.monitor(true);
    let mut latency = ctx.stage_latency();
    let mut progress = Progress::default();
    ctx.ready();
    serve(ctx, &[&first, &second], |ctx| {
        while let Some(m) = first.take()? {
            let received_ns = monotonic_now_ns();
            let checks = first_monitor.observe(&*m, received_ns);
            ctx.report(Some(S::FIRST.id), checks, m.sample_index());
            stage.take_first(&m, checks, received_ns);
        }
        // The second input's publish time stands for the outputs' input (the one waited for).
        let mut last_second_publish_ns = 0;
        while let Some(m) = second.take()? {
            last_second_publish_ns = m.header().publish_time_ns;
            let checks = second_monitor.observe(&*m, monotonic_now_ns());
            let found = stage.take_second(&m, checks);
            ctx.report(Some(S::SECOND.id), found, m.sample_index());
        }
        let receive_ns = monotonic_now_ns();
        loop {
            let mut out = outputs.loan()?;
            if !stage.next_output(receive_ns, &mut out) {
                break;
            }
            let work_done_ns = monotonic_now_ns();
            let (sample_time_ns, index, out_flags) =
                (out.header().sample_time_ns, out.sample_index(), out.flags());
            let published_ns = outputs.send(out)?;
            let times = StageTimes {
                input_publish_ns: (last_second_publish_ns > 0).then_some(last_second_publish_ns),
                receive_ns,
                work_done_ns,
                sample_time_ns,
                output_publish_ns: published_ns,
            };
            let lost = first.lost_samples() + second.lost_samples() + stage.degraded();
            let next = progress.next(index, lost);
            progress = ctx.end_sample(&mut latency, times, next);
            ctx.grant_credit(index);
            if out_flags & flags::END_OF_RUN != 0 {
                return Ok(Flow::Finished);
            }
        }
        ctx.check_silence(S::FIRST.id, &mut first_monitor);
        ctx.check_silence(S::SECOND.id, &mut second_monitor);
        Ok(Flow::Continue)
    })?;
    ctx.end_run(latency, progress, |_| {});
    Ok(())
}

/// A process paced by the sample clock (the hardware, or its stand-in): at each sample's
/// absolute deadline it waits, as long as it says, for the command that sample needs, then
/// produces the sample and its reference (the truth).
pub trait PacedSource {
    type Command: FaultPayload;
    type Output: FaultPayload + Default;
    type Reference: Message + Default;
    const PROCESS: ProcessId;
    const COMMANDS: Topic<Self::Command>;
    const OUTPUT: Topic<Self::Output>;
    const REFERENCE: Topic<Self::Reference>;

    /// The index of the run's last sample.
    fn last_index(&self) -> u64;
    /// Takes one command, with what the input checks found on it.
    fn take_command(&mut self, command: &Self::Command, checks: Findings);
    /// Whether the command the next sample needs is in.
    fn has_due_command(&self) -> bool;
    /// How long past the sample's deadline to wait for its command, wall-clock ns
    /// (`period_ns`: one sample period).
    fn command_patience_ns(&self, period_ns: u64) -> u64;
    /// The waiting is over (`command_in`: whether the command came).
    fn command_wait_over(&mut self, command_in: bool);
    /// Writes the next sample (flagged the run's last when `last`), stamped with
    /// `deadline_ns`, into `output` (a slot loaned in shared memory, holding the message's
    /// default); false when the source has run out.
    fn produce(&mut self, deadline_ns: u64, last: bool, output: &mut Self::Output) -> bool;
    /// Writes the reference of the sample just produced into `reference` (a loaned slot);
    /// asked for after the sample went out, so that it costs the sample's consumers nothing.
    fn reference(&mut self, reference: &mut Self::Reference);
    /// Commands that came too late so far (the heartbeat's losses).
    fn late_commands(&self) -> u64;
}

/// How long a paced source sleeps at most between heartbeats while it waits.
const BEAT: Duration = Duration::from_millis(50);

/// In lockstep, waits until every process has taken what sample `index` waits for
/// ([`CreditLedger::may_produce`]), beating meanwhile; after [`LOCKSTEP_PATIENCE`] without
/// it, says who is behind, gives up on them (a process that died) and goes on.
fn wait_for_credits(
    ctx: &mut ProcessContext,
    waiter: &Waiter,
    credits: &CreditLedger,
    index: u64,
    progress: Progress,
) -> Result<(), BoxError> {
    let give_up_ns = monotonic_now_ns() + LOCKSTEP_PATIENCE.as_nanos() as u64;
    let attached = waiter.attach(&credits.wake_sources())?;
    loop {
        credits.poll()?;
        if credits.may_produce(index) || ctx.shutdown_requested() {
            return Ok(());
        }
        if monotonic_now_ns() >= give_up_ns {
            crate::log_line!(
                "{}: warning: lockstep: sample {index} went out after {} ms without the credits of {}, not waited for again until they grant one (the run is no longer lockstep)",
                ctx.name,
                LOCKSTEP_PATIENCE.as_millis(),
                credits.give_up_on_behind(index).join(", ")
            );
            return Ok(());
        }
        let _ = attached.wait(BEAT)?;
        ctx.runner_step(progress);
    }
}

pub(crate) fn serve_paced_source<S: PacedSource>(
    ctx: &mut ProcessContext,
    mut source: S,
) -> Result<(), BoxError> {
    const {
        assert!(
            graph::reads(S::PROCESS, S::COMMANDS.id)
                && graph::writes(S::PROCESS, S::OUTPUT.id)
                && graph::writes(S::PROCESS, S::REFERENCE.id),
            "a paced source's topics must be in its process's row of graph::PROCESSES"
        )
    };
    let mut outputs = ctx.fault_publisher(S::OUTPUT)?;
    let mut references = ctx.publisher(S::REFERENCE)?;
    let commands = ctx.subscriber(S::COMMANDS)?;
    let mut monitor = ctx.monitor(false);
    let node = std::rc::Rc::clone(&ctx.node);
    let waiter = Waiter::new(&node, WakeMode::Event)?;
    let command_wait = waiter.attach(&[&commands])?;
    let mut latency = ctx.stage_latency();
    let credits = if ctx.lockstep() {
        Some(CreditLedger::new(&node)?)
    } else {
        None
    };
    let credit_waiter = Waiter::new(&node, WakeMode::Event)?;
    ctx.ready();
    let Some(start_ns) = ctx.wait_for_start() else {
        return Ok(());
    };
    let period_ns = ctx.timing.wall_period_ns;
    let last_index = source.last_index();
    let mut progress = Progress::default();
    for index in 0..=last_index {
        let deadline_ns = start_ns + index * period_ns;
        sleep_until_ns(deadline_ns);
        if let Some(credits) = &credits {
            wait_for_credits(ctx, &credit_waiter, credits, index, progress)?;
        }
        let woke_ns = monotonic_now_ns();
        let patience_ns = woke_ns + source.command_patience_ns(period_ns);
        loop {
            while let Some(c) = commands.take()? {
                let checks = monitor.observe(&*c, monotonic_now_ns());
                ctx.report(Some(S::COMMANDS.id), checks, index);
                source.take_command(&c, checks);
            }
            let now_ns = monotonic_now_ns();
            if source.has_due_command() || now_ns >= patience_ns {
                source.command_wait_over(source.has_due_command());
                break;
            }
            // Sleep on the command topic: its publisher may share this core. Heartbeats go
            // on meanwhile (a lockstep run may wait for longer than the watchdog's patience).
            let _ = command_wait.wait(Duration::from_nanos(patience_ns - now_ns).min(BEAT))?;
            ctx.runner_step(progress);
        }
        let work_start_ns = monotonic_now_ns();
        let mut output = outputs.loan()?;
        // A run is stopped (END_RUN) as it ends by itself: on a sample flagged its last.
        let last = index == last_index || ctx.end_requested();
        if !source.produce(deadline_ns, last, &mut output) {
            break;
        }
        let work_done_ns = monotonic_now_ns();
        let published_ns = outputs.send(output)?;
        let mut reference = references.loan()?;
        source.reference(&mut reference);
        references.send(reference)?;
        latency.record(StageTimes {
            input_publish_ns: None,
            receive_ns: woke_ns,
            work_done_ns,
            sample_time_ns: deadline_ns,
            output_publish_ns: published_ns,
        });
        ctx.record_hop(HopRecord {
            sample_index: index,
            sample_time_ns: deadline_ns,
            due_ns: deadline_ns,
            wake_ns: woke_ns,
            receive_ns: woke_ns,
            work_start_ns,
            work_end_ns: work_done_ns,
            publish_ns: published_ns,
            ..HopRecord::default()
        });
        latency.end_interval_if_due(published_ns);
        progress = Progress {
            samples: index + 1,
            last_sample_index: index,
            lost: source.late_commands(),
            deadline_misses: 0,
        };
        ctx.runner_step(progress);
        ctx.check_silence(S::COMMANDS.id, &mut monitor);
        if last || ctx.shutdown_requested() {
            break;
        }
    }
    ctx.end_run(latency, progress, |_| {});
    Ok(())
}
