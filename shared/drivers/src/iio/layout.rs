//! Where each enabled channel sits in a scan, computed as the kernel's
//! `iio_compute_scan_bytes()` does (drivers/iio/industrialio-buffer.c; the layout is
//! described in Documentation/iio/iio_devbuf.rst and sysfs-bus-iio, `in_*_index`):
//! enabled channels in increasing scan index, the timestamp last, each element aligned to
//! its own size (`storagebits / 8 * repeat`), the scan padded to a multiple of the largest
//! element.

use crate::error::{DriverError, Result};
use crate::iio::scan_type::ScanType;

/// The channel name of the software timestamp (`in_timestamp_*`).
pub const TIMESTAMP: &str = "timestamp";

/// One scan element as `scan_elements/` describes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScanElement {
    /// The channel name without `in_` and the attribute suffix, e.g. `anglvel_x`.
    pub name: String,
    /// `in_<name>_index`: its order in the scan.
    pub index: u32,
    /// `in_<name>_type`.
    pub scan_type: ScanType,
    /// `in_<name>_en`.
    pub enabled: bool,
}

/// One element's place in the scan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LayoutElement {
    /// Channel name.
    pub name: String,
    /// Scan index.
    pub index: u32,
    /// Storage format.
    pub scan_type: ScanType,
    /// Byte offset of the element in the scan.
    pub offset_bytes: usize,
    /// Position of its first value in [`Scan::values`].
    pub first_value: usize,
}

/// The byte layout of one scan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScanLayout {
    elements: Vec<LayoutElement>,
    scan_bytes: usize,
    value_count: usize,
    timestamp: Option<usize>,
}

/// One decoded scan: every value in layout order (repeats flattened), and the timestamp
/// when the layout has one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Scan {
    /// The values, in [`ScanLayout::elements`] order.
    pub values: Vec<i64>,
    /// The `timestamp` element, ns on the device's `current_timestamp_clock`.
    pub timestamp_ns: Option<i64>,
}

impl ScanLayout {
    /// The layout of the enabled elements among `elements` (disabled ones are skipped).
    pub fn from_elements(elements: &[ScanElement]) -> ScanLayout {
        let mut enabled: Vec<&ScanElement> = elements.iter().filter(|e| e.enabled).collect();
        // Increasing index, but the timestamp last whatever its index, as the kernel
        // appends it after the scan mask's channels.
        enabled.sort_by_key(|e| (e.name == TIMESTAMP, e.index));
        let mut offset = 0usize;
        let mut largest = 1usize;
        let mut first_value = 0usize;
        let mut out = Vec::with_capacity(enabled.len());
        for e in enabled {
            let size = e.scan_type.element_bytes();
            offset = align_up(offset, size);
            out.push(LayoutElement {
                name: e.name.clone(),
                index: e.index,
                scan_type: e.scan_type,
                offset_bytes: offset,
                first_value,
            });
            offset += size;
            largest = largest.max(size);
            first_value += e.scan_type.repeat as usize;
        }
        let timestamp = out.iter().position(|e| e.name == TIMESTAMP);
        ScanLayout {
            scan_bytes: align_up(offset, largest),
            elements: out,
            value_count: first_value,
            timestamp,
        }
    }

    /// The elements, in scan order.
    pub fn elements(&self) -> &[LayoutElement] {
        &self.elements
    }

    /// Bytes per scan (what one read of the char device returns per scan).
    pub fn scan_bytes(&self) -> usize {
        self.scan_bytes
    }

    /// Values per scan (repeats counted).
    pub fn value_count(&self) -> usize {
        self.value_count
    }

    /// The element of channel `name`.
    pub fn element(&self, name: &str) -> Option<&LayoutElement> {
        self.elements.iter().find(|e| e.name == name)
    }

    /// Whether the scan carries a timestamp.
    pub fn has_timestamp(&self) -> bool {
        self.timestamp.is_some()
    }

    /// Decodes one scan; `None` unless `bytes.len() == scan_bytes()`.
    pub fn decode(&self, bytes: &[u8]) -> Option<Scan> {
        if bytes.len() != self.scan_bytes {
            return None;
        }
        let mut values = Vec::with_capacity(self.value_count);
        for e in &self.elements {
            let n = e.scan_type.value_bytes();
            for r in 0..e.scan_type.repeat as usize {
                let at = e.offset_bytes + r * n;
                values.push(e.scan_type.decode_value(bytes.get(at..at + n)?));
            }
        }
        let timestamp_ns = self
            .timestamp
            .and_then(|i| self.elements.get(i))
            .and_then(|e| values.get(e.first_value).copied());
        Some(Scan {
            values,
            timestamp_ns,
        })
    }

    /// Encodes one scan from its values in layout order (the inverse of
    /// [`ScanLayout::decode`]); padding is zero.
    pub fn encode(&self, values: &[i64]) -> Result<Vec<u8>> {
        if values.len() != self.value_count {
            return Err(DriverError::InvalidArgument(format!(
                "a scan of this layout has {} values, got {}",
                self.value_count,
                values.len()
            )));
        }
        let mut out = vec![0u8; self.scan_bytes];
        for e in &self.elements {
            let n = e.scan_type.value_bytes();
            for r in 0..e.scan_type.repeat as usize {
                let at = e.offset_bytes + r * n;
                let value = values[e.first_value + r];
                e.scan_type.encode_value(value, &mut out[at..at + n])?;
            }
        }
        Ok(out)
    }
}

impl Scan {
    /// The values of channel `name` (one per repeat).
    pub fn channel<'a>(&'a self, layout: &ScanLayout, name: &str) -> Option<&'a [i64]> {
        let e = layout.element(name)?;
        self.values
            .get(e.first_value..e.first_value + e.scan_type.repeat as usize)
    }
}

/// `offset` rounded up to a multiple of `size` (the kernel's `ALIGN()`, which all in-tree
/// element sizes, powers of two, satisfy).
fn align_up(offset: usize, size: usize) -> usize {
    if size <= 1 {
        offset
    } else {
        offset.div_ceil(size) * size
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn el(name: &str, index: u32, ty: &str, enabled: bool) -> ScanElement {
        ScanElement {
            name: name.into(),
            index,
            scan_type: ScanType::parse(ty, Path::new("t")).unwrap(),
            enabled,
        }
    }

    #[test]
    fn adis16470_gyro_and_timestamp() {
        let els = [
            el("timestamp", 7, "le:s64/64>>0", true),
            el("anglvel_z", 2, "be:s32/32>>0", true),
            el("anglvel_x", 0, "be:s32/32>>0", true),
            el("accel_x", 3, "be:s32/32>>0", false),
            el("anglvel_y", 1, "be:s32/32>>0", true),
            el("temp0", 6, "be:s16/16>>0", false),
        ];
        let l = ScanLayout::from_elements(&els);
        let offs: Vec<_> = l
            .elements()
            .iter()
            .map(|e| (e.name.as_str(), e.offset_bytes))
            .collect();
        assert_eq!(
            offs,
            [
                ("anglvel_x", 0),
                ("anglvel_y", 4),
                ("anglvel_z", 8),
                ("timestamp", 16)
            ]
        );
        assert_eq!(l.scan_bytes(), 24);
    }

    #[test]
    fn odd_sizes_pad_to_the_largest_element() {
        // s16 ×3 then u8: 0,2,4,6 → 7 bytes, padded to 8.
        let l = ScanLayout::from_elements(&[
            el("a", 0, "le:s16/16>>0", true),
            el("b", 1, "le:s16/16>>0", true),
            el("c", 2, "le:s16/16>>0", true),
            el("d", 3, "le:u8/8>>0", true),
        ]);
        assert_eq!(l.elements()[3].offset_bytes, 6);
        assert_eq!(l.scan_bytes(), 8);
        // u8 then s32: the s32 aligns to 4.
        let l = ScanLayout::from_elements(&[
            el("a", 0, "le:u8/8>>0", true),
            el("b", 1, "le:s32/32>>0", true),
        ]);
        assert_eq!(l.elements()[1].offset_bytes, 4);
        assert_eq!(l.scan_bytes(), 8);
        // A repeated element (quaternion, 4 × s32 = 16 bytes) aligns to its whole size.
        let l = ScanLayout::from_elements(&[
            el("a", 0, "le:s16/16>>0", true),
            el("rot_quaternion", 1, "le:s32/32X4>>0", true),
        ]);
        assert_eq!(l.elements()[1].offset_bytes, 16);
        assert_eq!(l.scan_bytes(), 32);
        assert_eq!(l.value_count(), 5);
    }

    #[test]
    fn encode_decode_round_trip() {
        let l = ScanLayout::from_elements(&[
            el("anglvel_x", 0, "le:s12/16>>4", true),
            el("q", 1, "be:s16/16X2>>0", true),
            el("timestamp", 2, "le:s64/64>>0", true),
        ]);
        let values = [-7, 300, -300, 123_456_789_000];
        let bytes = l.encode(&values).unwrap();
        assert_eq!(bytes.len(), l.scan_bytes());
        let scan = l.decode(&bytes).unwrap();
        assert_eq!(scan.values, values);
        assert_eq!(scan.timestamp_ns, Some(123_456_789_000));
        assert_eq!(scan.channel(&l, "q"), Some(&[300, -300][..]));
        assert!(l.decode(&bytes[1..]).is_none());
        assert!(l.encode(&values[1..]).is_err());
    }
}
