//! `acquisition`: the device driver. Reads device frames and publishes synchronised sensor
//! samples (both triads and both encoders at one sample time).

use dimu_runtime::faults::Findings;
use dimu_runtime::graph::{self, ProcessId};
use dimu_runtime::messages::{DeviceFrame, SensorSampleMsg, flags};
use dimu_runtime::pipeline::stage::{Stage, run_stage};
use std::process::ExitCode;

/// The process body; `main` of the `dimu-acquisition` binary and of `dimu process acquisition`.
pub fn run() -> ExitCode {
    run_stage(|_| Ok(Acquisition))
}

pub struct Acquisition;

impl Stage for Acquisition {
    type Input = DeviceFrame;
    type Output = SensorSampleMsg;
    const PROCESS: ProcessId = ProcessId::Acquisition;
    const INPUT: graph::Topic<DeviceFrame> = graph::DEVICE_FRAME;
    const OUTPUT: graph::Topic<SensorSampleMsg> = graph::SENSOR_SAMPLE;

    /// Values pass through bit for bit (the filter does the plausibility checks, so that
    /// refused data is counted where it would do harm). A frame the checks found unusable
    /// goes on flagged [`flags::SUSPECT`], so that every consumer still answers for its
    /// sample time.
    fn answer(
        &mut self,
        frame: &DeviceFrame,
        checks: Findings,
        sample: &mut SensorSampleMsg,
    ) -> Findings {
        let suspect = if checks.usable() { 0 } else { flags::SUSPECT };
        *sample = SensorSampleMsg {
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
        Findings::default()
    }
}
