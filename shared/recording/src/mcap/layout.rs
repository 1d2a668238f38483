//! The schema of every raw channel: the `#[repr(C)]` layout of its message (field names,
//! types, byte offsets and sizes, and the versioned type name), as JSON. A reader that knows
//! nothing of this code can decode the exact bytes from it; replay decodes them with
//! [`Record::decode`](crate::Record::decode).

use dimu_runtime::graph::TopicId;
use dimu_runtime::plain;
use serde::Serialize;

pub use dimu_runtime::plain::{FieldLayout as Field, Layout};

/// The schema encoding of the raw channels (a custom one: MCAP's registry has none for a
/// C struct's bytes).
pub const LAYOUT_SCHEMA_ENCODING: &str = "dimu.repr_c.layout+json";
/// The message encoding of the raw channels: the struct's bytes, little-endian.
pub const RAW_MESSAGE_ENCODING: &str = "dimu.repr_c";

/// What a raw channel's schema says: its message's layout and the layouts it nests.
#[derive(Debug, Clone, Serialize)]
pub struct RawSchema {
    pub encoding: &'static str,
    pub endianness: &'static str,
    #[serde(flatten)]
    pub layout: Layout,
    pub nested: Vec<Layout>,
}

/// The layouts of `topic`'s message and of the structs it nests (the header, a device
/// frame's readings), the message's first: from its `message!` declaration.
fn layouts(topic: TopicId) -> Vec<Layout> {
    macro_rules! by_topic {
        ($( $(#[$doc:meta])* $konst:ident, $id:ident, $name:literal, $msg:ident, $publisher:ident, $faultable:literal; )*) => {
            match topic {
                $( TopicId::$id => plain::layouts::<dimu_runtime::messages::$msg>(), )*
            }
        };
    }
    dimu_runtime::topic_table!(by_topic)
}

/// The layout of `topic`'s message.
pub fn layout(topic: TopicId) -> Layout {
    layouts(topic).swap_remove(0)
}

/// The schema of `topic`'s raw channel.
pub fn raw_schema(topic: TopicId) -> RawSchema {
    let mut nested = layouts(topic);
    let layout = nested.remove(0);
    RawSchema {
        encoding: RAW_MESSAGE_ENCODING,
        endianness: if cfg!(target_endian = "little") {
            "little"
        } else {
            "big"
        },
        layout,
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

    /// Every byte of every message is in exactly one field of its published layout (the
    /// declarations check the same of the struct at compile time).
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

    /// The schemas, made from the `message!` declarations, are the ones the hand-written
    /// layouts gave before them (FNV-1a digests of the JSON, in topic order): recordings
    /// and Foxglove layouts made then still read. A layout change bumps its type name, and
    /// then these.
    #[test]
    fn schemas_are_the_ones_recordings_hold() {
        let fnv1a = |text: String| {
            text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
                (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
            })
        };
        let digests: Vec<u64> = TopicId::ALL
            .into_iter()
            .map(|t| fnv1a(raw_schema_json(t)))
            .collect();
        let before = [
            0x7940ac95dd847a70,
            0x3d788ff606a2a472,
            0x74f3489ff982aaea,
            0xeb46e0bf9333e44b,
            0xb750d2f3b2ca214d,
            0x77adb9ff3765a280,
        ];
        // The topics recordings were made with; a topic appended later pins its own.
        assert_eq!(digests[..before.len()], before);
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
