//! A process's log lines. Its stderr is the launcher's `logs/<process>.log`; `eprintln!`
//! panics when that write fails (a full disk, a log file on a vanished mount), which would
//! take a flight process down over a warning. [`log_line!`](crate::log_line) drops the line
//! instead and the process goes on.

use std::fmt;
use std::io::Write;

/// Writes one line to stderr; a failed write is ignored (see the module documentation).
pub fn write_line(args: fmt::Arguments<'_>) {
    let _ = writeln!(std::io::stderr().lock(), "{args}");
}

/// `eprintln!` that never panics: the line is lost if stderr cannot take it.
#[macro_export]
macro_rules! log_line {
    ($($arg:tt)*) => {
        $crate::pipeline::log::write_line(format_args!($($arg)*))
    };
}

#[cfg(test)]
mod tests {
    use std::process::{Command, Stdio};

    const CHILD_ENV: &str = "DUAL_IMU_LOG_TEST_CHILD";

    /// A child (this test binary, filtered to this test) writes log lines to a stderr that
    /// refuses every write (`/dev/full`: ENOSPC) and must still exit cleanly.
    #[test]
    fn a_full_log_does_not_stop_the_process() {
        if std::env::var_os(CHILD_ENV).is_some() {
            for i in 0..100 {
                crate::log_line!("filter: warning: line {i} of a process whose disk is full");
            }
            println!("CHILD_DONE");
            return;
        }
        let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
            // No /dev/full: nothing to check on this system.
            eprintln!("skipped: /dev/full is not there");
            return;
        };
        let output = Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "pipeline::log::tests::a_full_log_does_not_stop_the_process",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(CHILD_ENV, "1")
            .stdout(Stdio::piped())
            .stderr(Stdio::from(full))
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(
            output.status.success() && stdout.contains("CHILD_DONE"),
            "the child failed with its log full: {:?}\n{stdout}",
            output.status
        );
    }
}
