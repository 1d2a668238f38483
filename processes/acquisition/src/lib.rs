//! `acquisition`: the device driver's side. Takes the readings each device delivered (each
//! on its own clock, stamped, some late or lost) and aligns them into the filter's samples
//! (`dimu_core::devices::align`): IMU B's interval as the master, IMU A's motion over the
//! same interval, both encoder angles at its end. A sample whose parts had not arrived goes
//! out flagged, with what was missing, instead of a guess. With `[hardware]` devices it
//! reads them (Linux IIO gyros, generic-counter encoders) instead of the simulator's frames
//! ([`devices`]).

pub mod devices;

use dimu_core::devices::DeviceReading;
use dimu_core::devices::align::{Aligned, Aligner, Refused};
use dimu_core::simulator::MAX_READINGS_PER_TICK;
use dimu_runtime::faults::{Detection, Findings};
use dimu_runtime::graph::{self, ProcessId};
use dimu_runtime::messages::{DeviceFrame, SensorSampleMsg, flags};
use dimu_runtime::pipeline::convert::{aligned_to_message, record_to_reading};
use dimu_runtime::pipeline::stage::Stage;
use dimu_runtime::pipeline::{self, Runner};
use std::process::ExitCode;

/// The process body; `main` of the `dimu-acquisition` binary and of `dimu process acquisition`:
/// paced by the devices where the scenario has them, else a stage on the simulator's frames.
pub fn run() -> ExitCode {
    pipeline::run(ProcessId::Acquisition, |setup| {
        Ok(if setup.scenario.hardware.sensors_on_hardware() {
            Runner::device_source(devices::DeviceAcquisition::open(
                setup.scenario,
                setup.timing.wall_period_ns,
                &setup.args.run_dir,
            )?)
        } else {
            Runner::stage(Acquisition::new(setup.scenario))
        })
    })
}

/// The acquisition's own findings: readings it refused, and a sample with missing parts.
pub fn findings_of(refused: Refused, aligned: Option<&Aligned>) -> Findings {
    let mut own = Findings::default();
    if refused.future > 0 {
        own.insert(Detection::FutureTimestamp);
    }
    if refused.implausible > 0 {
        own.insert(Detection::ImplausibleTimestamp);
    }
    if aligned.is_some_and(|a| !a.usable()) {
        own.insert(Detection::DeviceMissing);
    }
    own
}

pub struct Acquisition {
    aligner: Aligner,
    /// The frame's readings, decoded (preallocated: no allocation per sample).
    readings: Vec<DeviceReading>,
    answered: bool,
}

impl Acquisition {
    pub fn new(scenario: &dimu_core::scenario::Scenario) -> Acquisition {
        Acquisition {
            aligner: Aligner::new(scenario),
            readings: Vec::with_capacity(MAX_READINGS_PER_TICK),
            answered: false,
        }
    }
}

impl Stage for Acquisition {
    type Input = DeviceFrame;
    type Output = SensorSampleMsg;
    const PROCESS: ProcessId = ProcessId::Acquisition;
    const INPUT: graph::Topic<DeviceFrame> = graph::DEVICE_FRAME;
    const OUTPUT: graph::Topic<SensorSampleMsg> = graph::SENSOR_SAMPLE;

    /// The frame's readings are aligned unless the checks found its values unusable (then
    /// they are not taken at all). The sample due now goes out flagged [`flags::SUSPECT`]
    /// when a part of it had not arrived, or when this frame was unusable, so that every
    /// consumer still answers for its sample time and none uses its values; values pass
    /// bit for bit otherwise (the filter does the plausibility checks).
    fn answer(
        &mut self,
        frame: &DeviceFrame,
        checks: Findings,
        sample: &mut SensorSampleMsg,
    ) -> Findings {
        self.readings.clear();
        let mut own = Findings::default();
        if checks.values_usable() {
            for record in frame.used() {
                match record_to_reading(record) {
                    Some(reading) => self.readings.push(reading),
                    None => own.insert(Detection::OutOfRange),
                }
            }
        }
        let now_ns = (frame.time_s * 1e9).round() as i64;
        let (aligned, refused) = self
            .aligner
            .align(frame.sample_index, now_ns, &self.readings);
        for d in findings_of(refused, aligned.as_ref()).iter() {
            own.insert(d);
        }
        self.answered = aligned.is_some();
        let Some(aligned) = aligned else {
            return own;
        };
        let suspect = if checks.usable() && aligned.usable() {
            0
        } else {
            flags::SUSPECT
        };
        *sample = aligned_to_message(&aligned, frame.header.sample_time_ns, frame.flags | suspect);
        own
    }

    fn has_output(&self) -> bool {
        self.answered
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_core::devices::{Device, Quantity};
    use dimu_core::scenario::Scenario;
    use dimu_runtime::messages::DeviceReadingRecord;

    /// The synchronous frame of tick `index`: all four devices at `index` ms.
    fn frame(index: u64) -> DeviceFrame {
        let mut f = DeviceFrame {
            sample_index: index,
            time_s: index as f64 * 1e-3,
            count: 4,
            flags: flags::END_OF_RUN,
            ..Default::default()
        };
        let stamp = index as i64 * 1_000_000;
        let triad = |device: Device, raw: [f64; 3]| DeviceReadingRecord {
            device: device as u32,
            quantity: Quantity::Rate as u32,
            seq: index,
            timestamp_ns: stamp,
            raw,
            scale: 1.0,
            offset: 0.0,
        };
        let encoder = |device: Device, angle: f64| DeviceReadingRecord {
            device: device as u32,
            quantity: Quantity::Angle as u32,
            raw: [angle, 0.0, 0.0],
            ..triad(device, [0.0; 3])
        };
        f.readings[0] = triad(Device::ImuA, [0.1, -0.2, 0.3]);
        f.readings[1] = triad(
            Device::ImuB,
            [-0.4, 0.5, f64::from_bits(0x3ff0_0000_0000_0001)],
        );
        f.readings[2] = encoder(Device::EncoderA, 0.25);
        f.readings[3] = encoder(Device::EncoderB, -0.75);
        f.header.sample_time_ns = 123_456;
        f
    }

    fn acquisition() -> Acquisition {
        Acquisition::new(&Scenario::default())
    }

    #[test]
    fn synchronous_readings_pass_bit_for_bit() {
        let mut a = acquisition();
        let mut s = SensorSampleMsg::default();
        a.answer(&frame(0), Findings::default(), &mut s);
        let f = frame(1);
        let own = a.answer(&f, Findings::default(), &mut s);
        assert!(own.is_empty(), "{own:?}");
        assert!(a.has_output());
        assert_eq!(s.gyro_b_rad_s[2].to_bits(), f.readings[1].raw[2].to_bits());
        assert_eq!(s.gyro_a_rad_s, [0.1, -0.2, 0.3]);
        assert_eq!(
            (s.sample_index, s.time_s, s.flags),
            (1, 0.001, flags::END_OF_RUN)
        );
        assert_eq!(s.header.sample_time_ns, 123_456);
        assert_eq!((s.encoder_a_rad, s.encoder_b_rad), (0.25, -0.75));
        assert_eq!(s.encoder_variance_scale, [1.0, 1.0]);
    }

    #[test]
    fn an_unusable_frame_goes_on_flagged_suspect() {
        let mut a = acquisition();
        let mut checks = Findings::default();
        checks.insert(Detection::NonFinite);
        let mut s = SensorSampleMsg::default();
        a.answer(&frame(0), checks, &mut s);
        assert_eq!(s.flags, flags::END_OF_RUN | flags::SUSPECT);
        // A gap alone does not make the values unusable.
        let mut gap = Findings::default();
        gap.insert(Detection::SequenceGap);
        a.answer(&frame(1), gap, &mut s);
        assert_eq!(s.flags & flags::SUSPECT, 0);
    }

    #[test]
    fn a_missing_reading_flags_the_sample_and_is_reported() {
        let mut a = acquisition();
        let mut s = SensorSampleMsg::default();
        a.answer(&frame(0), Findings::default(), &mut s);
        let mut f = frame(1);
        f.readings[0] = f.readings[3];
        f.count = 3;
        let own = a.answer(&f, Findings::default(), &mut s);
        assert!(own.contains(Detection::DeviceMissing));
        assert_eq!(s.flags & flags::SUSPECT, flags::SUSPECT);
        assert_eq!(s.missing_devices, 1 << Device::ImuA as u32);
    }

    #[test]
    fn a_reading_from_the_future_is_refused_and_reported() {
        let mut a = acquisition();
        let mut s = SensorSampleMsg::default();
        let mut f = frame(0);
        f.readings[2].timestamp_ns += 5_000_000;
        let own = a.answer(&f, Findings::default(), &mut s);
        assert!(own.contains(Detection::FutureTimestamp));
        assert!(own.contains(Detection::DeviceMissing));
        assert_ne!(s.flags & flags::SUSPECT, 0);
    }
}
