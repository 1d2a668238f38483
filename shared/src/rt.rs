//! Real-time setup (being written).
