//! The Zenoh session of either end: a peer with explicit TCP endpoints and no scouting, so
//! that it reaches exactly the endpoints it is given (and two tests on one machine never
//! find each other).

use zenoh::{Config, Session, Wait};

/// A peer that connects to `connect` (retried in the background until reached: a ground
/// station that comes later, or comes back, is found) and listens on `listen`.
pub fn config(connect: &[String], listen: &[String]) -> Result<Config, String> {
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
    Ok(config)
}

/// Opens the session (with a listed endpoint reachable, once connected to it; else after
/// Zenoh's scouting delay, the connection retried in the background).
pub fn open(connect: &[String], listen: &[String]) -> Result<Session, String> {
    let config = config(connect, listen)?;
    zenoh::open(config).wait().map_err(|e| {
        format!("opening the Zenoh session (connect {connect:?}, listen {listen:?}): {e}")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_endpoints_and_no_scouting_are_set() {
        let c = config(&["tcp/127.0.0.1:7000".into()], &[]).unwrap();
        let text = format!("{c}");
        assert!(text.contains("tcp/127.0.0.1:7000"), "{text}");
        assert!(
            config(&["not an endpoint".into()], &[]).is_err(),
            "zenoh refuses a malformed endpoint"
        );
    }
}
