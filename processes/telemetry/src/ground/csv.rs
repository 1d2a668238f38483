//! Every received message as CSV rows, one per field: `message,received_s,key,field,value`
//! (the message's number, seconds since the ground started, its key expression, the field's
//! dotted path in the JSON payload, e.g. `states.bias_b_x_deg_h.sigma`, and its value). One
//! shape for every topic, so a new field needs no new column.

use serde_json::Value;
use std::fmt::Write;

pub const HEADER: &str = "message,received_s,key,field,value";

/// Appends the rows of one message (each ending in a newline) to `out`.
pub fn rows(out: &mut String, message: u64, received_s: f64, key: &str, value: &Value) {
    let mut fields = Vec::new();
    flatten("", value, &mut fields);
    for (field, v) in fields {
        writeln!(
            out,
            "{message},{received_s:.6},{},{},{}",
            quote(key),
            quote(&field),
            quote(&v)
        )
        .expect("write to String");
    }
}

/// `(dotted path, value as text)` of every leaf of `value`: numbers as JSON writes them
/// (shortest round trip), null as empty.
fn flatten(path: &str, value: &Value, out: &mut Vec<(String, String)>) {
    let child = |k: &str| {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}.{k}")
        }
    };
    match value {
        Value::Object(map) => map.iter().for_each(|(k, v)| flatten(&child(k), v, out)),
        Value::Array(items) => items
            .iter()
            .enumerate()
            .for_each(|(i, v)| flatten(&child(&i.to_string()), v, out)),
        Value::Null => out.push((path.to_string(), String::new())),
        Value::String(s) => out.push((path.to_string(), s.clone())),
        other => out.push((path.to_string(), other.to_string())),
    }
}

/// A CSV field, quoted when it holds a comma, a quote or a line break.
fn quote(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_message_becomes_one_row_per_leaf() {
        let mut out = String::new();
        let v = json!({"sample_index": 5, "states": {"a_ppm": {"estimate": 0.1, "sigma": null}},
                       "q": [1.0, 0.5], "message": "a, \"b\""});
        rows(&mut out, 3, 1.25, "dimu/v/estimate", &v);
        let mut lines: Vec<&str> = out.lines().collect();
        lines.sort_unstable();
        assert_eq!(
            lines,
            [
                "3,1.250000,dimu/v/estimate,message,\"a, \"\"b\"\"\"",
                "3,1.250000,dimu/v/estimate,q.0,1.0",
                "3,1.250000,dimu/v/estimate,q.1,0.5",
                "3,1.250000,dimu/v/estimate,sample_index,5",
                "3,1.250000,dimu/v/estimate,states.a_ppm.estimate,0.1",
                "3,1.250000,dimu/v/estimate,states.a_ppm.sigma,",
            ]
        );
    }
}
