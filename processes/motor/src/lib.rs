//! `motor`: closes both platforms' position loops on the encoder angles and tracks the
//! modulation profile. A sample whose encoders cannot be used gets the open-loop
//! feed-forward command, so the platforms keep following the profile.

use dimu_core::motion::ModulationProfile;
use dimu_core::motor::MotorController;
use dimu_runtime::graph::{self, ProcessId, TopicId};
use dimu_runtime::ipc::monotonic_now_ns;
use dimu_runtime::latency::StageTimes;
use dimu_runtime::messages::{MotorCommandMsg, flags};
use dimu_runtime::pipeline::{Flow, Progress, run_process, serve};
use std::process::ExitCode;

/// The process body; `main` of the `dimu-motor` binary and of `dimu process motor`.
pub fn run() -> ExitCode {
    run_process(ProcessId::Motor, |ctx| {
        let samples = ctx.subscriber(graph::SENSOR_SAMPLE)?;
        let mut commands = ctx.fault_publisher(graph::MOTOR_COMMAND)?;
        let mut monitor = ctx.monitor(true);
        let mut controller = MotorController::new(
            ModulationProfile::from_scenario(&ctx.scenario),
            ctx.scenario.sample_period_s(),
        );
        let mut latency = ctx.stage_latency(None);
        let mut progress = Progress::default();
        ctx.ready();
        serve(ctx, &[&samples], |ctx| {
            while let Some(sample) = samples.try_take()? {
                let receive_ns = monotonic_now_ns();
                let findings = monitor.observe(&sample, receive_ns);
                ctx.report(Some(TopicId::SensorSample), findings, sample.sample_index);
                let c = if findings.usable() && sample.flags & flags::SUSPECT == 0 {
                    controller.command(
                        sample.sample_index,
                        sample.encoder_a_rad,
                        sample.encoder_b_rad,
                    )
                } else {
                    controller.open_loop(sample.sample_index)
                };
                let mut command = MotorCommandMsg {
                    from_sample: c.from_sample,
                    accel_a_rad_s2: c.accel_a_rad_s2,
                    accel_b_rad_s2: c.accel_b_rad_s2,
                    flags: sample.flags & flags::END_OF_RUN,
                    ..Default::default()
                };
                command.header.sample_time_ns = sample.header.sample_time_ns;
                let work_done_ns = monotonic_now_ns();
                let published_ns = commands.publish(command)?;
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
            ctx.check_silence(TopicId::SensorSample, &mut monitor);
            Ok(Flow::Continue)
        })?;
        ctx.write_latency(&latency, "command");
        ctx.finish(progress);
        Ok(())
    })
}
