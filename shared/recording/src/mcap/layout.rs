//! The schema of every raw channel: the `#[repr(C)]` layout of its message (field names,
//! types, byte offsets and sizes, and the versioned type name), as JSON. A reader that knows
//! nothing of this code can decode the exact bytes from it; replay decodes them with
//! [`Record::decode`](crate::Record::decode).

use dimu_core::state::STATE_COUNT;
use dimu_runtime::graph::TopicId;
use dimu_runtime::ipc::{Header, registered_type_name};
use dimu_runtime::messages::{
    AttitudeMsg, DeviceFrame, DeviceReadingRecord, EstimateMsg, FRAME_READINGS, MotorCommandMsg,
    SensorSampleMsg, TruthMsg,
};
use serde::Serialize;

/// The schema encoding of the raw channels (a custom one: MCAP's registry has none for a
/// C struct's bytes).
pub const LAYOUT_SCHEMA_ENCODING: &str = "dimu.repr_c.layout+json";
/// The message encoding of the raw channels: the struct's bytes, little-endian.
pub const RAW_MESSAGE_ENCODING: &str = "dimu.repr_c";

/// One field of a `#[repr(C)]` struct.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    /// `f64`, `u64`, `i64`, `u32`, an array `f64[27]`, or another layout's type name.
    #[serde(rename = "type")]
    pub type_name: String,
    pub offset: usize,
    pub size: usize,
}

/// A struct's layout.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct Layout {
    pub type_name: &'static str,
    pub size: usize,
    pub fields: Vec<Field>,
}

/// What a raw channel's schema says: its message's layout and the layouts it nests.
#[derive(Debug, Clone, Serialize)]
pub struct RawSchema {
    pub encoding: &'static str,
    pub endianness: &'static str,
    #[serde(flatten)]
    pub layout: Layout,
    pub nested: Vec<Layout>,
}

/// The size of the field that `get` borrows (the closure is never called).
fn field_size<T, F>(_get: fn(&T) -> &F) -> usize {
    std::mem::size_of::<F>()
}

macro_rules! layout {
    ($t:ty { $($field:ident : $ty:expr),* $(,)? }) => {
        Layout {
            type_name: registered_type_name::<$t>(),
            size: std::mem::size_of::<$t>(),
            fields: vec![$(Field {
                name: stringify!($field),
                type_name: $ty.to_string(),
                offset: std::mem::offset_of!($t, $field),
                size: field_size(|m: &$t| &m.$field),
            }),*],
        }
    };
}

fn header() -> Layout {
    layout!(Header {
        sequence: "u64",
        sample_time_ns: "u64",
        publish_time_ns: "u64",
    })
}

fn device_reading() -> Layout {
    layout!(DeviceReadingRecord {
        device: "u32",
        quantity: "u32",
        seq: "u64",
        timestamp_ns: "i64",
        raw: "f64[3]",
        scale: "f64",
        offset: "f64",
    })
}

/// The layout of `topic`'s message.
pub fn layout(topic: TopicId) -> Layout {
    let h = registered_type_name::<Header>();
    let state = format!("f64[{STATE_COUNT}]");
    match topic {
        TopicId::DeviceFrame => layout!(DeviceFrame {
            header: h,
            sample_index: "u64",
            time_s: "f64",
            count: "u32",
            flags: "u32",
            readings: format!(
                "{}[{FRAME_READINGS}]",
                registered_type_name::<DeviceReadingRecord>()
            ),
        }),
        TopicId::Truth => layout!(TruthMsg {
            header: h,
            sample_index: "u64",
            time_s: "f64",
            attitude_wxyz: "f64[4]",
            state: state,
            late_motor_commands: "u64",
            flags: "u32",
            _pad: "u32",
        }),
        TopicId::SensorSample => layout!(SensorSampleMsg {
            header: h,
            sample_index: "u64",
            time_s: "f64",
            gyro_a_rad_s: "f64[3]",
            gyro_b_rad_s: "f64[3]",
            encoder_a_rad: "f64",
            encoder_b_rad: "f64",
            encoder_variance_scale: "f64[2]",
            alignment_age_s: "f64",
            flags: "u32",
            missing_devices: "u32",
        }),
        TopicId::MotorCommand => layout!(MotorCommandMsg {
            header: h,
            from_sample: "u64",
            accel_a_rad_s2: "f64",
            accel_b_rad_s2: "f64",
            flags: "u32",
            _pad: "u32",
        }),
        TopicId::Estimate => layout!(EstimateMsg {
            header: h,
            sample_index: "u64",
            time_s: "f64",
            state: state,
            covariance: format!("f64[{}]", STATE_COUNT * STATE_COUNT),
            nis: "f64",
            outcome: "u32",
            flags: "u32",
            updated: "u64",
            gated: "u64",
            reanchored: "u64",
            refused: "u64",
        }),
        TopicId::Attitude => layout!(AttitudeMsg {
            header: h,
            sample_index: "u64",
            time_s: "f64",
            compensated_wxyz: "f64[4]",
            raw_wxyz: "f64[4]",
            estimate_index: "u64",
            flags: "u32",
            _pad: "u32",
        }),
    }
}

/// The schema of `topic`'s raw channel.
pub fn raw_schema(topic: TopicId) -> RawSchema {
    let mut nested = vec![header()];
    if topic == TopicId::DeviceFrame {
        nested.push(device_reading());
    }
    RawSchema {
        encoding: RAW_MESSAGE_ENCODING,
        endianness: if cfg!(target_endian = "little") {
            "little"
        } else {
            "big"
        },
        layout: layout(topic),
        nested,
    }
}

/// The schema's JSON text.
pub fn raw_schema_json(topic: TopicId) -> String {
    serde_json::to_string_pretty(&raw_schema(topic)).expect("a layout serialises")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every byte of every message is in exactly one listed field: a field added to a
    /// message and not to its layout fails here.
    fn assert_covers(l: &Layout) {
        let mut at = 0;
        for f in &l.fields {
            assert_eq!(
                f.offset, at,
                "{}: {} does not follow the field before",
                l.type_name, f.name
            );
            at += f.size;
        }
        assert_eq!(
            at, l.size,
            "{}: the fields do not cover the struct",
            l.type_name
        );
    }

    #[test]
    fn every_layout_covers_its_message_byte_for_byte() {
        for topic in TopicId::ALL {
            let schema = raw_schema(topic);
            assert_covers(&schema.layout);
            assert_eq!(schema.layout.size, topic.size());
            assert_eq!(schema.layout.type_name, topic.type_name());
            for nested in &schema.nested {
                assert_covers(nested);
            }
        }
    }

    #[test]
    fn array_fields_say_their_length() {
        let l = layout(TopicId::Estimate);
        let cov = l.fields.iter().find(|f| f.name == "covariance").unwrap();
        assert_eq!(cov.type_name, "f64[729]");
        assert_eq!(cov.size, 729 * 8);
        let json: serde_json::Value =
            serde_json::from_str(&raw_schema_json(TopicId::DeviceFrame)).unwrap();
        assert_eq!(json["nested"][1]["type_name"], "dimu_device_reading_v1");
        assert_eq!(json["fields"][5]["type"], "dimu_device_reading_v1[32]");
    }
}
