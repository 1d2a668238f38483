//! The live view, when the scenario asks for one (`pipeline.live_view_port`): the
//! `dimu-live-view` executable next to `dimu` (its own binary: `dimu` links no web server),
//! started once the pipeline's processes are, stopped after them. Whatever becomes of it is a
//! line in the report; the run goes on without it.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The executable, in the folder of `dimu`.
pub const LIVE_VIEW_EXE: &str = "dimu-live-view";
/// Where it listens: this machine only.
const BIND: &str = "127.0.0.1";
/// How long it may take to close its connections after SIGTERM.
const STOP_TIMEOUT: Duration = Duration::from_secs(3);

/// A live view started for a run (or the reason it is not there).
pub struct LiveView {
    port: u16,
    child: Option<Child>,
    problem: Option<String>,
}

/// What the report says of the live view.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct LiveViewOutcome {
    pub url: String,
    /// Why it did not serve the whole run; `None`: it did.
    pub warning: Option<String>,
}

impl LiveView {
    /// Starts the live view for the run in `dir` on `port` (none for port 0), from the
    /// folder of the running `dimu`.
    pub fn start(port: u16, dir: &Path) -> Option<LiveView> {
        if port == 0 {
            return None;
        }
        let exe = std::env::current_exe()
            .ok()
            .and_then(|dimu| dimu.parent().map(|d| d.join(LIVE_VIEW_EXE)))
            .unwrap_or_else(|| PathBuf::from(LIVE_VIEW_EXE));
        Some(LiveView::start_at(&exe, port, dir))
    }

    /// As [`LiveView::start`], with the executable at `exe`.
    pub fn start_at(exe: &Path, port: u16, dir: &Path) -> LiveView {
        let mut view = LiveView {
            port,
            child: None,
            problem: None,
        };
        if !exe.is_file() {
            view.problem = Some(format!(
                "pipeline.live_view_port = {port} asks for a live view, but {} is missing \
                 (build it: cargo build --release -p dimu-live-view); the run went on without it",
                exe.display()
            ));
            return view;
        }
        match spawn(exe, port, dir) {
            Ok(child) => view.child = Some(child),
            Err(e) => {
                view.problem = Some(format!(
                    "the live view ({}) could not be started: {e}; the run went on without it",
                    exe.display()
                ))
            }
        }
        view
    }

    /// Stops it (SIGTERM, then SIGKILL after [`STOP_TIMEOUT`]) and says how it went.
    pub fn stop(mut self) -> LiveViewOutcome {
        let url = format!("ws://{BIND}:{}", self.port);
        let log = "logs/live_view.log";
        if let Some(mut child) = self.child.take() {
            self.problem = match child.try_wait() {
                Ok(Some(exit)) => Some(format!(
                    "the live view ended during the run ({}; see {log})",
                    super::supervisor::describe(exit)
                )),
                _ => stop_child(&mut child, log),
            };
        }
        LiveViewOutcome {
            url,
            warning: self.problem,
        }
    }
}

fn spawn(exe: &Path, port: u16, dir: &Path) -> std::io::Result<Child> {
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs)?;
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(logs.join("live_view.log"))?;
    let mut command = Command::new(exe);
    // SAFETY: prctl only sets a flag of the new process; it is async-signal-safe. If the
    // launcher dies, even by SIGKILL, the live view gets SIGTERM: no orphan.
    unsafe {
        command.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    command
        .arg("--run-dir")
        .arg(dir)
        .args(["--port", &port.to_string(), "--bind", BIND])
        .stdin(Stdio::null())
        .process_group(0)
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
}

fn stop_child(child: &mut Child, log: &str) -> Option<String> {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let started = Instant::now();
    while started.elapsed() < STOP_TIMEOUT {
        match child.try_wait() {
            Ok(Some(exit)) if exit.success() => return None,
            Ok(Some(exit)) => {
                return Some(format!(
                    "the live view failed ({}; see {log})",
                    super::supervisor::describe(exit)
                ));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(10)),
            Err(e) => return Some(format!("the live view could not be waited for: {e}")),
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    Some(format!(
        "the live view did not stop within {} s of SIGTERM and was killed (see {log})",
        STOP_TIMEOUT.as_secs()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_port_no_live_view() {
        assert!(LiveView::start(0, Path::new("/nonexistent")).is_none());
    }

    #[test]
    fn a_missing_executable_is_a_warning_that_names_it() {
        let exe = Path::new("/nonexistent/dimu-live-view");
        let outcome = LiveView::start_at(exe, 8765, Path::new("/nonexistent")).stop();
        assert_eq!(outcome.url, "ws://127.0.0.1:8765");
        let warning = outcome.warning.expect("a warning");
        assert!(
            warning.contains("/nonexistent/dimu-live-view") && warning.contains("went on"),
            "{warning}"
        );
    }

    #[test]
    fn a_live_view_that_ends_early_is_reported() {
        let dir = std::env::temp_dir().join(format!("dimu-live-view-early-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // `false` ends at once with status 1, as a live view whose port is taken would.
        let mut view = LiveView::start_at(Path::new("/bin/false"), 8765, &dir);
        view.child.as_mut().expect("started").wait().unwrap();
        let warning = view.stop().warning.expect("a warning");
        assert!(warning.contains("ended during the run"), "{warning}");
        assert!(warning.contains("status 1"), "{warning}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
