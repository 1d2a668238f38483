//! One process's times for one sample, and the file they are written to at the end of a
//! run: blocks of `DIMUHOP3`, a little-endian u64 count and that many records of
//! [`HopRecord::FIELDS`] little-endian u64 each; a restarted process appends a block.

use std::fs::{File, OpenOptions};
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::Path;

const MAGIC: &[u8; 8] = b"DIMUHOP3";

/// `core` of a process that is not pinned.
pub const NO_CORE: u64 = u64::MAX;

/// One process's times for one sample (monotonic ns), and what the scheduler did to it
/// since the previous sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HopRecord {
    pub sample_index: u64,
    /// The sample's instant (what its end to end is measured from).
    pub sample_time_ns: u64,
    /// When the sample was due here: the source's deadline, else its input's publish.
    pub due_ns: u64,
    /// The wake-up that led to taking the sample (several samples taken in one wake-up share
    /// it).
    pub wake_ns: u64,
    pub receive_ns: u64,
    /// The start of the work (the source: once its command is in or waited out).
    pub work_start_ns: u64,
    pub work_end_ns: u64,
    pub publish_ns: u64,
    /// Run delay since the previous sample, ns.
    pub run_delay_ns: u64,
    /// Time on a CPU since the previous sample, ns.
    pub on_cpu_ns: u64,
    /// Involuntary context switches since the previous sample.
    pub involuntary_switches: u64,
    /// The core it is pinned to, or [`NO_CORE`].
    pub core: u64,
    /// 1 where this hop's end-to-end missed its deadline.
    pub missed: u64,
}

impl HopRecord {
    /// u64 fields per record in the file.
    pub const FIELDS: usize = 13;

    fn to_words(self) -> [u64; Self::FIELDS] {
        [
            self.sample_index,
            self.sample_time_ns,
            self.due_ns,
            self.wake_ns,
            self.receive_ns,
            self.work_start_ns,
            self.work_end_ns,
            self.publish_ns,
            self.run_delay_ns,
            self.on_cpu_ns,
            self.involuntary_switches,
            self.core,
            self.missed,
        ]
    }

    fn from_words(w: [u64; Self::FIELDS]) -> HopRecord {
        HopRecord {
            sample_index: w[0],
            sample_time_ns: w[1],
            due_ns: w[2],
            wake_ns: w[3],
            receive_ns: w[4],
            work_start_ns: w[5],
            work_end_ns: w[6],
            publish_ns: w[7],
            run_delay_ns: w[8],
            on_cpu_ns: w[9],
            involuntary_switches: w[10],
            core: w[11],
            missed: w[12],
        }
    }

    /// The pinned core, if any.
    pub fn core(&self) -> Option<usize> {
        (self.core != NO_CORE).then(|| usize::try_from(self.core).ok())?
    }
}

/// Appends one block of `records` to `path`.
pub fn write_records(path: &Path, records: &[HopRecord]) -> io::Result<()> {
    let file = OpenOptions::new().create(true).append(true).open(path)?;
    let mut w = BufWriter::new(file);
    w.write_all(MAGIC)?;
    w.write_all(&(records.len() as u64).to_le_bytes())?;
    for r in records {
        for word in r.to_words() {
            w.write_all(&word.to_le_bytes())?;
        }
    }
    w.flush()
}

/// Every record of every block of `path`, in file order. A malformed file is an error
/// naming the file and the byte offset.
pub fn read_records(path: &Path) -> io::Result<Vec<HopRecord>> {
    let bad = |offset: u64, what: &str| {
        io::Error::new(
            io::ErrorKind::InvalidData,
            format!("{}: byte {offset}: {what}", path.display()),
        )
    };
    let mut r = BufReader::new(File::open(path)?);
    let mut out = Vec::new();
    let mut offset = 0_u64;
    loop {
        let mut magic = [0_u8; 8];
        match r.read_exact(&mut magic) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => return Ok(out),
            Err(e) => return Err(e),
        }
        if &magic != MAGIC {
            return Err(bad(offset, "not a hop-record block (no DIMUHOP3)"));
        }
        let count = read_word(&mut r).map_err(|_| bad(offset + 8, "block cut short"))?;
        offset += 16;
        for _ in 0..count {
            let mut w = [0_u64; HopRecord::FIELDS];
            for word in &mut w {
                *word = read_word(&mut r).map_err(|_| bad(offset, "record cut short"))?;
            }
            offset += 8 * HopRecord::FIELDS as u64;
            out.push(HopRecord::from_words(w));
        }
    }
}

fn read_word(r: &mut impl Read) -> io::Result<u64> {
    let mut b = [0_u8; 8];
    r.read_exact(&mut b)?;
    Ok(u64::from_le_bytes(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_append_and_read_back() {
        let dir = std::env::temp_dir().join(format!("dimu-hop-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("filter.bin");
        let _ = std::fs::remove_file(&path);
        let a = HopRecord {
            sample_index: 7,
            due_ns: 1,
            publish_ns: 9,
            core: NO_CORE,
            ..HopRecord::default()
        };
        let b = HopRecord {
            sample_index: 8,
            core: 1,
            missed: 1,
            ..a
        };
        write_records(&path, &[a]).unwrap();
        write_records(&path, &[b]).unwrap();
        assert_eq!(read_records(&path).unwrap(), vec![a, b]);
        assert_eq!((a.core(), b.core()), (None, Some(1)));
        // Cut short: the error names the file and where.
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        let e = read_records(&path).unwrap_err().to_string();
        assert!(e.contains("filter.bin") && e.contains("cut short"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
