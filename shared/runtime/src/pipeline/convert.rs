//! Library types to messages and back. Values are copied bit for bit, which is what makes
//! the pipeline's estimates identical to the offline run's.

use crate::messages::{
    DeviceFrame, DeviceReadingRecord, EstimateMsg, FRAME_READINGS, SensorSampleMsg, TruthMsg, flags,
};
use dimu_core::devices::align::Aligned;
use dimu_core::devices::{Device, DeviceReading, Quantity};
use dimu_core::filter::{ModulationFilter, Refusal, StepOutcome, StepReport};
use dimu_core::frames::Vec3;
use dimu_core::health::spare::AttitudeSource;
use dimu_core::offline::true_state;
use dimu_core::sample::SensorSample;
use dimu_core::simulator::TruthSample;
use dimu_core::state::{STATE_COUNT, StateMatrix, StateVector};

pub fn reading_to_record(r: &DeviceReading) -> DeviceReadingRecord {
    DeviceReadingRecord {
        device: r.device as u32,
        quantity: r.quantity as u32,
        seq: r.seq,
        timestamp_ns: r.timestamp_ns,
        raw: r.raw,
        scale: r.scale,
        offset: r.offset,
    }
}

/// The reading a record carries; None for a device or quantity code that does not exist.
pub fn record_to_reading(r: &DeviceReadingRecord) -> Option<DeviceReading> {
    Some(DeviceReading {
        device: Device::from_code(u8::try_from(r.device).ok()?)?,
        quantity: Quantity::from_code(u8::try_from(r.quantity).ok()?)?,
        seq: r.seq,
        timestamp_ns: r.timestamp_ns,
        raw: r.raw,
        scale: r.scale,
        offset: r.offset,
    })
}

/// Fills `frame` with `readings` (at most [`FRAME_READINGS`]; the simulator never hands
/// over more).
pub fn fill_frame(frame: &mut DeviceFrame, readings: &[DeviceReading]) {
    let n = readings.len().min(FRAME_READINGS);
    for (record, reading) in frame.readings.iter_mut().zip(&readings[..n]) {
        *record = reading_to_record(reading);
    }
    frame.count = n as u32;
}

/// The acquisition's aligned sample as its message.
pub fn aligned_to_message(a: &Aligned, sample_time_ns: u64, flag_bits: u32) -> SensorSampleMsg {
    let mut m = sample_to_message(&a.sample, sample_time_ns, flag_bits);
    m.missing_devices = a.missing.0 as u32;
    m.alignment_age_s = a.age_s;
    m
}

pub fn sample_to_message(s: &SensorSample, sample_time_ns: u64, flag_bits: u32) -> SensorSampleMsg {
    SensorSampleMsg {
        sample_index: s.index,
        time_s: s.time_s,
        gyro_a_rad_s: s.gyro_a_rad_s.into(),
        gyro_b_rad_s: s.gyro_b_rad_s.into(),
        encoder_a_rad: s.encoder_a_rad,
        encoder_b_rad: s.encoder_b_rad,
        encoder_variance_scale: s.encoder_variance_scale,
        flags: flag_bits,
        header: crate::ipc::Header {
            sample_time_ns,
            ..Default::default()
        },
        ..Default::default()
    }
}

pub fn message_to_sample(m: &SensorSampleMsg) -> SensorSample {
    SensorSample {
        index: m.sample_index,
        time_s: m.time_s,
        gyro_a_rad_s: Vec3::from(m.gyro_a_rad_s),
        gyro_b_rad_s: Vec3::from(m.gyro_b_rad_s),
        encoder_a_rad: m.encoder_a_rad,
        encoder_b_rad: m.encoder_b_rad,
        encoder_variance_scale: m.encoder_variance_scale,
    }
}

pub fn truth_to_message(t: &TruthSample, late_motor_commands: u64, flag_bits: u32) -> TruthMsg {
    let q = t.attitude.quaternion();
    let x = true_state(t);
    TruthMsg {
        sample_index: t.index,
        time_s: t.time_s,
        attitude_wxyz: [q.w, q.i, q.j, q.k],
        state: std::array::from_fn(|i| x[i]),
        late_motor_commands,
        flags: flag_bits,
        ..Default::default()
    }
}

pub fn outcome_code(report: &Result<StepReport, Refusal>) -> u32 {
    match report {
        Ok(r) => match r.outcome {
            StepOutcome::Initialised => 0,
            StepOutcome::Updated => 1,
            StepOutcome::Gated => 2,
            StepOutcome::Reanchored => 3,
        },
        Err(_) => 4,
    }
}

/// Fills `out` (pre-allocated, 6 KB) with the filter's state after `sample`.
pub fn fill_estimate(
    out: &mut EstimateMsg,
    filter: &ModulationFilter,
    sample: &SensorSampleMsg,
    report: &Result<StepReport, Refusal>,
) {
    let x = filter.state();
    let p = filter.covariance();
    out.sample_index = sample.sample_index;
    out.time_s = sample.time_s;
    out.header.sample_time_ns = sample.header.sample_time_ns;
    for i in 0..STATE_COUNT {
        out.state[i] = x[i];
        for j in 0..STATE_COUNT {
            out.covariance[i * STATE_COUNT + j] = p[(i, j)];
        }
    }
    out.nis = report.as_ref().map_or(f64::NAN, |r| r.nis);
    out.outcome = outcome_code(report);
    out.flags =
        (sample.flags & flags::END_OF_RUN) | if report.is_err() { flags::REFUSED } else { 0 };
    let c = filter.counters();
    (out.updated, out.gated, out.reanchored, out.refused) =
        (c.updated, c.gated, c.reanchored, c.refused);
}

/// The estimate's flags for the spare logic's attitude decision: which unit carries the
/// attitude over the sample, and whether IMU A is in.
pub fn attitude_flags(source: AttitudeSource, imu_a_in: bool) -> u32 {
    let source = match source {
        AttitudeSource::ImuB => 0,
        AttitudeSource::ImuA => flags::ATTITUDE_FROM_A,
        AttitudeSource::Hold => flags::ATTITUDE_HELD,
    };
    source | if imu_a_in { flags::IMU_A_IN } else { 0 }
}

/// The attitude decision an estimate's flags carry ([`attitude_flags`]).
pub fn attitude_decision(flag_bits: u32) -> (AttitudeSource, bool) {
    let source = if flag_bits & flags::ATTITUDE_FROM_A != 0 {
        AttitudeSource::ImuA
    } else if flag_bits & flags::ATTITUDE_HELD != 0 {
        AttitudeSource::Hold
    } else {
        AttitudeSource::ImuB
    };
    (source, flag_bits & flags::IMU_A_IN != 0)
}

pub fn estimate_state(m: &EstimateMsg) -> StateVector {
    StateVector::from_column_slice(&m.state)
}

pub fn estimate_covariance(m: &EstimateMsg) -> StateMatrix {
    StateMatrix::from_row_slice(&m.covariance)
}
