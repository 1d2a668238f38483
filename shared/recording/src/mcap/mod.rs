//! Runs as MCAP files (`run.mcap`): what Foxglove, rosbag2's tools and the `mcap` CLI open.
//!
//! * [`layout`]: the raw channels' schemas, each message's `#[repr(C)]` layout;
//! * [`view`]: the viewable JSON channels (estimates with 3-sigma bounds and truth, frames,
//!   log, latency);
//! * [`stream`]: [`ViewStream`], records and rows into those channels' messages, decimated
//!   (what `run.mcap` and the live view show);
//! * [`order`]: [`LogTimeOrder`], those messages in log-time order within each channel;
//! * [`writer`]: [`McapRecorder`], a run into one file, chunked and zstd-compressed;
//! * [`offline`]: [`OfflineRecorder`], the offline `simulate` into the same channels;
//! * [`source`]: [`RecordedInput`], a recording's device frames as the pipeline's input;
//! * [`reader`]: [`read_recording`], every message back, from a file cut anywhere;
//! * [`close`]: [`close_cut_recording`], a file cut short closed so that every reader opens it.
//!
//! Channels: `/raw/<topic>` for every topic of the graph (the exact bytes of every
//! message, what replay reads), `/estimate`, `/tf`, `/log`, `/latency`. Log times are the
//! sample's time on the run's clock (`sample_index * period`), never going back within a
//! channel ([`order`]); publish times the pipeline's monotonic clock where a message was
//! published.

pub mod close;
pub mod layout;
pub mod offline;
pub mod order;
pub mod reader;
pub mod source;
pub mod stream;
pub mod view;
pub mod writer;

pub use close::{ClosedCut, close_cut_recording};
pub use offline::OfflineRecorder;
pub use order::LogTimeOrder;
pub use reader::{Damage, ReadError, Recording, read_recording, scan_recording};
pub use source::RecordedInput;
pub use stream::{RECORDING_ORDER_HORIZON, ViewMessage, ViewStream};
pub use writer::{McapCounts, McapRecorder, raw_topic};

use std::collections::BTreeMap;

/// The recorder's MCAP file in a run folder.
pub const MCAP_FILE: &str = "run.mcap";
/// The metadata record that says what made the recording, with what settings.
pub const RUN_METADATA: &str = "dimu.run";
/// Bumped when the channels or the metadata change meaning.
pub const RECORDING_FORMAT_VERSION: u32 = 1;

/// What made a recording, with the settings it ran with.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingInfo {
    /// `pipeline`, `simulate`, `export`.
    pub source: String,
    pub sample_rate_hz: f64,
    /// The run's scenario, as TOML: replay's recorded settings.
    pub scenario_toml: String,
    pub format_version: u32,
}

impl RecordingInfo {
    pub fn new(source: &str, scenario: &dimu_core::scenario::Scenario) -> RecordingInfo {
        RecordingInfo {
            source: source.into(),
            sample_rate_hz: scenario.run.sample_rate_hz,
            scenario_toml: scenario.to_toml_string(),
            format_version: RECORDING_FORMAT_VERSION,
        }
    }

    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("source".into(), self.source.clone()),
            ("sample_rate_hz".into(), self.sample_rate_hz.to_string()),
            ("scenario_toml".into(), self.scenario_toml.clone()),
            ("format_version".into(), self.format_version.to_string()),
        ])
    }

    /// The info in a metadata record; what is missing or malformed, by name.
    pub fn from_metadata(m: &BTreeMap<String, String>) -> Result<RecordingInfo, String> {
        let get = |k: &str| {
            m.get(k)
                .ok_or_else(|| format!("no `{k}` in the `{RUN_METADATA}` metadata"))
        };
        let parse_err = |k: &str, v: &str| {
            format!("`{k}` = {v:?} in the `{RUN_METADATA}` metadata is not a number")
        };
        let rate = get("sample_rate_hz")?;
        let version = get("format_version")?;
        Ok(RecordingInfo {
            source: get("source")?.clone(),
            sample_rate_hz: rate
                .parse()
                .map_err(|_| parse_err("sample_rate_hz", rate))?,
            scenario_toml: get("scenario_toml")?.clone(),
            format_version: version
                .parse()
                .map_err(|_| parse_err("format_version", version))?,
        })
    }
}

/// Writes the recorder log at `log` (an older run's `recorder_log.bin`, whose settings are
/// `scenario_toml`) as an MCAP file at `out`. A damaged log gives what it holds up to the
/// damage, which is returned beside the counts.
pub fn export_log(
    log: &std::path::Path,
    scenario_toml: &str,
    sample_rate_hz: f64,
    out: &std::path::Path,
) -> Result<(McapCounts, Option<super::LogError>), super::RecorderError> {
    let contents = super::read_log(log);
    let info = RecordingInfo {
        source: format!("export of {}", log.display()),
        sample_rate_hz,
        scenario_toml: scenario_toml.to_string(),
        format_version: RECORDING_FORMAT_VERSION,
    };
    let mut mcap = McapRecorder::create(out, &info)?;
    for record in &contents.records {
        mcap.record(record)?;
    }
    Ok((mcap.finish()?, contents.error))
}
