//! The run's ports, checked before anything starts: the live view's (`pipeline.live_view_port`
//! on 127.0.0.1) and every listen endpoint of the telemetry (`[telemetry] listen`). A port
//! another program (or another run) holds is an error that names the setting, where before
//! the sidecar died with "Address already in use" and the run reported success. (Between
//! this check and the sidecar's own bind another program may still take the port; the run is
//! then degraded, and says so.)

use anyhow::{Result, bail};
use dimu_core::scenario::Scenario;
use dimu_core::telemetry::listen_address;
use std::net::{SocketAddr, TcpListener};

/// Where the live view listens: this machine only.
pub const LIVE_VIEW_BIND: [u8; 4] = [127, 0, 0, 1];

/// Every address the run's sidecars will listen on, each with the setting that asks for it.
pub fn listened(scenario: &Scenario) -> Vec<(SocketAddr, String)> {
    let mut all = Vec::new();
    let port = scenario.pipeline.live_view_port;
    if port != 0 {
        all.push((
            SocketAddr::from((LIVE_VIEW_BIND, port)),
            format!("pipeline.live_view_port = {port}"),
        ));
    }
    if scenario.telemetry.enabled {
        for endpoint in &scenario.telemetry.listen {
            if let Some(address) = listen_address(endpoint) {
                all.push((address, format!("telemetry.listen \"{endpoint}\"")));
            }
        }
    }
    all
}

/// Refuses the run if one of its listen addresses is taken (or cannot be bound here).
pub fn check_ports(scenario: &Scenario) -> Result<()> {
    for (address, setting) in listened(scenario) {
        if let Err(e) = TcpListener::bind(address) {
            let why = if e.kind() == std::io::ErrorKind::AddrInUse {
                "is in use (another run's sidecar, or another program)".to_string()
            } else {
                format!("cannot be listened on here: {e}")
            };
            bail!("{setting}: {address} {why}; choose another port (or stop what holds it)");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_port_in_use_is_refused_by_its_setting() {
        let holder = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = holder.local_addr().unwrap().port();
        let mut scenario = Scenario::default();
        scenario.pipeline.live_view_port = port;
        let error = check_ports(&scenario).unwrap_err().to_string();
        assert!(
            error.contains(&format!(
                "pipeline.live_view_port = {port}: 127.0.0.1:{port} is in use"
            )),
            "{error}"
        );
        scenario.pipeline.live_view_port = 0;
        scenario.telemetry.enabled = true;
        scenario.telemetry.listen = vec![format!("tcp/127.0.0.1:{port}")];
        let error = check_ports(&scenario).unwrap_err().to_string();
        assert!(error.contains("telemetry.listen"), "{error}");
        drop(holder);
        check_ports(&scenario).expect("a free port");
    }
}
