//! Scenario configuration: what the user writes (TOML, datasheet units), how it is
//! checked, and `--set key=value` overrides.
//!
//! Deserialisation rejects unknown fields and wrong types with the field's path and line;
//! [`Scenario::validate`] then rejects out-of-range values with the field's name and reason.

pub use crate::devices::config::{AcquisitionConfig, DevicesConfig};
pub use crate::devices::hardware::HardwareConfig;
use crate::faults::Fault;
pub use crate::recording::RecordingConfig;
pub use crate::telemetry::{TelemetryConfig, TelemetryTopic};
pub use crate::verdict::VerdictConfig;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

/// The paper's simulation, embedded so that a fresh checkout runs with no file at all.
pub const DEFAULT_SCENARIO_TOML: &str = include_str!("../../scenarios/paper.toml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub run: RunConfig,
    pub motion: MotionConfig,
    pub platform: PlatformConfig,
    pub gyro: GyroConfig,
    pub mounting: MountingConfig,
    pub encoder: EncoderConfig,
    pub filter: FilterConfig,
    /// Each device's clock, timestamps and transport; omitted, the synchronous case.
    #[serde(default, skip_serializing_if = "is_default")]
    pub devices: DevicesConfig,
    /// How the acquisition aligns the devices' streams.
    #[serde(default, skip_serializing_if = "is_default")]
    pub acquisition: AcquisitionConfig,
    /// Real devices (Linux IIO, counter, PWM) instead of simulated ones; omitted, none.
    #[serde(default, skip_serializing_if = "is_default")]
    pub hardware: HardwareConfig,
    #[serde(default)]
    pub pipeline: PipelineConfig,
    /// The ground link (`dimu-telemetry` over Zenoh); omitted, off.
    #[serde(default, skip_serializing_if = "is_default")]
    pub telemetry: TelemetryConfig,
    /// How much disk the recorder may take ([`crate::recording`]); omitted, no budget of its
    /// own and 16 MB kept free.
    #[serde(default, skip_serializing_if = "is_default")]
    pub recording: RecordingConfig,
    /// What a run must deliver to be called completed ([`crate::verdict`]); omitted, the
    /// defaults (estimates for 95 % of the samples, no flight topic silent for 1 s).
    #[serde(default, skip_serializing_if = "is_default")]
    pub verdict: VerdictConfig,
    /// Faults, the `[[fault]]` tables, each read and checked by the one fault parser
    /// ([`crate::faults`]): a device fault strikes one part of the hardware, and the
    /// simulator applies it (`devices::faults`); a pipeline fault names a topic or a
    /// process, which the runtime's graph resolves (`dimu_runtime::faults::schedule`).
    #[serde(
        default,
        rename = "fault",
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "crate::faults::deserialize_numbered"
    )]
    pub faults: Vec<Fault>,
}

/// The most hop records a flight process may preallocate (`pipeline.forensics_samples`):
/// 70 minutes at 1 kHz, 436 MB per process.
pub const MAX_FORENSICS_SAMPLES: usize = 4_194_304;

/// How the real-time pipeline runs: speed, cores, priorities, waking.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PipelineConfig {
    /// Simulated seconds per wall-clock second (1 = real time).
    pub time_scale: f64,
    /// Lock all memory (`mlockall`) in every flight process, where permitted.
    pub lock_memory: bool,
    /// The sim waits for every motor command (up to 200 ms) instead of one period, as a
    /// hardware stand-in in lockstep: the truth then never depends on how the machine
    /// scheduled the motor, so a run compares bit for bit with the offline run even on a
    /// noisy machine. Off for real-time runs, where a late command is held and counted.
    pub lockstep: bool,
    /// The launcher holds `/dev/cpu_dma_latency` open at 0 us for the run (as cyclictest
    /// does), so that idle cores poll instead of entering an idle state whose exit would
    /// delay the next wake-up; a warning, not a failure, where the file cannot be opened.
    pub hold_cpu_dma_latency: bool,
    /// A pipeline recording (`run.mcap`) whose device frames and truth the sim hands over
    /// again instead of simulating (`dimu replay RECORDING --pipeline` sets it, with the
    /// recorded scenario): latency profiling on recorded data.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub replay_from: Option<String>,
    /// The TCP port on which `dimu run` serves the viewable channels live to Foxglove
    /// (`dimu-live-view`, an extra subscriber at normal priority in a process of its own, on
    /// 127.0.0.1); 0: no live view.
    pub live_view_port: u16,
    /// Page origins beside this machine's that may open the live view from a browser
    /// (`dimu-live-view` refuses any other `Origin` with 403; clients that are not browsers
    /// send none). Default: the Foxglove web app.
    pub live_view_origins: Vec<String>,
    /// Samples of per-sample forensics each flight process keeps (the last ones, in a
    /// preallocated ring; every missed deadline is kept apart as well); 0: off.
    pub forensics_samples: usize,
    /// The launcher runs the wake-up probe (`dimu jitter`'s) on the scenario's cores
    /// alongside the run, at `SCHED_FIFO` 1 (below every flight process), so that each
    /// miss can be set against what the bare platform did at that instant.
    pub probe: bool,
    /// Placements by process name (`filter = { core = 1, fifo_priority = 70 }`), as
    /// written. The processes are the runtime's (its pipeline graph, which also holds each
    /// one's default placement), so it checks the names and fills in the rest.
    #[serde(flatten)]
    pub placements: BTreeMap<String, ProcessConfig>,
}
/// Placement of one process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessConfig {
    /// CPU core to pin the process to; none leaves it to the scheduler.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub core: Option<usize>,
    /// `SCHED_FIFO` priority (1..=99); 0 keeps the normal scheduler.
    #[serde(default)]
    pub fifo_priority: i32,
    /// Spin on the inputs instead of sleeping on events; only on a core of its own.
    #[serde(default)]
    pub busy_poll: bool,
    /// What the launcher does when the process ends before the run does.
    #[serde(default)]
    pub restart: RestartPolicy,
    /// Restarts allowed in one run.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// Wait before the first restart; it doubles with every further one.
    #[serde(default = "default_restart_backoff_ms")]
    pub restart_backoff_ms: u64,
}

/// Restart policy of a supervised process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// A process that ends early stops the run.
    #[default]
    Never,
    /// Restart it if it failed (non-zero status or killed by a signal).
    OnFailure,
    /// Restart it whenever it ends before the run does.
    Always,
}

fn default_max_restarts() -> u32 {
    3
}

fn default_restart_backoff_ms() -> u64 {
    100
}

impl ProcessConfig {
    /// A pinned process with the default restart policy.
    pub fn on(core: usize, fifo_priority: i32) -> ProcessConfig {
        ProcessConfig {
            core: Some(core),
            fifo_priority,
            busy_poll: false,
            restart: RestartPolicy::Never,
            max_restarts: default_max_restarts(),
            restart_backoff_ms: default_restart_backoff_ms(),
        }
    }

    /// Checks what one placement can say alone (`name` is the process it places); whether
    /// placements collide is the runtime's check, which knows them all.
    pub fn validate(&self, name: &str) -> Result<(), ScenarioError> {
        if !(0..=99).contains(&self.fifo_priority) {
            return Err(ScenarioError::Invalid {
                field: "pipeline.<process>.fifo_priority",
                reason: format!("{name}: {} is not in 0..=99", self.fifo_priority),
            });
        }
        if self.busy_poll && self.core.is_none() {
            return Err(ScenarioError::Invalid {
                field: "pipeline.<process>.busy_poll",
                reason: format!(
                    "{name} busy-polls but is not pinned: a busy poller needs a core of its own"
                ),
            });
        }
        Ok(())
    }
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            time_scale: 1.0,
            lock_memory: true,
            lockstep: false,
            hold_cpu_dma_latency: false,
            replay_from: None,
            live_view_port: 0,
            live_view_origins: default_live_view_origins(),
            forensics_samples: 65_536,
            probe: false,
            placements: BTreeMap::new(),
        }
    }
}

fn default_live_view_origins() -> Vec<String> {
    vec!["https://app.foxglove.dev".into()]
}

/// The sample count of a run until stopped: a quarter of the range (2^62 on a 64-bit
/// target, 1.46 million years at the highest rate a scenario may ask, 100 kHz), so that the
/// tick arithmetic built on it cannot overflow.
pub const UNTIL_STOPPED_SAMPLES: usize = usize::MAX / 4;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// The run's length in seconds of sample time, or, written `"until_stopped"`, no end:
    /// the pipeline runs until it is stopped (SIGTERM, SIGINT, systemd's stop) and then ends
    /// as a timed run does. Held as `f64::INFINITY` ([`RunConfig::until_stopped`]); the
    /// offline commands need a length.
    #[serde(with = "run_length")]
    pub duration_s: f64,
    pub sample_rate_hz: f64,
    pub seed: u64,
}

impl RunConfig {
    /// How a scenario writes a run with no end.
    pub const UNTIL_STOPPED: &'static str = "until_stopped";

    /// Whether the run has no end of its own (`duration_s = "until_stopped"`).
    pub fn until_stopped(&self) -> bool {
        self.duration_s == f64::INFINITY
    }
}

/// `run.duration_s`: seconds, or `"until_stopped"` (infinity) both ways.
mod run_length {
    use super::RunConfig;
    use serde::de::{self, Deserializer, Visitor};
    use serde::ser::Serializer;
    use std::fmt;

    pub fn serialize<S: Serializer>(duration_s: &f64, s: S) -> Result<S::Ok, S::Error> {
        if *duration_s == f64::INFINITY {
            s.serialize_str(RunConfig::UNTIL_STOPPED)
        } else {
            s.serialize_f64(*duration_s)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        struct Length;
        impl Visitor<'_> for Length {
            type Value = f64;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                write!(f, "a number of seconds or \"{}\"", RunConfig::UNTIL_STOPPED)
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
                // A run with no end is spelled out, not `inf`.
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(E::invalid_value(de::Unexpected::Float(v), &self))
                }
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
                Ok(v as f64)
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
                Ok(v as f64)
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<f64, E> {
                if v == RunConfig::UNTIL_STOPPED {
                    Ok(f64::INFINITY)
                } else {
                    Err(E::invalid_value(de::Unexpected::Str(v), &self))
                }
            }
        }
        d.deserialize_any(Length)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionConfig {
    pub body_rate_amplitude_rad_s: [f64; 3],
    pub body_rate_frequency_hz: [f64; 3],
    pub body_rate_phase_deg: [f64; 3],
    pub initial_attitude_xyz_deg: [f64; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlatformConfig {
    pub amplitude_deg: f64,
    pub period_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GyroConfig {
    pub arw_deg_sqrt_h: f64,
    pub bias_deg_h: f64,
    pub scale_factor_ppm: f64,
    pub misalignment_mrad: f64,
    #[serde(default)]
    pub bias_instability_deg_h: f64,
    #[serde(default = "default_bias_correlation_time_s")]
    pub bias_correlation_time_s: f64,
}

fn default_redundancy() -> bool {
    true
}

fn is_true(value: &bool) -> bool {
    *value
}

fn default_bias_correlation_time_s() -> f64 {
    100.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MountingConfig {
    pub delta_mrad: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderConfig {
    /// Constant error of encoder A and encoder B.
    pub constant_error_arcsec: [f64; 2],
    pub noise_arcsec: f64,
    /// 0 means unquantised.
    pub resolution_bits: u32,
    #[serde(default)]
    pub harmonics: Vec<HarmonicConfig>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HarmonicConfig {
    pub order: u32,
    pub amplitude_arcsec: f64,
    pub phase_deg: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterConfig {
    pub prior_scale_factor_ppm: f64,
    pub prior_bias_deg_h: f64,
    pub prior_misalignment_mrad: f64,
    pub prior_delta_mrad: f64,
    /// NIS above which an innovation is refused; 0 disables the gate.
    pub gate_nis: f64,
    pub regressor_window: usize,
    /// The second triad as a spare: per-device checks and the A/B parity test isolate a
    /// failed unit, the filter re-opens a stepped unit's errors, and the attitude goes on
    /// with the healthy unit (`health`). Off, every sample goes to the filter as it is.
    #[serde(default = "default_redundancy", skip_serializing_if = "is_true")]
    pub redundancy: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gyro_arw_deg_sqrt_h: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder_noise_arcsec: Option<f64>,
}

/// What is wrong with a scenario, and where.
#[derive(Debug, Clone, PartialEq)]
pub enum ScenarioError {
    /// The file could not be read.
    Io { path: String, reason: String },
    /// The text is not valid TOML or does not match the schema (the message names the
    /// field and the line).
    Parse { source_name: String, reason: String },
    /// A `--set key=value` override could not be applied.
    Override { assignment: String, reason: String },
    /// A value is out of range.
    Invalid { field: &'static str, reason: String },
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ScenarioError::Io { path, reason } => {
                write!(f, "cannot read scenario {path}: {reason}")
            }
            ScenarioError::Parse {
                source_name,
                reason,
            } => {
                write!(f, "scenario {source_name} is malformed: {reason}")
            }
            ScenarioError::Override { assignment, reason } => {
                write!(f, "cannot apply --set {assignment}: {reason}")
            }
            ScenarioError::Invalid { field, reason } => {
                write!(f, "scenario field `{field}` is out of range: {reason}")
            }
        }
    }
}

impl std::error::Error for ScenarioError {}

impl Default for Scenario {
    fn default() -> Self {
        Scenario::from_toml_str(DEFAULT_SCENARIO_TOML, "<embedded default>", &[])
            .expect("the embedded default scenario is valid")
    }
}

impl Scenario {
    /// Loads a scenario file (or the embedded default when `path` is `None`) and applies
    /// `key=value` overrides, e.g. `gyro.arw_deg_sqrt_h=0.5`.
    pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<Scenario, ScenarioError> {
        match path {
            None => Scenario::from_toml_str(DEFAULT_SCENARIO_TOML, "<embedded default>", overrides),
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Io {
                    path: path.display().to_string(),
                    reason: e.to_string(),
                })?;
                Scenario::from_toml_str(&text, &path.display().to_string(), overrides)
            }
        }
    }

    /// Parses TOML text laid over the embedded default (a file gives only what it changes:
    /// a table is merged key by key, any other value, `[[fault]]` lists included, replaces
    /// the default's; every key is still checked), applies overrides, and validates the
    /// result.
    pub fn from_toml_str(
        text: &str,
        source_name: &str,
        overrides: &[String],
    ) -> Result<Scenario, ScenarioError> {
        let parse_error = |reason: String| ScenarioError::Parse {
            source_name: source_name.to_string(),
            reason,
        };
        let given: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| parse_error(e.to_string()))?;
        let mut table: toml::Table = DEFAULT_SCENARIO_TOML
            .parse()
            .expect("the embedded default scenario is valid TOML");
        lay_over(&mut table, given);
        for assignment in overrides {
            apply_override(&mut table, assignment)?;
        }
        let scenario: Scenario = table
            .try_into()
            .map_err(|e: toml::de::Error| parse_error(e.to_string()))?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// Adds a fault to the scenario's schedule, as a `[[fault]]` table would: a device
    /// fault, or a pipeline fault by names or by the runtime's ids.
    pub fn schedule(&mut self, fault: impl Into<Fault>) {
        self.faults.push(fault.into());
    }

    /// The scenario as TOML, for recording next to results.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a scenario always serialises")
    }

    /// Number of IMU samples in the run; a run until stopped counts [`UNTIL_STOPPED_SAMPLES`]
    /// (an end no run reaches, with room for the ticks after it).
    pub fn sample_count(&self) -> usize {
        if self.run.until_stopped() {
            return UNTIL_STOPPED_SAMPLES;
        }
        (self.run.duration_s * self.run.sample_rate_hz).round() as usize
    }

    /// Refuses a run with no end where `what` needs one (an offline run, a replay, a
    /// campaign): the error names the field and how to give a length.
    pub fn require_end(&self, what: &str) -> Result<(), ScenarioError> {
        if self.run.until_stopped() {
            return invalid(
                "run.duration_s",
                format!(
                    "\"{}\" has no end, and {what} needs one: give a length, e.g. --set run.duration_s=50",
                    RunConfig::UNTIL_STOPPED
                ),
            );
        }
        Ok(())
    }

    pub fn sample_period_s(&self) -> f64 {
        1.0 / self.run.sample_rate_hz
    }

    /// Samples from a motor command's sample to the end of the interval it drives: one
    /// period of actuation delay after the acquisition made the sample, which it does
    /// `acquisition.alignment_delay_samples` periods after the sample's interval ended.
    pub fn motor_command_lead(&self) -> u64 {
        2 + self.acquisition.alignment_delay_samples as u64
    }

    /// The run's sample and wall-clock periods and deadline, derived once.
    pub fn timing(&self) -> crate::timing::SampleTiming {
        crate::timing::SampleTiming::of(self)
    }

    /// Checks every value's range; the error names the field.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let s = self;
        if !s.run.until_stopped() {
            positive("run.duration_s", s.run.duration_s)?;
        }
        positive("run.sample_rate_hz", s.run.sample_rate_hz)?;
        at_most("run.sample_rate_hz", s.run.sample_rate_hz, 100_000.0)?;
        if s.sample_count() < 2 {
            return invalid(
                "run.duration_s",
                "the run must hold at least two samples".into(),
            );
        }
        for i in 0..3 {
            non_negative(
                "motion.body_rate_amplitude_rad_s",
                s.motion.body_rate_amplitude_rad_s[i],
            )?;
            non_negative(
                "motion.body_rate_frequency_hz",
                s.motion.body_rate_frequency_hz[i],
            )?;
            finite(
                "motion.body_rate_phase_deg",
                s.motion.body_rate_phase_deg[i],
            )?;
            finite(
                "motion.initial_attitude_xyz_deg",
                s.motion.initial_attitude_xyz_deg[i],
            )?;
        }
        let nyquist = s.run.sample_rate_hz / 2.0;
        for f in s.motion.body_rate_frequency_hz {
            at_most("motion.body_rate_frequency_hz", f, nyquist)?;
        }
        non_negative("platform.amplitude_deg", s.platform.amplitude_deg)?;
        at_most("platform.amplitude_deg", s.platform.amplitude_deg, 180.0)?;
        positive("platform.period_s", s.platform.period_s)?;
        non_negative("gyro.arw_deg_sqrt_h", s.gyro.arw_deg_sqrt_h)?;
        at_most("gyro.arw_deg_sqrt_h", s.gyro.arw_deg_sqrt_h, 100.0)?;
        non_negative("gyro.bias_deg_h", s.gyro.bias_deg_h)?;
        at_most("gyro.bias_deg_h", s.gyro.bias_deg_h, 36_000.0)?;
        non_negative("gyro.scale_factor_ppm", s.gyro.scale_factor_ppm)?;
        at_most("gyro.scale_factor_ppm", s.gyro.scale_factor_ppm, 50_000.0)?;
        non_negative("gyro.misalignment_mrad", s.gyro.misalignment_mrad)?;
        at_most("gyro.misalignment_mrad", s.gyro.misalignment_mrad, 50.0)?;
        non_negative("gyro.bias_instability_deg_h", s.gyro.bias_instability_deg_h)?;
        positive(
            "gyro.bias_correlation_time_s",
            s.gyro.bias_correlation_time_s,
        )?;
        non_negative("mounting.delta_mrad", s.mounting.delta_mrad)?;
        at_most("mounting.delta_mrad", s.mounting.delta_mrad, 50.0)?;
        for e in s.encoder.constant_error_arcsec {
            finite("encoder.constant_error_arcsec", e)?;
            at_most("encoder.constant_error_arcsec", e.abs(), 36_000.0)?;
        }
        non_negative("encoder.noise_arcsec", s.encoder.noise_arcsec)?;
        at_most("encoder.noise_arcsec", s.encoder.noise_arcsec, 36_000.0)?;
        if s.encoder.resolution_bits > 40 {
            return invalid(
                "encoder.resolution_bits",
                format!(
                    "{} bits is beyond any encoder (0 = ideal, at most 40)",
                    s.encoder.resolution_bits
                ),
            );
        }
        for h in &s.encoder.harmonics {
            if h.order == 0 || h.order > 64 {
                return invalid(
                    "encoder.harmonics.order",
                    format!("{} is not in 1..=64", h.order),
                );
            }
            non_negative("encoder.harmonics.amplitude_arcsec", h.amplitude_arcsec)?;
            finite("encoder.harmonics.phase_deg", h.phase_deg)?;
        }
        positive(
            "filter.prior_scale_factor_ppm",
            s.filter.prior_scale_factor_ppm,
        )?;
        positive("filter.prior_bias_deg_h", s.filter.prior_bias_deg_h)?;
        positive(
            "filter.prior_misalignment_mrad",
            s.filter.prior_misalignment_mrad,
        )?;
        positive("filter.prior_delta_mrad", s.filter.prior_delta_mrad)?;
        non_negative("filter.gate_nis", s.filter.gate_nis)?;
        if !(2..=1024).contains(&s.filter.regressor_window) {
            return invalid(
                "filter.regressor_window",
                format!("{} is not in 2..=1024 samples", s.filter.regressor_window),
            );
        }
        if let Some(v) = s.filter.gyro_arw_deg_sqrt_h {
            positive("filter.gyro_arw_deg_sqrt_h", v)?;
        }
        if let Some(v) = s.filter.encoder_noise_arcsec {
            positive("filter.encoder_noise_arcsec", v)?;
        }
        s.devices.validate(s.run.sample_rate_hz)?;
        s.acquisition.validate()?;
        s.hardware.validate()?;
        if s.hardware.sensors_on_hardware() && s.acquisition.alignment_delay_samples == 0 {
            return invalid(
                "acquisition.alignment_delay_samples",
                "live devices deliver in no set order: give the others at least one IMU B \
                 period to arrive (alignment_delay_samples = 1 or more)"
                    .into(),
            );
        }
        positive("pipeline.time_scale", s.pipeline.time_scale)?;
        at_most("pipeline.time_scale", s.pipeline.time_scale, 1000.0)?;
        // Each flight process preallocates this many hop records (104 bytes each).
        at_most(
            "pipeline.forensics_samples",
            s.pipeline.forensics_samples as f64,
            MAX_FORENSICS_SAMPLES as f64,
        )?;
        for (name, p) in &s.pipeline.placements {
            p.validate(name)?;
        }
        crate::faults::check_scheduled(&s.faults, s.run.duration_s, |part| {
            s.hardware.simulator_strikes(part)
        })?;
        s.telemetry.validate()?;
        s.recording.validate()?;
        s.verdict.validate()?;
        Ok(())
    }
}

fn is_default<T: Default + PartialEq>(value: &T) -> bool {
    *value == T::default()
}

fn invalid(field: &'static str, reason: String) -> Result<(), ScenarioError> {
    Err(ScenarioError::Invalid { field, reason })
}

fn finite(field: &'static str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() {
        Ok(())
    } else {
        invalid(field, format!("{v} is not a finite number"))
    }
}

fn non_negative(field: &'static str, v: f64) -> Result<(), ScenarioError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        invalid(field, format!("{v} is negative"))
    }
}

fn positive(field: &'static str, v: f64) -> Result<(), ScenarioError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        invalid(field, format!("{v} must be greater than zero"))
    }
}

fn at_most(field: &'static str, v: f64, max: f64) -> Result<(), ScenarioError> {
    if v <= max {
        Ok(())
    } else {
        invalid(field, format!("{v} exceeds the limit {max}"))
    }
}

/// Applies `a.b.c=value` to a TOML table. The value is parsed as a TOML value (number,
/// boolean, array, quoted string); a bare word is taken as a string.
/// Lays `over` onto `base`: a table merges key by key (recursively); any other value,
/// arrays of tables included, replaces the base's.
fn lay_over(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => lay_over(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

pub fn apply_override(table: &mut toml::Table, assignment: &str) -> Result<(), ScenarioError> {
    let fail = |reason: String| ScenarioError::Override {
        assignment: assignment.to_string(),
        reason,
    };
    let (key, value_text) = assignment
        .split_once('=')
        .ok_or_else(|| fail("expected key=value, for example gyro.arw_deg_sqrt_h=0.5".into()))?;
    let key = key.trim();
    let value_text = value_text.trim();
    let value: toml::Value = match format!("v = {value_text}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").expect("parsed table holds v"),
        Err(_) => toml::Value::String(value_text.to_string()),
    };
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(fail(format!("`{key}` is not a dotted key")));
    }
    let (last, parents) = parts.split_last().expect("split yields at least one part");
    let mut current = table;
    for part in parents {
        current = current
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| fail(format!("`{part}` is not a section")))?;
    }
    current.insert(last.to_string(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_paper() {
        let s = Scenario::default();
        assert_eq!(s.run.duration_s, 50.0);
        assert_eq!(s.run.sample_rate_hz, 1000.0);
        assert_eq!(s.sample_count(), 50_000);
        assert_eq!(s.motion.body_rate_frequency_hz, [0.1, 0.12, 0.13]);
        assert_eq!(s.platform.period_s, 15.0);
    }

    /// A run with no end is written `"until_stopped"`, survives the round trip through the
    /// run folder's `scenario.toml`, and is refused by what needs a length; any other word
    /// is refused naming what is expected.
    #[test]
    fn a_run_until_stopped_is_spelled_once() {
        let s = Scenario::load(None, &["run.duration_s=until_stopped".into()]).unwrap();
        assert!(s.run.until_stopped());
        assert_eq!(s.sample_count(), UNTIL_STOPPED_SAMPLES);
        let toml = s.to_toml_string();
        assert!(toml.contains("duration_s = \"until_stopped\""), "{toml}");
        assert_eq!(Scenario::from_toml_str(&toml, "run.toml", &[]).unwrap(), s);
        let refused = s.require_end("`dimu simulate`").unwrap_err().to_string();
        assert!(
            refused.contains("run.duration_s") && refused.contains("`dimu simulate` needs one"),
            "{refused}"
        );
        assert!(Scenario::default().require_end("x").is_ok());
        assert!(!Scenario::default().run.until_stopped());
        let err = Scenario::load(None, &["run.duration_s=forever".into()])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("until_stopped") && err.contains("forever"),
            "{err}"
        );
        let err = Scenario::load(None, &["run.duration_s=inf".into()]).unwrap_err();
        assert!(err.to_string().contains("run.duration_s"), "{err}");
    }

    /// A file gives only what it changes: it is laid over the embedded default, table by
    /// table, and every key is still checked. A fault that could never happen is refused,
    /// naming it.
    #[test]
    fn a_file_extends_the_default() {
        let only_a_fault = "[[fault]]\ndevice = \"imu_b\"\naxis = \"x\"\nkind = \"bias_step\"\n\
                            start_s = 3.0\nduration_s = 1.0\nbias_deg_h = 200.0\n";
        let s = Scenario::from_toml_str(only_a_fault, "fault.toml", &[]).unwrap();
        assert_eq!(s.faults.len(), 1);
        assert_eq!(
            Scenario {
                faults: Vec::new(),
                ..s.clone()
            },
            Scenario::default(),
            "the rest is the default"
        );
        let partial_run = Scenario::from_toml_str("[run]\nseed = 7\n", "seed.toml", &[]).unwrap();
        assert_eq!(partial_run.run.seed, 7);
        assert_eq!(partial_run.run.duration_s, 50.0);
        assert_eq!(partial_run.gyro, Scenario::default().gyro);
        let unknown = Scenario::from_toml_str("[run]\nseeds = 7\n", "typo.toml", &[])
            .unwrap_err()
            .to_string();
        assert!(unknown.contains("seeds"), "{unknown}");
        let never = Scenario::from_toml_str(
            &only_a_fault.replace("start_s = 3.0", "start_s = 100.0"),
            "late.toml",
            &["run.duration_s=5".into()],
        )
        .unwrap_err()
        .to_string();
        assert!(
            never.contains("[[fault]] number 1 (imu_b x bias_step)")
                && never.contains("never happen"),
            "{never}"
        );
        // With no end, any start is within the run.
        assert!(
            Scenario::from_toml_str(
                &only_a_fault.replace("start_s = 3.0", "start_s = 100.0"),
                "flight.toml",
                &["run.duration_s=until_stopped".into()],
            )
            .is_ok()
        );
    }

    #[test]
    fn override_changes_a_value() {
        let s = Scenario::load(
            None,
            &["gyro.arw_deg_sqrt_h=0.5".into(), "run.seed=7".into()],
        )
        .unwrap();
        assert_eq!(s.gyro.arw_deg_sqrt_h, 0.5);
        assert_eq!(s.run.seed, 7);
    }

    #[test]
    fn out_of_range_names_the_field() {
        let err = Scenario::load(None, &["gyro.arw_deg_sqrt_h=-1".into()]).unwrap_err();
        assert!(
            matches!(
                err,
                ScenarioError::Invalid {
                    field: "gyro.arw_deg_sqrt_h",
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("negative"));
    }

    #[test]
    fn a_forensics_ring_beyond_its_limit_is_refused_by_name() {
        let s = Scenario::load(None, &["pipeline.forensics_samples=0".into()]).unwrap();
        assert_eq!(s.pipeline.forensics_samples, 0);
        let too_many = format!("pipeline.forensics_samples={}", MAX_FORENSICS_SAMPLES + 1);
        let err = Scenario::load(None, &[too_many]).unwrap_err();
        assert!(
            matches!(
                err,
                ScenarioError::Invalid {
                    field: "pipeline.forensics_samples",
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn unknown_field_is_rejected_with_its_name() {
        let err = Scenario::load(None, &["gyro.arw_deg_per_h=1".into()]).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("arw_deg_per_h"), "{text}");
    }

    #[test]
    fn malformed_text_is_rejected_with_a_line() {
        let err = Scenario::from_toml_str("[run\nduration_s = 1", "bad.toml", &[]).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("bad.toml") && text.contains("line"), "{text}");
    }

    #[test]
    fn wrong_type_is_rejected() {
        let err = Scenario::load(None, &["run.sample_rate_hz=fast".into()]).unwrap_err();
        assert!(err.to_string().contains("sample_rate_hz"), "{err}");
    }

    #[test]
    fn idle_state_control_is_off_by_default_and_can_be_set() {
        assert!(!Scenario::default().pipeline.hold_cpu_dma_latency);
        let s = Scenario::load(None, &["pipeline.hold_cpu_dma_latency=true".into()]).unwrap();
        assert!(s.pipeline.hold_cpu_dma_latency);
        let back = Scenario::from_toml_str(&s.to_toml_string(), "round trip", &[]).unwrap();
        assert_eq!(s, back);
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/onboard.toml");
        let onboard = Scenario::load(Some(Path::new(path)), &[]).unwrap();
        assert!(onboard.pipeline.hold_cpu_dma_latency);
        assert!(onboard.run.until_stopped(), "a flight runs until stopped");
        assert_eq!(
            onboard.recording.max_disk_mb,
            Some(2000.0),
            "a flight has a disk budget"
        );
        assert!(Scenario::load(None, &["pipeline.hold_cpu_dma_latency=3".into()]).is_err());
    }

    #[test]
    fn round_trips_through_toml() {
        let s = Scenario::default();
        let back = Scenario::from_toml_str(&s.to_toml_string(), "round trip", &[]).unwrap();
        assert_eq!(s, back);
    }
}
