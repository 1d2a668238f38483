//! The header every IPC message starts with, and the clock its times are read from.

use iceoryx2::prelude::ZeroCopySend;

crate::messages::declare::message! {
    plain
    /// Common first field of every message exchanged between the pipeline processes.
    ///
    /// `#[repr(C)]` and [`ZeroCopySend`] make it safe to place in shared memory; every field is a
    /// plain `u64` so the layout has no padding and is identical in every process.
    ///
    /// Ownership of the fields:
    /// * `sample_time_ns` is set by the producer: when the data it describes was sampled.
    /// * `sequence` and `publish_time_ns` are stamped by
    ///   [`TopicPublisher::send`](super::TopicPublisher::send); whatever the caller put there
    ///   is overwritten. `sequence` counts up by one per publish on that publisher, so a subscriber
    ///   can detect lost samples from gaps.
    ///
    /// All times are nanoseconds of [`monotonic_now_ns`].
    #[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
    #[type_name("dimu_header_v1")]
    pub struct Header {
        /// Per-publisher message counter, starting at 0.
        pub sequence: u64,
        /// When the data was sampled (producer's choice), monotonic ns.
        pub sample_time_ns: u64,
        /// When the message was handed to iceoryx2, monotonic ns.
        pub publish_time_ns: u64,
    }
}

/// Nanoseconds of `CLOCK_MONOTONIC`.
///
/// This clock is shared by every process on the machine and never jumps, so a timestamp taken in
/// one process can be subtracted from one taken in another to measure pipeline latency. (It is
/// the clock behind [`std::time::Instant`] on Linux, but `Instant` cannot be sent to another
/// process; a plain `u64` can.) Reading it is a vDSO call, no system call.
pub fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the duration of the call.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    // CLOCK_MONOTONIC is mandatory on Linux; the call can only fail for a bad pointer or clock id.
    debug_assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) failed");
    (ts.tv_sec as u64)
        .wrapping_mul(1_000_000_000)
        .wrapping_add(ts.tv_nsec as u64)
}
