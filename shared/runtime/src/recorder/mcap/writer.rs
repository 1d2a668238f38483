//! [`McapRecorder`]: one run into one MCAP file, fed one record at a time by the recorder's
//! writer thread (or by the offline `simulate`).
//!
//! Every message goes to its topic's raw channel as its exact `#[repr(C)]` bytes (what
//! replay reads back); truth, estimate and attitude joined by sample, attitudes, flag episodes and per-second latencies go
//! to the viewable JSON channels of [`super::view`], decimated to [`VIEW_RATE_HZ`].

use super::layout::{LAYOUT_SCHEMA_ENCODING, RAW_MESSAGE_ENCODING, raw_schema_json};
use super::view::{
    self, ESTIMATE_VIEW, FRAMES_VIEW, JSON_ENCODING, JSON_SCHEMA_ENCODING, LATENCY_VIEW, LOG_VIEW,
    LatencySummary, VIEW_RATE_HZ, ViewChannel, level,
};
use super::{RUN_METADATA, RecordingInfo};
use crate::graph::TopicId;
use crate::messages::flags;
use crate::recorder::WRITE_CHUNK_BYTES;
use crate::recorder::csv::decimation;
use crate::recorder::error::RecorderError;
use crate::recorder::join::{DEFAULT_WINDOW, SampleJoin};
use crate::recorder::record::{PerTopic, Record};
use hdrhistogram::Histogram;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Uncompressed bytes per chunk: what a crash can cost (about 0.15 s of a 1 kHz run, whose
/// estimates are 6 KB each), and what each compression step works on.
pub const CHUNK_BYTES: u64 = 1024 * 1024;

/// What an MCAP file received.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct McapCounts {
    /// Messages of the raw channels.
    pub raw_messages: u64,
    /// Messages of the viewable channels.
    pub view_messages: u64,
    pub bytes: u64,
}

/// The file handed to the MCAP writer: every `write(2)` at most [`WRITE_CHUNK_BYTES`] (a
/// compressed chunk written at once would hold a non-preemptible kernel for as long; see
/// [`WRITE_CHUNK_BYTES`]).
struct SlicedFile(BufWriter<File>);

impl Write for SlicedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.write(&buf[..buf.len().min(WRITE_CHUNK_BYTES)])
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
    }
}

impl Seek for SlicedFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.0.seek(pos)
    }
}

/// A stretch of samples carrying one flag, reported once as it begins and once as it ends.
#[derive(Debug, Clone, Copy)]
struct Episode {
    topic: TopicId,
    flag: u32,
    /// Who speaks in the log, and what the flag means.
    name: &'static str,
    what: &'static str,
    since: Option<u64>,
}

const EPISODES: [Episode; 3] = [
    Episode {
        topic: TopicId::SensorSample,
        flag: flags::SUSPECT,
        name: "acquisition",
        what: "flagged suspect",
        since: None,
    },
    Episode {
        topic: TopicId::Estimate,
        flag: flags::REFUSED,
        name: "filter",
        what: "refused",
        since: None,
    },
    Episode {
        topic: TopicId::Attitude,
        flag: flags::DEGRADED,
        name: "attitude",
        what: "integrated degraded",
        since: None,
    },
];

/// One run's MCAP file.
pub struct McapRecorder {
    writer: mcap::Writer<SlicedFile>,
    path: PathBuf,
    period_ns: f64,
    view_every: u64,
    raw_channels: PerTopic<u16>,
    view_channels: HashMap<&'static str, u16>,
    sequences: HashMap<u16, u32>,
    episodes: [Episode; 3],
    /// Per second of the run, per topic: microseconds from the sample instant to publish.
    latency: BTreeMap<u64, PerTopic<Option<Histogram<u64>>>>,
    /// Truth, estimate and attitude of one sample, joined for the estimate view.
    join: SampleJoin,
    last_time_ns: u64,
    counts: McapCounts,
    scratch: Vec<u8>,
}

fn mcap_error(path: &Path, error: mcap::McapError) -> RecorderError {
    RecorderError::Mcap {
        path: path.to_owned(),
        error,
    }
}

impl McapRecorder {
    /// Creates (or truncates) the file at `path` and writes its channels and the run's
    /// metadata (the scenario, so that replay has the recorded settings).
    pub fn create(
        path: impl AsRef<Path>,
        info: &RecordingInfo,
    ) -> Result<McapRecorder, RecorderError> {
        let path = path.as_ref().to_owned();
        let file = File::create(&path).map_err(|e| RecorderError::io("creating", &path, e))?;
        let out = SlicedFile(BufWriter::with_capacity(WRITE_CHUNK_BYTES, file));
        let err = |e| mcap_error(&path, e);
        // No compression threads of its own: zstd's workers would be unpinned threads that
        // the scheduler may put on the real-time cores.
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .profile("")
            .create(out)
            .map_err(err)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: RUN_METADATA.into(),
                metadata: info.to_metadata(),
            })
            .map_err(err)?;
        let mut raw = [0u16; TopicId::COUNT];
        for topic in TopicId::ALL {
            let schema = writer
                .add_schema(
                    topic.type_name(),
                    LAYOUT_SCHEMA_ENCODING,
                    raw_schema_json(topic).as_bytes(),
                )
                .map_err(err)?;
            let metadata = BTreeMap::from([("size_bytes".to_string(), topic.size().to_string())]);
            raw[topic.index()] = writer
                .add_channel(schema, &raw_topic(topic), RAW_MESSAGE_ENCODING, &metadata)
                .map_err(err)?;
        }
        let mut view_channels = HashMap::new();
        for channel in view::VIEW_CHANNELS {
            let schema_text =
                serde_json::to_vec(&(channel.schema)()).expect("a JSON value serialises");
            let schema = writer
                .add_schema(channel.schema_name, JSON_SCHEMA_ENCODING, &schema_text)
                .map_err(err)?;
            let id = writer
                .add_channel(schema, channel.topic, JSON_ENCODING, &BTreeMap::new())
                .map_err(err)?;
            view_channels.insert(channel.topic, id);
        }
        Ok(McapRecorder {
            writer,
            path,
            period_ns: 1e9 / info.sample_rate_hz,
            view_every: decimation(info.sample_rate_hz, VIEW_RATE_HZ),
            raw_channels: PerTopic(raw),
            view_channels,
            sequences: HashMap::new(),
            episodes: EPISODES,
            latency: BTreeMap::new(),
            join: SampleJoin::new(DEFAULT_WINDOW),
            last_time_ns: 0,
            counts: McapCounts::default(),
            scratch: Vec::with_capacity(8 * 1024),
        })
    }

    /// The sample's time on the run's clock, ns: the log time of its messages.
    fn time_ns(&self, sample_index: u64) -> u64 {
        (sample_index as f64 * self.period_ns).round() as u64
    }

    fn write(
        &mut self,
        channel: u16,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), RecorderError> {
        let sequence = self.sequences.entry(channel).or_insert(0);
        *sequence = sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: *sequence,
            log_time,
            publish_time,
        };
        self.last_time_ns = self.last_time_ns.max(log_time);
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| mcap_error(&self.path, e))
    }

    fn write_view(
        &mut self,
        channel: ViewChannel,
        log_time: u64,
        value: &serde_json::Value,
    ) -> Result<(), RecorderError> {
        let id = self.view_channels[channel.topic];
        let bytes = serde_json::to_vec(value).expect("a JSON value serialises");
        self.write(id, log_time, log_time, &bytes)?;
        self.counts.view_messages += 1;
        Ok(())
    }

    /// Records `record`'s bytes on its raw channel, and what it shows on the viewable ones.
    pub fn record(&mut self, record: &Record) -> Result<(), RecorderError> {
        let kind = record.kind();
        let index = record.sample_index();
        let log_time = self.time_ns(index);
        let header = *record.header();
        let publish_time = if header.publish_time_ns > 0 {
            header.publish_time_ns
        } else {
            log_time
        };
        let mut bytes = std::mem::take(&mut self.scratch);
        bytes.clear();
        record.encode(&mut bytes);
        let written = self.write(self.raw_channels[kind], log_time, publish_time, &bytes);
        self.scratch = bytes;
        written?;
        self.counts.raw_messages += 1;

        let on_view = index.is_multiple_of(self.view_every) || record.is_end_of_run();
        match record {
            Record::Attitude(m) if on_view => {
                self.write_view(FRAMES_VIEW, log_time, &view::attitude_frames(m, log_time))?
            }
            Record::Truth(m) if on_view => {
                self.write_view(FRAMES_VIEW, log_time, &view::truth_frames(m, log_time))?
            }
            _ => {}
        }
        let row = match record {
            Record::Truth(m) => self.join.insert_truth(m),
            Record::Estimate(m) => self.join.insert_estimate(m),
            Record::Attitude(m) => self.join.insert_attitude(m),
            _ => None,
        };
        if let Some(row) = row
            && (row.sample_index.is_multiple_of(self.view_every) || row.end_of_run)
        {
            let t = self.time_ns(row.sample_index);
            self.write_view(ESTIMATE_VIEW, t, &view::estimate_view(&row, t))?;
        }
        self.follow_episodes(kind, index, record.flags(), log_time)?;
        if header.publish_time_ns > 0 && header.sample_time_ns > 0 {
            self.add_latency(
                kind,
                index,
                header.publish_time_ns.saturating_sub(header.sample_time_ns),
            )?;
        }
        Ok(())
    }

    /// A line on the log view.
    pub fn log(
        &mut self,
        sample_index: u64,
        level: u8,
        name: &str,
        message: &str,
    ) -> Result<(), RecorderError> {
        let t = self.time_ns(sample_index);
        self.write_view(LOG_VIEW, t, &view::log(t, level, name, message))
    }

    fn follow_episodes(
        &mut self,
        kind: TopicId,
        index: u64,
        bits: u32,
        t: u64,
    ) -> Result<(), RecorderError> {
        for i in 0..self.episodes.len() {
            let e = self.episodes[i];
            if e.topic != kind {
                continue;
            }
            match (e.since, bits & e.flag != 0) {
                (None, true) => {
                    self.episodes[i].since = Some(index);
                    let text = format!(
                        "sample {index} {} (and those after it, until a line says otherwise)",
                        e.what
                    );
                    self.write_view(LOG_VIEW, t, &view::log(t, level::WARNING, e.name, &text))?;
                }
                (Some(since), false) => {
                    self.episodes[i].since = None;
                    let text = format!(
                        "samples {since} to {} {} ({} samples); sample {index} is not",
                        index.saturating_sub(1),
                        e.what,
                        index - since
                    );
                    self.write_view(LOG_VIEW, t, &view::log(t, level::INFO, e.name, &text))?;
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn add_latency(
        &mut self,
        kind: TopicId,
        index: u64,
        latency_ns: u64,
    ) -> Result<(), RecorderError> {
        let second = self.time_ns(index) / 1_000_000_000;
        let per_topic = self.latency.entry(second).or_default();
        let histogram = per_topic[kind]
            .get_or_insert_with(|| Histogram::new(3).expect("3 significant figures"));
        histogram.saturating_record(latency_ns.div_ceil(1_000).max(1));
        // A second is complete once a sample two seconds later arrived (topics interleave
        // within milliseconds).
        while let Some((&first, _)) = self.latency.first_key_value() {
            if first + 2 > second {
                break;
            }
            self.flush_latency_second()?;
        }
        Ok(())
    }

    fn flush_latency_second(&mut self) -> Result<(), RecorderError> {
        let Some((second, per_topic)) = self.latency.pop_first() else {
            return Ok(());
        };
        let summaries: Vec<(&str, LatencySummary)> = TopicId::ALL
            .iter()
            .filter_map(|&t| {
                per_topic[t].as_ref().map(|h| {
                    (
                        t.name(),
                        LatencySummary {
                            count: h.len(),
                            p50_us: h.value_at_quantile(0.5) as f64,
                            p99_us: h.value_at_quantile(0.99) as f64,
                            max_us: h.max() as f64,
                        },
                    )
                })
            })
            .collect();
        let t = (second + 1) * 1_000_000_000;
        self.write_view(LATENCY_VIEW, t, &view::latency_view(second, t, &summaries))
    }

    /// What went in so far (bytes: as far as the file was written).
    pub fn counts(&self) -> McapCounts {
        self.counts
    }

    /// Closes open flag episodes and latency seconds, writes the summary section and
    /// flushes the file to the disk.
    pub fn finish(mut self) -> Result<McapCounts, RecorderError> {
        for i in 0..self.episodes.len() {
            if let Some(since) = self.episodes[i].since.take() {
                let e = self.episodes[i];
                let text = format!(
                    "samples from {since} {} until the end of the recording",
                    e.what
                );
                let t = self.last_time_ns;
                self.write_view(LOG_VIEW, t, &view::log(t, level::WARNING, e.name, &text))?;
            }
        }
        while !self.latency.is_empty() {
            self.flush_latency_second()?;
        }
        self.writer
            .finish()
            .map_err(|e| mcap_error(&self.path, e))?;
        let mut file = self
            .writer
            .into_inner()
            .0
            .into_inner()
            .map_err(|e| RecorderError::io("flushing", &self.path, e.into_error()))?;
        file.flush()
            .map_err(|e| RecorderError::io("flushing", &self.path, e))?;
        file.sync_all()
            .map_err(|e| RecorderError::io("syncing", &self.path, e))?;
        self.counts.bytes = file
            .metadata()
            .map_err(|e| RecorderError::io("reading the size of", &self.path, e))?
            .len();
        Ok(self.counts)
    }
}

impl std::fmt::Debug for McapRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapRecorder")
            .field("path", &self.path)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

/// The raw channel's topic name.
pub fn raw_topic(topic: TopicId) -> String {
    format!("/raw/{}", topic.name())
}
