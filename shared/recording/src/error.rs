//! The recorder's error: which file, and what failed.

use super::log::LogError;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error("{action} {}: {error}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        error: std::io::Error,
    },
    #[error(transparent)]
    Log(#[from] LogError),
    #[error("encoding the summary {}: {error}", path.display())]
    Summary {
        path: PathBuf,
        error: serde_json::Error,
    },
    #[error("writing the MCAP file {}: {error}", path.display())]
    Mcap {
        path: PathBuf,
        error: mcap::McapError,
    },
    #[error("starting the recorder's writer thread: {0}")]
    Spawn(std::io::Error),
    /// The writer thread ended without handing back its summary.
    #[error("the recorder's writer thread {0}")]
    Writer(&'static str),
}

impl RecorderError {
    pub fn io(action: &'static str, path: &Path, error: std::io::Error) -> RecorderError {
        RecorderError::Io {
            action,
            path: path.to_owned(),
            error,
        }
    }
}
