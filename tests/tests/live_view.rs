//! The live view: a sped-up `dimu run` with `pipeline.live_view_port` set serves its
//! viewable channels over the Foxglove WebSocket protocol while it runs, from
//! `dimu-live-view`, and the run still ends as it should.

mod foxglove_client;

use dimu_core::state::STATES;
use dimu_integration_tests::*;
use foxglove_client::{Client, Event};
use serde_json::Value;
use std::time::{Duration, Instant};

const LIMIT: Duration = Duration::from_secs(120);

/// Two pipelines pinned to the same two cores would each starve the other's live view (a
/// cold CI saw the first test's client come in after the last estimate): one at a time.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn exclusive() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

#[test]
fn a_foxglove_client_receives_the_estimates_while_the_run_goes_on() {
    let _one = exclusive();
    let dir = fresh_dir("live-view");
    let port = free_port();
    let port_setting = format!("pipeline.live_view_port={port}");
    let (scenario, _) = write_scenario(
        &dir,
        &["pipeline.time_scale=5", "run.duration_s=5", &port_setting],
    );
    let out = dir.join("run");
    let run = start_run(&scenario, &out);

    let mut client = Client::connect(port, Duration::from_secs(60)).expect("a live view");
    assert_eq!(
        client.protocol, "foxglove.sdk.v1",
        "the foxglove crate's name of the protocol"
    );
    assert_eq!(client.server_info["name"], "dimu live view");
    let topics: Vec<&str> = client.channels.iter().map(|c| c.topic.as_str()).collect();
    for topic in ["/estimate", "/tf", "/log", "/latency"] {
        assert!(
            topics.contains(&topic),
            "{topic} not advertised: {topics:?}"
        );
    }
    let estimate = client.channel("/estimate").expect("advertised").clone();
    assert_eq!(
        (
            estimate.encoding.as_str(),
            estimate.schema_name.as_str(),
            estimate.schema_encoding.as_str()
        ),
        ("json", "dimu.EstimateView", "jsonschema")
    );
    let schema: Value = serde_json::from_str(&estimate.schema).expect("a JSON schema");
    assert_eq!(schema["title"], "dimu.EstimateView");
    client.subscribe(7, estimate.id).expect("subscribed");

    // Until the launcher stops the live view at the end of the run.
    let started = Instant::now();
    let mut estimates = Vec::new();
    while started.elapsed() < LIMIT {
        match client.next().expect("the protocol") {
            Event::Data(d) => {
                assert_eq!(d.subscription_id, 7, "only what was subscribed to");
                let v: Value = serde_json::from_slice(&d.payload).expect("a JSON estimate");
                estimates.push((d.log_time_ns, v));
            }
            Event::Closed => break,
            Event::Text(_) | Event::Idle => {}
        }
    }
    let summary = summary_of_run_with_sidecar(run, &out, LIMIT, "live_view");
    assert_eq!(
        summary["live_view"]["url"],
        format!("ws://127.0.0.1:{port}")
    );

    // 5 s at 5x: 1 s of wall-clock time at 50 estimates a second, from whenever the client
    // came in; each one whole, in order, stamped with its sample's time on the run's clock.
    assert!(
        estimates.len() >= 3,
        "{} estimates received",
        estimates.len()
    );
    let mut last_index = None;
    for (log_time_ns, v) in &estimates {
        let index = v["sample_index"].as_u64().expect("sample_index");
        assert!(
            last_index < Some(index),
            "sample {index} after {last_index:?}"
        );
        last_index = Some(index);
        assert_eq!(*log_time_ns, index * 1_000_000, "1 kHz: the sample's time");
        assert_eq!(v["states"].as_object().expect("states").len(), STATES.len());
        assert!(v["states"][STATES[0].name]["plus_3sigma"].is_number());
        assert!(
            index % 100 == 0 || index == 4999,
            "sample {index}: decimated to 50 Hz of wall-clock time at 5x (and the last)"
        );
    }
    assert!(
        last_index.expect("some") <= 5000,
        "no sample after the run's 5000"
    );
    let log = std::fs::read_to_string(out.join("logs/live_view.log")).expect("its log");
    assert!(log.contains("stopped (SIGINT or SIGTERM)"), "{log}");
}

/// Issues 27 and 28: a client that offers only the published name of the protocol
/// (`foxglove.websocket.v1`: older Foxglove apps, Lichtblick, PlotJuggler) gets it and
/// receives `/estimate`; a page of another origin is refused (403) before any data, while
/// the Foxglove web app's origin and this machine's are let in.
#[test]
fn old_clients_get_in_and_foreign_pages_do_not() {
    let _one = exclusive();
    let dir = fresh_dir("live-view-gate");
    let port = free_port();
    let port_setting = format!("pipeline.live_view_port={port}");
    let (scenario, _) = write_scenario(
        &dir,
        &["pipeline.time_scale=2", "run.duration_s=6", &port_setting],
    );
    let out = dir.join("run");
    let run = start_run(&scenario, &out);
    let old_name = ["foxglove.websocket.v1"];
    let mut client = Client::connect_offering(port, Duration::from_secs(60), &old_name, None)
        .expect("a client offering the old name only");
    assert_eq!(client.protocol, "foxglove.websocket.v1");
    let estimate = client.channel("/estimate").expect("advertised").id;
    client.subscribe(1, estimate).expect("subscribed");
    let started = Instant::now();
    let mut received = 0;
    while received == 0 && started.elapsed() < LIMIT {
        match client.next().expect("the protocol") {
            Event::Data(d) => {
                let v: Value = serde_json::from_slice(&d.payload).expect("a JSON estimate");
                assert!(v["sample_index"].is_u64(), "{v}");
                received += 1;
            }
            Event::Closed => break,
            Event::Text(_) | Event::Idle => {}
        }
    }
    assert!(received > 0, "no estimate for the old protocol's client");
    let refused = Client::connect_offering(
        port,
        Duration::from_secs(5),
        &["foxglove.sdk.v1"],
        Some("https://evil.example"),
    )
    .err()
    .expect("a foreign page refused");
    assert!(refused.contains("403"), "{refused}");
    for origin in ["https://app.foxglove.dev", "http://localhost:5173"] {
        Client::connect_offering(
            port,
            Duration::from_secs(5),
            &["foxglove.sdk.v1"],
            Some(origin),
        )
        .unwrap_or_else(|e| panic!("{origin} refused: {e}"));
    }
    drop(client);
    summary_of_run_with_sidecar(run, &out, LIMIT, "live_view");
}
