//! The machine's monotonic clock, the time base of every [`dimu_core::devices::DeviceReading`].

use crate::error::{DriverError, Result};

/// `CLOCK_MONOTONIC` now, ns (clock_gettime(2)); the clock the kernel's `ktime_get_ns()`
/// reads, so it matches IIO timestamps (with `current_timestamp_clock` = `monotonic`) and
/// counter event timestamps.
#[allow(unsafe_code)]
// `time_t` and `c_long` are i32 on some targets: keep the conversions.
#[allow(clippy::useless_conversion)]
pub fn monotonic_now_ns() -> Result<i64> {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the duration of the call.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return Err(DriverError::Io {
            op: "read",
            path: "CLOCK_MONOTONIC".into(),
            source: std::io::Error::last_os_error(),
        });
    }
    Ok(i64::from(ts.tv_sec)
        .saturating_mul(1_000_000_000)
        .saturating_add(i64::from(ts.tv_nsec)))
}
