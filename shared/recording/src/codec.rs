//! The byte encoding of a message in the log: its `#[repr(C)]` memory image, written field by
//! field in little-endian order, without `unsafe`.
//!
//! Every message is plain old data (only `u32`, `u64`, `f64` and arrays of them, with explicit
//! padding fields). For each type, `plain_fields!` lists the fields in declaration order and
//! checks at compile time that each one sits at the offset the running sum of the previous
//! sizes gives and that the sizes add up to `size_of`, so the encoding has no gaps, misses no
//! field and is byte for byte the in-memory layout on a little-endian machine (and portable to
//! a big-endian one). The struct literal in `take` makes the compiler reject a list that
//! forgets or misnames a field; decoding accepts any bit pattern, as every field type does.

use dimu_runtime::ipc::Header;
use dimu_runtime::messages::{
    AttitudeMsg, DeviceFrame, DeviceReadingRecord, EstimateMsg, FRAME_READINGS, MotorCommandMsg,
    SensorSampleMsg, TruthMsg,
};

/// A message's byte encoding in the log (its `#[repr(C)]` image, little-endian).
pub trait Encoded: Sized {
    /// Bytes of one encoded message (equal to `size_of::<Self>()`).
    const ENCODED_SIZE: usize;
    /// Appends the encoding of `self` to `out`.
    fn encode(&self, out: &mut Vec<u8>);
    /// The message encoded in `bytes`; `None` unless `bytes` is exactly `ENCODED_SIZE` long.
    fn decode(bytes: &[u8]) -> Option<Self>;
}

/// A fixed-size value with a little-endian byte encoding.
trait Field: Sized {
    const SIZE: usize;
    fn put(&self, out: &mut Vec<u8>);
    /// Takes `SIZE` bytes from the front of `input`; `None` if there are fewer.
    fn take(input: &mut &[u8]) -> Option<Self>;
}

macro_rules! primitive_field {
    ($($t:ty),*) => {$(
        impl Field for $t {
            const SIZE: usize = core::mem::size_of::<$t>();
            fn put(&self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
            fn take(input: &mut &[u8]) -> Option<Self> {
                let (head, rest) = input.split_first_chunk::<{ core::mem::size_of::<$t>() }>()?;
                *input = rest;
                Some(<$t>::from_le_bytes(*head))
            }
        }
    )*};
}

primitive_field!(u32, u64, i64, f64);

impl<T: Field + Copy + Default, const N: usize> Field for [T; N] {
    const SIZE: usize = T::SIZE * N;
    fn put(&self, out: &mut Vec<u8>) {
        self.iter().for_each(|v| v.put(out));
    }
    fn take(input: &mut &[u8]) -> Option<Self> {
        let mut values = [T::default(); N];
        for v in &mut values {
            *v = T::take(input)?;
        }
        Some(values)
    }
}

/// Implements [`Field`] and [`Encoded`] for a struct from its field list, with the layout
/// checks described in the module documentation.
macro_rules! plain_fields {
    ($t:ty { $($field:ident: $ft:ty),* $(,)? }) => {
        impl Field for $t {
            const SIZE: usize = 0 $(+ <$ft as Field>::SIZE)*;
            fn put(&self, out: &mut Vec<u8>) {
                $(Field::put(&self.$field, out);)*
            }
            fn take(input: &mut &[u8]) -> Option<Self> {
                Some(Self { $($field: <$ft as Field>::take(input)?,)* })
            }
        }
        impl Encoded for $t {
            const ENCODED_SIZE: usize = <$t as Field>::SIZE;
            fn encode(&self, out: &mut Vec<u8>) {
                out.reserve(Self::ENCODED_SIZE);
                Field::put(self, out);
            }
            fn decode(mut bytes: &[u8]) -> Option<Self> {
                if bytes.len() != Self::ENCODED_SIZE {
                    return None;
                }
                <$t as Field>::take(&mut bytes)
            }
        }
        const _: () = {
            let mut offset = 0;
            $(
                assert!(
                    core::mem::offset_of!($t, $field) == offset,
                    concat!(stringify!($t), ".", stringify!($field), " is out of order or preceded by implicit padding")
                );
                offset += <$ft as Field>::SIZE;
            )*
            assert!(
                offset == core::mem::size_of::<$t>(),
                concat!(stringify!($t), " has trailing padding")
            );
        };
    };
}

plain_fields!(Header {
    sequence: u64,
    sample_time_ns: u64,
    publish_time_ns: u64
});

plain_fields!(DeviceReadingRecord {
    device: u32,
    quantity: u32,
    seq: u64,
    timestamp_ns: i64,
    raw: [f64; 3],
    scale: f64,
    offset: f64,
});

plain_fields!(DeviceFrame {
    header: Header,
    sample_index: u64,
    time_s: f64,
    count: u32,
    flags: u32,
    readings: [DeviceReadingRecord; FRAME_READINGS],
});

plain_fields!(SensorSampleMsg {
    header: Header,
    sample_index: u64,
    time_s: f64,
    gyro_a_rad_s: [f64; 3],
    gyro_b_rad_s: [f64; 3],
    encoder_a_rad: f64,
    encoder_b_rad: f64,
    encoder_variance_scale: [f64; 2],
    alignment_age_s: f64,
    flags: u32,
    missing_devices: u32,
});

plain_fields!(TruthMsg {
    header: Header,
    sample_index: u64,
    time_s: f64,
    attitude_wxyz: [f64; 4],
    state: [f64; dimu_core::state::STATE_COUNT],
    late_motor_commands: u64,
    flags: u32,
    _pad: u32,
});

plain_fields!(MotorCommandMsg {
    header: Header,
    from_sample: u64,
    accel_a_rad_s2: f64,
    accel_b_rad_s2: f64,
    flags: u32,
    _pad: u32,
});

plain_fields!(EstimateMsg {
    header: Header,
    sample_index: u64,
    time_s: f64,
    state: [f64; dimu_core::state::STATE_COUNT],
    covariance: [f64; dimu_core::state::STATE_COUNT * dimu_core::state::STATE_COUNT],
    nis: f64,
    outcome: u32,
    flags: u32,
    updated: u64,
    gated: u64,
    reanchored: u64,
    refused: u64,
});

plain_fields!(AttitudeMsg {
    header: Header,
    sample_index: u64,
    time_s: f64,
    compensated_wxyz: [f64; 4],
    raw_wxyz: [f64; 4],
    estimate_index: u64,
    flags: u32,
    _pad: u32,
});

#[cfg(test)]
mod tests {
    use super::*;
    use crate::LogMessage;
    use dimu_runtime::ipc::registered_type_name;

    /// Decoding then encoding again gives the same bytes (NaN payloads included).
    fn round_trip<T: LogMessage>(value: T) {
        let mut bytes = Vec::new();
        value.encode(&mut bytes);
        assert_eq!(bytes.len(), core::mem::size_of::<T>());
        let mut again = Vec::new();
        T::decode(&bytes).expect("decodes").encode(&mut again);
        assert_eq!(again, bytes);
        assert!(T::decode(&bytes[1..]).is_none());
    }

    #[test]
    fn every_message_round_trips_bit_for_bit() {
        let header = Header {
            sequence: 7,
            sample_time_ns: 8,
            publish_time_ns: 9,
        };
        let mut frame = DeviceFrame {
            header,
            sample_index: 3,
            time_s: 0.003,
            count: 2,
            flags: 1,
            ..Default::default()
        };
        frame.readings[1] = DeviceReadingRecord {
            device: 2,
            quantity: 2,
            seq: u64::MAX,
            timestamp_ns: -5,
            raw: [1.0, -2.0, f64::NAN],
            scale: 1e-6,
            offset: 0.5,
        };
        round_trip(frame);
        round_trip(SensorSampleMsg {
            header,
            encoder_b_rad: -0.5,
            encoder_variance_scale: [0.5, 0.75],
            missing_devices: 0xdead,
            ..Default::default()
        });
        round_trip(TruthMsg {
            header,
            attitude_wxyz: [1.0, 0.0, 0.0, 0.0],
            state: std::array::from_fn(|i| i as f64),
            late_motor_commands: 4,
            ..Default::default()
        });
        round_trip(MotorCommandMsg {
            header,
            from_sample: 11,
            accel_a_rad_s2: 1e-300,
            ..Default::default()
        });
        let mut estimate = EstimateMsg {
            header,
            nis: 2.5,
            outcome: 1,
            refused: 3,
            ..Default::default()
        };
        estimate.covariance[728] = 42.0;
        round_trip(estimate);
        round_trip(AttitudeMsg {
            header,
            compensated_wxyz: [0.5; 4],
            estimate_index: 99,
            ..Default::default()
        });
    }

    #[test]
    fn encoding_is_little_endian_field_order() {
        let m = MotorCommandMsg {
            header: Header {
                sequence: 0x0102,
                ..Default::default()
            },
            flags: 0xAABBCCDD,
            ..Default::default()
        };
        let mut bytes = Vec::new();
        m.encode(&mut bytes);
        assert_eq!(&bytes[..2], &[0x02, 0x01]);
        assert_eq!(&bytes[48..52], &[0xDD, 0xCC, 0xBB, 0xAA]);
    }

    #[test]
    fn type_names_are_the_versioned_ones() {
        assert_eq!(registered_type_name::<EstimateMsg>(), "dimu_estimate_v1");
        assert_eq!(
            registered_type_name::<DeviceFrame>(),
            "dimu_device_frame_v2"
        );
        assert_eq!(
            registered_type_name::<SensorSampleMsg>(),
            "dimu_sensor_sample_v2"
        );
    }
}
