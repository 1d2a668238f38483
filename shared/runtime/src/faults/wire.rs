//! A [`FaultSpec`] as a fixed-size [`FaultCommandMsg`] and back: optional parameters travel
//! as NaN when not given.

use super::spec::{FaultError, FaultKind, FaultSpec, FaultTarget};
use crate::graph::{ProcessId, TopicId};
use crate::messages::FaultCommandMsg;

/// The order of [`FaultCommandMsg::params`].
pub const PARAMETERS: [&str; 8] = [
    "bias_deg_h",
    "scale_ppm",
    "angle_mrad",
    "keep_every",
    "delay_ms",
    "drop_probability",
    "jump_ms",
    "extra_work_us",
];

/// Neither a topic nor a process.
pub const NONE: u32 = u32::MAX;

pub fn to_message(id: u32, spec: &FaultSpec) -> FaultCommandMsg {
    let opt = |v: Option<f64>| v.unwrap_or(f64::NAN);
    FaultCommandMsg {
        fault_id: id,
        topic: spec.topic().map_or(NONE, |t| t.fault_code()),
        process: spec.process().map_or(NONE, |p| p.code()),
        kind: spec.kind.code(),
        start_s: opt(spec.start_s),
        duration_s: spec.duration_s,
        params: [
            opt(spec.bias_deg_h),
            opt(spec.scale_ppm),
            opt(spec.angle_mrad),
            opt(spec.keep_every.map(f64::from)),
            opt(spec.delay_ms),
            opt(spec.drop_probability),
            opt(spec.jump_ms),
            opt(spec.extra_work_us),
        ],
        ..Default::default()
    }
}

/// The spec a message carries, validated.
pub fn from_message(m: &FaultCommandMsg) -> Result<FaultSpec, FaultError> {
    let fail = |field, reason: String| Err(FaultError::new(field, reason));
    let Some(kind) = FaultKind::from_code(m.kind) else {
        return fail("kind", format!("unknown fault kind code {}", m.kind));
    };
    let topic = match m.topic {
        NONE => None,
        code => match TopicId::from_fault_code(code) {
            Some(t) => Some(t),
            None => return fail("topic", format!("unknown topic code {code}")),
        },
    };
    let process = match m.process {
        NONE => None,
        code => match ProcessId::from_code(code) {
            Some(p) => Some(p),
            None => return fail("process", format!("unknown process code {code}")),
        },
    };
    let opt = |v: f64| (!v.is_nan()).then_some(v);
    let keep_every = match opt(m.params[3]) {
        None => None,
        Some(v) if v.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&v) => Some(v as u32),
        Some(v) => return fail("keep_every", format!("must be a whole number, got {v}")),
    };
    let spec = FaultSpec {
        target: FaultTarget::from_options(topic, process)?,
        kind,
        start_s: opt(m.start_s),
        duration_s: m.duration_s,
        bias_deg_h: opt(m.params[0]),
        scale_ppm: opt(m.params[1]),
        angle_mrad: opt(m.params[2]),
        keep_every,
        delay_ms: opt(m.params[4]),
        drop_probability: opt(m.params[5]),
        jump_ms: opt(m.params[6]),
        extra_work_us: opt(m.params[7]),
    };
    spec.validate()?;
    Ok(spec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_survive_the_wire() {
        let mut spec = FaultSpec::on_topic(TopicId::Estimate, FaultKind::Slow, 3.0, 1.5);
        spec.keep_every = Some(4);
        assert_eq!(from_message(&to_message(9, &spec)), Ok(spec));
        let mut spec = FaultSpec::on_process(ProcessId::Motor, FaultKind::SlowLoop, 1.0, 2.0);
        spec.start_s = None;
        spec.extra_work_us = Some(300.0);
        assert_eq!(from_message(&to_message(1, &spec)), Ok(spec));
    }

    #[test]
    fn bad_messages_are_named() {
        let mut m = to_message(
            0,
            &FaultSpec::on_process(ProcessId::Filter, FaultKind::Crash, 1.0, 1.0),
        );
        m.process = 42;
        assert_eq!(from_message(&m).unwrap_err().field, "process");
        m.process = NONE;
        assert_eq!(from_message(&m).unwrap_err().field, "topic");
        m.kind = 99;
        assert_eq!(from_message(&m).unwrap_err().field, "kind");
    }
}
