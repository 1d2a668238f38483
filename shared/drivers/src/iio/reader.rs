//! Reading whole scans from a stream: the IIO char device `/dev/iio:deviceN` (a read of
//! `scan_bytes` returns one scan, Documentation/iio/iio_devbuf.rst), a FIFO or a file.

use std::io::Read;
use std::path::{Path, PathBuf};

use crate::error::{DriverError, Result};
use crate::iio::layout::{Scan, ScanLayout};
use crate::stream::read_full;

/// Reads scans of one layout from any byte stream.
#[derive(Debug)]
pub struct ScanReader<R> {
    source: R,
    layout: ScanLayout,
    path: PathBuf,
    buf: Vec<u8>,
}

impl<R: Read> ScanReader<R> {
    /// A reader of `layout` scans from `source`; `path` names the stream in errors.
    pub fn new(source: R, layout: ScanLayout, path: impl Into<PathBuf>) -> ScanReader<R> {
        let buf = vec![0u8; layout.scan_bytes()];
        ScanReader {
            source,
            layout,
            path: path.into(),
            buf,
        }
    }

    /// The layout read.
    pub fn layout(&self) -> &ScanLayout {
        &self.layout
    }

    /// The stream's name.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The next scan; `Ok(None)` at the end of the stream (a device that stops delivering,
    /// a FIFO whose writer closed, the end of a file); an error if the stream ends inside a
    /// scan.
    pub fn read_scan(&mut self) -> Result<Option<Scan>> {
        let got = read_full(&mut self.source, &mut self.buf, &self.path)?;
        if got == 0 {
            return Ok(None);
        }
        match (got == self.buf.len())
            .then(|| self.layout.decode(&self.buf))
            .flatten()
        {
            Some(scan) => Ok(Some(scan)),
            None => Err(DriverError::ScanSizeMismatch {
                path: self.path.clone(),
                expected: self.buf.len(),
                got,
            }),
        }
    }

    /// The stream back.
    pub fn into_inner(self) -> R {
        self.source
    }
}
