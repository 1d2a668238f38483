//! Fixed-size records (IIO scans, counter events) from a character device or a FIFO read
//! without blocking: the flight process waits with `poll(2)` and a timeout, so that it keeps
//! its heartbeats and notices a device that stopped delivering.

use std::fs::File;
use std::io::{ErrorKind, Read};
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::error::{DriverError, Result};

/// A non-blocking stream of `record_bytes`-long records.
#[derive(Debug)]
pub struct RecordStream {
    file: File,
    path: PathBuf,
    record_bytes: usize,
    buffer: Vec<u8>,
    /// Bytes of a record begun but not complete.
    pending: usize,
}

/// What a wait found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Readiness {
    /// Bytes are there to read.
    Ready,
    /// Nothing within the timeout.
    Idle,
    /// No writer (a FIFO whose writer has not opened it yet, or has closed it).
    Hangup,
}

impl RecordStream {
    /// Opens `path` for reading without blocking (a FIFO opens at once, writer or not).
    pub fn open(path: &Path, record_bytes: usize) -> Result<RecordStream> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NONBLOCK)
            .open(path)
            .map_err(|e| DriverError::io("open", path, e))?;
        Ok(RecordStream {
            file,
            path: path.to_path_buf(),
            record_bytes: record_bytes.max(1),
            buffer: vec![0; record_bytes.max(1) * 256],
            pending: 0,
        })
    }

    /// The device's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The open device (for its ioctls).
    pub fn file(&self) -> &File {
        &self.file
    }

    /// Waits up to `timeout` for bytes to read (`poll(2)`).
    #[allow(unsafe_code)]
    pub fn wait(&self, timeout: Duration) -> Result<Readiness> {
        let mut fd = libc::pollfd {
            fd: self.file.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
        // SAFETY: one valid pollfd for the duration of the call.
        let rc = unsafe { libc::poll(&mut fd, 1, ms) };
        if rc < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == ErrorKind::Interrupted {
                return Ok(Readiness::Idle);
            }
            return Err(DriverError::io("poll", &self.path, e));
        }
        Ok(if fd.revents & libc::POLLIN != 0 {
            Readiness::Ready
        } else if fd.revents & libc::POLLHUP != 0 {
            Readiness::Hangup
        } else {
            Readiness::Idle
        })
    }

    /// Reads what is there and hands each complete record to `each`; a record begun is kept
    /// for the next call. Returns the records handed over.
    pub fn drain(&mut self, mut each: impl FnMut(&[u8])) -> Result<usize> {
        let mut records = 0;
        loop {
            match self.file.read(&mut self.buffer[self.pending..]) {
                Ok(0) => return Ok(records),
                Ok(n) => {
                    let filled = self.pending + n;
                    let whole = filled / self.record_bytes * self.record_bytes;
                    for record in self.buffer[..whole].chunks_exact(self.record_bytes) {
                        each(record);
                        records += 1;
                    }
                    self.buffer.copy_within(whole..filled, 0);
                    self.pending = filled - whole;
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(records),
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(DriverError::io("read", &self.path, e)),
            }
        }
    }
}
