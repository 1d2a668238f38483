//! The channels a viewer draws without a plugin: JSON messages with JSON schemas, in
//! display units, decimated. Foxglove reads `foxglove.FrameTransforms` (the 3D panel's
//! frames) and `foxglove.Log` (the log panel) by their schema names; the estimate and latency
//! channels plot field by field (`/estimate.states.bias_b_x_deg_h.error`).
//!
//! The two `foxglove.*` schemas are Foxglove's own, as published (`schemas/foxglove/`,
//! from `@foxglove/schemas`), and every message of them keeps to them: a body frame whose
//! quaternion is no rotation (not finite, or its norm off 1 by more than
//! [`UNIT_TOLERANCE`]: a garbled attitude) is left out of its `/tf` message, which then
//! holds the frames that are; the raw `attitude` channel still records what was published.

use crate::join::Row;
use dimu_core::state::STATES;
use dimu_runtime::messages::{AttitudeMsg, TruthMsg};
use serde_json::{Value, json};

/// The viewable channels' rate, Hz: a laptop draws 50 Hz of 27 states without strain.
pub const VIEW_RATE_HZ: f64 = 50.0;

pub const JSON_ENCODING: &str = "json";
pub const JSON_SCHEMA_ENCODING: &str = "jsonschema";

/// A viewable channel: its topic, schema name and JSON schema.
#[derive(Debug, Clone, Copy)]
pub struct ViewChannel {
    pub topic: &'static str,
    pub schema_name: &'static str,
    pub schema: fn() -> Value,
}

pub const ESTIMATE_VIEW: ViewChannel = ViewChannel {
    topic: "/estimate",
    schema_name: "dimu.EstimateView",
    schema: estimate_schema,
};
pub const FRAMES_VIEW: ViewChannel = ViewChannel {
    topic: "/tf",
    schema_name: "foxglove.FrameTransforms",
    schema: frame_transforms_schema,
};
pub const LOG_VIEW: ViewChannel = ViewChannel {
    topic: "/log",
    schema_name: "foxglove.Log",
    schema: log_schema,
};
pub const LATENCY_VIEW: ViewChannel = ViewChannel {
    topic: "/latency",
    schema_name: "dimu.LatencyView",
    schema: latency_schema,
};

/// Every viewable channel.
pub const VIEW_CHANNELS: [ViewChannel; 4] = [ESTIMATE_VIEW, FRAMES_VIEW, LOG_VIEW, LATENCY_VIEW];

/// The reference frame the attitudes are given in, and the body frames.
pub const REFERENCE_FRAME: &str = "reference";
pub const BODY_FRAME: &str = "body";
pub const BODY_RAW_FRAME: &str = "body_raw";
pub const BODY_TRUTH_FRAME: &str = "body_truth";

/// `foxglove.Log` levels.
pub mod level {
    pub const INFO: u8 = 2;
    pub const WARNING: u8 = 3;
    pub const ERROR: u8 = 4;
}

/// A time in the `{sec, nsec}` form Foxglove's schemas use.
pub fn timestamp(time_ns: u64) -> Value {
    json!({ "sec": time_ns / 1_000_000_000, "nsec": time_ns % 1_000_000_000 })
}

/// One joined sample: every state's estimate, truth, error and 3-sigma bounds (display
/// units, the names say which), the attitude errors and the NIS.
pub fn estimate_view(row: &Row, time_ns: u64) -> Value {
    let states: serde_json::Map<String, Value> = STATES
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let error = row.estimate[i] - row.truth[i];
            let bound = 3.0 * row.sigma[i];
            (
                s.name.to_string(),
                json!({
                    "estimate": finite(row.estimate[i]),
                    "truth": finite(row.truth[i]),
                    "error": finite(error),
                    "plus_3sigma": finite(bound),
                    "minus_3sigma": finite(-bound),
                }),
            )
        })
        .collect();
    json!({
        "timestamp": timestamp(time_ns),
        "sample_index": row.sample_index,
        "time_s": row.time_s,
        "nis": finite(row.nis),
        "attitude_error_compensated_mrad": finite(row.attitude_error_compensated_mrad),
        "attitude_error_raw_mrad": finite(row.attitude_error_raw_mrad),
        "states": states,
    })
}

/// How far from 1 a quaternion's norm may be for it to be drawn as a rotation. The attitude
/// process keeps its quaternions unit to about 1e-15; anything further off is not one of its.
pub const UNIT_TOLERANCE: f64 = 1e-6;

/// The body frame as integrated (compensated and raw) in the reference frame; a frame whose
/// quaternion is no rotation is left out.
pub fn attitude_frames(attitude: &AttitudeMsg, time_ns: u64) -> Value {
    frames(
        &[
            (BODY_FRAME, attitude.compensated_wxyz),
            (BODY_RAW_FRAME, attitude.raw_wxyz),
        ],
        time_ns,
    )
}

/// The true body frame in the reference frame.
pub fn truth_frames(truth: &TruthMsg, time_ns: u64) -> Value {
    frames(&[(BODY_TRUTH_FRAME, truth.attitude_wxyz)], time_ns)
}

fn frames(children: &[(&str, [f64; 4])], time_ns: u64) -> Value {
    let transforms: Vec<Value> = children
        .iter()
        .filter_map(|&(child, wxyz)| Some(frame(child, rotation(wxyz)?, time_ns)))
        .collect();
    json!({ "transforms": transforms })
}

/// Whether both of the attitude's quaternions are rotations (else a frame is left out).
pub fn is_rotation(attitude: &AttitudeMsg) -> bool {
    rotation(attitude.compensated_wxyz).is_some() && rotation(attitude.raw_wxyz).is_some()
}

/// `wxyz` as a unit rotation (renormalised), if it is one to [`UNIT_TOLERANCE`].
pub fn rotation(wxyz: [f64; 4]) -> Option<[f64; 4]> {
    let norm = wxyz.iter().map(|c| c * c).sum::<f64>().sqrt();
    ((norm - 1.0).abs() <= UNIT_TOLERANCE).then(|| wxyz.map(|c| c / norm))
}

fn frame(child: &str, [w, x, y, z]: [f64; 4], time_ns: u64) -> Value {
    json!({
        "timestamp": timestamp(time_ns),
        "parent_frame_id": REFERENCE_FRAME,
        "child_frame_id": child,
        "translation": { "x": 0.0, "y": 0.0, "z": 0.0 },
        "rotation": { "x": x, "y": y, "z": z, "w": w },
    })
}

/// A `foxglove.Log` message from `name` (the process or part that speaks).
pub fn log(time_ns: u64, level: u8, name: &str, message: &str) -> Value {
    json!({
        "timestamp": timestamp(time_ns),
        "level": level,
        "message": message,
        "name": name,
        "file": "",
        "line": 0,
    })
}

/// End-to-end latency percentiles of one topic over one second of the run, microseconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatencySummary {
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

/// One second's latency summaries, from the sample instant to each topic's publish, stamped
/// `time_ns` (the second's end).
pub fn latency_view(second: u64, time_ns: u64, per_topic: &[(&str, LatencySummary)]) -> Value {
    let topics: serde_json::Map<String, Value> = per_topic
        .iter()
        .map(|(name, s)| {
            (
                name.to_string(),
                json!({ "count": s.count, "p50_us": s.p50_us, "p99_us": s.p99_us, "max_us": s.max_us }),
            )
        })
        .collect();
    json!({
        "timestamp": timestamp(time_ns),
        "second": second,
        "from_sample_instant": topics,
    })
}

/// JSON has no NaN or infinity: such a value is written as null.
fn finite(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

fn time_schema() -> Value {
    json!({
        "type": "object",
        "properties": { "sec": { "type": "integer", "minimum": 0 }, "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 } },
        "required": ["sec", "nsec"],
    })
}

fn number() -> Value {
    json!({ "type": ["number", "null"] })
}

fn estimate_schema() -> Value {
    let state = json!({
        "type": "object",
        "properties": {
            "estimate": number(), "truth": number(), "error": number(),
            "plus_3sigma": number(), "minus_3sigma": number(),
        },
    });
    let states: serde_json::Map<String, Value> = STATES
        .iter()
        .map(|s| (s.name.to_string(), state.clone()))
        .collect();
    json!({
        "title": "dimu.EstimateView",
        "description": "The filter's estimate of one sample with its truth and 3-sigma bounds, in display units (each state's name ends in its unit).",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "sample_index": { "type": "integer" },
            "time_s": { "type": "number" },
            "nis": number(),
            "attitude_error_compensated_mrad": number(),
            "attitude_error_raw_mrad": number(),
            "states": { "type": "object", "properties": states },
        },
    })
}

/// `foxglove.FrameTransforms` as Foxglove publishes it.
fn frame_transforms_schema() -> Value {
    official(include_str!("../../schemas/foxglove/FrameTransforms.json"))
}

/// `foxglove.Log` as Foxglove publishes it.
fn log_schema() -> Value {
    official(include_str!("../../schemas/foxglove/Log.json"))
}

fn official(text: &str) -> Value {
    serde_json::from_str(text).expect("the embedded schema is JSON (a test reads each)")
}

fn latency_schema() -> Value {
    let summary = json!({
        "type": "object",
        "properties": { "count": { "type": "integer" }, "p50_us": number(), "p99_us": number(), "max_us": number() },
    });
    json!({
        "title": "dimu.LatencyView",
        "description": "Per second of the run: percentiles of the time from each sample's instant to the publish of each topic's message for it, microseconds.",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "second": { "type": "integer" },
            "from_sample_instant": { "type": "object", "additionalProperties": summary },
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_estimate_view_holds_every_state_and_writes_nan_as_null() {
        let mut row = Row {
            sample_index: 7,
            time_s: 0.007,
            estimate: [1.0; 27],
            sigma: [0.5; 27],
            truth: [0.25; 27],
            attitude_error_compensated_mrad: 1.0,
            attitude_error_raw_mrad: 2.0,
            nis: f64::NAN,
            end_of_run: false,
        };
        row.estimate[3] = f64::INFINITY;
        let v = estimate_view(&row, 7_000_000);
        let states = v["states"].as_object().unwrap();
        assert_eq!(states.len(), STATES.len());
        let s = &v["states"][STATES[2].name];
        assert_eq!(
            (s["error"].as_f64(), s["plus_3sigma"].as_f64()),
            (Some(0.75), Some(1.5))
        );
        assert!(v["nis"].is_null());
        assert!(v["states"][STATES[3].name]["estimate"].is_null());
        assert_eq!(v["timestamp"]["nsec"], 7_000_000);
    }

    #[test]
    fn frames_carry_the_quaternion_in_foxglove_order() {
        let a = AttitudeMsg {
            compensated_wxyz: [0.8, 0.0, 0.0, 0.6],
            raw_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        let v = attitude_frames(&a, 1_500_000_000);
        let t = &v["transforms"][0];
        assert_eq!(t["child_frame_id"], BODY_FRAME);
        assert_eq!(
            (t["rotation"]["w"].as_f64(), t["rotation"]["z"].as_f64()),
            (Some(0.8), Some(0.6))
        );
        assert_eq!(v["transforms"][1]["child_frame_id"], BODY_RAW_FRAME);
        assert_eq!(
            (
                t["timestamp"]["sec"].as_u64(),
                t["timestamp"]["nsec"].as_u64()
            ),
            (Some(1), Some(500_000_000))
        );
    }

    /// A garbled attitude never reaches a viewer as a rotation: NaN, a zero quaternion and
    /// one of norm 2 are left out, one a little off unit is renormalised.
    #[test]
    fn a_frame_that_is_no_rotation_is_left_out() {
        for bad in [[f64::NAN, 0.0, 0.0, 1.0], [0.0; 4], [2.0, 0.0, 0.0, 0.0]] {
            let a = AttitudeMsg {
                compensated_wxyz: bad,
                raw_wxyz: [1.0, 0.0, 0.0, 0.0],
                ..Default::default()
            };
            let v = attitude_frames(&a, 0);
            let transforms = v["transforms"].as_array().unwrap();
            assert_eq!(transforms.len(), 1, "{bad:?}: {v}");
            assert_eq!(transforms[0]["child_frame_id"], BODY_RAW_FRAME);
        }
        let [w, ..] = rotation([1.0 + 5e-7, 0.0, 0.0, 0.0]).unwrap();
        assert_eq!(w, 1.0);
        assert_eq!(rotation([1.0 + 2e-6, 0.0, 0.0, 0.0]), None);
    }

    /// The `foxglove.*` schemas are Foxglove's published ones (what a strict viewer checks):
    /// every field required, `level` one of the named levels.
    #[test]
    fn the_foxglove_schemas_are_the_official_ones() {
        let frames = frame_transforms_schema();
        let item = &frames["properties"]["transforms"]["items"];
        assert_eq!(
            item["required"],
            json!([
                "timestamp",
                "parent_frame_id",
                "child_frame_id",
                "translation",
                "rotation"
            ])
        );
        let log = log_schema();
        assert_eq!(
            log["required"],
            json!(["timestamp", "level", "message", "name", "file", "line"])
        );
        assert_eq!(log["properties"]["level"]["oneOf"][3]["title"], "WARNING");
    }

    #[test]
    fn every_schema_is_an_object_schema_titled_with_its_name() {
        for c in VIEW_CHANNELS {
            let s = (c.schema)();
            assert_eq!(s["title"], c.schema_name);
            assert_eq!(s["type"], "object");
        }
    }
}
