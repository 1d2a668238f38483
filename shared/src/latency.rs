//! Latency accounting (being written).
