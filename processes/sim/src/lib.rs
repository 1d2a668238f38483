//! `sim`: the hardware stand-in. Paced by absolute deadlines, it produces one device frame
//! per sample period (both triads and encoders, with their error models) and the truth,
//! and drives both platforms with the motor's commands (each acts one sample after the
//! sample it answers).

use dimu_core::motor::MotorCommand;
use dimu_core::simulator::Simulator;
use dimu_runtime::graph::{self, ProcessId, TopicId};
use dimu_runtime::ipc::{Waiter, WakeMode, monotonic_now_ns};
use dimu_runtime::latency::StageTimes;
use dimu_runtime::messages::{DeviceFrame, flags};
use dimu_runtime::pipeline::convert::truth_to_message;
use dimu_runtime::pipeline::{Progress, run_process};
use dimu_runtime::rt::sleep_until_ns;
use std::process::ExitCode;
use std::rc::Rc;
use std::time::Duration;

/// How long the sim waits for a motor command in `pipeline.lockstep` (below the launcher's
/// 500 ms heartbeat watchdog).
const LOCKSTEP_PATIENCE_NS: u64 = 200_000_000;

/// The process body; `main` of the `dimu-sim` binary and of `dimu process sim`.
pub fn run() -> ExitCode {
    run_process(ProcessId::Sim, |ctx| {
        let mut frames = ctx.fault_publisher(graph::DEVICE_FRAME)?;
        let mut truths = ctx.publisher(graph::TRUTH)?;
        let commands = ctx.subscriber(graph::MOTOR_COMMAND)?;
        let mut monitor = ctx.monitor(false);
        let node = Rc::clone(&ctx.node);
        let waiter = Waiter::new(&node, WakeMode::Event)?;
        let command_wait = waiter.attach(&[&commands])?;
        let mut sim = Simulator::new(&ctx.scenario);
        let last_index = ctx.scenario.sample_count() as u64;
        let mut latency = ctx.stage_latency();
        ctx.ready();
        let Some(start_ns) = ctx.wait_for_start() else {
            return Ok(());
        };
        let period_ns = ctx.timing.wall_period_ns;
        let mut progress = Progress::default();
        let mut last_was_late = false;
        let lockstep = ctx.scenario.pipeline.lockstep;
        for index in 0..=last_index {
            let deadline_ns = start_ns + index * period_ns;
            sleep_until_ns(deadline_ns);
            let woke_ns = monotonic_now_ns();
            // The actuator takes the command at the start of the interval; a late command
            // is waited for up to one period (it shows in this stage's latency), then the
            // last one is held and counted late. After a late one it is not waited for: a
            // silent motor must not slow the hardware down (a sim that falls behind catches
            // up in a burst that starves its core). Implausible commands are never applied.
            let patience_ns = woke_ns
                + if lockstep {
                    LOCKSTEP_PATIENCE_NS
                } else if last_was_late {
                    0
                } else {
                    period_ns
                };
            loop {
                while let Some(c) = commands.try_take()? {
                    let findings = monitor.observe(&c, monotonic_now_ns());
                    ctx.report(Some(TopicId::MotorCommand), findings, index);
                    // Commands are kept by the sample they answer: their order does not matter.
                    if findings.values_usable() {
                        sim.submit_command(MotorCommand {
                            from_sample: c.from_sample,
                            accel_a_rad_s2: c.accel_a_rad_s2,
                            accel_b_rad_s2: c.accel_b_rad_s2,
                        });
                    }
                }
                let now_ns = monotonic_now_ns();
                if sim.has_due_command() || now_ns >= patience_ns {
                    last_was_late = !sim.has_due_command();
                    break;
                }
                // Sleep on the command topic: the motor may share this core.
                let _ = command_wait.wait(Duration::from_nanos(patience_ns - now_ns))?;
            }
            let Some((sample, truth)) = sim.next_sample() else {
                break;
            };
            let end = if index == last_index {
                flags::END_OF_RUN
            } else {
                0
            };
            let mut frame = DeviceFrame {
                sample_index: sample.index,
                time_s: sample.time_s,
                gyro_a_rad_s: sample.gyro_a_rad_s.into(),
                gyro_b_rad_s: sample.gyro_b_rad_s.into(),
                encoder_a_rad: sample.encoder_a_rad,
                encoder_b_rad: sample.encoder_b_rad,
                flags: end,
                ..Default::default()
            };
            frame.header.sample_time_ns = deadline_ns;
            let work_done_ns = monotonic_now_ns();
            let published_ns = frames.publish(frame)?;
            let mut truth = truth_to_message(&truth, sim.late_commands(), end);
            truth.header.sample_time_ns = deadline_ns;
            truths.publish(truth)?;
            latency.record(StageTimes {
                input_publish_ns: None,
                receive_ns: woke_ns,
                work_done_ns,
                sample_time_ns: deadline_ns,
                output_publish_ns: published_ns,
            });
            latency.end_interval_if_due(published_ns);
            progress = Progress {
                samples: index + 1,
                last_sample_index: index,
                lost: sim.late_commands(),
                deadline_misses: 0,
            };
            ctx.note_progress(progress);
            ctx.check_silence(TopicId::MotorCommand, &mut monitor);
            if ctx.shutdown_requested() {
                break;
            }
        }
        ctx.write_latency(&latency);
        ctx.finish(progress);
        Ok(())
    })
}
