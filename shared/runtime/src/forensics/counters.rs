//! What the scheduler did to the calling thread: its time on a CPU and its run delay (time runnable but waiting on
//! a runqueue, `/proc/thread-self/schedstat`) and its involuntary context switches
//! (`getrusage(RUSAGE_THREAD)`), read without allocating.

use std::fs::File;
use std::os::unix::fs::FileExt;

/// Cumulative counts of one thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ThreadCounts {
    /// Time spent running on a CPU, ns (on a guest with steal accounting, without the time
    /// the hypervisor took the CPU away).
    pub on_cpu_ns: u64,
    /// Time spent runnable on a runqueue but not running, ns.
    pub run_delay_ns: u64,
    /// Involuntary context switches (preempted, or its time slice ended).
    pub involuntary_switches: u64,
}

/// The calling thread's counters, its schedstat file held open (one `pread` per reading).
#[derive(Debug)]
pub struct ThreadCounters {
    schedstat: Option<File>,
}

impl ThreadCounters {
    /// Opens the calling thread's `/proc/thread-self/schedstat`; where it is missing (a
    /// kernel without `CONFIG_SCHED_INFO`) the run delay reads as 0.
    pub fn open() -> ThreadCounters {
        ThreadCounters {
            schedstat: File::open("/proc/thread-self/schedstat").ok(),
        }
    }

    /// The counts now: a `pread` of a 30-byte file and one `getrusage`, no allocation.
    pub fn read(&self) -> ThreadCounts {
        let mut buf = [0_u8; 96];
        let n = self
            .schedstat
            .as_ref()
            .and_then(|f| f.read_at(&mut buf, 0).ok())
            .unwrap_or(0);
        let on_cpu_ns = parse_field(&buf[..n], 0).unwrap_or(0);
        let run_delay_ns = parse_field(&buf[..n], 1).unwrap_or(0);
        // SAFETY: an all-zero rusage is valid, and getrusage writes only into it.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: `usage` is a valid, writable rusage for the duration of the call.
        let rc = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut usage) };
        let involuntary_switches = if rc == 0 {
            u64::try_from(usage.ru_nivcsw).unwrap_or(0)
        } else {
            0
        };
        ThreadCounts {
            on_cpu_ns,
            run_delay_ns,
            involuntary_switches,
        }
    }
}

/// Number `index` of a schedstat line (`<on cpu ns> <run delay ns> <timeslices>`).
fn parse_field(text: &[u8], index: usize) -> Option<u64> {
    let mut fields = text
        .split(|b| b.is_ascii_whitespace())
        .filter(|f| !f.is_empty());
    let field = fields.nth(index)?;
    let mut value: u64 = 0;
    for &b in field {
        if !b.is_ascii_digit() {
            return None;
        }
        value = value.checked_mul(10)?.checked_add(u64::from(b - b'0'))?;
    }
    Some(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_cpu_and_run_delay_are_schedstat_s_first_fields() {
        assert_eq!(parse_field(b"123456 7890 12\n", 0), Some(123456));
        assert_eq!(parse_field(b"123456 7890 12\n", 1), Some(7890));
        assert_eq!(parse_field(b"123456\n", 1), None);
        assert_eq!(parse_field(b"1 x2 3\n", 1), None);
    }

    #[test]
    fn the_counters_of_this_thread_only_grow() {
        let counters = ThreadCounters::open();
        let before = counters.read();
        // Give the scheduler a chance to count something.
        std::thread::yield_now();
        let after = counters.read();
        assert!(after.run_delay_ns >= before.run_delay_ns);
        assert!(after.on_cpu_ns >= before.on_cpu_ns);
        assert!(after.involuntary_switches >= before.involuntary_switches);
    }
}
