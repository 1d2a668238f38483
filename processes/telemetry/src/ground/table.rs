//! What the ground shows: the latest message of each key, as a table redrawn in place (plain
//! ANSI: home, clear). A plain function of what was received.

use dimu_core::scenario::TelemetryTopic;
use dimu_core::state::STATES;
use serde_json::Value;
use std::collections::BTreeMap;
use std::fmt::Write;

/// Fault lines kept for the table.
pub const FAULT_LINES: usize = 6;

/// Everything received so far, as the table needs it.
#[derive(Debug, Default)]
pub struct GroundView {
    /// The latest payload of each key.
    pub latest: BTreeMap<String, Value>,
    /// Messages per topic.
    pub counts: BTreeMap<&'static str, u64>,
    /// Payloads that were not JSON or not of a known topic.
    pub unreadable: u64,
    /// The latest fault lines, `(key, payload)`, oldest first.
    pub faults: Vec<(String, Value)>,
}

impl GroundView {
    /// One received message; `None` if its payload is not JSON or its key names no topic.
    pub fn take(&mut self, key: &str, payload: &[u8]) -> Option<(TelemetryTopic, Value)> {
        let (Some(topic), Ok(value)) = (
            TelemetryTopic::of_key(key),
            serde_json::from_slice::<Value>(payload),
        ) else {
            self.unreadable += 1;
            return None;
        };
        *self.counts.entry(topic.name()).or_default() += 1;
        if topic == TelemetryTopic::Faults {
            self.faults.push((key.to_string(), value.clone()));
            if self.faults.len() > FAULT_LINES {
                self.faults.remove(0);
            }
        }
        self.latest.insert(key.to_string(), value.clone());
        Some((topic, value))
    }

    fn latest_of(&self, topic: TelemetryTopic) -> impl Iterator<Item = (&String, &Value)> {
        self.latest
            .iter()
            .filter(move |(k, _)| TelemetryTopic::of_key(k) == Some(topic))
    }
}

fn number(v: &Value, digits: usize) -> String {
    v.as_f64()
        .map(|x| format!("{x:.digits$}"))
        .unwrap_or_else(|| "-".into())
}

/// The table under `header`, about 80 columns wide (no escape codes: the caller clears the
/// screen).
pub fn render(view: &GroundView, header: &str) -> String {
    let mut out = String::new();
    let counts: Vec<String> = view
        .counts
        .iter()
        .map(|(t, n)| format!("{t} {n}"))
        .collect();
    let _ = writeln!(out, "{header}");
    let _ = writeln!(
        out,
        "received: {}{}",
        if counts.is_empty() {
            "nothing yet".into()
        } else {
            counts.join(", ")
        },
        if view.unreadable > 0 {
            format!(", {} unreadable", view.unreadable)
        } else {
            String::new()
        }
    );
    for (key, e) in view.latest_of(TelemetryTopic::Estimate) {
        let _ = writeln!(
            out,
            "\n{key}: sample {} at {} s, {}, NIS {}{}{}",
            e["sample_index"],
            number(&e["time_s"], 3),
            e["outcome"].as_str().unwrap_or("-"),
            number(&e["nis"], 2),
            if e["refused"] == true {
                ", REFUSED"
            } else {
                ""
            },
            if e["end_of_run"] == true {
                ", the run's last sample"
            } else {
                ""
            },
        );
        let _ = writeln!(out, "  {:<18} {:>14} {:>12}", "state", "estimate", "sigma");
        for s in &STATES {
            let state = &e["states"][s.name];
            let _ = writeln!(
                out,
                "  {:<18} {:>14} {:>12}",
                s.name,
                number(&state["estimate"], 4),
                number(&state["sigma"], 4)
            );
        }
    }
    for (key, a) in view.latest_of(TelemetryTopic::Attitude) {
        let q = |name: &str| {
            (0..4)
                .map(|i| number(&a[name][i], 5))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let _ = writeln!(
            out,
            "\n{key}: sample {}{}\n  compensated wxyz {}\n  raw wxyz         {}",
            a["sample_index"],
            if a["degraded"] == true {
                ", DEGRADED"
            } else {
                ""
            },
            q("compensated_wxyz"),
            q("raw_wxyz")
        );
    }
    for (key, h) in view.latest_of(TelemetryTopic::Health) {
        let f = &h["filter"];
        let s = &h["since_start"];
        let _ = writeln!(
            out,
            "\n{key}: sample {}\n  filter: updated {}, gated {}, re-anchored {}, refused {}\n  \
             since start: {} samples suspect, {} estimates refused, {} attitudes degraded; \
             telemetry lost {} in its queues",
            h["sample_index"],
            f["updated"],
            f["gated"],
            f["reanchored"],
            f["refused"],
            s["samples_suspect"],
            s["estimates_refused"],
            s["attitudes_degraded"],
            h["telemetry"]["lost_in_queues"]
        );
    }
    for (key, l) in view.latest_of(TelemetryTopic::Latency) {
        let _ = writeln!(
            out,
            "\n{key}: second {} of the run, us from the sample's instant",
            l["second"]
        );
        if let Some(topics) = l["from_sample_instant"].as_object() {
            for (topic, s) in topics {
                let _ = writeln!(
                    out,
                    "  {topic:<14} p50 {:>8} p99 {:>8} max {:>8}",
                    number(&s["p50_us"], 0),
                    number(&s["p99_us"], 0),
                    number(&s["max_us"], 0)
                );
            }
        }
    }
    if !view.faults.is_empty() {
        let _ = writeln!(out, "\nfaults (latest {}):", view.faults.len());
        for (key, f) in &view.faults {
            let _ = writeln!(
                out,
                "  {key}: {}: {}",
                f["name"].as_str().unwrap_or("-"),
                f["message"].as_str().unwrap_or("-")
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_shows_the_latest_of_each_topic_and_counts_the_rest() {
        let mut view = GroundView::default();
        let estimate = |i: u64| {
            format!(
                r#"{{"sample_index":{i},"time_s":{},"outcome":"updated","nis":1.5,"refused":false,
                   "end_of_run":false,"states":{{"{}":{{"estimate":12.5,"sigma":0.25}}}}}}"#,
                i as f64 / 1000.0,
                STATES[5].name
            )
        };
        view.take("dimu/v/estimate", estimate(100).as_bytes())
            .unwrap();
        view.take("dimu/v/estimate", estimate(200).as_bytes())
            .unwrap();
        for i in 0..8 {
            let line = format!(r#"{{"name":"filter","message":"line {i}"}}"#);
            view.take("dimu/v/faults", line.as_bytes()).unwrap();
        }
        assert!(view.take("dimu/v/estimate", b"not json").is_none());
        assert!(view.take("dimu/v/other", b"{}").is_none());
        let table = render(&view, "dimu ground");
        assert!(
            table.contains("estimate 2, faults 8, 2 unreadable"),
            "{table}"
        );
        assert!(
            table.contains("sample 200 at 0.200 s, updated, NIS 1.50"),
            "{table}"
        );
        assert!(
            table.contains(&format!(
                "{:<18} {:>14} {:>12}",
                STATES[5].name, "12.5000", "0.2500"
            )),
            "{table}"
        );
        assert!(
            !table.contains("line 1\n") && table.contains("line 7"),
            "only the latest {FAULT_LINES}"
        );
        assert_eq!(view.faults.len(), FAULT_LINES);
    }
}
