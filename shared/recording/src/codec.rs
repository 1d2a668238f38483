//! The byte encoding of a message in the log: its `#[repr(C)]` memory image, written field by
//! field in little-endian order, without `unsafe`.
//!
//! The encoding is made where the messages are declared: each `message!` declaration in
//! [`dimu_runtime::messages`] implements [`dimu_runtime::plain::Plain`] (and so [`Encoded`])
//! from its one field list, with the compile-time checks that the fields cover the struct
//! without padding. This module names it for the recorder.

pub use dimu_runtime::plain::Encoded;
