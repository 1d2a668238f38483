//! `dimu replay RECORDING`: the filter and the attitude on a recording's sensor samples
//! (not the simulator), offline, against the estimates and attitudes the recorded run made:
//! bit for bit the same with the recorded settings; with `--set filter.…` changed, the
//! table of what the change did (tuning on recorded data).

mod engine;
pub mod load;

use crate::common::{num, table};
use anyhow::{Context, Result};
use dimu_core::attitude::attitude_error_rad;
use dimu_core::fingerprint::{FINGERPRINT_SEED, chain_fingerprint};
use dimu_core::scenario::Scenario;
use dimu_core::state::{STATE_COUNT, STATES};
use dimu_runtime::messages::AttitudeMsg;
pub use engine::Replay;
pub use load::{Loaded, RecordedEstimate, load};
use nalgebra::{Quaternion, UnitQuaternion};
use serde_json::json;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ReplayArgs {
    /// A recording: a `run.mcap`, a run folder, or an older run's `recorder_log.bin` (with
    /// the `scenario.toml` beside it).
    pub recording: PathBuf,
    /// Change one recorded setting, e.g. `--set filter.gate_sigma=4` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Print one machine-readable JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Instead: run the real-time pipeline on the recording (its device frames handed over
    /// at the sample clock, at `pipeline.time_scale`), to profile latency on recorded data.
    #[arg(long)]
    pub pipeline: bool,
    /// With `--pipeline`: the run's folder (default `runs/replay-<time>-<pid>`).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// `dimu replay RECORDING --pipeline`: the recorded scenario (with the changes asked for)
/// run by the pipeline, its sim handing over the recording's frames.
fn run_pipeline(args: &ReplayArgs) -> Result<bool> {
    let loaded = load(&args.recording)?;
    let mcap = std::path::absolute(&loaded.path)
        .with_context(|| format!("the absolute path of {}", loaded.path.display()))?;
    let mut overrides = args.overrides.clone();
    let path = mcap.to_str().context("the recording's path is not UTF-8")?;
    overrides.push(format!("pipeline.replay_from={}", toml_string(path)));
    let scenario = Scenario::from_toml_str(
        &loaded.scenario_toml,
        &format!("the recorded scenario of {}", loaded.path.display()),
        &overrides,
    )?;
    let dir = args.out.clone().unwrap_or_else(|| {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        PathBuf::from("runs").join(format!("replay-{now}-{}", std::process::id()))
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    crate::common::write_file(&dir.join("scenario.toml"), &scenario.to_toml_string())?;
    let output = if args.json {
        crate::run::Output::Json
    } else {
        crate::run::Output::Text
    };
    crate::run::execute(&scenario, &dir, output)
        .map(|verdict| verdict == dimu_core::verdict::RunVerdict::Completed)
}

/// `text` as a TOML string literal (for a `--set` value).
fn toml_string(text: &str) -> String {
    toml::Value::String(text.to_string()).to_string()
}

/// How the replayed run compares with the recorded one.
#[derive(Debug, Clone, Default)]
pub struct Comparison {
    pub samples: u64,
    /// Samples with a recorded estimate to compare with, and those bit for bit the same.
    pub estimates_compared: u64,
    pub estimates_identical: u64,
    pub first_estimate_difference: Option<u64>,
    pub attitudes_compared: u64,
    pub attitudes_identical: u64,
    pub first_attitude_difference: Option<u64>,
    /// The first recorded attitude the pipeline integrated with an earlier estimate, its
    /// own being late (flagged degraded): a timing the replay, which always has the
    /// estimate, does not reproduce, so the attitudes may differ from there on.
    pub first_recorded_degraded_attitude: Option<u64>,
    /// Over the replayed estimates of the samples with a recorded one.
    pub replayed_fingerprint: u64,
    /// Over the recorded estimates of the samples replayed (the recorder's own fingerprint
    /// when the recording is complete).
    pub recorded_fingerprint: u64,
    /// Per state, display units: the largest |replayed - recorded| over the run.
    pub max_difference: [f64; STATE_COUNT],
    /// The last compared sample's recorded and replayed estimates.
    pub last_recorded: Option<RecordedEstimate>,
    pub last_replayed: Option<RecordedEstimate>,
    /// The last compared attitudes (compensated), and how far apart, rad.
    pub final_attitude_difference_rad: Option<f64>,
    /// The samples between the recording's first and last that were not compared, in runs
    /// of one reason.
    pub not_compared: Vec<NotCompared>,
}

/// A run of samples replay could not compare, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct NotCompared {
    pub from_sample: u64,
    pub to_sample: u64,
    pub why: &'static str,
}

impl NotCompared {
    pub fn samples(&self) -> u64 {
        self.to_sample - self.from_sample + 1
    }
}

/// Why a sample of the recording's span was not compared.
mod why_not {
    pub const NO_SAMPLE: &str = "no recorded sensor sample, so not replayed";
    pub const NO_ESTIMATE_OR_ATTITUDE: &str = "no recorded estimate or attitude to compare with";
    pub const NO_ESTIMATE: &str = "no recorded estimate to compare with";
    pub const NO_ATTITUDE: &str = "no recorded attitude to compare with";
}

/// The samples from the first to the last `loaded` holds (of any topic) that cannot be
/// compared in full: a damaged chunk left out, a cut, messages the run lost or dropped.
pub fn not_compared(loaded: &Loaded) -> Vec<NotCompared> {
    let first = [
        loaded.samples.first().map(|s| s.sample_index),
        loaded.estimates.keys().next().copied(),
        loaded.attitudes.keys().next().copied(),
    ];
    let last = [
        loaded.samples.last().map(|s| s.sample_index),
        loaded.estimates.keys().next_back().copied(),
        loaded.attitudes.keys().next_back().copied(),
    ];
    let (Some(first), Some(last)) = (
        first.into_iter().flatten().min(),
        last.into_iter().flatten().max(),
    ) else {
        return Vec::new();
    };
    let mut samples = loaded.samples.iter().map(|s| s.sample_index).peekable();
    let mut runs: Vec<NotCompared> = Vec::new();
    for index in first..=last {
        while samples.next_if(|&s| s < index).is_some() {}
        let replayed = samples.peek() == Some(&index);
        let estimate = loaded.estimates.contains_key(&index);
        let attitude = loaded.attitudes.contains_key(&index);
        let why = match (replayed, estimate, attitude) {
            (false, _, _) => why_not::NO_SAMPLE,
            (true, false, false) => why_not::NO_ESTIMATE_OR_ATTITUDE,
            (true, false, true) => why_not::NO_ESTIMATE,
            (true, true, false) => why_not::NO_ATTITUDE,
            (true, true, true) => continue,
        };
        match runs.last_mut() {
            Some(run) if run.why == why && run.to_sample + 1 == index => run.to_sample = index,
            _ => runs.push(NotCompared {
                from_sample: index,
                to_sample: index,
                why,
            }),
        }
    }
    runs
}

impl Comparison {
    pub fn identical(&self) -> bool {
        self.estimates_compared > 0
            && self.estimates_identical == self.estimates_compared
            && self.attitudes_identical == self.attitudes_compared
            && self.replayed_fingerprint == self.recorded_fingerprint
    }
}

fn quaternion([w, x, y, z]: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z))
}

fn same_attitude(a: &AttitudeMsg, b: &AttitudeMsg) -> bool {
    a.compensated_wxyz.map(f64::to_bits) == b.compensated_wxyz.map(f64::to_bits)
        && a.raw_wxyz.map(f64::to_bits) == b.raw_wxyz.map(f64::to_bits)
        && a.flags == b.flags
        && a.estimate_index == b.estimate_index
}

/// Replays `loaded` with `scenario` and compares.
pub fn compare(loaded: &Loaded, scenario: &Scenario) -> Comparison {
    let mut replay = Replay::new(scenario);
    let mut c = Comparison {
        replayed_fingerprint: FINGERPRINT_SEED,
        recorded_fingerprint: FINGERPRINT_SEED,
        ..Default::default()
    };
    let mut attitudes = Vec::new();
    let mut last_attitudes = None;
    for sample in &loaded.samples {
        let estimate = RecordedEstimate::of(replay.step(sample, &mut attitudes));
        c.samples += 1;
        if let Some(recorded) = loaded.estimates.get(&sample.sample_index) {
            // Over the samples replayed only: a file cut short may hold the estimate of a
            // sample whose own record was lost (topics reach the recorder interleaved).
            c.recorded_fingerprint = chain_fingerprint(c.recorded_fingerprint, &recorded.state);
            c.replayed_fingerprint = chain_fingerprint(c.replayed_fingerprint, &estimate.state);
            c.estimates_compared += 1;
            if recorded.same_as(&estimate) {
                c.estimates_identical += 1;
            } else {
                c.first_estimate_difference
                    .get_or_insert(sample.sample_index);
            }
            for (i, s) in STATES.iter().enumerate() {
                let d = ((estimate.state[i] - recorded.state[i]) * s.to_display).abs();
                c.max_difference[i] = c.max_difference[i].max(d);
            }
            c.last_recorded = Some(*recorded);
            c.last_replayed = Some(estimate);
        }
        for a in attitudes.drain(..) {
            if let Some(recorded) = loaded.attitudes.get(&a.sample_index) {
                c.attitudes_compared += 1;
                if recorded.flags & dimu_runtime::messages::flags::DEGRADED != 0 {
                    c.first_recorded_degraded_attitude
                        .get_or_insert(a.sample_index);
                }
                if same_attitude(recorded, &a) {
                    c.attitudes_identical += 1;
                } else {
                    c.first_attitude_difference.get_or_insert(a.sample_index);
                }
                last_attitudes = Some((*recorded, a));
            }
        }
    }
    c.not_compared = not_compared(loaded);
    c.final_attitude_difference_rad = last_attitudes.map(|(r, a)| {
        attitude_error_rad(
            &quaternion(a.compensated_wxyz),
            &quaternion(r.compensated_wxyz),
        )
    });
    c
}

/// `dimu replay`'s exit statuses beyond 0 (bit for bit, the file whole) and 1 (differs,
/// or could not be replayed): a script can tell a recording that is only incomplete from one
/// that is damaged.
pub mod status {
    /// The file is cut short (no summary: its writer died), and every estimate and attitude
    /// it holds is bit for bit the replayed one.
    pub const INCOMPLETE: u8 = 4;
    /// A part of the file failed its check (a chunk CRC) or could not be read: what follows
    /// it was not compared. (A chunk whose broken length the summary's index mended is
    /// damage too, though everything in it is compared.)
    pub const DAMAGED: u8 = 5;
}

/// The exit status of a replay that `identical` (or not) over what `loaded` held.
fn exit_status(loaded: &Loaded, identical: bool) -> u8 {
    match (&loaded.damage, loaded.corrupt, identical) {
        (Some(_), true, _) => status::DAMAGED,
        (_, _, false) => 1,
        (Some(_), false, true) => status::INCOMPLETE,
        (None, _, true) => 0,
    }
}

pub fn run(args: &ReplayArgs) -> Result<u8> {
    if args.pipeline {
        return run_pipeline(args).map(|completed| u8::from(!completed));
    }
    let loaded = load(&args.recording)?;
    let scenario = Scenario::from_toml_str(
        &loaded.scenario_toml,
        &format!("the recorded scenario of {}", loaded.path.display()),
        &args.overrides,
    )
    .context("the recorded settings with the changes asked for")?;
    let c = compare(&loaded, &scenario);
    let settings = if args.overrides.is_empty() {
        "the recorded settings".to_string()
    } else {
        format!("the recorded settings but {}", args.overrides.join(", "))
    };
    if args.json {
        let states: serde_json::Map<String, serde_json::Value> = STATES
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let k = s.to_display;
                let value = |e: &Option<RecordedEstimate>| e.map(|e| e.state[i] * k);
                let sigma = |e: &Option<RecordedEstimate>| e.map(|e| e.sigma[i] * k.abs());
                (s.name.to_string(), json!({
                    "recorded": value(&c.last_recorded), "replayed": value(&c.last_replayed),
                    "recorded_sigma": sigma(&c.last_recorded), "replayed_sigma": sigma(&c.last_replayed),
                    "max_abs_difference": c.max_difference[i],
                }))
            })
            .collect();
        let out = json!({
            "command": "replay",
            "file": loaded.path,
            "recorded_by": loaded.source,
            "overrides": args.overrides,
            "damage": loaded.damage,
            "recording": if loaded.corrupt { "damaged" } else if loaded.damage.is_some() { "incomplete" } else { "whole" },
            "samples": c.samples,
            "not_compared": c.not_compared,
            "estimates_compared": c.estimates_compared,
            "estimates_identical": c.estimates_identical,
            "first_estimate_difference": c.first_estimate_difference,
            "attitudes_compared": c.attitudes_compared,
            "attitudes_identical": c.attitudes_identical,
            "first_attitude_difference": c.first_attitude_difference,
            "first_recorded_degraded_attitude": c.first_recorded_degraded_attitude,
            "final_attitude_difference_mrad": c.final_attitude_difference_rad.map(|r| r * 1e3),
            "replayed_fingerprint": format!("{:016x}", c.replayed_fingerprint),
            "recorded_fingerprint": format!("{:016x}", c.recorded_fingerprint),
            "identical": c.identical(),
            "recorded_counters": c.last_recorded.map(|e| e.counters),
            "replayed_counters": c.last_replayed.map(|e| e.counters),
            "final": states,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_text(&loaded, &c, &settings);
    }
    // With the recorded settings anything but identical is a failure of replay.
    Ok(exit_status(
        &loaded,
        c.identical() || !args.overrides.is_empty(),
    ))
}

/// Runs of samples shown in full before the rest are summed up.
const NOT_COMPARED_SHOWN: usize = 10;

fn print_not_compared(runs: &[NotCompared]) {
    if runs.is_empty() {
        return;
    }
    let total: u64 = runs.iter().map(NotCompared::samples).sum();
    let plural = if runs.len() == 1 { "" } else { "s" };
    println!(
        "Not compared: {total} samples in {} run{plural}:",
        runs.len()
    );
    for run in runs.iter().take(NOT_COMPARED_SHOWN) {
        let samples = match run.samples() {
            1 => format!("sample {}", run.from_sample),
            n => format!("samples {} to {} ({n})", run.from_sample, run.to_sample),
        };
        println!("  {samples}: {}", run.why);
    }
    if let Some(rest) = runs.get(NOT_COMPARED_SHOWN..).filter(|r| !r.is_empty()) {
        let samples: u64 = rest.iter().map(NotCompared::samples).sum();
        println!(
            "  and {} runs more ({samples} samples): `--json` lists them all",
            rest.len()
        );
    }
    if let Some(gap) = runs.iter().find(|r| r.why == why_not::NO_SAMPLE) {
        println!(
            "  The replayed filter never saw the samples not replayed: from sample {} on, it \
             cannot be bit for bit the recorded one (a gap in the recording, not a fault of \
             the filter).",
            gap.to_sample + 1
        );
    }
}

fn print_text(loaded: &Loaded, c: &Comparison, settings: &str) {
    println!(
        "Replayed {} samples of {} (recorded by {}) through the filter and the attitude, with {settings}.",
        c.samples,
        loaded.path.display(),
        loaded.source
    );
    if let Some(damage) = &loaded.damage {
        println!("Recording: {damage}.");
    }
    print_not_compared(&c.not_compared);
    let first = |d: Option<u64>| {
        d.map_or(String::new(), |i| {
            format!("; the first differs at sample {i}")
        })
    };
    println!(
        "Estimates: {} of {} bit for bit the recorded ones (state, covariance, NIS, flags){}.",
        c.estimates_identical,
        c.estimates_compared,
        first(c.first_estimate_difference)
    );
    println!(
        "Attitudes: {} of {} bit for bit the recorded ones{}.",
        c.attitudes_identical,
        c.attitudes_compared,
        first(c.first_attitude_difference)
    );
    println!(
        "Estimate fingerprint: replayed {:016x}, recorded {:016x}.",
        c.replayed_fingerprint, c.recorded_fingerprint
    );
    if c.identical() {
        return;
    }
    let (Some(recorded), Some(replayed)) = (c.last_recorded, c.last_replayed) else {
        return;
    };
    let mut rows = vec![vec![
        "state".to_string(),
        "recorded".into(),
        "replayed".into(),
        "difference".into(),
        "recorded 3 sigma".into(),
        "replayed 3 sigma".into(),
        "largest |difference|".into(),
    ]];
    for (i, s) in STATES.iter().enumerate().skip(2) {
        let k = s.to_display;
        rows.push(vec![
            s.name.to_string(),
            num(recorded.state[i] * k),
            num(replayed.state[i] * k),
            num((replayed.state[i] - recorded.state[i]) * k),
            num(3.0 * recorded.sigma[i] * k.abs()),
            num(3.0 * replayed.sigma[i] * k.abs()),
            num(c.max_difference[i]),
        ]);
    }
    let counts = |e: &RecordedEstimate| {
        let [u, g, a, r] = e.counters;
        format!("{u} updated, {g} gated, {a} re-anchored, {r} refused")
    };
    println!(
        "Samples: recorded {}; replayed {}.",
        counts(&recorded),
        counts(&replayed)
    );
    println!("\nAt the last sample compared (display units, as the names say):\n");
    print!("{}", table(&rows));
    if let Some(d) = c.final_attitude_difference_rad {
        println!(
            "\nThe replayed attitude ends {:.4} mrad from the recorded one.",
            d * 1e3
        );
    }
}
