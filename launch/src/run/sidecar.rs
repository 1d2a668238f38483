//! A process beside the pipeline (the live view, the telemetry): its own executable next to
//! `dimu` (so `dimu` links neither a web server nor Zenoh), started with the run's folder
//! once the pipeline's processes are, stopped after them, its output in
//! `logs/<log>.log`. Whatever becomes of it is a warning in the report; the run goes on
//! without it.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How long it may take to end after SIGTERM.
const STOP_TIMEOUT: Duration = Duration::from_secs(3);

/// What a sidecar is: how the report names it, its executable, its package (to say how to
/// build it) and its log's name.
#[derive(Debug, Clone, Copy)]
pub struct SidecarKind {
    pub what: &'static str,
    pub exe: &'static str,
    pub package: &'static str,
    pub log: &'static str,
}

/// A sidecar started for a run (or the reason it is not there).
pub struct Sidecar {
    kind: SidecarKind,
    pub(super) child: Option<Child>,
    problem: Option<String>,
}

/// `name` in the folder of the running `dimu`.
pub fn beside_dimu(name: &str) -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|dimu| dimu.parent().map(|d| d.join(name)))
        .unwrap_or_else(|| PathBuf::from(name))
}

impl Sidecar {
    /// Starts `kind` from the folder of `dimu` with `args`, for the run in `dir`; `why` says
    /// which setting asked for it (in the warning when it is missing).
    pub fn start(kind: SidecarKind, why: &str, args: &[String], dir: &Path) -> Sidecar {
        Sidecar::start_at(kind, &beside_dimu(kind.exe), why, args, dir)
    }

    /// As [`Sidecar::start`], with the executable at `exe`.
    pub fn start_at(
        kind: SidecarKind,
        exe: &Path,
        why: &str,
        args: &[String],
        dir: &Path,
    ) -> Sidecar {
        let mut sidecar = Sidecar {
            kind,
            child: None,
            problem: None,
        };
        if !exe.is_file() {
            sidecar.problem = Some(format!(
                "{why} asks for the {}, but {} is missing (build it: cargo build --release -p {}); \
                 the run went on without it",
                kind.what,
                exe.display(),
                kind.package
            ));
            return sidecar;
        }
        match spawn(exe, kind.log, args, dir) {
            Ok(child) => sidecar.child = Some(child),
            Err(e) => {
                sidecar.problem = Some(format!(
                    "the {} ({}) could not be started: {e}; the run went on without it",
                    kind.what,
                    exe.display()
                ))
            }
        }
        sidecar
    }

    /// Stops it (SIGTERM, then SIGKILL after [`STOP_TIMEOUT`]); why it did not serve the
    /// whole run, if it did not.
    pub fn stop(mut self) -> Option<String> {
        let log = format!("logs/{}.log", self.kind.log);
        let what = self.kind.what;
        if let Some(mut child) = self.child.take() {
            self.problem = match child.try_wait() {
                Ok(Some(exit)) => Some(format!(
                    "the {what} ended during the run ({}; see {log})",
                    super::supervisor::describe(exit)
                )),
                _ => stop_child(&mut child, what, &log),
            };
        }
        self.problem
    }
}

fn spawn(exe: &Path, log: &str, args: &[String], dir: &Path) -> std::io::Result<Child> {
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs)?;
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(logs.join(format!("{log}.log")))?;
    let mut command = Command::new(exe);
    // SAFETY: prctl only sets a flag of the new process; it is async-signal-safe. If the
    // launcher dies, even by SIGKILL, the sidecar gets SIGTERM: no orphan.
    unsafe {
        command.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    command
        .arg("--run-dir")
        .arg(dir)
        .args(args)
        .stdin(Stdio::null())
        .process_group(0)
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
}

fn stop_child(child: &mut Child, what: &str, log: &str) -> Option<String> {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let started = Instant::now();
    while started.elapsed() < STOP_TIMEOUT {
        match child.try_wait() {
            Ok(Some(exit)) if exit.success() => return None,
            Ok(Some(exit)) => {
                return Some(format!(
                    "the {what} failed ({}; see {log})",
                    super::supervisor::describe(exit)
                ));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(10)),
            Err(e) => return Some(format!("the {what} could not be waited for: {e}")),
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    Some(format!(
        "the {what} did not stop within {} s of SIGTERM and was killed (see {log})",
        STOP_TIMEOUT.as_secs()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    const KIND: SidecarKind = SidecarKind {
        what: "test sidecar",
        exe: "dimu-test-sidecar",
        package: "dimu-test",
        log: "test_sidecar",
    };

    #[test]
    fn a_missing_executable_is_a_warning_that_names_it() {
        let exe = Path::new("/nonexistent/dimu-test-sidecar");
        let warning = Sidecar::start_at(KIND, exe, "setting = 1", &[], Path::new("/nonexistent"))
            .stop()
            .expect("a warning");
        assert!(
            warning.contains("/nonexistent/dimu-test-sidecar")
                && warning.contains("setting = 1")
                && warning.contains("-p dimu-test")
                && warning.contains("went on"),
            "{warning}"
        );
    }

    #[test]
    fn a_sidecar_that_ends_early_is_reported() {
        let dir = std::env::temp_dir().join(format!("dimu-sidecar-early-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // `false` ends at once with status 1, as a sidecar whose port is taken would.
        let mut sidecar = Sidecar::start_at(KIND, Path::new("/bin/false"), "x", &[], &dir);
        sidecar.child.as_mut().expect("started").wait().unwrap();
        let warning = sidecar.stop().expect("a warning");
        assert!(
            warning.contains("test sidecar ended during the run"),
            "{warning}"
        );
        assert!(
            warning.contains("status 1") && warning.contains("logs/test_sidecar.log"),
            "{warning}"
        );
        assert!(dir.join("logs/test_sidecar.log").is_file());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
