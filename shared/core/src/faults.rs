//! The one fault vocabulary: a `[[fault]]` table (a scenario's, or `dimu inject`'s words)
//! is a [`Fault`], either a device fault ([`DeviceFaultSpec`]: one part of the hardware,
//! which the simulator fails) or a pipeline fault ([`PipelineFault`]: a topic at its
//! publisher, or a process). Every table is read by one parser ([`FaultTable`] into
//! [`Fault`]), checked by one set of rules, and refused with one error ([`FaultError`]),
//! which names the table's number and the field.
//!
//! ```toml
//! [[fault]]
//! device = "imu_b"      # or topic = "sensor_sample", or process = "filter"
//! axis = "x"
//! kind = "bias_step"
//! start_s = 8.0
//! duration_s = 2.0
//! bias_deg_h = 200.0
//! ```
//!
//! The core knows no pipeline: a pipeline fault's topic and process are names here
//! (`PipelineFault<String, String>`); the runtime resolves them to its graph's ids through
//! [`PipelineName`] (`PipelineFault<TopicId, ProcessId>`), with the same parser and errors.

use crate::devices::faults::{Axis, DeviceFaultKind, DeviceFaultSpec, FaultedPart};
use crate::scenario::ScenarioError;
use crate::units::{deg_h_to_rad_s, mrad_to_rad, ppm_to_ratio};
use serde::{Deserialize, Deserializer, Serialize};
use std::fmt;

/// A topic or process as a pipeline fault names it: as written (`String`, the core's), or
/// resolved by the runtime's graph.
pub trait PipelineName: Clone + PartialEq + fmt::Debug {
    /// What `name` stands for, or why nothing does (unknown, or not to be faulted).
    fn resolve(name: &str) -> Result<Self, String>;
    fn name(&self) -> &str;
}

/// A name as written: any name (the runtime's graph decides whether it names anything).
impl PipelineName for String {
    fn resolve(name: &str) -> Result<String, String> {
        Ok(name.to_string())
    }

    fn name(&self) -> &str {
        self
    }
}

/// Kinds of pipeline fault (a device's are [`DeviceFaultKind`]). The first ten act on a
/// topic (named after PX4's failure injection), the last four on a process. Their order is
/// their code on the wire ([`FaultKind::code`]): append, never reorder.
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

/// What a pipeline fault acts on: a topic (at its publisher) or a process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultTarget<T = String, P = String> {
    Topic(T),
    Process(P),
}

impl<T: PipelineName, P: PipelineName> FaultTarget<T, P> {
    /// The target of a table or message that gives a topic, a process, or (wrongly) both
    /// or neither.
    pub fn from_options(topic: Option<T>, process: Option<P>) -> Result<Self, FaultError> {
        match (topic, process) {
            (Some(t), None) => Ok(FaultTarget::Topic(t)),
            (None, Some(p)) => Ok(FaultTarget::Process(p)),
            (Some(_), Some(_)) => Err(FaultError::new(
                "topic",
                "give either `topic` or `process`, not both".into(),
            )),
            (None, None) => Err(FaultError::new(
                "topic",
                "give the `device`, `topic` or `process` it acts on".into(),
            )),
        }
    }

    /// "topic sensor_sample" or "process filter".
    pub fn label(&self) -> String {
        match self {
            FaultTarget::Topic(t) => format!("topic {}", t.name()),
            FaultTarget::Process(p) => format!("process {}", p.name()),
        }
    }
}

/// A pipeline fault: its target, its kind, when it starts and how long it lasts, in sample
/// time, and its parameters in datasheet units (left out, the kind's default:
/// [`PipelineFault::params`]). `T` and `P` name the topic and the process: `String` as
/// written, or the runtime's graph ids.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(
    try_from = "FaultTable",
    into = "FaultTable",
    bound = "T: PipelineName, P: PipelineName"
)]
pub struct PipelineFault<T = String, P = String> {
    pub target: FaultTarget<T, P>,
    pub kind: FaultKind,
    /// Sample time at which the fault begins, s; a live injection without it begins at once.
    pub start_s: Option<f64>,
    /// How long the fault lasts, s of sample time (a crash has no duration).
    pub duration_s: f64,
    /// `wrong` on a rate topic: bias added to every axis of triad A (device frame, sensor
    /// sample) or to triad B's bias estimate (estimate), deg/h.
    pub bias_deg_h: Option<f64>,
    /// `wrong` on the motor command: scale error of both accelerations, ppm.
    pub scale_ppm: Option<f64>,
    /// `wrong` on the attitude: rotation of the compensated attitude about body z, mrad.
    pub angle_mrad: Option<f64>,
    /// `slow`: publish one sample in this many.
    pub keep_every: Option<u32>,
    /// `delayed`: how late each sample is published, ms of sample time.
    pub delay_ms: Option<f64>,
    /// `intermittent`: probability that a sample is dropped.
    pub drop_probability: Option<f64>,
    /// `time_backward`, `time_forward`: size of the jump, ms.
    pub jump_ms: Option<f64>,
    /// `slow_loop`: extra work per sample, us of wall-clock time.
    pub extra_work_us: Option<f64>,
}

/// A pipeline fault's parameters with every default filled in, in SI units.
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

impl<T: PipelineName, P: PipelineName> PipelineFault<T, P> {
    /// A fault of `kind` on `target` from `start_s` for `duration_s`, default parameters.
    pub fn new(target: FaultTarget<T, P>, kind: FaultKind, start_s: f64, duration_s: f64) -> Self {
        PipelineFault {
            target,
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

    /// A fault of `kind` on `topic` from `start_s` for `duration_s`, default parameters.
    pub fn on_topic(topic: T, kind: FaultKind, start_s: f64, duration_s: f64) -> Self {
        PipelineFault::new(FaultTarget::Topic(topic), kind, start_s, duration_s)
    }

    /// A fault of `kind` on `process` from `start_s` for `duration_s`, default parameters.
    pub fn on_process(process: P, kind: FaultKind, start_s: f64, duration_s: f64) -> Self {
        PipelineFault::new(FaultTarget::Process(process), kind, start_s, duration_s)
    }

    pub fn topic(&self) -> Option<&T> {
        match &self.target {
            FaultTarget::Topic(t) => Some(t),
            FaultTarget::Process(_) => None,
        }
    }

    pub fn process(&self) -> Option<&P> {
        match &self.target {
            FaultTarget::Process(p) => Some(p),
            FaultTarget::Topic(_) => None,
        }
    }

    /// "topic sensor_sample" or "process filter".
    pub fn target(&self) -> String {
        self.target.label()
    }

    /// "topic sensor_sample stuck", for reports and errors.
    pub fn label(&self) -> String {
        format!("{} {}", self.target(), self.kind.name())
    }

    /// The same fault with its topic or process resolved by other names (the runtime's
    /// graph ids from the names written, or back): the error names the field.
    pub fn resolve<T2: PipelineName, P2: PipelineName>(
        &self,
    ) -> Result<PipelineFault<T2, P2>, FaultError> {
        let target = match &self.target {
            FaultTarget::Topic(t) => FaultTarget::Topic(
                T2::resolve(t.name()).map_err(|reason| FaultError::new("topic", reason))?,
            ),
            FaultTarget::Process(p) => FaultTarget::Process(
                P2::resolve(p.name()).map_err(|reason| FaultError::new("process", reason))?,
            ),
        };
        Ok(PipelineFault {
            target,
            kind: self.kind,
            start_s: self.start_s,
            duration_s: self.duration_s,
            bias_deg_h: self.bias_deg_h,
            scale_ppm: self.scale_ppm,
            angle_mrad: self.angle_mrad,
            keep_every: self.keep_every,
            delay_ms: self.delay_ms,
            drop_probability: self.drop_probability,
            jump_ms: self.jump_ms,
            extra_work_us: self.extra_work_us,
        })
    }

    /// Checks the fault as its table would be checked (the one set of rules).
    pub fn validate(&self) -> Result<(), FaultError> {
        PipelineFault::<T, P>::try_from(FaultTable::from(self.clone())).map(drop)
    }

    /// The parameters with every default filled in, converted to SI once, here.
    pub fn params(&self) -> FaultParams {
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

    /// Whether sample time `t_s` falls inside the fault begun at `start_s` (crash: only
    /// its instant matters).
    pub fn active_at(&self, start_s: f64, t_s: f64) -> bool {
        t_s >= start_s && t_s < start_s + self.duration_s
    }
}

/// One `[[fault]]` table, typed: a device fault or a pipeline fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "FaultTable", into = "FaultTable")]
pub enum Fault {
    /// One part of the hardware, failed by the simulator (offline and in the pipeline).
    Device(DeviceFaultSpec),
    /// A topic at its publisher, or a process, by name.
    Pipeline(PipelineFault),
}

impl Fault {
    pub fn device(&self) -> Option<&DeviceFaultSpec> {
        match self {
            Fault::Device(d) => Some(d),
            Fault::Pipeline(_) => None,
        }
    }

    pub fn pipeline(&self) -> Option<&PipelineFault> {
        match self {
            Fault::Pipeline(p) => Some(p),
            Fault::Device(_) => None,
        }
    }

    /// "imu_b x bias_step" or "topic estimate stuck".
    pub fn label(&self) -> String {
        match self {
            Fault::Device(d) => d.label(),
            Fault::Pipeline(p) => p.label(),
        }
    }

    /// When it begins, s of sample time (a live pipeline fault: at once, `None`).
    pub fn start_s(&self) -> Option<f64> {
        match self {
            Fault::Device(d) => Some(d.start_s),
            Fault::Pipeline(p) => p.start_s,
        }
    }

    /// Checks the fault as its table would be checked (the one set of rules).
    pub fn validate(&self) -> Result<(), FaultError> {
        Fault::try_from(FaultTable::from(self.clone())).map(drop)
    }
}

impl From<DeviceFaultSpec> for Fault {
    fn from(spec: DeviceFaultSpec) -> Fault {
        Fault::Device(spec)
    }
}

impl<T: PipelineName, P: PipelineName> From<PipelineFault<T, P>> for Fault {
    /// The fault by the names of its topic or process (what a scenario holds).
    fn from(spec: PipelineFault<T, P>) -> Fault {
        let named = spec
            .resolve::<String, String>()
            .expect("any name is a name as written");
        Fault::Pipeline(named)
    }
}

impl DeviceFaultSpec {
    /// Checks the fault as its table would be checked (the one set of rules).
    pub fn validate(&self) -> Result<(), FaultError> {
        DeviceFaultSpec::try_from(FaultTable::from(self.clone())).map(drop)
    }
}

/// What is wrong with a fault: the field, why, and where known the `[[fault]]` table's
/// number (from 1) and what the fault is ("imu_b x bias_step").
#[derive(Debug, Clone, PartialEq)]
pub struct FaultError {
    pub table: Option<usize>,
    pub fault: Option<String>,
    pub field: &'static str,
    pub reason: String,
}

impl FaultError {
    pub fn new(field: &'static str, reason: String) -> FaultError {
        FaultError {
            table: None,
            fault: None,
            field,
            reason,
        }
    }

    /// The error of the scenario's `number`-th `[[fault]]` table (from 1).
    pub fn in_table(self, number: usize) -> FaultError {
        FaultError {
            table: Some(number),
            ..self
        }
    }

    /// The error of the fault `fault` ("imu_b x bias_step"), unless it already names one.
    pub fn about(self, fault: String) -> FaultError {
        FaultError {
            fault: self.fault.or(Some(fault)),
            ..self
        }
    }
}

impl fmt::Display for FaultError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.table, &self.fault) {
            (Some(n), Some(what)) => write!(f, "[[fault]] number {n} ({what}): ")?,
            (Some(n), None) => write!(f, "[[fault]] number {n}: ")?,
            (None, Some(what)) => write!(f, "({what}): ")?,
            (None, None) => {}
        }
        write!(f, "fault.{}: {}", self.field, self.reason)
    }
}

impl std::error::Error for FaultError {}

impl From<FaultError> for ScenarioError {
    fn from(e: FaultError) -> ScenarioError {
        ScenarioError::Invalid {
            field: "fault",
            reason: e.to_string(),
        }
    }
}

/// A `[[fault]]` table as written: every key any fault may have (unknown keys are refused).
/// [`Fault`] and its parts are read from it, checked, and written back as it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultTable {
    /// A device fault's part: imu_a, imu_b, encoder_a, encoder_b, motor_a, motor_b.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<FaultedPart>,
    /// A gyro's axis; left out, all three.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<Axis>,
    /// A pipeline fault's topic, by name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub topic: Option<String>,
    /// A pipeline fault's process, by name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub process: Option<String>,
    /// The kind, of the device's kinds or of the pipeline's.
    pub kind: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_s: Option<f64>,
    #[serde(default = "default_duration_s")]
    pub duration_s: f64,
    /// Device `stuck` gyro: the frozen value, deg/s (default: the first faulted reading).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_deg_s: Option<f64>,
    /// Device `saturated`: the gyro's range, deg/s (default 2000).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_deg_s: Option<f64>,
    /// Device `bias_step` (default 200) or pipeline `wrong` (default 1000), deg/h.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bias_deg_h: Option<f64>,
    /// Device `scale_step` (default 5000) or pipeline `wrong` (default 200000), ppm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_ppm: Option<f64>,
    /// Device `noise_burst`: one sigma per reading, deg/s (default 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_deg_s: Option<f64>,
    /// Device `spikes`: size, deg/s (default 100).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spike_deg_s: Option<f64>,
    /// Device `spikes`: one reading in this many (default 50).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spike_every: Option<u32>,
    /// Device `missed_counts`: the angle lost, arcsec (default 3600).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jump_arcsec: Option<f64>,
    /// Device `noisy` encoder: one sigma per reading, arcsec (default 600).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_arcsec: Option<f64>,
    /// Device `sluggish`: the fraction of the commanded acceleration left (default 0.2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_fraction: Option<f64>,
    /// Pipeline `wrong` on the attitude, mrad (default 10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle_mrad: Option<f64>,
    /// Pipeline `slow`: one sample in this many (default 10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_every: Option<u32>,
    /// Pipeline `delayed`, ms of sample time (default 50).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_ms: Option<f64>,
    /// Pipeline `intermittent` (default 0.3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drop_probability: Option<f64>,
    /// Pipeline `time_backward`, `time_forward`, ms (default 100).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jump_ms: Option<f64>,
    /// Pipeline `slow_loop`, us of wall-clock time (default two sample periods).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub extra_work_us: Option<f64>,
}

fn default_duration_s() -> f64 {
    2.0
}

/// Which faults a parameter belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Family {
    Device,
    Pipeline,
    Both,
}

/// What a parameter's value must be.
#[derive(Debug, Clone, Copy)]
enum Rule {
    Finite,
    Positive,
    AtLeastOne,
    Fraction,
}

impl FaultTable {
    /// A table from `key=value` words, the keys of a `[[fault]]` table, e.g.
    /// `topic=sensor_sample kind=stuck duration_s=2` (`dimu inject`'s arguments); a value
    /// that is not a finite number is taken as a string.
    pub fn from_words<S: AsRef<str>>(words: &[S]) -> Result<FaultTable, FaultError> {
        let fail = |reason: String| FaultError::new("arguments", reason);
        let mut table = toml::Table::new();
        for word in words {
            let word = word.as_ref();
            let Some((key, value)) = word.split_once('=') else {
                return Err(fail(format!("`{word}` is not key=value")));
            };
            let key = key.trim();
            if key.is_empty() || !key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(fail(format!("`{key}` is not a field name")));
            }
            let value = value.trim();
            let value = match value.parse::<f64>() {
                Ok(v) if v.is_finite() && value.parse::<i64>().is_ok() => {
                    toml::Value::Integer(value.parse().expect("just parsed"))
                }
                Ok(v) if v.is_finite() => toml::Value::Float(v),
                _ => toml::Value::String(value.to_string()),
            };
            if table.insert(key.to_string(), value).is_some() {
                return Err(fail(format!("`{key}` is given twice")));
            }
        }
        FaultTable::from_toml(toml::Value::Table(table), "arguments")
    }

    /// A table from a TOML value; a key of no fault, or a value of the wrong type, is
    /// refused as `field`.
    fn from_toml(value: toml::Value, field: &'static str) -> Result<FaultTable, FaultError> {
        FaultTable::deserialize(value).map_err(|e| FaultError::new(field, e.message().to_string()))
    }

    /// Every parameter once: its name, whose it is, its rule and its value.
    fn parameters(&self) -> [(&'static str, Family, Rule, Option<f64>); 16] {
        use Family::*;
        use Rule::*;
        let whole = |v: Option<u32>| v.map(f64::from);
        [
            ("value_deg_s", Device, Finite, self.value_deg_s),
            ("range_deg_s", Device, Positive, self.range_deg_s),
            ("bias_deg_h", Both, Finite, self.bias_deg_h),
            ("scale_ppm", Both, Finite, self.scale_ppm),
            ("noise_deg_s", Device, Positive, self.noise_deg_s),
            ("spike_deg_s", Device, Positive, self.spike_deg_s),
            ("spike_every", Device, AtLeastOne, whole(self.spike_every)),
            ("jump_arcsec", Device, Finite, self.jump_arcsec),
            ("noise_arcsec", Device, Positive, self.noise_arcsec),
            ("torque_fraction", Device, Fraction, self.torque_fraction),
            ("angle_mrad", Pipeline, Finite, self.angle_mrad),
            ("keep_every", Pipeline, AtLeastOne, whole(self.keep_every)),
            ("delay_ms", Pipeline, Positive, self.delay_ms),
            (
                "drop_probability",
                Pipeline,
                Fraction,
                self.drop_probability,
            ),
            ("jump_ms", Pipeline, Positive, self.jump_ms),
            ("extra_work_us", Pipeline, Positive, self.extra_work_us),
        ]
    }

    /// The one set of rules: every key belongs to the fault's family, and every time and
    /// parameter is in range.
    fn check(&self, family: Family) -> Result<(), FaultError> {
        let fail = |field, reason: String| Err(FaultError::new(field, reason));
        if family == Family::Pipeline && self.axis.is_some() {
            return fail("axis", "a topic or a process has no axes".into());
        }
        for (field, whose, rule, value) in self.parameters() {
            let Some(v) = value else { continue };
            if whose != Family::Both && whose != family {
                return fail(
                    field,
                    match family {
                        Family::Device => "is a topic's or process's parameter, not a device's",
                        _ => "is a device's parameter, not a topic's or process's",
                    }
                    .into(),
                );
            }
            let refused = match rule {
                Rule::Finite if !v.is_finite() => Some(format!("must be finite, got {v}")),
                Rule::Positive if !(v.is_finite() && v > 0.0) => {
                    Some(format!("must be > 0, got {v}"))
                }
                Rule::AtLeastOne if v < 1.0 => Some("must be at least 1".into()),
                Rule::Fraction if !(0.0..=1.0).contains(&v) => {
                    Some(format!("must be within 0..=1, got {v}"))
                }
                _ => None,
            };
            if let Some(reason) = refused {
                return fail(field, reason);
            }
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
        Ok(())
    }

    /// The device fault the table describes.
    fn device_fault(&self, part: FaultedPart) -> Result<DeviceFaultSpec, FaultError> {
        let kind = DeviceFaultKind::from_name(&self.kind)
            .filter(|k| part.kinds().contains(k))
            .ok_or_else(|| {
                let kinds: Vec<_> = part.kinds().iter().map(|k| k.name()).collect();
                FaultError::new(
                    "kind",
                    format!(
                        "`{}` is not a fault of {} (its kinds: {})",
                        self.kind,
                        part.name(),
                        kinds.join(", ")
                    ),
                )
            })?;
        let what = match self.axis {
            Some(axis) => format!("{} {} {}", part.name(), axis.name(), kind.name()),
            None => format!("{} {}", part.name(), kind.name()),
        };
        let checked = || {
            self.check(Family::Device)?;
            if self.axis.is_some() && !part.is_gyro() {
                return Err(FaultError::new(
                    "axis",
                    format!("{} has no axes", part.name()),
                ));
            }
            let Some(start_s) = self.start_s else {
                return Err(FaultError::new(
                    "start_s",
                    "a device fault needs its start time".into(),
                ));
            };
            Ok(DeviceFaultSpec {
                device: part,
                axis: self.axis,
                kind,
                start_s,
                duration_s: self.duration_s,
                value_deg_s: self.value_deg_s,
                range_deg_s: self.range_deg_s,
                bias_deg_h: self.bias_deg_h,
                scale_ppm: self.scale_ppm,
                noise_deg_s: self.noise_deg_s,
                spike_deg_s: self.spike_deg_s,
                spike_every: self.spike_every,
                jump_arcsec: self.jump_arcsec,
                noise_arcsec: self.noise_arcsec,
                torque_fraction: self.torque_fraction,
            })
        };
        checked().map_err(|e| e.about(what))
    }

    /// The pipeline fault the table describes, by the names written.
    fn pipeline_fault(&self) -> Result<PipelineFault, FaultError> {
        let target = FaultTarget::from_options(self.topic.clone(), self.process.clone())?;
        let kinds = |kinds: &[FaultKind]| kinds.iter().map(|k| k.name()).collect::<Vec<_>>();
        let kind = FaultKind::from_name(&self.kind).ok_or_else(|| {
            FaultError::new(
                "kind",
                format!(
                    "`{}` is no fault kind (topics: {}; processes: {})",
                    self.kind,
                    kinds(&FaultKind::TOPIC_KINDS).join(", "),
                    kinds(&FaultKind::PROCESS_KINDS).join(", ")
                ),
            )
        })?;
        let what = format!("{} {}", target.label(), kind.name());
        let checked = || {
            match &target {
                FaultTarget::Topic(t) if !kind.acts_on_topic() => {
                    return Err(FaultError::new(
                        "kind",
                        format!("`{}` acts on a process, not on topic {t}", kind.name()),
                    ));
                }
                FaultTarget::Process(p) if kind.acts_on_topic() => {
                    return Err(FaultError::new(
                        "kind",
                        format!("`{}` acts on a topic, not on process {p}", kind.name()),
                    ));
                }
                _ => {}
            }
            self.check(Family::Pipeline)?;
            Ok(PipelineFault {
                target: target.clone(),
                kind,
                start_s: self.start_s,
                duration_s: self.duration_s,
                bias_deg_h: self.bias_deg_h,
                scale_ppm: self.scale_ppm,
                angle_mrad: self.angle_mrad,
                keep_every: self.keep_every,
                delay_ms: self.delay_ms,
                drop_probability: self.drop_probability,
                jump_ms: self.jump_ms,
                extra_work_us: self.extra_work_us,
            })
        };
        checked().map_err(|e| e.about(what))
    }
}

/// The one parser: a table into a device or a pipeline fault, checked.
impl TryFrom<FaultTable> for Fault {
    type Error = FaultError;

    fn try_from(table: FaultTable) -> Result<Fault, FaultError> {
        match table.device {
            Some(_) if table.topic.is_some() || table.process.is_some() => Err(FaultError::new(
                "device",
                "give one of `device`, `topic` and `process`, not several".into(),
            )),
            Some(part) => table.device_fault(part).map(Fault::Device),
            None => table.pipeline_fault().map(Fault::Pipeline),
        }
    }
}

impl TryFrom<FaultTable> for DeviceFaultSpec {
    type Error = FaultError;

    fn try_from(table: FaultTable) -> Result<DeviceFaultSpec, FaultError> {
        match Fault::try_from(table)? {
            Fault::Device(d) => Ok(d),
            Fault::Pipeline(p) => Err(FaultError::new(
                "device",
                "a device fault names the `device` it fails".into(),
            )
            .about(p.label())),
        }
    }
}

impl<T: PipelineName, P: PipelineName> TryFrom<FaultTable> for PipelineFault<T, P> {
    type Error = FaultError;

    fn try_from(table: FaultTable) -> Result<PipelineFault<T, P>, FaultError> {
        match Fault::try_from(table)? {
            Fault::Pipeline(p) => p.resolve().map_err(|e| e.about(p.label())),
            Fault::Device(d) => Err(FaultError::new(
                "device",
                "a device fault is the simulator's, scheduled in the scenario: here, give the \
                 `topic` or `process` it acts on"
                    .into(),
            )
            .about(d.label())),
        }
    }
}

impl From<DeviceFaultSpec> for FaultTable {
    fn from(d: DeviceFaultSpec) -> FaultTable {
        FaultTable {
            device: Some(d.device),
            axis: d.axis,
            kind: d.kind.name().into(),
            start_s: Some(d.start_s),
            duration_s: d.duration_s,
            value_deg_s: d.value_deg_s,
            range_deg_s: d.range_deg_s,
            bias_deg_h: d.bias_deg_h,
            scale_ppm: d.scale_ppm,
            noise_deg_s: d.noise_deg_s,
            spike_deg_s: d.spike_deg_s,
            spike_every: d.spike_every,
            jump_arcsec: d.jump_arcsec,
            noise_arcsec: d.noise_arcsec,
            torque_fraction: d.torque_fraction,
            ..FaultTable::default()
        }
    }
}

impl<T: PipelineName, P: PipelineName> From<PipelineFault<T, P>> for FaultTable {
    fn from(p: PipelineFault<T, P>) -> FaultTable {
        FaultTable {
            topic: p.topic().map(|t| t.name().to_string()),
            process: p.process().map(|p| p.name().to_string()),
            kind: p.kind.name().into(),
            start_s: p.start_s,
            duration_s: p.duration_s,
            bias_deg_h: p.bias_deg_h,
            scale_ppm: p.scale_ppm,
            angle_mrad: p.angle_mrad,
            keep_every: p.keep_every,
            delay_ms: p.delay_ms,
            drop_probability: p.drop_probability,
            jump_ms: p.jump_ms,
            extra_work_us: p.extra_work_us,
            ..FaultTable::default()
        }
    }
}

impl From<Fault> for FaultTable {
    fn from(f: Fault) -> FaultTable {
        match f {
            Fault::Device(d) => d.into(),
            Fault::Pipeline(p) => p.into(),
        }
    }
}

/// A scenario's `[[fault]]` tables, each read by the one parser; the error names the
/// table's number and the field.
pub fn deserialize_numbered<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Fault>, D::Error> {
    Vec::<toml::Value>::deserialize(d)?
        .into_iter()
        .enumerate()
        .map(|(i, value)| {
            FaultTable::from_toml(value, "table")
                .and_then(Fault::try_from)
                .map_err(|e| serde::de::Error::custom(e.in_table(i + 1)))
        })
        .collect()
}

/// Checks a scenario's faults: each by the one set of rules, and each with its start time
/// (a scheduled fault needs one); the error names the table's number and the field.
pub fn check_scheduled(
    faults: &[Fault],
    run_duration_s: f64,
    simulator_makes: impl Fn(crate::devices::faults::FaultedPart) -> bool,
) -> Result<(), FaultError> {
    for (i, fault) in faults.iter().enumerate() {
        fault.validate().map_err(|e| e.in_table(i + 1))?;
        // The simulator strikes a device fault: real devices it does not feed have none.
        if let Fault::Device(d) = fault
            && !simulator_makes(d.device)
        {
            return Err(FaultError::new(
                "device",
                format!(
                    "{} is a real device here ([hardware] without simulator_feeds_devices): \
                     the simulator that applies device faults does not make its readings, so \
                     the fault would never happen",
                    d.device.name()
                ),
            )
            .about(fault.label())
            .in_table(i + 1));
        }
        let Some(start_s) = fault.start_s() else {
            return Err(FaultError::new(
                "start_s",
                "a scheduled fault needs its start time".into(),
            )
            .about(fault.label())
            .in_table(i + 1));
        };
        // A fault that can never happen is a mistake in the scenario, not a quiet no-op.
        if start_s >= run_duration_s {
            return Err(FaultError::new(
                "start_s",
                format!(
                    "{start_s} s is not before the run's end ({run_duration_s} s): the fault \
                     would never happen"
                ),
            )
            .about(fault.label())
            .in_table(i + 1));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{DEFAULT_SCENARIO_TOML, Scenario};

    fn scenario(tables: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_toml_str(
            &format!("{DEFAULT_SCENARIO_TOML}\n{tables}"),
            "faults.toml",
            &[],
        )
    }

    /// Issue 28: a fault that can never happen is refused, naming it: beyond the run's end,
    /// or on a real device that the simulator (which applies device faults) does not feed.
    #[test]
    fn a_fault_that_can_never_happen_is_refused_by_name() {
        let late = "[[fault]]\nprocess = \"filter\"\nkind = \"crash\"\nstart_s = 100\n";
        let five_s = ["run.duration_s=5".to_string()];
        let error = Scenario::from_toml_str(
            &format!("{DEFAULT_SCENARIO_TOML}\n{late}"),
            "late.toml",
            &five_s,
        )
        .unwrap_err()
        .to_string();
        assert!(
            error.contains("process filter crash")
                && error.contains("100 s is not before the run's end (5 s)"),
            "{error}"
        );
        let devices = include_str!("../../scenarios/linux-devices.toml");
        let fault =
            "[[fault]]\ndevice = \"imu_a\"\naxis = \"z\"\nkind = \"bias_step\"\nstart_s = 1\n";
        let error = Scenario::from_toml_str(&format!("{devices}\n{fault}"), "real.toml", &[])
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("imu_a z bias_step") && error.contains("real device"),
            "{error}"
        );
        // Fed by the simulator (the fake tree's runs), the same fault happens.
        let fed = format!("{devices}\n{fault}").replace(
            "[hardware]\n",
            "[hardware]\nsimulator_feeds_devices = true\n",
        );
        Scenario::from_toml_str(&fed, "fed.toml", &[]).expect("a fed device may be faulted");
    }

    #[test]
    fn one_list_holds_every_kind_of_fault() {
        let s = scenario(
            "[[fault]]\ndevice = \"imu_b\"\naxis = \"x\"\nkind = \"bias_step\"\nstart_s = 8\n\
             [[fault]]\ntopic = \"estimate\"\nkind = \"stuck\"\nstart_s = 1\n\
             [[fault]]\nprocess = \"filter\"\nkind = \"crash\"\nstart_s = 2\n",
        )
        .unwrap();
        let labels: Vec<_> = s.faults.iter().map(Fault::label).collect();
        assert_eq!(
            labels,
            [
                "imu_b x bias_step",
                "topic estimate stuck",
                "process filter crash"
            ]
        );
        let back = Scenario::from_toml_str(&s.to_toml_string(), "round trip", &[]).unwrap();
        assert_eq!(back.faults, s.faults);
    }

    #[test]
    fn errors_name_the_table_and_the_field() {
        for (table, needle) in [
            (
                "topic = \"estimate\"\nkind = \"stuck\"\nstart_s = 1\nvalue_deg_s = 3",
                "number 2 (topic estimate stuck): fault.value_deg_s",
            ),
            (
                "device = \"imu_a\"\nkind = \"stuck\"\nstart_s = 1\ndelay_ms = 3",
                "number 2 (imu_a stuck): fault.delay_ms",
            ),
            (
                "device = \"imu_a\"\nprocess = \"filter\"\nkind = \"stuck\"\nstart_s = 1",
                "number 2: fault.device",
            ),
            (
                "process = \"filter\"\nkind = \"hang\"",
                "number 2 (process filter hang): fault.start_s",
            ),
            (
                "device = \"imu_a\"\nkind = \"stuck\"",
                "number 2 (imu_a stuck): fault.start_s",
            ),
            ("topic = \"estimate\"\nkind = \"melt\"\nstart_s = 1", "melt"),
            ("kind = \"stuck\"\nstart_s = 1", "fault.topic"),
            (
                "topic = \"estimate\"\nkind = \"stuck\"\nstart_s = 1\ncolour = 1",
                "colour",
            ),
        ] {
            let first = "[[fault]]\ntopic = \"estimate\"\nkind = \"off\"\nstart_s = 1\n";
            let e = scenario(&format!("{first}[[fault]]\n{table}\n")).unwrap_err();
            assert!(e.to_string().contains(needle), "{needle}: {e}");
            assert!(e.to_string().contains("number 2"), "{e}");
        }
    }

    #[test]
    fn words_are_tables() {
        let t = FaultTable::from_words(&["topic=estimate", "kind=slow", "keep_every=4"]).unwrap();
        let f = Fault::try_from(t).unwrap();
        assert_eq!(f.pipeline().unwrap().keep_every, Some(4));
        let e = FaultTable::from_words(&["kind"]).unwrap_err();
        assert_eq!(e.field, "arguments");
        let words = ["topic=estimate", "kind=crash", "start_s=1"];
        let e = Fault::try_from(FaultTable::from_words(&words).unwrap()).unwrap_err();
        assert_eq!(
            e.in_table(2).to_string(),
            "[[fault]] number 2 (topic estimate crash): fault.kind: `crash` acts on a process, \
             not on topic estimate"
        );
    }
}
