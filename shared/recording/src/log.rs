//! The recorder's binary log: every message of every recorded topic, in order of arrival.
//!
//! Layout (all integers little-endian):
//!
//! ```text
//! file header
//!   magic        8 bytes   "DIMU-LOG"
//!   version      u32       FORMAT_VERSION
//!   table_len    u32       bytes of the type table
//!   type table   count u16, then per kind:
//!                  code u8, size u32, name_len u8, name (UTF-8), topic_len u8, topic (UTF-8)
//!   crc          u32       CRC-32 of everything above
//! records, until the end of the file
//!   kind         u8        a code declared in the type table (see TopicId)
//!   length       u32       payload bytes, equal to the declared size of the kind
//!   payload      length bytes, the message's #[repr(C)] image (see the codec module)
//!   crc          u32       CRC-32 of kind, length and payload
//! ```
//!
//! The type table names each kind's iceoryx2 type (`dimu_estimate_v1`, ...) and size, so a
//! reader from another build refuses a log whose layouts it does not share instead of
//! misreading it. [`LogReader`] never panics on damaged input: it yields every record up to the
//! damage, then one [`LogError`] naming the file, the byte offset and the problem.

use super::crc::{Crc32, crc32};
use super::record::LogMessage;
use super::record::{PerTopic, Record};
use dimu_runtime::graph::TopicId;
use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::{self, BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The first eight bytes of every log.
pub const MAGIC: [u8; 8] = *b"DIMU-LOG";
/// The layout described in the module documentation.
pub const FORMAT_VERSION: u32 = 1;
/// Magic, version and table length.
const FIXED_HEADER_LEN: usize = 16;
/// A type table larger than this is damage, not data (six entries take about 200 bytes).
const MAX_TABLE_LEN: u32 = 64 * 1024;
/// Kind byte and length before the payload.
const RECORD_PREFIX_LEN: usize = 5;
const CRC_LEN: usize = 4;

/// One entry of the file header's type table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogType {
    pub kind: TopicId,
    /// The iceoryx2 type name, e.g. `dimu_estimate_v1`.
    pub type_name: String,
    /// Payload bytes of one record.
    pub size: u32,
    pub topic: String,
}

/// What a log's file header declares.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogHeader {
    pub version: u32,
    pub types: Vec<LogType>,
}

impl LogHeader {
    /// The header this build writes: every [`TopicId`].
    pub fn current() -> LogHeader {
        LogHeader {
            version: FORMAT_VERSION,
            types: TopicId::ALL
                .into_iter()
                .map(|kind| LogType {
                    kind,
                    type_name: kind.type_name().to_owned(),
                    size: kind.size() as u32,
                    topic: kind.name().to_owned(),
                })
                .collect(),
        }
    }

    fn encode(&self) -> Vec<u8> {
        let mut table = Vec::new();
        table.extend_from_slice(&(self.types.len() as u16).to_le_bytes());
        for t in &self.types {
            table.push(t.kind.record_code());
            table.extend_from_slice(&t.size.to_le_bytes());
            for text in [&t.type_name, &t.topic] {
                table.push(text.len() as u8);
                table.extend_from_slice(text.as_bytes());
            }
        }
        let mut out = Vec::with_capacity(FIXED_HEADER_LEN + table.len() + CRC_LEN);
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&self.version.to_le_bytes());
        out.extend_from_slice(&(table.len() as u32).to_le_bytes());
        out.extend_from_slice(&table);
        let crc = crc32(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }
}

/// What is wrong with a log, or which I/O call failed.
#[derive(Debug)]
pub enum LogProblem {
    Io {
        action: &'static str,
        error: io::Error,
    },
    /// The file does not start with [`MAGIC`].
    BadMagic {
        found: Vec<u8>,
    },
    UnknownVersion {
        found: u32,
    },
    /// The file ends inside its header.
    TruncatedHeader {
        needed: u64,
        available: u64,
    },
    /// The type table is malformed.
    BadHeader(String),
    /// The header declares a kind with another type than this build's.
    TypeMismatch {
        kind: TopicId,
        found: String,
        found_size: u32,
        expected: &'static str,
        expected_size: usize,
    },
    /// A record (or the header's table) declares a kind code this build does not know.
    UnknownKind {
        code: u8,
    },
    /// A record's length field disagrees with its kind's size.
    LengthMismatch {
        kind: TopicId,
        found: u32,
        expected: usize,
    },
    /// The file ends inside a record.
    TruncatedRecord {
        kind: TopicId,
        needed: u64,
        available: u64,
    },
    ChecksumMismatch {
        what: &'static str,
        stored: u32,
        computed: u32,
    },
}

impl fmt::Display for LogProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LogProblem::Io { action, error } => write!(f, "{action} failed: {error}"),
            LogProblem::BadMagic { found } => write!(
                f,
                "bad magic: not a recorder log (starts with {found:02x?}, expected {:?})",
                "DIMU-LOG"
            ),
            LogProblem::UnknownVersion { found } => write!(
                f,
                "unknown format version {found} (this build reads version {FORMAT_VERSION})"
            ),
            LogProblem::TruncatedHeader { needed, available } => {
                write!(
                    f,
                    "truncated file header: it needs {needed} bytes, the file has {available}"
                )
            }
            LogProblem::BadHeader(reason) => write!(f, "bad file header: {reason}"),
            LogProblem::TypeMismatch {
                kind,
                found,
                found_size,
                expected,
                expected_size,
            } => write!(
                f,
                "type mismatch: kind {} ({}) holds `{found}` of {found_size} bytes, this build reads `{expected}` of {expected_size} bytes",
                kind.record_code(),
                kind.name()
            ),
            LogProblem::UnknownKind { code } => write!(f, "unknown record kind {code}"),
            LogProblem::LengthMismatch {
                kind,
                found,
                expected,
            } => {
                write!(
                    f,
                    "bad record length: a {} record claims {found} bytes, the type has {expected}",
                    kind.name()
                )
            }
            LogProblem::TruncatedRecord {
                kind,
                needed,
                available,
            } => {
                write!(
                    f,
                    "truncated record: the {} record needs {needed} bytes, only {available} are left",
                    kind.name()
                )
            }
            LogProblem::ChecksumMismatch {
                what,
                stored,
                computed,
            } => {
                write!(
                    f,
                    "checksum mismatch in the {what}: stored {stored:#010x}, computed {computed:#010x}"
                )
            }
        }
    }
}

/// A log problem with where it is: the file and the byte offset (of the record or header field
/// at fault).
#[derive(Debug, thiserror::Error)]
#[error("{}: at byte {offset}: {problem}", path.display())]
pub struct LogError {
    pub path: PathBuf,
    pub offset: u64,
    pub problem: LogProblem,
}

fn io_error(path: &Path, offset: u64, action: &'static str, error: io::Error) -> LogError {
    LogError {
        path: path.to_owned(),
        offset,
        problem: LogProblem::Io { action, error },
    }
}

/// Appends records to a log. Buffered: call [`flush`](Self::flush) (or
/// [`into_inner`](Self::into_inner)) to push them out; dropping a file-backed writer flushes
/// too, but without reporting errors.
#[derive(Debug)]
pub struct LogWriter<W: Write = BufWriter<File>> {
    out: W,
    path: PathBuf,
    offset: u64,
    records: u64,
    scratch: Vec<u8>,
}

/// A log opened by [`LogWriter::append`].
#[derive(Debug)]
pub struct Appended {
    pub writer: LogWriter,
    /// Intact records already in the file.
    pub existing_records: u64,
    /// The damage after the last intact record, cut off before appending.
    pub discarded: Option<LogError>,
}

impl LogWriter {
    /// Creates (or truncates) the log at `path` and writes its header.
    pub fn create(path: impl AsRef<Path>) -> Result<LogWriter, LogError> {
        let path = path.as_ref();
        let file = File::create(path).map_err(|e| io_error(path, 0, "create", e))?;
        LogWriter::new(
            BufWriter::with_capacity(super::WRITE_CHUNK_BYTES, file),
            path,
        )
    }

    /// Opens the log at `path` to add records after the existing ones (creating it if it is
    /// missing or empty). A damaged tail (a record cut by a crash) is removed first; a file
    /// with another header (not a log, another version or other types) is refused.
    pub fn append(path: impl AsRef<Path>) -> Result<Appended, LogError> {
        let path = path.as_ref();
        let length = match std::fs::metadata(path) {
            Ok(m) => m.len(),
            Err(e) if e.kind() == io::ErrorKind::NotFound => 0,
            Err(e) => return Err(io_error(path, 0, "inspect", e)),
        };
        if length == 0 {
            return Ok(Appended {
                writer: LogWriter::create(path)?,
                existing_records: 0,
                discarded: None,
            });
        }
        let mut reader = LogReader::open(path)?;
        if reader.header() != &LogHeader::current() {
            return Err(LogError {
                path: path.to_owned(),
                offset: 0,
                problem: LogProblem::BadHeader(
                    "its type table differs from this build's; append to a new log".into(),
                ),
            });
        }
        let mut existing_records = 0;
        let mut discarded = None;
        for record in reader.by_ref() {
            match record {
                Ok(_) => existing_records += 1,
                Err(e) if matches!(e.problem, LogProblem::Io { .. }) => return Err(e),
                Err(e) => discarded = Some(e),
            }
        }
        let end = reader.offset();
        let mut file = OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| io_error(path, 0, "open", e))?;
        file.set_len(end)
            .map_err(|e| io_error(path, end, "truncate", e))?;
        file.seek(SeekFrom::Start(end))
            .map_err(|e| io_error(path, end, "seek", e))?;
        let writer = LogWriter {
            out: BufWriter::with_capacity(super::WRITE_CHUNK_BYTES, file),
            path: path.to_owned(),
            offset: end,
            records: 0,
            scratch: Vec::new(),
        };
        Ok(Appended {
            writer,
            existing_records,
            discarded,
        })
    }

    /// Flushes and asks the OS to put the data on disk.
    pub fn sync(&mut self) -> Result<(), LogError> {
        self.flush()?;
        self.out
            .get_ref()
            .sync_data()
            .map_err(|e| io_error(&self.path, self.offset, "sync", e))
    }
}

impl<W: Write> LogWriter<W> {
    /// Writes the file header to `out`; `name` is the path errors report.
    pub fn new(mut out: W, name: impl Into<PathBuf>) -> Result<LogWriter<W>, LogError> {
        let path = name.into();
        let header = LogHeader::current().encode();
        out.write_all(&header)
            .map_err(|e| io_error(&path, 0, "write", e))?;
        Ok(LogWriter {
            out,
            path,
            offset: header.len() as u64,
            records: 0,
            scratch: Vec::with_capacity(8192),
        })
    }

    /// Appends one record.
    pub fn write(&mut self, record: &Record) -> Result<(), LogError> {
        self.write_encoded(record.kind(), |out| record.encode(out))
    }

    /// Appends one message without wrapping it in a [`Record`] first.
    pub fn write_message<M: LogMessage>(&mut self, message: &M) -> Result<(), LogError> {
        self.write_encoded(M::KIND, |out| message.encode(out))
    }

    fn write_encoded(
        &mut self,
        kind: TopicId,
        encode: impl FnOnce(&mut Vec<u8>),
    ) -> Result<(), LogError> {
        let buf = &mut self.scratch;
        buf.clear();
        buf.push(kind.record_code());
        buf.extend_from_slice(&[0; 4]);
        encode(buf);
        let length = (buf.len() - RECORD_PREFIX_LEN) as u32;
        buf[1..RECORD_PREFIX_LEN].copy_from_slice(&length.to_le_bytes());
        let crc = crc32(buf);
        buf.extend_from_slice(&crc.to_le_bytes());
        self.out
            .write_all(buf)
            .map_err(|e| io_error(&self.path, self.offset, "write", e))?;
        self.offset += buf.len() as u64;
        self.records += 1;
        Ok(())
    }

    pub fn flush(&mut self) -> Result<(), LogError> {
        self.out
            .flush()
            .map_err(|e| io_error(&self.path, self.offset, "flush", e))
    }

    /// Bytes of the log so far, header included (buffered ones too).
    pub fn bytes_written(&self) -> u64 {
        self.offset
    }

    /// Records written by this writer.
    pub fn records_written(&self) -> u64 {
        self.records
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes and returns the output.
    pub fn into_inner(mut self) -> Result<W, LogError> {
        self.flush()?;
        Ok(self.out)
    }
}

/// Reads a log's records in order. Yields `Ok` records up to the first problem, then that
/// problem as one `Err`, then nothing.
#[derive(Debug)]
pub struct LogReader<R: Read = BufReader<File>> {
    input: R,
    path: PathBuf,
    header: LogHeader,
    declared: PerTopic<bool>,
    offset: u64,
    done: bool,
    buf: Vec<u8>,
}

impl LogReader {
    /// Opens the log at `path` and reads its header.
    pub fn open(path: impl AsRef<Path>) -> Result<LogReader, LogError> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|e| io_error(path, 0, "open", e))?;
        LogReader::new(BufReader::with_capacity(1 << 16, file), path)
    }
}

impl<R: Read> LogReader<R> {
    /// Reads the file header from `input`; `name` is the path errors report.
    pub fn new(mut input: R, name: impl Into<PathBuf>) -> Result<LogReader<R>, LogError> {
        let path = name.into();
        let fail = |offset: u64, problem: LogProblem| LogError {
            path: path.clone(),
            offset,
            problem,
        };
        let read = |input: &mut R, buf: &mut [u8], at: u64| {
            read_full(input, buf).map_err(|e| io_error(&path, at, "read", e))
        };

        let mut fixed = [0u8; FIXED_HEADER_LEN];
        let n = read(&mut input, &mut fixed, 0)?;
        let truncated = |available: usize| LogProblem::TruncatedHeader {
            needed: FIXED_HEADER_LEN as u64,
            available: available as u64,
        };
        let magic_len = n.min(MAGIC.len());
        if fixed[..magic_len] != MAGIC[..magic_len] {
            return Err(fail(
                0,
                LogProblem::BadMagic {
                    found: fixed[..magic_len].to_vec(),
                },
            ));
        }
        if n < MAGIC.len() + 4 {
            return Err(fail(0, truncated(n)));
        }
        let version = u32::from_le_bytes([fixed[8], fixed[9], fixed[10], fixed[11]]);
        if version != FORMAT_VERSION {
            return Err(fail(8, LogProblem::UnknownVersion { found: version }));
        }
        if n < FIXED_HEADER_LEN {
            return Err(fail(0, truncated(n)));
        }
        let table_len = u32::from_le_bytes([fixed[12], fixed[13], fixed[14], fixed[15]]);
        if table_len > MAX_TABLE_LEN {
            return Err(fail(
                12,
                LogProblem::BadHeader(format!(
                    "a type table of {table_len} bytes (at most {MAX_TABLE_LEN})"
                )),
            ));
        }
        let mut rest = vec![0u8; table_len as usize + CRC_LEN];
        let m = read(&mut input, &mut rest, FIXED_HEADER_LEN as u64)?;
        let header_len = (FIXED_HEADER_LEN + rest.len()) as u64;
        if m < rest.len() {
            return Err(fail(
                0,
                LogProblem::TruncatedHeader {
                    needed: header_len,
                    available: (FIXED_HEADER_LEN + m) as u64,
                },
            ));
        }
        let (table, stored) = rest.split_at(table_len as usize);
        let stored = u32::from_le_bytes([stored[0], stored[1], stored[2], stored[3]]);
        let mut crc = Crc32::new();
        crc.update(&fixed);
        crc.update(table);
        if crc.value() != stored {
            return Err(fail(
                0,
                LogProblem::ChecksumMismatch {
                    what: "file header",
                    stored,
                    computed: crc.value(),
                },
            ));
        }
        let types = parse_table(table).map_err(|p| fail(FIXED_HEADER_LEN as u64, p))?;
        let mut declared = PerTopic::<bool>::default();
        for t in &types {
            declared[t.kind] = true;
        }
        Ok(LogReader {
            input,
            path,
            header: LogHeader { version, types },
            declared,
            offset: header_len,
            done: false,
            buf: Vec::new(),
        })
    }

    pub fn header(&self) -> &LogHeader {
        &self.header
    }

    /// Bytes consumed so far: the end of the last intact record (or of the header).
    pub fn offset(&self) -> u64 {
        self.offset
    }

    fn next_record(&mut self) -> Result<Option<Record>, LogError> {
        let start = self.offset;
        let fail = |problem: LogProblem| LogError {
            path: self.path.clone(),
            offset: start,
            problem,
        };
        let mut prefix = [0u8; RECORD_PREFIX_LEN];
        let n = read_full(&mut self.input, &mut prefix)
            .map_err(|e| io_error(&self.path, start, "read", e))?;
        if n == 0 {
            return Ok(None);
        }
        let code = prefix[0];
        let Some(kind) = TopicId::from_record_code(code).filter(|k| self.declared[*k]) else {
            return Err(fail(LogProblem::UnknownKind { code }));
        };
        let expected = kind.size();
        let needed = (RECORD_PREFIX_LEN + expected + CRC_LEN) as u64;
        if n < RECORD_PREFIX_LEN {
            return Err(fail(LogProblem::TruncatedRecord {
                kind,
                needed,
                available: n as u64,
            }));
        }
        let length = u32::from_le_bytes([prefix[1], prefix[2], prefix[3], prefix[4]]);
        if length as usize != expected {
            return Err(fail(LogProblem::LengthMismatch {
                kind,
                found: length,
                expected,
            }));
        }
        self.buf.resize(expected + CRC_LEN, 0);
        let m = read_full(&mut self.input, &mut self.buf)
            .map_err(|e| io_error(&self.path, start, "read", e))?;
        if m < self.buf.len() {
            return Err(fail(LogProblem::TruncatedRecord {
                kind,
                needed,
                available: (RECORD_PREFIX_LEN + m) as u64,
            }));
        }
        let (payload, stored) = self.buf.split_at(expected);
        let stored = u32::from_le_bytes([stored[0], stored[1], stored[2], stored[3]]);
        let mut crc = Crc32::new();
        crc.update(&prefix);
        crc.update(payload);
        if crc.value() != stored {
            return Err(fail(LogProblem::ChecksumMismatch {
                what: "record",
                stored,
                computed: crc.value(),
            }));
        }
        let record = Record::decode(kind, payload).ok_or_else(|| {
            fail(LogProblem::LengthMismatch {
                kind,
                found: length,
                expected,
            })
        })?;
        self.offset += needed;
        Ok(Some(record))
    }
}

impl<R: Read> Iterator for LogReader<R> {
    type Item = Result<Record, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let item = self.next_record().transpose();
        if !matches!(item, Some(Ok(_))) {
            self.done = true;
        }
        item
    }
}

/// Everything a log holds: the records up to the first problem, and that problem.
#[derive(Debug)]
pub struct LogContents {
    /// `None` if the header itself could not be read.
    pub header: Option<LogHeader>,
    pub records: Vec<Record>,
    pub error: Option<LogError>,
}

/// Reads the whole log at `path` into memory (use [`LogReader`] to stream a large one).
pub fn read_log(path: impl AsRef<Path>) -> LogContents {
    contents_of(LogReader::open(path))
}

/// [`read_log`] from any reader; `name` is the path errors report.
pub fn read_log_from<R: Read>(input: R, name: impl Into<PathBuf>) -> LogContents {
    contents_of(LogReader::new(input, name))
}

fn contents_of<R: Read>(reader: Result<LogReader<R>, LogError>) -> LogContents {
    let mut reader = match reader {
        Ok(r) => r,
        Err(e) => {
            return LogContents {
                header: None,
                records: Vec::new(),
                error: Some(e),
            };
        }
    };
    let mut records = Vec::new();
    let mut error = None;
    for item in reader.by_ref() {
        match item {
            Ok(r) => records.push(r),
            Err(e) => error = Some(e),
        }
    }
    LogContents {
        header: Some(reader.header),
        records,
        error,
    }
}

/// Fills `buf` as far as the input goes; returns the bytes read (less than `buf.len()` only at
/// the end of the input).
fn read_full(input: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match input.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(k) => filled += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

/// Parses and checks the type table: every kind known, with this build's type and size, and
/// declared once.
fn parse_table(table: &[u8]) -> Result<Vec<LogType>, LogProblem> {
    let bad = |what: &str| LogProblem::BadHeader(what.to_owned());
    let mut input = table;
    let count = take_u16(&mut input).ok_or_else(|| bad("the type table has no entry count"))?;
    let mut types = Vec::new();
    let mut seen = PerTopic::<bool>::default();
    for _ in 0..count {
        let entry = (|| {
            let code = take_u8(&mut input)?;
            let size = take_u32(&mut input)?;
            let name = take_text(&mut input)?;
            let topic = take_text(&mut input)?;
            Some((code, size, name, topic))
        })();
        let (code, size, name, topic) =
            entry.ok_or_else(|| bad("a type table entry is cut short or not UTF-8"))?;
        let kind = TopicId::from_record_code(code).ok_or(LogProblem::UnknownKind { code })?;
        if name != kind.type_name() || size as usize != kind.size() {
            return Err(LogProblem::TypeMismatch {
                kind,
                found: name,
                found_size: size,
                expected: kind.type_name(),
                expected_size: kind.size(),
            });
        }
        if std::mem::replace(&mut seen[kind], true) {
            return Err(LogProblem::BadHeader(format!(
                "kind {code} is declared twice"
            )));
        }
        types.push(LogType {
            kind,
            type_name: name,
            size,
            topic,
        });
    }
    if !input.is_empty() {
        return Err(bad("bytes after the last type table entry"));
    }
    Ok(types)
}

fn take_u8(input: &mut &[u8]) -> Option<u8> {
    let (&b, rest) = input.split_first()?;
    *input = rest;
    Some(b)
}

fn take_u16(input: &mut &[u8]) -> Option<u16> {
    let (head, rest) = input.split_first_chunk::<2>()?;
    *input = rest;
    Some(u16::from_le_bytes(*head))
}

fn take_u32(input: &mut &[u8]) -> Option<u32> {
    let (head, rest) = input.split_first_chunk::<4>()?;
    *input = rest;
    Some(u32::from_le_bytes(*head))
}

fn take_text(input: &mut &[u8]) -> Option<String> {
    let len = take_u8(input)? as usize;
    if input.len() < len {
        return None;
    }
    let (text, rest) = input.split_at(len);
    *input = rest;
    String::from_utf8(text.to_vec()).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_runtime::messages::{AttitudeMsg, EstimateMsg};

    #[test]
    fn header_round_trips_and_lists_every_kind() {
        let mut w = LogWriter::new(Vec::new(), "mem.log").unwrap();
        w.write_message(&AttitudeMsg {
            sample_index: 5,
            ..Default::default()
        })
        .unwrap();
        w.write(&Record::from(EstimateMsg::default())).unwrap();
        let bytes = w.into_inner().unwrap();
        let contents = read_log_from(bytes.as_slice(), "mem.log");
        assert!(contents.error.is_none(), "{:?}", contents.error);
        assert_eq!(contents.header.unwrap(), LogHeader::current());
        assert_eq!(contents.records.len(), 2);
        assert_eq!(contents.records[0].sample_index(), 5);
    }

    #[test]
    fn errors_name_file_offset_and_problem() {
        let e = read_log_from(&b"NOTALOG!xxxxxxxxxxxx"[..], "/runs/r1/recorder_log.bin")
            .error
            .unwrap();
        let text = e.to_string();
        assert!(
            text.starts_with("/runs/r1/recorder_log.bin: at byte 0: bad magic"),
            "{text}"
        );
    }
}
