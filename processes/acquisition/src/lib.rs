//! `acquisition`: the device driver. Reads device frames, checks them, and publishes
//! synchronised sensor samples (both triads and both encoders at one sample time).

use dimu_runtime::graph::{self, ProcessId, TopicId};
use dimu_runtime::ipc::monotonic_now_ns;
use dimu_runtime::latency::StageTimes;
use dimu_runtime::messages::{DeviceFrame, SensorSampleMsg, flags};
use dimu_runtime::pipeline::{Flow, Progress, run_process, serve};
use std::process::ExitCode;

/// The process body; `main` of the `dimu-acquisition` binary and of `dimu process acquisition`.
pub fn run() -> ExitCode {
    run_process(ProcessId::Acquisition, |ctx| {
        let frames = ctx.subscriber(graph::DEVICE_FRAME)?;
        let mut samples = ctx.fault_publisher(graph::SENSOR_SAMPLE)?;
        let mut monitor = ctx.monitor(true);
        let mut latency = ctx.stage_latency(None);
        let mut progress = Progress::default();
        ctx.ready();
        serve(ctx, &[&frames], |ctx| {
            while let Some(frame) = frames.try_take()? {
                let receive_ns = monotonic_now_ns();
                let findings = monitor.observe(&frame, receive_ns);
                ctx.report(Some(TopicId::DeviceFrame), findings, frame.sample_index);
                let suspect = if findings.usable() { 0 } else { flags::SUSPECT };
                let sample = to_sample(&frame, suspect);
                let work_done_ns = monotonic_now_ns();
                let published_ns = samples.publish(sample)?;
                let times =
                    StageTimes::for_input(&frame.header, receive_ns, work_done_ns, published_ns);
                progress = ctx.account(
                    &mut latency,
                    times,
                    progress.next(frame.sample_index, frames.lost_samples()),
                );
                if frame.flags & flags::END_OF_RUN != 0 {
                    return Ok(Flow::Finished);
                }
            }
            ctx.check_silence(TopicId::DeviceFrame, &mut monitor);
            Ok(Flow::Continue)
        })?;
        ctx.write_latency(&latency, "sample");
        ctx.finish(progress);
        Ok(())
    })
}

/// A device frame as a sensor sample; values pass through bit for bit (the filter does the
/// plausibility checks, so that refused data is counted where it would do harm). A frame
/// the checks found unusable goes on flagged [`flags::SUSPECT`], so that every consumer
/// still answers for its sample time.
fn to_sample(frame: &DeviceFrame, suspect: u32) -> SensorSampleMsg {
    let mut sample = SensorSampleMsg {
        sample_index: frame.sample_index,
        time_s: frame.time_s,
        gyro_a_rad_s: frame.gyro_a_rad_s,
        gyro_b_rad_s: frame.gyro_b_rad_s,
        encoder_a_rad: frame.encoder_a_rad,
        encoder_b_rad: frame.encoder_b_rad,
        flags: frame.flags | suspect,
        ..Default::default()
    };
    sample.header.sample_time_ns = frame.header.sample_time_ns;
    sample
}
