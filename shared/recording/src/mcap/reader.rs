//! Reads a recording back: every raw message as a [`Record`], the run's metadata, what each
//! channel held, and, for a file cut short (the process or the machine died mid-run),
//! everything up to the last complete record and how much was lost after it.

use super::{RUN_METADATA, RecordingInfo};
use crate::record::Record;
use dimu_runtime::graph::TopicId;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub(crate) const MAGIC: [u8; 8] = *b"\x89MCAP0\r\n";
pub(crate) const OP_FOOTER: u8 = 0x02;
pub(crate) const OP_DATA_END: u8 = 0x0F;
const RECORD_FRAME_BYTES: usize = 1 + 8;

/// Why a recording could not be read at all.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("reading {}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{} is not an MCAP file (it does not begin with the MCAP magic)", path.display())]
    NotMcap { path: PathBuf },
}

/// What was lost at the end of a recording that was cut short.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    pub file_bytes: u64,
    /// Bytes up to the end of the last complete record: everything before is read.
    pub intact_bytes: u64,
    /// What stopped the reading.
    pub reason: String,
}

impl Damage {
    pub fn lost_bytes(&self) -> u64 {
        self.file_bytes - self.intact_bytes
    }
}

/// One channel's messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelCount {
    pub schema_name: String,
    pub message_encoding: String,
    pub messages: u64,
}

/// A recording read back.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The `dimu.run` metadata, or why it could not be had.
    pub info: Result<RecordingInfo, String>,
    /// Every raw message in the order of the file (empty from [`scan_recording`]).
    pub records: Vec<Record>,
    /// Raw messages whose bytes did not decode (a size that is not the message's).
    pub undecodable: u64,
    /// Every channel by topic.
    pub channels: BTreeMap<String, ChannelCount>,
    /// None: the file is complete (its footer and closing magic are there).
    pub damage: Option<Damage>,
}

/// Reads the recording at `path`, every record into [`Recording::records`].
pub fn read_recording(path: impl AsRef<Path>) -> Result<Recording, ReadError> {
    let mut records = Vec::new();
    let mut recording = scan_recording(path, &mut |r| records.push(r))?;
    recording.records = records;
    Ok(recording)
}

/// Reads the recording at `path`, handing each record to `each` in file order instead of
/// keeping it ([`Recording::records`] stays empty): a 50 s run holds 300 MB of estimates.
pub fn scan_recording(
    path: impl AsRef<Path>,
    each: &mut dyn FnMut(Record),
) -> Result<Recording, ReadError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|error| ReadError::Io {
        path: path.to_owned(),
        error,
    })?;
    parse_recording_with(&bytes, each).ok_or_else(|| ReadError::NotMcap {
        path: path.to_owned(),
    })
}

/// The end of the last complete record, and whether the file's footer and closing magic
/// follow it (None if `bytes` does not begin with the magic).
fn intact_prefix(bytes: &[u8]) -> Option<(usize, bool)> {
    if !bytes.starts_with(&MAGIC) {
        return None;
    }
    let mut at = MAGIC.len();
    while at + RECORD_FRAME_BYTES <= bytes.len() {
        let op = bytes[at];
        let length = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("8 bytes"));
        // A killed writer leaves a chunk's length as its placeholder, u64::MAX: cut there.
        let end = usize::try_from(length)
            .ok()
            .and_then(|length| (at + RECORD_FRAME_BYTES).checked_add(length));
        let Some(end) = end.filter(|&end| end <= bytes.len()) else {
            break;
        };
        at = end;
        if op == OP_FOOTER {
            return Some((at, bytes[at..].starts_with(&MAGIC)));
        }
    }
    Some((at, false))
}

/// The recording in `bytes`, every record kept; None if they are not MCAP.
pub fn parse_recording(bytes: &[u8]) -> Option<Recording> {
    let mut records = Vec::new();
    let mut recording = parse_recording_with(bytes, &mut |r| records.push(r))?;
    recording.records = records;
    Some(recording)
}

/// The recording in `bytes`, each record handed to `each`; None if they are not MCAP.
pub fn parse_recording_with(bytes: &[u8], each: &mut dyn FnMut(Record)) -> Option<Recording> {
    let (intact, complete) = intact_prefix(bytes)?;
    let mut damage = (!complete).then(|| Damage {
        file_bytes: bytes.len() as u64,
        intact_bytes: intact as u64,
        reason: "the file ends inside a record (cut short before its summary was written)".into(),
    });
    let prefix = &bytes[..intact];
    let options = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);

    let mut info = Err(format!("no `{RUN_METADATA}` metadata record"));
    if let Ok(reader) = mcap::read::LinearReader::new_with_options(prefix, options) {
        for record in reader.flatten() {
            if let mcap::records::Record::Metadata(m) = record
                && m.name == RUN_METADATA
            {
                info = RecordingInfo::from_metadata(&m.metadata);
            }
        }
    }

    let mut undecodable = 0;
    let mut channels: BTreeMap<String, ChannelCount> = BTreeMap::new();
    let topics: BTreeMap<String, TopicId> = TopicId::ALL
        .iter()
        .map(|&t| (super::raw_topic(t), t))
        .collect();
    match mcap::MessageStream::new_with_options(prefix, options) {
        Ok(stream) => {
            for message in stream {
                let message = match message {
                    Ok(m) => m,
                    Err(e) => {
                        damage.get_or_insert_with(|| Damage {
                            file_bytes: bytes.len() as u64,
                            intact_bytes: intact as u64,
                            reason: String::new(),
                        });
                        if let Some(d) = damage.as_mut() {
                            d.reason = format!("{}; then: {e}", d.reason);
                        }
                        break;
                    }
                };
                let channel = &message.channel;
                let count = channels
                    .entry(channel.topic.clone())
                    .or_insert_with(|| ChannelCount {
                        schema_name: channel
                            .schema
                            .as_ref()
                            .map_or(String::new(), |s| s.name.clone()),
                        message_encoding: channel.message_encoding.clone(),
                        messages: 0,
                    });
                count.messages += 1;
                if let Some(&topic) = topics.get(&channel.topic) {
                    match Record::decode(topic, &message.data) {
                        Some(r) => each(r),
                        None => undecodable += 1,
                    }
                }
            }
        }
        Err(e) => {
            damage = Some(Damage {
                file_bytes: bytes.len() as u64,
                intact_bytes: intact as u64,
                reason: e.to_string(),
            })
        }
    }
    Some(Recording {
        info,
        records: Vec::new(),
        undecodable,
        channels,
        damage,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcap::MCAP_FILE;
    use crate::record::PerTopic;
    use crate::sink::{RecorderOptions, RunRecorder};
    use crate::summary::{InputStats, StopReason};
    use dimu_core::scenario::Scenario;
    use dimu_runtime::messages::{AttitudeMsg, EstimateMsg, SensorSampleMsg, TruthMsg, flags};

    /// A small run of `samples` samples (every 5th estimate refused) into `dir`.
    fn record_run(dir: &Path, samples: u64) -> Vec<Record> {
        let info = RecordingInfo::new("test", &Scenario::default());
        let mut rec = RunRecorder::create(dir, RecorderOptions::default())
            .unwrap()
            .with_mcap(&info)
            .unwrap();
        let mut all = Vec::new();
        for i in 0..samples {
            let end = if i + 1 == samples {
                flags::END_OF_RUN
            } else {
                0
            };
            let q = [1.0, 0.0, 0.0, 0.0];
            let t = i as f64 * 1e-3;
            let records: [Record; 4] = [
                SensorSampleMsg {
                    sample_index: i,
                    time_s: t,
                    gyro_a_rad_s: [t, 0.1, 0.2],
                    flags: end,
                    ..Default::default()
                }
                .into(),
                TruthMsg {
                    sample_index: i,
                    time_s: t,
                    attitude_wxyz: q,
                    flags: end,
                    ..Default::default()
                }
                .into(),
                EstimateMsg {
                    sample_index: i,
                    time_s: t,
                    state: [t; 27],
                    covariance: [1e-6; 729],
                    flags: end | if i % 5 == 4 { flags::REFUSED } else { 0 },
                    ..Default::default()
                }
                .into(),
                AttitudeMsg {
                    sample_index: i,
                    time_s: t,
                    compensated_wxyz: q,
                    raw_wxyz: q,
                    flags: end,
                    ..Default::default()
                }
                .into(),
            ];
            for r in records {
                rec.record(&r);
                all.push(r);
            }
        }
        let summary = rec
            .finish(&InputStats {
                stop_reason: StopReason::EndOfRun,
                topics: PerTopic::default(),
            })
            .unwrap();
        let mcap = summary.files.mcap.expect("an MCAP was written");
        assert_eq!(mcap.raw_messages, samples * 4);
        assert_eq!(
            mcap.bytes,
            std::fs::metadata(dir.join(MCAP_FILE)).unwrap().len()
        );
        all
    }

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dimu-mcap-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_recording_reads_back_message_for_message_with_its_settings() {
        let dir = temp_dir("roundtrip");
        let written = record_run(&dir, 600);
        let r = read_recording(dir.join(MCAP_FILE)).unwrap();
        assert!(r.damage.is_none(), "{:?}", r.damage);
        assert_eq!(r.records, written);
        assert_eq!(r.undecodable, 0);
        let info = r.info.unwrap();
        assert_eq!(
            (info.source.as_str(), info.sample_rate_hz),
            ("test", 1000.0)
        );
        assert_eq!(info.scenario_toml, Scenario::default().to_toml_string());
        // Views: 600 samples at 1 kHz decimated to 50 Hz, and the refusals as log lines.
        assert_eq!(r.channels["/estimate"].messages, 31);
        assert_eq!(r.channels["/tf"].schema_name, "foxglove.FrameTransforms");
        assert_eq!(
            r.channels["/log"].messages,
            2 * 120,
            "each refusal begins and ends once"
        );
        assert_eq!(r.channels["/raw/estimate"].messages, 600);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// However short a file is cut, every message up to its last complete chunk is read,
    /// in order, and what was lost is said.
    #[test]
    fn a_file_cut_anywhere_gives_every_message_before_the_cut() {
        let dir = temp_dir("cut");
        let written = record_run(&dir, 2000);
        let bytes = std::fs::read(dir.join(MCAP_FILE)).unwrap();
        let mut read_before = 0;
        for fraction in [0.05, 0.3, 0.5, 0.77, 0.95, 0.999] {
            let cut = (bytes.len() as f64 * fraction) as usize;
            let r = parse_recording(&bytes[..cut]).unwrap();
            let damage = r.damage.clone().expect("a cut file is damaged");
            assert_eq!(damage.file_bytes, cut as u64);
            assert!(damage.intact_bytes <= cut as u64 && damage.lost_bytes() > 0);
            assert_eq!(
                r.records[..],
                written[..r.records.len()],
                "a prefix, in order"
            );
            assert!(
                r.records.len() >= read_before,
                "a longer file never reads less"
            );
            read_before = r.records.len();
            assert!(r.info.is_ok(), "the settings come first");
        }
        // The last cut lost at most the chunk in flight (about 160 samples of 6.4 KB).
        assert!(
            read_before > written.len() - 4 * 200,
            "{read_before} of {}",
            written.len()
        );
        assert!(parse_recording(b"not an mcap file").is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// An older run's log (no MCAP beside it) exports to the channels a new run has.
    #[test]
    fn an_older_runs_log_exports_to_the_same_channels() {
        let dir = temp_dir("export");
        let written = record_run(&dir, 300);
        let log = dir.join(crate::sink::LOG_FILE);
        let out = dir.join("exported.mcap");
        let toml = Scenario::default().to_toml_string();
        let (counts, damage) = crate::mcap::export_log(&log, &toml, 1000.0, &out).unwrap();
        assert!(damage.is_none());
        assert_eq!(counts.raw_messages, written.len() as u64);
        let exported = read_recording(&out).unwrap();
        let recorded = read_recording(dir.join(MCAP_FILE)).unwrap();
        assert_eq!(exported.records, written);
        assert_eq!(exported.channels, recorded.channels);
        assert_eq!(exported.info.unwrap().scenario_toml, toml);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
