//! `cargo run --release -p dimu-integration-tests --example live_view_client -- PORT`:
//! connects to a live view (retrying for up to a minute), subscribes to every channel and
//! counts what arrives until the server closes; then prints one JSON line. Used to keep a
//! client on the live view while BENCHMARKS.md measures the pipeline with it.

#[path = "../tests/foxglove_client/mod.rs"]
mod foxglove_client;

use foxglove_client::{Client, Event};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

fn main() -> Result<(), String> {
    let port: u16 = std::env::args()
        .nth(1)
        .and_then(|p| p.parse().ok())
        .ok_or("usage: live_view_client PORT")?;
    let mut client = Client::connect(port, Duration::from_secs(60))?;
    let channels = client.channels.clone();
    for (i, c) in channels.iter().enumerate() {
        client.subscribe(i as u32, c.id)?;
    }
    let started = Instant::now();
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut bytes = 0usize;
    while started.elapsed() < Duration::from_secs(600) {
        match client.next()? {
            Event::Data(d) => {
                let topic = channels[d.subscription_id as usize].topic.clone();
                *counts.entry(topic).or_default() += 1;
                bytes += d.payload.len();
            }
            Event::Closed => break,
            Event::Text(_) | Event::Idle => {}
        }
    }
    println!(
        "{}",
        serde_json::json!({ "messages": counts, "payload_bytes": bytes, "seconds": started.elapsed().as_secs_f64() })
    );
    Ok(())
}
