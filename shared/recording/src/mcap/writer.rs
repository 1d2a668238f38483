//! [`McapRecorder`]: one run into one MCAP file, fed one record at a time by the recorder's
//! writer thread (or by the offline `simulate`).
//!
//! Every message goes to its topic's raw channel as its exact `#[repr(C)]` bytes (what
//! replay reads back); truth, estimate and attitude joined by sample, attitudes, flag episodes and per-second latencies go
//! to the viewable JSON channels of [`super::view`], decimated to [`VIEW_RATE_HZ`], as the
//! [`ViewStream`] makes them (the live view sends the same stream to Foxglove).

use super::layout::{LAYOUT_SCHEMA_ENCODING, RAW_MESSAGE_ENCODING, raw_schema_json};
use super::stream::{RECORDING_ORDER_HORIZON, ViewMessage, ViewStream};
use super::view::{self, JSON_ENCODING, JSON_SCHEMA_ENCODING, VIEW_RATE_HZ};
use super::{RUN_METADATA, RecordingInfo};
use crate::WRITE_CHUNK_BYTES;
use crate::csv::decimation;
use crate::error::RecorderError;
use crate::record::{PerTopic, Record};
use dimu_runtime::graph::TopicId;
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
    /// View messages that came later than the order horizon: written with their channel's
    /// last log time, so that log time never goes back within a channel.
    #[serde(default)]
    pub view_restamped: u64,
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

/// One run's MCAP file.
pub struct McapRecorder {
    writer: mcap::Writer<SlicedFile>,
    path: PathBuf,
    raw_channels: PerTopic<u16>,
    view_channels: HashMap<&'static str, u16>,
    sequences: HashMap<u16, u32>,
    views: ViewStream,
    /// The view messages of the record in hand (kept for its capacity).
    pending: Vec<ViewMessage>,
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
            raw_channels: PerTopic(raw),
            view_channels,
            sequences: HashMap::new(),
            views: ViewStream::new(
                info.sample_rate_hz,
                decimation(info.sample_rate_hz, VIEW_RATE_HZ),
                RECORDING_ORDER_HORIZON,
            ),
            pending: Vec::new(),
            counts: McapCounts::default(),
            scratch: Vec::with_capacity(8 * 1024),
        })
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
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| mcap_error(&self.path, e))
    }

    /// Writes the view messages in `pending` (and empties it).
    fn write_pending(&mut self) -> Result<(), RecorderError> {
        let mut pending = std::mem::take(&mut self.pending);
        let mut written = Ok(());
        for m in pending.drain(..) {
            let id = self.view_channels[m.channel.topic];
            let bytes = serde_json::to_vec(&m.value).expect("a JSON value serialises");
            written = self.write(id, m.log_time_ns, m.log_time_ns, &bytes);
            if written.is_err() {
                break;
            }
            self.counts.view_messages += 1;
        }
        pending.clear();
        self.pending = pending;
        written
    }

    /// Records `record`'s bytes on its raw channel, and what it shows on the viewable ones.
    pub fn record(&mut self, record: &Record) -> Result<(), RecorderError> {
        let kind = record.kind();
        let log_time = self.views.time_ns(record.sample_index());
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
        self.views.record(record.view(), &mut self.pending);
        self.write_pending()
    }

    /// What went in so far (bytes: as far as the file was written).
    pub fn counts(&self) -> McapCounts {
        McapCounts {
            view_restamped: self.views.restamped(),
            ..self.counts
        }
    }

    /// Closes open flag episodes and latency seconds, writes the summary section and
    /// flushes the file to the disk.
    pub fn finish(mut self) -> Result<McapCounts, RecorderError> {
        self.views.finish(&mut self.pending);
        self.write_pending()?;
        self.counts.view_restamped = self.views.restamped();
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
