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

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_runtime::faults::Detection;

    fn frame() -> DeviceFrame {
        let mut f = DeviceFrame {
            sample_index: 7,
            time_s: 0.007,
            gyro_a_rad_s: [0.1, -0.2, 0.3],
            gyro_b_rad_s: [-0.4, 0.5, f64::from_bits(0x3ff0_0000_0000_0001)],
            encoder_a_rad: 0.25,
            encoder_b_rad: -0.75,
            flags: flags::END_OF_RUN,
            ..Default::default()
        };
        f.header.sample_time_ns = 123_456;
        f
    }

    #[test]
    fn a_usable_frame_passes_bit_for_bit() {
        let f = frame();
        let mut s = SensorSampleMsg::default();
        let own = Acquisition.answer(&f, Findings::default(), &mut s);
        assert!(own.is_empty());
        assert_eq!(s.gyro_b_rad_s[2].to_bits(), f.gyro_b_rad_s[2].to_bits());
        assert_eq!(
            (s.sample_index, s.time_s, s.flags),
            (7, 0.007, flags::END_OF_RUN)
        );
        assert_eq!(s.header.sample_time_ns, 123_456);
        assert_eq!(s.encoder_b_rad, -0.75);
    }

    #[test]
    fn an_unusable_frame_goes_on_flagged_suspect() {
        let mut checks = Findings::default();
        checks.insert(Detection::NonFinite);
        let mut s = SensorSampleMsg::default();
        Acquisition.answer(&frame(), checks, &mut s);
        assert_eq!(s.flags, flags::END_OF_RUN | flags::SUSPECT);
        // A gap alone does not make the values unusable.
        let mut gap = Findings::default();
        gap.insert(Detection::SequenceGap);
        Acquisition.answer(&frame(), gap, &mut s);
        assert_eq!(s.flags & flags::SUSPECT, 0);
    }
}
