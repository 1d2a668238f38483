//! The sysfs writes that start a buffered IIO device, as data: what the driver does, and
//! what a model of the kernel ([`crate::fake::IioCoreRules`]) judges, since a file in a fake
//! tree takes any write in any order. The order is the kernel's: scan elements, rate, clock
//! and trigger while the buffer is off (`iio_scan_el_store` and `iio_trigger_write_current`
//! answer EBUSY while it runs), the enable last (`iio_verify_update` needs the trigger and
//! at least one element).

use std::path::PathBuf;

use crate::iio::layout::ScanElement;

/// `value` written to the attribute at `attr` (relative to the device's sysfs directory).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AttrWrite {
    /// E.g. `scan_elements/in_anglvel_x_en`, `trigger/current_trigger`, `buffer/enable`.
    pub attr: String,
    /// The text written.
    pub value: String,
}

impl AttrWrite {
    fn new(attr: impl Into<String>, value: impl Into<String>) -> AttrWrite {
        AttrWrite {
            attr: attr.into(),
            value: value.into(),
        }
    }

    /// Whether this write enables the buffer.
    pub fn is_enable(&self) -> bool {
        self.attr == "buffer/enable" && self.value == "1"
    }
}

/// What the plan is made from.
#[derive(Debug, Clone)]
pub struct BufferPlanInputs<'a> {
    /// Every scan element of the device.
    pub elements: &'a [ScanElement],
    /// The elements to enable.
    pub wanted: &'a [String],
    /// The rate attribute and the rate, Hz, when one is written.
    pub rate: Option<(PathBuf, f64)>,
    /// Whether to write `current_timestamp_clock` = `monotonic`.
    pub timestamp_clock: bool,
    /// The trigger's name.
    pub trigger: &'a str,
    /// `buffer/length`, scans.
    pub buffer_length: u32,
    /// `buffer/watermark`, scans, when given.
    pub watermark: Option<u32>,
}

/// The writes, in order, that start the buffer (it is disabled when they begin).
pub fn buffer_writes(inputs: &BufferPlanInputs) -> Vec<AttrWrite> {
    let mut out = Vec::new();
    for e in inputs.elements {
        let on = inputs.wanted.contains(&e.name);
        out.push(AttrWrite::new(
            format!("scan_elements/in_{}_en", e.name),
            if on { "1" } else { "0" },
        ));
    }
    if let Some((path, hz)) = &inputs.rate {
        let name = path.file_name().map_or("sampling_frequency".into(), |n| {
            n.to_string_lossy().into_owned()
        });
        out.push(AttrWrite::new(name, crate::iio::device::format_hz(*hz)));
    }
    if inputs.timestamp_clock {
        out.push(AttrWrite::new("current_timestamp_clock", "monotonic"));
    }
    out.push(AttrWrite::new("trigger/current_trigger", inputs.trigger));
    out.push(AttrWrite::new(
        "buffer/length",
        inputs.buffer_length.to_string(),
    ));
    if let Some(w) = inputs.watermark {
        out.push(AttrWrite::new("buffer/watermark", w.to_string()));
    }
    out.push(AttrWrite::new("buffer/enable", "1"));
    out
}
