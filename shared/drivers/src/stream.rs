//! Reading fixed-size records from byte streams.

use std::io::{ErrorKind, Read};
use std::path::Path;

use crate::error::{DriverError, Result};

/// Fills `buf` from `source` until full or end of stream; the bytes read. Retries on
/// `EINTR`.
pub(crate) fn read_full<R: Read>(source: &mut R, buf: &mut [u8], path: &Path) -> Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match source.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(e) => return Err(DriverError::io("read", path, e)),
        }
    }
    Ok(filled)
}
