//! The one error type of the crate. Every variant names the path it concerns and, where
//! there is one, what to do about it.

use std::io;
use std::path::{Path, PathBuf};

/// What went wrong talking to a kernel ABI.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// No device of that name (or index) under the sysfs root.
    #[error(
        "no {subsystem} device `{wanted}` under {}; found: {}. Check that the driver is loaded \
         (dmesg, lsmod) and that the name matches the device's `name` file",
        root.display(), list(found)
    )]
    DeviceNotFound {
        /// `iio`, `counter`, `pwm`.
        subsystem: &'static str,
        /// The name or index asked for.
        wanted: String,
        /// The directory searched.
        root: PathBuf,
        /// The names (or directory names) that were there.
        found: Vec<String>,
    },

    /// The device has no channel (scan element, count, pwm output) of that name.
    #[error(
        "device `{device}` has no channel `{channel}` in {}; available: {}. Check the device \
         model (the driver decides which channels exist)",
        dir.display(), list(available)
    )]
    ChannelNotFound {
        /// The device's name.
        device: String,
        /// The channel asked for.
        channel: String,
        /// The directory searched.
        dir: PathBuf,
        /// The channels that were there.
        available: Vec<String>,
    },

    /// The kernel refused access to a sysfs attribute or a /dev node.
    #[error(
        "permission denied: cannot {op} {}. Run as a user with access to it: e.g. a udev rule \
         giving a group (such as `iio`, `counter` or `pwm`) read/write on the sysfs attributes \
         and the /dev node, and add the user to that group",
        path.display()
    )]
    PermissionDenied {
        /// `read`, `write`, `open`, `list`, `create`.
        op: &'static str,
        /// The file refused.
        path: PathBuf,
    },

    /// A scan element's `_type` file does not follow the documented grammar.
    #[error(
        "{}: bad scan element type `{text}`: {reason}; expected \
         `[be|le]:[s|u]<realbits>/<storagebits>[X<repeat>]>><shift>` \
         (Documentation/ABI/testing/sysfs-bus-iio, in_*_type)",
        path.display()
    )]
    BadScanType {
        /// The `_type` file.
        path: PathBuf,
        /// Its text, trimmed.
        text: String,
        /// What is wrong with it.
        reason: String,
    },

    /// A read returned part of a scan and then the stream ended.
    #[error(
        "{}: short scan: expected {expected} bytes, got {got}. The enabled channels do not \
         match the stream: compute the layout after enabling the channels, and do not change \
         scan_elements while buffer/enable is 1",
        path.display()
    )]
    ScanSizeMismatch {
        /// The stream read.
        path: PathBuf,
        /// The scan size of the layout, bytes.
        expected: usize,
        /// The bytes that arrived before the end of the stream.
        got: usize,
    },

    /// A read returned part of a `struct counter_event` and then the stream ended.
    #[error(
        "{}: short counter event: expected {expected} bytes (struct counter_event, \
         include/uapi/linux/counter.h), got {got}",
        path.display()
    )]
    ShortCounterEvent {
        /// The stream read.
        path: PathBuf,
        /// `size_of::<struct counter_event>()`, 24.
        expected: usize,
        /// The bytes that arrived before the end of the stream.
        got: usize,
    },

    /// An attribute's text is not what the ABI documents for it.
    #[error("{}: cannot parse `{text}` as {what}", path.display())]
    BadValue {
        /// The attribute.
        path: PathBuf,
        /// Its text, trimmed.
        text: String,
        /// What it should have been.
        what: &'static str,
    },

    /// A required attribute is absent under every name the ABI allows for it.
    #[error(
        "missing attribute: {what}; none of these exists: {}",
        candidates.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    MissingAttribute {
        /// What was looked for.
        what: String,
        /// The paths tried, in order.
        candidates: Vec<PathBuf>,
    },

    /// The caller passed a value the ABI cannot take.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),

    /// Any other I/O failure.
    #[error("cannot {op} {}: {source}", path.display())]
    Io {
        /// `read`, `write`, `open`, `list`, `create`.
        op: &'static str,
        /// The file concerned.
        path: PathBuf,
        /// The system's error.
        #[source]
        source: io::Error,
    },
}

impl DriverError {
    /// Maps an I/O error on `path` to [`DriverError::PermissionDenied`] when that is its
    /// kind, else to [`DriverError::Io`].
    pub fn io(op: &'static str, path: &Path, source: io::Error) -> DriverError {
        if source.kind() == io::ErrorKind::PermissionDenied {
            DriverError::PermissionDenied {
                op,
                path: path.to_path_buf(),
            }
        } else {
            DriverError::Io {
                op,
                path: path.to_path_buf(),
                source,
            }
        }
    }
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, DriverError>;

fn list(items: &[String]) -> String {
    if items.is_empty() {
        "(none)".to_string()
    } else {
        items.join(", ")
    }
}
