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

/// What was lost of a recording: the end of one cut short, or what follows a part that
/// could not be read (a chunk whose CRC does not match its bytes).
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    pub file_bytes: u64,
    /// Bytes up to the end of the last complete record: everything before is read, unless
    /// `corrupt`.
    pub intact_bytes: u64,
    /// What stopped the reading.
    pub reason: String,
    /// A record inside the file failed its check (a chunk CRC) or could not be read, so what
    /// follows it was not read: the file is damaged, not only cut short.
    pub corrupt: bool,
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

const OP_CHUNK: u8 = 0x06;
const OP_CHUNK_INDEX: u8 = 0x08;
/// A footer record: opcode, length, then summary start, summary offset start and CRC.
const FOOTER_RECORD_BYTES: usize = RECORD_FRAME_BYTES + 8 + 8 + 4;

/// A chunk whose length field was broken, rewritten from the summary's chunk index.
#[derive(Debug, Clone, PartialEq)]
struct RepairedChunk {
    offset: usize,
    /// The chunk record's length as the index gives it, opcode and length field included.
    length: usize,
    /// What the length field said.
    broken: u64,
}

/// `bytes` with every chunk length field that disagrees with the summary's chunk index
/// rewritten from the index, if the file has an intact footer and summary and one does:
/// the chunk's records are intact, only the walk from record to record was broken (a
/// corrupted length would otherwise cut the file short there). None: nothing to repair.
fn repair_chunk_lengths(bytes: &[u8]) -> Option<(Vec<u8>, Vec<RepairedChunk>)> {
    let u64_at = |i: usize| {
        bytes
            .get(i..i + 8)
            .map(|s| u64::from_le_bytes(s.try_into().expect("8")))
    };
    if !bytes.ends_with(&MAGIC) {
        return None;
    }
    let footer = bytes.len().checked_sub(MAGIC.len() + FOOTER_RECORD_BYTES)?;
    if bytes[footer] != OP_FOOTER {
        return None;
    }
    let summary_start = usize::try_from(u64_at(footer + RECORD_FRAME_BYTES)?).ok()?;
    if summary_start == 0 || summary_start > footer {
        return None;
    }
    let mut repaired = Vec::new();
    let mut at = summary_start;
    while at + RECORD_FRAME_BYTES <= footer {
        let length = usize::try_from(u64_at(at + 1)?).ok()?;
        let body = at + RECORD_FRAME_BYTES;
        if bytes[at] == OP_CHUNK_INDEX {
            let offset = usize::try_from(u64_at(body + 16)?).ok()?;
            let chunk_length = usize::try_from(u64_at(body + 24)?).ok()?;
            let fits = chunk_length > RECORD_FRAME_BYTES
                && offset
                    .checked_add(chunk_length)
                    .is_some_and(|end| end <= summary_start);
            let field = u64_at(offset + 1)?;
            if fits
                && bytes[offset] == OP_CHUNK
                && field != (chunk_length - RECORD_FRAME_BYTES) as u64
            {
                repaired.push(RepairedChunk {
                    offset,
                    length: chunk_length,
                    broken: field,
                });
            }
        }
        at = body.checked_add(length)?;
    }
    if repaired.is_empty() {
        return None;
    }
    let mut copy = bytes.to_vec();
    for r in &repaired {
        let field = ((r.length - RECORD_FRAME_BYTES) as u64).to_le_bytes();
        copy[r.offset + 1..r.offset + RECORD_FRAME_BYTES].copy_from_slice(&field);
    }
    Some((copy, repaired))
}

/// A chunk of the file that failed its check: where it is and why.
#[derive(Debug, Clone, PartialEq)]
struct BadChunk {
    /// The chunk record's first byte and its length, opcode and length field included.
    offset: usize,
    length: usize,
    /// Its header's first and last message log times (the samples it held), if readable.
    log_times_ns: Option<(u64, u64)>,
    why: String,
}

/// Every chunk among the top-level records of `prefix` whose records do not hash to its
/// `uncompressed_crc` (or do not decompress): checked before anything of it is read, since
/// the mcap crate checks a chunk's CRC only after it has yielded the chunk's messages.
/// Compressions other than the writer's (zstd) and none are left to the mcap crate.
fn bad_chunks(prefix: &[u8]) -> Vec<BadChunk> {
    let mut bad = Vec::new();
    let mut at = MAGIC.len();
    let u64_at = |b: &[u8], i: usize| {
        b.get(i..i + 8)
            .map(|s| u64::from_le_bytes(s.try_into().expect("8")))
    };
    let u32_at = |b: &[u8], i: usize| {
        b.get(i..i + 4)
            .map(|s| u32::from_le_bytes(s.try_into().expect("4")))
    };
    while at + RECORD_FRAME_BYTES <= prefix.len() {
        let op = prefix[at];
        let Some(length) = u64_at(prefix, at + 1).and_then(|l| usize::try_from(l).ok()) else {
            break;
        };
        let body_start = at + RECORD_FRAME_BYTES;
        let Some(body) = body_start
            .checked_add(length)
            .and_then(|end| prefix.get(body_start..end))
        else {
            break;
        };
        if op == OP_CHUNK
            && let Some(why) = chunk_problem(body, u64_at, u32_at)
        {
            bad.push(BadChunk {
                offset: at,
                length: RECORD_FRAME_BYTES + length,
                log_times_ns: u64_at(body, 0).zip(u64_at(body, 8)),
                why,
            });
        }
        at = body_start + length;
    }
    bad
}

/// Why a chunk record's body (start and end times, uncompressed size and CRC, compression,
/// records) fails its check, if it does.
fn chunk_problem(
    body: &[u8],
    u64_at: impl Fn(&[u8], usize) -> Option<u64>,
    u32_at: impl Fn(&[u8], usize) -> Option<u32>,
) -> Option<String> {
    let malformed = || Some("its header is malformed".to_string());
    let (Some(size), Some(crc), Some(name_len)) =
        (u64_at(body, 16), u32_at(body, 24), u32_at(body, 28))
    else {
        return malformed();
    };
    let name_end = 32 + name_len as usize;
    let Some(compression) = body.get(32..name_end) else {
        return malformed();
    };
    let Some(records_len) = u64_at(body, name_end).and_then(|l| usize::try_from(l).ok()) else {
        return malformed();
    };
    let Some(records) = body.get(name_end + 8..).and_then(|r| r.get(..records_len)) else {
        return malformed();
    };
    if crc == 0 {
        return None;
    }
    let decompressed;
    let uncompressed: &[u8] = match compression {
        b"" => records,
        b"zstd" => match usize::try_from(size)
            .ok()
            .map(|n| zstd::bulk::decompress(records, n))
        {
            Some(Ok(bytes)) => {
                decompressed = bytes;
                &decompressed
            }
            Some(Err(e)) => return Some(format!("its records do not decompress ({e})")),
            None => return malformed(),
        },
        _ => return None,
    };
    let calculated = crc32fast::hash(uncompressed);
    (calculated != crc).then(|| {
        format!("its CRC fails (recorded {crc:08X}, its records hash to {calculated:08X})")
    })
}

/// `prefix` without the chunks in `bad` (whole top-level records: the rest still reads).
fn without(prefix: &[u8], bad: &[BadChunk]) -> Vec<u8> {
    let mut kept = Vec::with_capacity(prefix.len());
    let mut from = 0;
    for b in bad {
        kept.extend_from_slice(&prefix[from..b.offset]);
        from = b.offset + b.length;
    }
    kept.extend_from_slice(&prefix[from..]);
    kept
}

/// Marks the recording damaged inside (`corrupt`) by `what`: the first reason, or added to
/// what was already found after `joiner`.
fn mark_corrupt(
    damage: &mut Option<Damage>,
    file_bytes: usize,
    intact: usize,
    what: String,
    joiner: &str,
) {
    match damage {
        Some(d) => {
            d.corrupt = true;
            d.reason = format!("{}; {joiner} {what}", d.reason);
        }
        None => {
            *damage = Some(Damage {
                file_bytes: file_bytes as u64,
                intact_bytes: intact as u64,
                reason: what,
                corrupt: true,
            })
        }
    }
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
    if !bytes.starts_with(&MAGIC) {
        return None;
    }
    let repair = repair_chunk_lengths(bytes);
    let bytes = repair.as_ref().map_or(bytes, |(copy, _)| &copy[..]);
    let (intact, complete) = intact_prefix(bytes)?;
    let mut damage = (!complete).then(|| Damage {
        file_bytes: bytes.len() as u64,
        intact_bytes: intact as u64,
        reason: "the file ends inside a record (cut short before its summary was written)".into(),
        corrupt: false,
    });
    if let Some((_, repaired)) = &repair {
        let named: Vec<String> = repaired
            .iter()
            .map(|r| {
                format!(
                    "the chunk at byte {} has a broken length ({}, where its record is {} bytes long)",
                    r.offset, r.broken, r.length
                )
            })
            .collect();
        let what = format!(
            "{}; read by the summary's chunk index, its records intact",
            named.join("; ")
        );
        mark_corrupt(&mut damage, bytes.len(), bytes.len(), what, "and");
    }
    // A damaged chunk is named by its offset and left out: every other chunk is read.
    let bad = bad_chunks(&bytes[..intact]);
    let cleaned;
    let prefix = if bad.is_empty() {
        &bytes[..intact]
    } else {
        let named: Vec<String> = bad
            .iter()
            .map(|b| {
                // Its header's times say which samples it held (log time: the sample's).
                let held = b.log_times_ns.map_or(String::new(), |(from, to)| {
                    format!(
                        ", messages of {:.3} s to {:.3} s",
                        from as f64 * 1e-9,
                        to as f64 * 1e-9
                    )
                });
                format!(
                    "the chunk at byte {} ({} bytes{held}): {}",
                    b.offset, b.length, b.why
                )
            })
            .collect();
        let skipped = format!("{}; skipped, the other chunks read", named.join("; "));
        mark_corrupt(&mut damage, bytes.len(), intact, skipped, "and");
        cleaned = without(&bytes[..intact], &bad);
        &cleaned[..]
    };
    let options = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);
    // Every chunk's CRC is checked as it is read: a flipped byte is damage, never data.
    let message_options = options | mcap::read::Options::ValidateChunkCrcs;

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
    match mcap::MessageStream::new_with_options(prefix, message_options) {
        Ok(stream) => {
            for message in stream {
                let message = match message {
                    Ok(m) => m,
                    Err(e) => {
                        let what = if damage.is_none() {
                            format!("{e}; nothing after it was read")
                        } else {
                            e.to_string()
                        };
                        mark_corrupt(&mut damage, bytes.len(), intact, what, "then:");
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
                corrupt: true,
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

    /// A small file of `messages` messages of 16 bytes on one channel, in uncompressed chunks
    /// (no decompression to notice a damaged byte first).
    fn uncompressed_mcap(messages: u32) -> Vec<u8> {
        let mut bytes = std::io::Cursor::new(Vec::new());
        {
            let mut writer = mcap::WriteOptions::new()
                .compression(None)
                .create(&mut bytes)
                .unwrap();
            let channel = writer
                .add_channel(0, "/raw/x", "application/octet-stream", &Default::default())
                .unwrap();
            for sequence in 0..messages {
                let header = mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence,
                    log_time: u64::from(sequence),
                    publish_time: 0,
                };
                writer
                    .write_to_known_channel(&header, b"sixteen bytes ok")
                    .unwrap();
            }
            writer.finish().unwrap();
        }
        bytes.into_inner()
    }

    /// A byte flipped in an uncompressed chunk (no decompression to notice it) is found by
    /// the chunk's CRC: the file is damaged, and nothing of the chunk is read as data.
    #[test]
    fn a_flipped_byte_fails_its_chunks_crc() {
        let mut bytes = uncompressed_mcap(1);
        assert!(parse_recording(&bytes).unwrap().damage.is_none());
        let at = bytes
            .windows(16)
            .position(|w| w == b"sixteen bytes ok")
            .expect("the message in the file");
        bytes[at] ^= 0x01;
        let damage = parse_recording(&bytes).unwrap().damage.expect("damaged");
        assert!(damage.corrupt, "{damage:?}");
        assert!(
            damage.reason.contains("its CRC fails") && damage.reason.contains("skipped"),
            "{damage:?}"
        );
        // Nothing of the damaged chunk was read as data.
        assert_eq!(parse_recording(&bytes).unwrap().channels.len(), 0);
    }

    /// A chunk whose length field is broken (here: past the end of the file) in a file
    /// whose summary is intact is read whole through the summary's chunk index, and the
    /// file is still reported damaged, naming the chunk.
    #[test]
    fn a_broken_chunk_length_is_read_through_the_index() {
        let mut bytes = uncompressed_mcap(3);
        // The first top-level record after the header is the chunk.
        let header_length = u64::from_le_bytes(bytes[9..17].try_into().unwrap()) as usize;
        let chunk = MAGIC.len() + RECORD_FRAME_BYTES + header_length;
        assert_eq!(bytes[chunk], OP_CHUNK);
        bytes[chunk + 1..chunk + 9].copy_from_slice(&(1u64 << 40).to_le_bytes());
        let read = parse_recording(&bytes).unwrap();
        assert_eq!(read.channels["/raw/x"].messages, 3, "every message read");
        let damage = read.damage.expect("damaged all the same");
        assert!(damage.corrupt, "{damage:?}");
        assert!(
            damage
                .reason
                .contains(&format!("the chunk at byte {chunk} has a broken length"))
                && damage.reason.contains("chunk index"),
            "{damage:?}"
        );
        // Without the summary (the file cut before it), the same chunk cuts the file there.
        let cut = &bytes[..bytes.len() - 40];
        assert_eq!(parse_recording(cut).unwrap().channels.len(), 0);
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
