//! The watch an encoder's events come from, set up on `/dev/counterN` with the kernel's
//! ioctls (include/uapi/linux/counter.h, drivers/counter/counter-chrdev.c): without
//! `COUNTER_ADD_WATCH_IOCTL` and `COUNTER_ENABLE_EVENTS_IOCTL` the kernel discards every
//! event it is pushed and a non-blocking read returns EAGAIN forever.
//!
//! The watch is count 0's value (component COUNT, scope COUNT) on the scenario's event and
//! channel; an event of any other watch, or one whose read of the count failed (`status`),
//! is not a reading.

use std::fs::File;
use std::os::fd::AsRawFd;
use std::os::unix::fs::FileTypeExt;
use std::path::Path;

use dimu_core::devices::hardware::CounterEventKind;

use super::event::{
    CounterComponent, CounterEvent, CounterWatch, component_type, event_type, scope,
};
use crate::error::{DriverError, Result};

/// `sizeof(struct counter_watch)`: a `counter_component` (4 bytes) and two bytes.
pub const WATCH_BYTES: usize = 6;

/// `_IOC(dir, type, nr, size)` of asm-generic/ioctl.h (x86, arm, arm64 alike).
const fn ioc(dir: u64, kind: u64, nr: u64, size: u64) -> u64 {
    (dir << 30) | (size << 16) | (kind << 8) | nr
}
const IOC_NONE: u64 = 0;
const IOC_WRITE: u64 = 1;
/// The counter's ioctl type, `0x3E`.
const COUNTER_IOCTL_TYPE: u64 = 0x3E;

/// `_IOW(0x3E, 0x00, struct counter_watch)`.
pub const COUNTER_ADD_WATCH_IOCTL: u64 = ioc(IOC_WRITE, COUNTER_IOCTL_TYPE, 0, WATCH_BYTES as u64);
/// `_IO(0x3E, 0x01)`.
pub const COUNTER_ENABLE_EVENTS_IOCTL: u64 = ioc(IOC_NONE, COUNTER_IOCTL_TYPE, 1, 0);

/// The kernel's code of `kind` (`enum counter_event_type`).
pub fn event_code(kind: CounterEventKind) -> u8 {
    match kind {
        CounterEventKind::Overflow => event_type::OVERFLOW,
        CounterEventKind::Underflow => event_type::UNDERFLOW,
        CounterEventKind::OverflowUnderflow => event_type::OVERFLOW_UNDERFLOW,
        CounterEventKind::Threshold => event_type::THRESHOLD,
        CounterEventKind::Index => event_type::INDEX,
        CounterEventKind::ChangeOfState => event_type::CHANGE_OF_STATE,
        CounterEventKind::Capture => event_type::CAPTURE,
    }
}

/// The watch of count `count`'s value on `kind`, channel `channel`.
pub fn count_watch(count: u8, kind: CounterEventKind, channel: u8) -> CounterWatch {
    CounterWatch {
        component: CounterComponent {
            component_type: component_type::COUNT,
            scope: scope::COUNT,
            parent: count,
            id: 0,
        },
        event: event_code(kind),
        channel,
    }
}

/// `struct counter_watch` as the kernel reads it.
pub fn watch_bytes(watch: &CounterWatch) -> [u8; WATCH_BYTES] {
    let c = watch.component;
    [
        c.component_type,
        c.scope,
        c.parent,
        c.id,
        watch.event,
        watch.channel,
    ]
}

/// Whether `event` is a reading of `watch`: its watch, and its count read without error.
pub fn is_reading_of(event: &CounterEvent, watch: &CounterWatch) -> bool {
    event.watch == *watch && event.status == 0
}

/// What setting up the watch did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WatchSetup {
    /// Added and events enabled on the counter's char device.
    Enabled,
    /// `path` is no character device (a fake tree's file or FIFO, into which the events
    /// are written directly): there is nothing to set up.
    NotADevice,
}

/// Adds `watch` on the open `/dev/counterN` and enables its events. The error names the
/// device and what the kernel refused.
#[allow(unsafe_code)]
pub fn set_up_watch(file: &File, path: &Path, watch: &CounterWatch) -> Result<WatchSetup> {
    let is_device = file
        .metadata()
        .map_err(|e| DriverError::io("stat", path, e))?
        .file_type()
        .is_char_device();
    if !is_device {
        return Ok(WatchSetup::NotADevice);
    }
    let bytes = watch_bytes(watch);
    // SAFETY: ioctl(2) on an open fd with a pointer to WATCH_BYTES bytes, which the kernel
    // copies in (`copy_from_user` of a `struct counter_watch`) and does not keep.
    let added = unsafe {
        libc::ioctl(
            file.as_raw_fd(),
            COUNTER_ADD_WATCH_IOCTL as _,
            bytes.as_ptr(),
        )
    };
    if added < 0 {
        return Err(refused(path, "COUNTER_ADD_WATCH_IOCTL", watch));
    }
    // SAFETY: ioctl(2) without an argument on an open fd.
    let enabled = unsafe { libc::ioctl(file.as_raw_fd(), COUNTER_ENABLE_EVENTS_IOCTL as _) };
    if enabled < 0 {
        return Err(refused(path, "COUNTER_ENABLE_EVENTS_IOCTL", watch));
    }
    Ok(WatchSetup::Enabled)
}

fn refused(path: &Path, ioctl: &str, watch: &CounterWatch) -> DriverError {
    let error = std::io::Error::last_os_error();
    let hint = if error.raw_os_error() == Some(libc::EINVAL) {
        ": the driver does not push this event on this channel (set the encoder's `event` \
         and `event_channel` to one it does, or read = \"count\")"
    } else {
        ""
    };
    DriverError::InvalidArgument(format!(
        "{}: {ioctl} with the watch of count {}'s value on event {} channel {} failed: \
         {error}{hint}",
        path.display(),
        watch.component.parent,
        watch.event,
        watch.channel
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The numbers the kernel's headers give (include/uapi/linux/counter.h and
    /// asm-generic/ioctl.h: `_IOW(0x3E, 0x00, struct counter_watch)`, `_IO(0x3E, 0x01)`).
    #[test]
    fn the_ioctls_and_the_watch_are_the_kernels() {
        assert_eq!(COUNTER_ADD_WATCH_IOCTL, 0x4006_3E00);
        assert_eq!(COUNTER_ENABLE_EVENTS_IOCTL, 0x3E01);
        let watch = count_watch(0, CounterEventKind::Capture, 2);
        // type COUNT (2), scope COUNT (2), parent 0, id 0, CAPTURE (6), channel 2.
        assert_eq!(watch_bytes(&watch), [2, 2, 0, 0, 6, 2]);
    }

    #[test]
    fn only_an_event_of_the_watch_read_without_error_is_a_reading() {
        let watch = count_watch(0, CounterEventKind::Capture, 0);
        let event = CounterEvent {
            timestamp_ns: 1,
            value: 42,
            watch,
            status: 0,
        };
        assert!(is_reading_of(&event, &watch));
        // What the fake tree wrote before: component NONE, OVERFLOW.
        let unwatched = CounterEvent {
            watch: CounterWatch::default(),
            ..event
        };
        assert!(!is_reading_of(&unwatched, &watch));
        let failed = CounterEvent {
            status: libc::EIO as u8,
            ..event
        };
        assert!(!is_reading_of(&failed, &watch));
    }

    #[test]
    fn a_file_is_no_device_to_set_a_watch_on() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("counter0");
        std::fs::write(&path, b"").unwrap();
        let file = File::open(&path).unwrap();
        let watch = count_watch(0, CounterEventKind::Capture, 0);
        assert_eq!(
            set_up_watch(&file, &path, &watch).unwrap(),
            WatchSetup::NotADevice
        );
    }
}
