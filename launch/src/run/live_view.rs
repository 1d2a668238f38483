//! The live view, when the scenario asks for one (`pipeline.live_view_port`): the
//! `dimu-live-view` sidecar ([`super::sidecar`]) on 127.0.0.1.

use super::sidecar::{Sidecar, SidecarKind};
use std::path::Path;

pub const LIVE_VIEW: SidecarKind = SidecarKind {
    what: "live view",
    exe: "dimu-live-view",
    package: "dimu-live-view",
    log: "live_view",
};
/// Where it listens: this machine only.
fn bind() -> String {
    std::net::Ipv4Addr::from(super::ports::LIVE_VIEW_BIND).to_string()
}

/// A live view started for a run.
pub struct LiveView {
    port: u16,
    sidecar: Sidecar,
}

/// What the report says of the live view.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct LiveViewOutcome {
    pub url: String,
    /// Why it did not serve the whole run; `None`: it did.
    pub warning: Option<String>,
}

impl LiveView {
    /// Starts the live view for the run in `dir` on `port` (none for port 0).
    pub fn start(port: u16, dir: &Path) -> Option<LiveView> {
        if port == 0 {
            return None;
        }
        let args = ["--port".into(), port.to_string(), "--bind".into(), bind()];
        let why = format!("pipeline.live_view_port = {port}");
        Some(LiveView {
            port,
            sidecar: Sidecar::start(LIVE_VIEW, &why, &args, dir),
        })
    }

    pub fn stop(self) -> LiveViewOutcome {
        LiveViewOutcome {
            url: format!("ws://{}:{}", bind(), self.port),
            warning: self.sidecar.stop(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_port_no_live_view() {
        assert!(LiveView::start(0, Path::new("/nonexistent")).is_none());
    }
}
