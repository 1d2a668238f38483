//! The run report's health section: the filter's health events (the spare logic's: a unit
//! out and back in, isolated, re-estimated, a platform off its profile), from the
//! `health.json` the filter process writes once it has left real time
//! ([`dimu_runtime::health_record`]). A filter that did not finish leaves no record; the
//! report says so and goes on.

use dimu_runtime::health_record::HealthRecord;
use serde_json::{Value, json};
use std::path::Path;

/// What the report says when the filter left no record.
pub const NO_RECORD: &str = "no health record: the filter did not finish";

/// The health record of the run in `dir`: the `summary.json` entry (`"health"`) and the
/// report's lines.
pub fn read(dir: &Path) -> (Value, Vec<String>) {
    match HealthRecord::read(dir) {
        Ok(Some(record)) => (
            json!({
                "recorded": true,
                "spare": record.spare,
                "events": record.events,
                "capacity": record.capacity,
                "beyond_capacity": record.beyond_capacity,
            }),
            lines(&record),
        ),
        Ok(None) => (
            json!({"recorded": false, "note": NO_RECORD}),
            vec![format!("Health: {NO_RECORD}.")],
        ),
        Err(e) => {
            let note = format!("health record unreadable: {e}");
            (
                json!({"recorded": false, "note": note}),
                vec![format!("Health: {note}.")],
            )
        }
    }
}

/// The report's lines for `record` (`dimu simulate` prints the same).
pub fn lines(record: &HealthRecord) -> Vec<String> {
    if !record.spare {
        return vec!["Health: the spare logic was off (filter.redundancy = false).".to_string()];
    }
    if record.events.is_empty() {
        return vec!["Health: no events (both units in throughout).".to_string()];
    }
    let mut lines = vec!["Health (the filter's spare logic):".to_string()];
    for e in &record.events {
        lines.push(format!("  {:>9.3} s  {}  {}", e.time_s, e.unit, e.what));
    }
    if record.beyond_capacity > 0 {
        lines.push(format!(
            "  and {} more events beyond the {} kept",
            record.beyond_capacity, record.capacity
        ));
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_runtime::health_record::HealthEventRecord;

    fn scratch_dir(test: &str) -> std::path::PathBuf {
        let dir =
            std::env::temp_dir().join(format!("dimu-report-health-{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// A filter killed before its end leaves no file: the report says so, and it is no
    /// error.
    #[test]
    fn no_record_is_said_so() {
        let dir = scratch_dir("none");
        let (json, lines) = read(&dir);
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(json["recorded"], false);
        assert_eq!(json["note"], NO_RECORD);
        assert_eq!(lines, [format!("Health: {NO_RECORD}.")]);
    }

    /// One line per event, and the count beyond capacity.
    #[test]
    fn events_are_listed_with_what_was_not_kept() {
        let dir = scratch_dir("events");
        let event = |time_s, kind: &str, what: &str| HealthEventRecord {
            time_s,
            unit: "imu_b".into(),
            kind: kind.into(),
            what: what.into(),
        };
        let record = HealthRecord {
            spare: true,
            events: vec![
                event(8.002, "out", "imu_b out: imu_b stuck"),
                event(10.2, "back", "imu_b back in"),
            ],
            capacity: 2,
            beyond_capacity: 3,
        };
        record.write(&dir).unwrap();
        let (json, lines) = read(&dir);
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(json["recorded"], true);
        assert_eq!(json["events"][1]["kind"], "back");
        assert_eq!(json["beyond_capacity"], 3);
        assert_eq!(lines.len(), 4, "{lines:?}");
        assert_eq!(lines[1], "      8.002 s  imu_b  imu_b out: imu_b stuck");
        assert_eq!(lines[3], "  and 3 more events beyond the 2 kept");
    }
}
