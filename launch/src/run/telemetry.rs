//! The ground link, when the scenario asks for it (`[telemetry] enabled = true`): the
//! `dimu-telemetry` sidecar ([`super::sidecar`]), which reads its settings from the run's
//! `scenario.toml`. (`dimu` itself links no Zenoh.)

use super::sidecar::{Sidecar, SidecarKind};
use dimu_core::scenario::TelemetryConfig;
use std::path::Path;

pub const TELEMETRY: SidecarKind = SidecarKind {
    what: "telemetry",
    exe: "dimu-telemetry",
    package: "dimu-telemetry",
    log: "telemetry",
};

/// The telemetry started for a run.
pub struct Telemetry {
    keys: Vec<String>,
    sidecar: Sidecar,
}

/// What the report says of the telemetry.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TelemetryOutcome {
    /// The key expressions it published under.
    pub keys: Vec<String>,
    pub rate_hz: f64,
    /// Why it did not serve the whole run; `None`: it did.
    pub warning: Option<String>,
}

/// Refuses the run before it starts if the telemetry's TLS files cannot be read (the
/// sidecar would only die at its first connection, the run degraded).
pub fn check_tls_files(config: &TelemetryConfig) -> anyhow::Result<()> {
    let Some(tls) = config.tls.as_ref().filter(|_| config.enabled) else {
        return Ok(());
    };
    for (name, path) in tls.files() {
        if let Err(e) = std::fs::File::open(path) {
            anyhow::bail!(
                "telemetry.tls.{name}: {} cannot be read: {e}",
                path.display()
            );
        }
    }
    Ok(())
}

impl Telemetry {
    /// Starts the telemetry for the run in `dir` (none unless `config.enabled`).
    pub fn start(config: &TelemetryConfig, dir: &Path) -> Option<Telemetry> {
        if !config.enabled {
            return None;
        }
        Some(Telemetry {
            keys: config.topics.iter().map(|&t| config.key(t)).collect(),
            sidecar: Sidecar::start(TELEMETRY, "telemetry.enabled = true", &[], dir),
        })
    }

    pub fn stop(self, config: &TelemetryConfig) -> TelemetryOutcome {
        TelemetryOutcome {
            keys: self.keys,
            rate_hz: config.rate_hz,
            warning: self.sidecar.stop(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_no_telemetry_on_its_keys_are_reported() {
        let dir = Path::new("/nonexistent");
        assert!(Telemetry::start(&TelemetryConfig::default(), dir).is_none());
        let config = TelemetryConfig {
            enabled: true,
            ..TelemetryConfig::default()
        };
        let outcome = Telemetry::start(&config, dir)
            .expect("asked for")
            .stop(&config);
        assert_eq!(outcome.keys[0], "dimu/vehicle/estimate");
        assert_eq!(outcome.keys.len(), 5);
        // The test binary has no dimu-telemetry beside it.
        let warning = outcome.warning.expect("missing beside the test binary");
        assert!(
            warning.contains("dimu-telemetry") && warning.contains("telemetry.enabled"),
            "{warning}"
        );
    }
}
