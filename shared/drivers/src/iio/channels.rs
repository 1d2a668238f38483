//! A device's channel description in sysfs (Documentation/ABI/testing/sysfs-bus-iio):
//! `scan_elements/in_<chan>_{en,index,type}` and the `in_<chan>_scale` / `in_<chan>_offset`
//! attributes, separate per channel or shared by channel type (`in_<type>_scale`).

use std::path::{Path, PathBuf};

use crate::error::{DriverError, Result};
use crate::iio::layout::ScanElement;
use crate::iio::scan_type::ScanType;
use crate::sysfs;

/// The IIO convention of a channel's value in SI units: `(raw + offset) * scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelCalibration {
    /// SI units per count (`in_*_scale`; rad/s for `anglvel`, rad for `deltaangl`).
    pub scale: f64,
    /// Counts added before scaling (`in_*_offset`, 0 when absent).
    pub offset: f64,
}

/// Every scan element of `scan_elements_dir`, in increasing scan index.
pub fn read_scan_elements(scan_elements_dir: &Path) -> Result<Vec<ScanElement>> {
    let mut out = Vec::new();
    for file in sysfs::list_dir(scan_elements_dir)? {
        let Some(name) = file.strip_prefix("in_").and_then(|f| f.strip_suffix("_en")) else {
            continue;
        };
        let attr = |suffix: &str| scan_elements_dir.join(format!("in_{name}_{suffix}"));
        let type_path = attr("type");
        let type_text = sysfs::read_trimmed(&type_path)?;
        out.push(ScanElement {
            name: name.to_string(),
            index: sysfs::read_parsed(&attr("index"), "a scan index (unsigned integer)")?,
            scan_type: ScanType::parse(&type_text, &type_path)?,
            enabled: sysfs::read_bool(&attr("en"))?,
        });
    }
    out.sort_by_key(|e| e.index);
    Ok(out)
}

/// The channel type of a channel name: its leading letters (`anglvel_x` → `anglvel`,
/// `voltage0` → `voltage`), the prefix of attributes shared by type.
pub fn channel_type(channel: &str) -> &str {
    let end = channel
        .find(|c: char| !c.is_ascii_alphabetic())
        .unwrap_or(channel.len());
    &channel[..end]
}

/// The paths the ABI allows for attribute `what` (`scale`, `offset`) of `channel`, in the
/// order the kernel's precedence implies: separate, then shared by type.
pub fn attribute_candidates(device_dir: &Path, channel: &str, what: &str) -> Vec<PathBuf> {
    let mut out = vec![device_dir.join(format!("in_{channel}_{what}"))];
    let ty = channel_type(channel);
    if ty != channel {
        out.push(device_dir.join(format!("in_{ty}_{what}")));
    }
    out
}

/// The `scale` attribute that holds `channel`'s scale.
pub fn scale_path(device_dir: &Path, channel: &str) -> Result<PathBuf> {
    let scales = attribute_candidates(device_dir, channel, "scale");
    sysfs::first_existing(&scales)
        .cloned()
        .ok_or_else(|| DriverError::MissingAttribute {
            what: format!("scale of channel `{channel}`"),
            candidates: scales.clone(),
        })
}

/// The scale (required) and offset (0 when absent) of `channel`.
pub fn read_calibration(device_dir: &Path, channel: &str) -> Result<ChannelCalibration> {
    let scales = attribute_candidates(device_dir, channel, "scale");
    let scale_path =
        sysfs::first_existing(&scales).ok_or_else(|| DriverError::MissingAttribute {
            what: format!("scale of channel `{channel}`"),
            candidates: scales.clone(),
        })?;
    let scale = read_f64(scale_path)?;
    let offsets = attribute_candidates(device_dir, channel, "offset");
    let offset = match sysfs::first_existing(&offsets) {
        Some(p) => read_f64(p)?,
        None => 0.0,
    };
    Ok(ChannelCalibration { scale, offset })
}

fn read_f64(path: &Path) -> Result<f64> {
    let v: f64 = sysfs::read_parsed(path, "a decimal number")?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(DriverError::BadValue {
            path: path.to_path_buf(),
            text: v.to_string(),
            what: "a finite decimal number",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channel_types() {
        assert_eq!(channel_type("anglvel_x"), "anglvel");
        assert_eq!(channel_type("deltaangl_z"), "deltaangl");
        assert_eq!(channel_type("temp0"), "temp");
        assert_eq!(channel_type("timestamp"), "timestamp");
    }
}
