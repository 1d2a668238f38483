//! What a fault is: its target (a topic at its publisher, or a process), its kind, when it
//! starts and how long it lasts, in sample time, and its parameters in datasheet units.
//!
//! The same [`FaultSpec`] comes from a scenario's `[[fault]]` table or from `dimu inject` on
//! a live run; [`FaultSpec::validate`] names what is wrong.

use crate::graph::{ProcessId, TopicId};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Kinds of fault. The first ten act on a topic (named after PX4's failure injection), the
/// last four on a process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// Stop publishing.
    Off,
    /// Repeat the last value (fresh index and time, frozen data).
    Stuck,
    /// Random values, NaN and Inf included.
    Garbage,
    /// Plausible but biased or scaled values.
    Wrong,
    /// Publish only every `keep_every`-th sample.
    Slow,
    /// Valid data, held back by `delay_ms`.
    Delayed,
    /// Drop each sample with `drop_probability`.
    Intermittent,
    /// Timestamps jump back by `jump_ms`.
    TimeBackward,
    /// Timestamps jump forward by `jump_ms`.
    TimeForward,
    /// Consecutive pairs of samples swap places.
    Reorder,
    /// SIGKILL.
    Crash,
    /// SIGSTOP, then SIGCONT when the fault ends.
    Hang,
    /// A busy thread pinned to the process's core.
    Hog,
    /// The process's loop spends `extra_work_us` more on every sample.
    SlowLoop,
}

impl FaultKind {
    pub const TOPIC_KINDS: [FaultKind; 10] = [
        FaultKind::Off,
        FaultKind::Stuck,
        FaultKind::Garbage,
        FaultKind::Wrong,
        FaultKind::Slow,
        FaultKind::Delayed,
        FaultKind::Intermittent,
        FaultKind::TimeBackward,
        FaultKind::TimeForward,
        FaultKind::Reorder,
    ];
    pub const PROCESS_KINDS: [FaultKind; 4] = [
        FaultKind::Crash,
        FaultKind::Hang,
        FaultKind::Hog,
        FaultKind::SlowLoop,
    ];

    pub fn acts_on_topic(self) -> bool {
        FaultKind::TOPIC_KINDS.contains(&self)
    }

    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Off => "off",
            FaultKind::Stuck => "stuck",
            FaultKind::Garbage => "garbage",
            FaultKind::Wrong => "wrong",
            FaultKind::Slow => "slow",
            FaultKind::Delayed => "delayed",
            FaultKind::Intermittent => "intermittent",
            FaultKind::TimeBackward => "time_backward",
            FaultKind::TimeForward => "time_forward",
            FaultKind::Reorder => "reorder",
            FaultKind::Crash => "crash",
            FaultKind::Hang => "hang",
            FaultKind::Hog => "hog",
            FaultKind::SlowLoop => "slow_loop",
        }
    }

    fn all() -> impl Iterator<Item = FaultKind> {
        FaultKind::TOPIC_KINDS
            .into_iter()
            .chain(FaultKind::PROCESS_KINDS)
    }

    pub fn from_name(name: &str) -> Option<FaultKind> {
        FaultKind::all().find(|k| k.name() == name)
    }

    pub fn code(self) -> u32 {
        FaultKind::all().position(|k| k == self).unwrap_or(0) as u32
    }

    pub fn from_code(code: u32) -> Option<FaultKind> {
        FaultKind::all().nth(code as usize)
    }
}

/// One fault: `[[fault]]` in a scenario, or the arguments of `dimu inject`.
///
/// Exactly one of `topic` and `process` is given; topic kinds need `topic`, process kinds
/// need `process`. Parameters left out take the kind's default ([`FaultSpec::params`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub topic: Option<TopicId>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub process: Option<ProcessId>,
    pub kind: FaultKind,
    /// Sample time at which the fault begins, s; a live injection without it begins at once.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_s: Option<f64>,
    /// How long the fault lasts, s of sample time (a crash has no duration).
    #[serde(default = "default_duration_s")]
    pub duration_s: f64,
    /// `wrong` on a rate topic: bias added to every axis of triad A (device frame, sensor
    /// sample) or to triad B's bias estimate (estimate), deg/h.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bias_deg_h: Option<f64>,
    /// `wrong` on the motor command: scale error of both accelerations, ppm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_ppm: Option<f64>,
    /// `wrong` on the attitude: rotation of the compensated attitude about body z, mrad.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle_mrad: Option<f64>,
    /// `slow`: publish one sample in this many.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_every: Option<u32>,
    /// `delayed`: how late each sample is published, ms of sample time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_ms: Option<f64>,
    /// `intermittent`: probability that a sample is dropped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drop_probability: Option<f64>,
    /// `time_backward`, `time_forward`: size of the jump, ms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jump_ms: Option<f64>,
    /// `slow_loop`: extra work per sample, us of wall-clock time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub extra_work_us: Option<f64>,
}

fn default_duration_s() -> f64 {
    2.0
}

/// A fault's parameters with every default filled in, in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultParams {
    pub bias_rad_s: f64,
    pub scale: f64,
    pub angle_rad: f64,
    pub keep_every: u32,
    pub delay_s: f64,
    pub drop_probability: f64,
    pub jump_s: f64,
    /// Zero: two wall-clock sample periods, decided by the process.
    pub extra_work_ns: u64,
}

/// What is wrong with a fault spec, naming the field.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpecError {
    pub field: &'static str,
    pub reason: String,
}

impl fmt::Display for FaultSpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "fault.{}: {}", self.field, self.reason)
    }
}

impl std::error::Error for FaultSpecError {}

impl FaultSpec {
    /// A fault of `kind` on `topic` from `start_s` for `duration_s`, default parameters.
    pub fn on_topic(topic: TopicId, kind: FaultKind, start_s: f64, duration_s: f64) -> Self {
        FaultSpec {
            topic: Some(topic),
            ..FaultSpec::bare(kind, start_s, duration_s)
        }
    }

    /// A fault of `kind` on `process` from `start_s` for `duration_s`, default parameters.
    pub fn on_process(process: ProcessId, kind: FaultKind, start_s: f64, duration_s: f64) -> Self {
        FaultSpec {
            process: Some(process),
            ..FaultSpec::bare(kind, start_s, duration_s)
        }
    }

    fn bare(kind: FaultKind, start_s: f64, duration_s: f64) -> Self {
        FaultSpec {
            topic: None,
            process: None,
            kind,
            start_s: Some(start_s),
            duration_s,
            bias_deg_h: None,
            scale_ppm: None,
            angle_mrad: None,
            keep_every: None,
            delay_ms: None,
            drop_probability: None,
            jump_ms: None,
            extra_work_us: None,
        }
    }

    /// "topic sensor_sample" or "process filter".
    pub fn target(&self) -> String {
        match (&self.topic, &self.process) {
            (Some(t), _) => format!("topic {}", t.name()),
            (None, Some(p)) => format!("process {}", p.name()),
            (None, None) => "nothing".into(),
        }
    }

    /// The process that applies the fault: a topic's publisher, or the launcher (`None`)
    /// for crash, hang and hog; a slowed loop is applied by the process itself.
    pub fn applied_by(&self) -> Option<ProcessId> {
        match (self.topic, self.process, self.kind) {
            (Some(t), _, _) => Some(t.publisher()),
            (None, Some(p), FaultKind::SlowLoop) => Some(p),
            _ => None,
        }
    }

    pub fn validate(&self) -> Result<(), FaultSpecError> {
        let fail = |field, reason: String| Err(FaultSpecError { field, reason });
        match (&self.topic, &self.process) {
            (Some(_), Some(_)) => {
                return fail("topic", "give either `topic` or `process`, not both".into());
            }
            (None, None) => {
                return fail("topic", "give the `topic` or `process` it acts on".into());
            }
            (Some(t), None) if !t.faultable() => {
                return fail(
                    "topic",
                    format!(
                        "no faults on topic {}: it is what faults are judged against (faultable: {})",
                        t.name(),
                        TopicId::faultable_topics()
                            .map(TopicId::name)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                );
            }
            (Some(t), None) if !self.kind.acts_on_topic() => {
                return fail(
                    "kind",
                    format!(
                        "`{}` acts on a process, not on topic {}",
                        self.kind.name(),
                        t.name()
                    ),
                );
            }
            (None, Some(p)) if self.kind.acts_on_topic() => {
                return fail(
                    "kind",
                    format!(
                        "`{}` acts on a topic, not on process {}",
                        self.kind.name(),
                        p.name()
                    ),
                );
            }
            _ => {}
        }
        if let Some(start) = self.start_s
            && !(start.is_finite() && start >= 0.0)
        {
            return fail("start_s", format!("must be a time >= 0 s, got {start}"));
        }
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return fail(
                "duration_s",
                format!("must be > 0 s, got {}", self.duration_s),
            );
        }
        let finite = |field, v: Option<f64>| match v {
            Some(v) if !v.is_finite() => fail(field, format!("must be finite, got {v}")),
            _ => Ok(()),
        };
        finite("bias_deg_h", self.bias_deg_h)?;
        finite("scale_ppm", self.scale_ppm)?;
        finite("angle_mrad", self.angle_mrad)?;
        if self.keep_every == Some(0) {
            return fail("keep_every", "must be at least 1".into());
        }
        let positive = |field, v: Option<f64>| match v {
            Some(v) if !(v.is_finite() && v > 0.0) => fail(field, format!("must be > 0, got {v}")),
            _ => Ok(()),
        };
        positive("delay_ms", self.delay_ms)?;
        positive("jump_ms", self.jump_ms)?;
        positive("extra_work_us", self.extra_work_us)?;
        if let Some(p) = self.drop_probability
            && !(0.0..=1.0).contains(&p)
        {
            return fail("drop_probability", format!("must be within 0..=1, got {p}"));
        }
        Ok(())
    }

    /// The parameters with every default filled in, converted to SI once, here.
    pub fn params(&self) -> FaultParams {
        use dimu_core::units::{deg_h_to_rad_s, mrad_to_rad, ppm_to_ratio};
        FaultParams {
            bias_rad_s: deg_h_to_rad_s(self.bias_deg_h.unwrap_or(1000.0)),
            scale: ppm_to_ratio(self.scale_ppm.unwrap_or(200_000.0)),
            angle_rad: mrad_to_rad(self.angle_mrad.unwrap_or(10.0)),
            keep_every: self.keep_every.unwrap_or(10),
            delay_s: self.delay_ms.unwrap_or(50.0) * 1e-3,
            drop_probability: self.drop_probability.unwrap_or(0.3),
            jump_s: self.jump_ms.unwrap_or(100.0) * 1e-3,
            extra_work_ns: self.extra_work_us.map_or(0, |us| (us * 1e3).round() as u64),
        }
    }

    /// Whether sample time `t_s` falls inside the fault (crash: only its instant matters).
    pub fn active_at(&self, start_s: f64, t_s: f64) -> bool {
        t_s >= start_s && t_s < start_s + self.duration_s
    }
}

/// Parses a fault given as `key=value` words, the keys of a `[[fault]]` table, e.g.
/// `topic=sensor_sample kind=stuck duration_s=2` (`dimu inject`'s arguments).
pub fn parse_words<S: AsRef<str>>(words: &[S]) -> Result<FaultSpec, FaultSpecError> {
    let mut text = String::new();
    for word in words {
        let word = word.as_ref();
        let Some((key, value)) = word.split_once('=') else {
            return Err(FaultSpecError {
                field: "arguments",
                reason: format!("`{word}` is not key=value"),
            });
        };
        let key = key.trim();
        if key.is_empty() || !key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(FaultSpecError {
                field: "arguments",
                reason: format!("`{key}` is not a field name"),
            });
        }
        let value = value.trim();
        let literal = if value.parse::<f64>().is_ok_and(f64::is_finite) {
            value.to_string()
        } else {
            format!("{value:?}")
        };
        text.push_str(&format!("{key} = {literal}\n"));
    }
    let spec: FaultSpec = toml::from_str(&text).map_err(|e| FaultSpecError {
        field: "arguments",
        reason: e.message().to_string(),
    })?;
    spec.validate()?;
    Ok(spec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_parse_into_a_spec_or_a_named_error() {
        let spec = parse_words(&["topic=estimate", "kind=delayed", "delay_ms=20"]).unwrap();
        assert_eq!(spec.topic, Some(TopicId::Estimate));
        assert_eq!(spec.delay_ms, Some(20.0));
        assert_eq!(spec.start_s, None, "a live fault begins at once");
        let spec = parse_words(&["process=filter", "kind=crash"]).unwrap();
        assert_eq!(spec.process, Some(ProcessId::Filter));
        let e = parse_words(&["process=navigator", "kind=hang"]).unwrap_err();
        assert!(e.reason.contains("navigator"), "{e}");
        let e = parse_words(&["topic=truth", "kind=stuck"]).unwrap_err();
        assert_eq!(e.field, "topic", "{e}");
        let e = parse_words(&["topic=estimate", "kind=melt"]).unwrap_err();
        assert!(e.reason.contains("melt"), "{e}");
        let e = parse_words(&["topic=estimate", "kind=stuck", "colour=red"]).unwrap_err();
        assert!(e.reason.contains("colour"), "{e}");
        let e = parse_words(&["topic=estimate", "kind"]).unwrap_err();
        assert!(e.reason.contains("key=value"), "{e}");
        let e = parse_words(&["process=filter", "kind=hang", "duration_s=nan"]).unwrap_err();
        assert_eq!(e.field, "arguments", "{e}");
    }

    #[test]
    fn codes_round_trip() {
        for k in FaultKind::TOPIC_KINDS
            .into_iter()
            .chain(FaultKind::PROCESS_KINDS)
        {
            assert_eq!(FaultKind::from_code(k.code()), Some(k));
            assert_eq!(FaultKind::from_name(k.name()), Some(k));
        }
    }

    #[test]
    fn validation_names_the_field() {
        let mut spec = FaultSpec::on_topic(TopicId::Estimate, FaultKind::Crash, 1.0, 1.0);
        assert_eq!(spec.validate().unwrap_err().field, "kind");
        spec.kind = FaultKind::Stuck;
        assert!(spec.validate().is_ok());
        spec.drop_probability = Some(1.5);
        assert_eq!(spec.validate().unwrap_err().field, "drop_probability");
        let spec = FaultSpec::on_process(ProcessId::Filter, FaultKind::Hang, 1.0, -1.0);
        assert_eq!(spec.validate().unwrap_err().field, "duration_s");
    }
}
