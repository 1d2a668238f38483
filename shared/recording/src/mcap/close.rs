//! Closing a recording that was cut short: a recorder killed mid-run leaves `run.mcap` ending
//! inside a chunk whose length was never written (the writer fills it in when the chunk is
//! done), and readers that trust the file's structure (Python's `mcap`, the `mcap` CLI) stop
//! at it. [`close_cut_recording`] truncates the file after its last whole record and writes
//! the end an MCAP file must have: a Data End record, a Footer with no summary section
//! (`summary_start` 0, which the specification allows) and the closing magic. Every message
//! of the whole chunks is then readable by every reader; what the cut chunk held is lost, as
//! it was already.
//!
//! Only the records' frames are read (a byte for the opcode, eight for the length), with a
//! seek over each body: a recording of hours is closed without reading it.

use super::reader::{MAGIC, OP_DATA_END, OP_FOOTER};
use std::fs::{File, OpenOptions};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::Path;

/// What closing a cut recording did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClosedCut {
    /// The file's length as it was found.
    pub found_bytes: u64,
    /// Bytes kept: up to the end of its last whole record.
    pub kept_bytes: u64,
}

impl ClosedCut {
    /// The bytes of the cut record, dropped.
    pub fn dropped_bytes(&self) -> u64 {
        self.found_bytes - self.kept_bytes
    }
}

/// Closes the MCAP file at `path` if it was cut short; `Ok(None)` if it already ends with
/// its footer and magic. An error if it is no MCAP file or cannot be written.
pub fn close_cut_recording(path: &Path) -> io::Result<Option<ClosedCut>> {
    let mut file = OpenOptions::new().read(true).write(true).open(path)?;
    let found_bytes = file.metadata()?.len();
    let mut magic = [0u8; 8];
    if file.read_exact(&mut magic).is_err() || magic != MAGIC {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!(
                "{} is not an MCAP file (it does not begin with the MCAP magic)",
                path.display()
            ),
        ));
    }
    let (kept_bytes, data_ended) = match walk(&mut file, found_bytes)? {
        Walk::Complete => return Ok(None),
        Walk::Cut { at, data_ended } => (at, data_ended),
    };
    file.set_len(kept_bytes)?;
    file.seek(SeekFrom::Start(kept_bytes))?;
    let mut end = Vec::with_capacity(2 * 9 + 4 + 20 + MAGIC.len());
    if !data_ended {
        // Data End: its data section CRC, 0 ("not computed").
        end.push(OP_DATA_END);
        end.extend_from_slice(&4u64.to_le_bytes());
        end.extend_from_slice(&0u32.to_le_bytes());
    }
    // Footer: summary_start 0 and summary_offset_start 0 (no summary section), summary CRC 0.
    end.push(OP_FOOTER);
    end.extend_from_slice(&20u64.to_le_bytes());
    end.extend_from_slice(&0u64.to_le_bytes());
    end.extend_from_slice(&0u64.to_le_bytes());
    end.extend_from_slice(&0u32.to_le_bytes());
    end.extend_from_slice(&MAGIC);
    file.write_all(&end)?;
    file.sync_all()?;
    Ok(Some(ClosedCut {
        found_bytes,
        kept_bytes,
    }))
}

enum Walk {
    /// The footer and the closing magic are there.
    Complete,
    /// The last whole record ends at `at`; whether a Data End record was among them (the
    /// file was cut inside its summary section).
    Cut { at: u64, data_ended: bool },
}

fn walk(file: &mut File, len: u64) -> io::Result<Walk> {
    let mut at = MAGIC.len() as u64;
    let mut data_ended = false;
    let mut frame = [0u8; 9];
    loop {
        if at + 9 > len {
            return Ok(Walk::Cut { at, data_ended });
        }
        file.seek(SeekFrom::Start(at))?;
        file.read_exact(&mut frame)?;
        let op = frame[0];
        let body = u64::from_le_bytes(frame[1..].try_into().expect("8 bytes"));
        let Some(end) = (at + 9).checked_add(body).filter(|&end| end <= len) else {
            return Ok(Walk::Cut { at, data_ended });
        };
        if op == OP_FOOTER {
            let mut tail = [0u8; 8];
            file.seek(SeekFrom::Start(end))?;
            let closed = end + 8 <= len && file.read_exact(&mut tail).is_ok() && tail == MAGIC;
            return Ok(if closed {
                Walk::Complete
            } else {
                Walk::Cut { at, data_ended }
            });
        }
        data_ended |= op == OP_DATA_END;
        at = end;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcap::{McapRecorder, RecordingInfo, read_recording};
    use crate::record::Record;
    use dimu_runtime::messages::SensorSampleMsg;

    /// A complete recording of `n` sensor samples, and the offset of its last chunk.
    fn recording(path: &Path, n: u64) -> Vec<u8> {
        let info = RecordingInfo::new("test", &dimu_core::scenario::Scenario::default());
        let mut rec = McapRecorder::create(path, &info).unwrap();
        for i in 0..n {
            rec.record(&Record::from(SensorSampleMsg {
                sample_index: i,
                ..Default::default()
            }))
            .unwrap();
        }
        rec.finish().unwrap();
        std::fs::read(path).unwrap()
    }

    /// The top-level records' (offset, opcode).
    fn records(bytes: &[u8]) -> Vec<(usize, u8)> {
        let mut at = 8;
        let mut out = Vec::new();
        while at + 9 <= bytes.len() {
            let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
            out.push((at, bytes[at]));
            at += 9 + len;
        }
        out
    }

    #[test]
    fn a_recording_cut_inside_a_chunk_is_closed_after_its_last_whole_chunk() {
        let dir = std::env::temp_dir().join(format!("dimu-mcap-close-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.mcap");
        let whole = recording(&path, 20_000);
        assert_eq!(close_cut_recording(&path).unwrap(), None, "already closed");
        const OP_CHUNK: u8 = 0x06;
        let chunks: Vec<usize> = records(&whole)
            .into_iter()
            .filter(|&(_, op)| op == OP_CHUNK)
            .map(|(at, _)| at)
            .collect();
        assert!(chunks.len() >= 3, "{} chunks", chunks.len());
        // As a killed writer leaves it: the last chunk begun, its length not yet written.
        let last = chunks[chunks.len() - 1];
        let mut cut = whole[..last + 5000].to_vec();
        cut[last + 1..last + 9].copy_from_slice(&u64::MAX.to_le_bytes());
        std::fs::write(&path, &cut).unwrap();
        let before = read_recording(&path).unwrap();
        assert!(before.damage.is_some());

        let closed = close_cut_recording(&path).unwrap().expect("it was cut");
        assert_eq!(closed.kept_bytes, last as u64);
        assert_eq!(closed.found_bytes, cut.len() as u64);
        let after = read_recording(&path).unwrap();
        assert!(after.damage.is_none(), "{:?}", after.damage);
        assert_eq!(after.records.len(), before.records.len());
        assert!(!after.records.is_empty());
        // The strict reader of the `mcap` crate (closing magic required) reads it to its end.
        let bytes = std::fs::read(&path).unwrap();
        let strict: Vec<_> = mcap::MessageStream::new(&bytes).unwrap().collect();
        assert!(strict.iter().all(Result::is_ok));
        assert_eq!(close_cut_recording(&path).unwrap(), None, "closed once");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn what_is_no_mcap_file_is_refused() {
        let path = std::env::temp_dir().join(format!("dimu-mcap-close-{}.txt", std::process::id()));
        std::fs::write(&path, "not a recording").unwrap();
        let err = close_cut_recording(&path).unwrap_err();
        assert!(err.to_string().contains("not an MCAP file"), "{err}");
        assert_eq!(std::fs::read(&path).unwrap(), b"not a recording");
        std::fs::remove_file(&path).unwrap();
    }
}
