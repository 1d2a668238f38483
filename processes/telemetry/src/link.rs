//! The Zenoh session of either end: a peer with explicit TCP (or TLS) endpoints and no
//! scouting, so that it reaches exactly the endpoints it is given (and two tests on one
//! machine never find each other).

use dimu_core::telemetry::TlsConfig;
use zenoh::{Config, Session, Wait};

/// Where one end reaches the other: its endpoints, and its certificates for `tls/` ones.
#[derive(Debug, Clone, Copy)]
pub struct Endpoints<'a> {
    /// Connected to, retried in the background until reached (a ground station that comes
    /// later, or comes back, is found).
    pub connect: &'a [String],
    pub listen: &'a [String],
    pub tls: Option<&'a TlsConfig>,
}

/// A peer that connects to and listens on `endpoints`.
pub fn config(endpoints: Endpoints) -> Result<Config, String> {
    let Endpoints {
        connect,
        listen,
        tls,
    } = endpoints;
    let mut config = Config::default();
    let json = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
    let set = |config: &mut Config, key: &str, value: &str| {
        config
            .insert_json5(key, value)
            .map_err(|e| format!("zenoh setting {key} = {value}: {e}"))
    };
    set(&mut config, "mode", "\"peer\"")?;
    set(&mut config, "connect/endpoints", &json(connect))?;
    set(&mut config, "listen/endpoints", &json(listen))?;
    set(&mut config, "scouting/multicast/enabled", "false")?;
    set(&mut config, "scouting/gossip/enabled", "false")?;
    if let Some(tls) = tls {
        set_tls(&mut config, tls, &set)?;
    }
    Ok(config)
}

/// Zenoh's TLS link settings for mutual authentication: the same identity whether this
/// end listens or connects, the other end's certificate required and checked against the
/// CA, and a listener's name checked by whoever dials it.
fn set_tls(
    config: &mut Config,
    tls: &TlsConfig,
    set: &dyn Fn(&mut Config, &str, &str) -> Result<(), String>,
) -> Result<(), String> {
    let path = |p: &std::path::Path| {
        serde_json::to_string(&p.to_string_lossy()).expect("a string serialises")
    };
    let certificate = path(&tls.certificate);
    let key = path(&tls.private_key);
    for (key_name, value) in [
        ("root_ca_certificate", path(&tls.ca_certificate)),
        ("listen_certificate", certificate.clone()),
        ("listen_private_key", key.clone()),
        ("connect_certificate", certificate),
        ("connect_private_key", key),
        ("enable_mtls", "true".into()),
        ("verify_name_on_connect", "true".into()),
    ] {
        set(config, &format!("transport/link/tls/{key_name}"), &value)?;
    }
    Ok(())
}

/// Opens the session (with a listed endpoint reachable, once connected to it; else after
/// Zenoh's scouting delay, the connection retried in the background).
pub fn open(endpoints: Endpoints) -> Result<Session, String> {
    let config = config(endpoints)?;
    let Endpoints {
        connect, listen, ..
    } = endpoints;
    zenoh::open(config).wait().map_err(|e| {
        format!("opening the Zenoh session (connect {connect:?}, listen {listen:?}): {e}")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_endpoints_and_no_scouting_are_set() {
        let connect = |list: &[String]| {
            config(Endpoints {
                connect: list,
                listen: &[],
                tls: None,
            })
        };
        let c = connect(&["tcp/127.0.0.1:7000".into()]).unwrap();
        let text = format!("{c}");
        assert!(text.contains("tcp/127.0.0.1:7000"), "{text}");
        assert!(
            connect(&["not an endpoint".into()]).is_err(),
            "zenoh refuses a malformed endpoint"
        );
    }

    #[test]
    fn tls_asks_for_the_other_ends_certificate() {
        let tls = TlsConfig {
            ca_certificate: "/etc/dimu/ca.pem".into(),
            certificate: "/etc/dimu/vehicle.pem".into(),
            private_key: "/etc/dimu/vehicle.key".into(),
        };
        let c = config(Endpoints {
            connect: &[],
            listen: &["tls/127.0.0.1:7000".into()],
            tls: Some(&tls),
        })
        .unwrap();
        let text = format!("{c}");
        for wanted in [
            "\"enable_mtls\":true",
            "\"root_ca_certificate\":\"/etc/dimu/ca.pem\"",
            "\"listen_certificate\":\"/etc/dimu/vehicle.pem\"",
            "\"connect_private_key\":\"/etc/dimu/vehicle.key\"",
            "\"verify_name_on_connect\":true",
        ] {
            assert!(text.contains(wanted), "{wanted} not in {text}");
        }
    }
}
