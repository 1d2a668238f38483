//! What replay reads from a recording: the sensor samples in sample order, and the
//! estimates and attitudes the recorded run made from them, with the recorded settings.
//!
//! A recording is a `run.mcap` (its settings in its `dimu.run` metadata), a run folder
//! (its `run.mcap`, else its `recorder_log.bin` with the folder's `scenario.toml`), or a
//! `recorder_log.bin` (with the `scenario.toml` beside it).

use anyhow::{Context, Result, bail};
use dimu_recording::mcap::{MCAP_FILE, scan_recording};
use dimu_recording::sink::LOG_FILE;
use dimu_recording::{Record, read_log};
use dimu_runtime::messages::{AttitudeMsg, EstimateMsg, SensorSampleMsg};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What a recorded estimate is compared by: its state's bits, its sigmas and a digest of
/// its covariance's bits (the covariance itself is 6 KB a sample).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordedEstimate {
    pub state: [f64; 27],
    pub sigma: [f64; 27],
    pub covariance_digest: u64,
    pub nis_bits: u64,
    pub flags: u32,
    /// The filter's counters: updated, gated, re-anchored, refused.
    pub counters: [u64; 4],
}

impl RecordedEstimate {
    pub fn of(m: &EstimateMsg) -> RecordedEstimate {
        RecordedEstimate {
            state: m.state,
            sigma: std::array::from_fn(|i| m.covariance[i * 27 + i].sqrt()),
            covariance_digest: dimu_core::fingerprint::chain_fingerprint(
                dimu_core::fingerprint::FINGERPRINT_SEED,
                &m.covariance,
            ),
            nis_bits: m.nis.to_bits(),
            flags: m.flags,
            counters: [m.updated, m.gated, m.reanchored, m.refused],
        }
    }

    /// Bit for bit the same estimate.
    pub fn same_as(&self, other: &RecordedEstimate) -> bool {
        self.state.map(f64::to_bits) == other.state.map(f64::to_bits)
            && self.covariance_digest == other.covariance_digest
            && self.nis_bits == other.nis_bits
            && self.flags == other.flags
    }
}

/// A recording, loaded for replay.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The file read.
    pub path: PathBuf,
    /// What made it (`pipeline`, `simulate`; `recorder log` for an old run's log).
    pub source: String,
    /// The recorded settings.
    pub scenario_toml: String,
    /// In sample order, one per index (a repeat from a restarted process is dropped).
    pub samples: Vec<SensorSampleMsg>,
    pub estimates: BTreeMap<u64, RecordedEstimate>,
    pub attitudes: BTreeMap<u64, AttitudeMsg>,
    /// What was lost at the end of a file cut short, or after a part that could not be read.
    pub damage: Option<String>,
    /// The damage is inside the file (a chunk failed its CRC), not only a missing end.
    pub corrupt: bool,
}

#[derive(Default)]
struct Collect {
    samples: BTreeMap<u64, SensorSampleMsg>,
    estimates: BTreeMap<u64, RecordedEstimate>,
    attitudes: BTreeMap<u64, AttitudeMsg>,
}

impl Collect {
    fn take(&mut self, record: Record) {
        match record {
            Record::SensorSample(m) => {
                self.samples.entry(m.sample_index).or_insert(*m);
            }
            Record::Estimate(m) => {
                self.estimates
                    .entry(m.sample_index)
                    .or_insert_with(|| RecordedEstimate::of(&m));
            }
            Record::Attitude(m) => {
                self.attitudes.entry(m.sample_index).or_insert(*m);
            }
            _ => {}
        }
    }
}

/// Whether the file at `path` is an MCAP file (true) or a recorder log (false), from its
/// first bytes; anything else is refused saying what the file is not.
fn is_mcap_file(path: &Path) -> Result<bool> {
    use std::io::Read;
    let mut head = Vec::with_capacity(8);
    std::fs::File::open(path)
        .and_then(|f| f.take(8).read_to_end(&mut head))
        .with_context(|| format!("reading {}", path.display()))?;
    let head = head.as_slice();
    if head.starts_with(b"\x89MCAP") {
        Ok(true)
    } else if head == dimu_recording::log::MAGIC {
        Ok(false)
    } else if head.is_empty() {
        bail!("{} is not a recording: the file is empty", path.display())
    } else {
        bail!(
            "{} is not a recording: it begins neither with the MCAP magic (a run.mcap) nor \
             with a recorder log's header (DIMU-LOG, a recorder_log.bin)",
            path.display()
        )
    }
}

/// Loads the recording at `path` (a file or a run folder).
pub fn load(path: &Path) -> Result<Loaded> {
    let (file, is_mcap) = if path.is_dir() {
        if path.join(MCAP_FILE).exists() {
            (path.join(MCAP_FILE), true)
        } else if path.join(LOG_FILE).exists() {
            (path.join(LOG_FILE), false)
        } else {
            bail!(
                "{} holds no recording (neither {MCAP_FILE} nor {LOG_FILE})",
                path.display()
            );
        }
    } else {
        (path.to_owned(), is_mcap_file(path)?)
    };
    let mut collect = Collect::default();
    let mut corrupt = false;
    let (source, scenario_toml, damage) = if is_mcap {
        let recording = scan_recording(&file, &mut |r| collect.take(r))?;
        let info = recording
            .info
            .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
        corrupt = recording.damage.as_ref().is_some_and(|d| d.corrupt);
        let damage = recording.damage.map(|d| {
            if d.corrupt {
                format!(
                    "the file is DAMAGED: {} (a file of {} bytes)",
                    d.reason, d.file_bytes
                )
            } else {
                format!(
                    "the file is cut short: {} of its {} bytes read, {} lost after the last complete record ({})",
                    d.intact_bytes,
                    d.file_bytes,
                    d.lost_bytes(),
                    d.reason
                )
            }
        });
        (info.source, info.scenario_toml, damage)
    } else {
        let log = read_log(&file);
        for r in log.records {
            collect.take(r);
        }
        let scenario_path = file.with_file_name("scenario.toml");
        let scenario_toml = std::fs::read_to_string(&scenario_path).with_context(|| {
            format!(
                "reading {} (a recorder log's settings are the scenario beside it)",
                scenario_path.display()
            )
        })?;
        let damage = log.error.map(|e| format!("the log is damaged: {e}"));
        ("recorder log".to_string(), scenario_toml, damage)
    };
    if collect.samples.is_empty() {
        bail!("{} holds no sensor samples to replay", file.display());
    }
    Ok(Loaded {
        path: file,
        source,
        scenario_toml,
        samples: collect.samples.into_values().collect(),
        estimates: collect.estimates,
        attitudes: collect.attitudes,
        damage,
        corrupt,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Junk given to replay (an empty file, a text file, random bytes named `.mcap`) is
    /// refused saying what it is not, not with a missing `scenario.toml`.
    #[test]
    fn a_file_that_is_no_recording_is_named_so() {
        let dir = std::env::temp_dir().join(format!("dimu-replay-junk-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cases: [(&str, &[u8], &str); 3] = [
            ("empty.mcap", b"", "the file is empty"),
            (
                "passwd",
                b"root:x:0:0:root:/root:/bin/bash\n",
                "begins neither with the MCAP magic",
            ),
            (
                "x.mcap",
                &[0x13, 0x37, 0xde, 0xad, 0xbe, 0xef, 0, 1, 2],
                "begins neither",
            ),
        ];
        for (name, bytes, expected) in cases {
            let path = dir.join(name);
            std::fs::write(&path, bytes).unwrap();
            let Err(e) = load(&path) else {
                panic!("{name} was taken for a recording");
            };
            let e = format!("{e:#}");
            assert!(
                e.contains("is not a recording") && e.contains(expected),
                "{name}: {e}"
            );
            assert!(!e.contains("scenario.toml"), "{name}: {e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
