//! Which IIO device a scenario means. A driver names its devices after the part, so two
//! identical gyros on one board both read `adis16470` in `name`; they differ in `label`
//! (the device tree's `label` property, which the IIO core exposes), in the bus device they
//! hang from (`/sys/bus/iio/devices/iio:deviceN` links into `/sys/devices/.../spi0.0/`),
//! and in N. Every criterion the scenario gives must hold, and exactly one device may
//! match.

use std::path::{Path, PathBuf};

use crate::error::{DriverError, Result};
use crate::sysfs;

/// What picks a device.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct IioSelector {
    /// The `name` file.
    pub name: String,
    /// The `label` file, when given.
    pub label: Option<String>,
    /// The parent bus device's directory name (`spi0.0`), when given.
    pub bus_device: Option<String>,
    /// N of `iio:deviceN`, when given.
    pub index: Option<u32>,
}

impl IioSelector {
    /// The device named `name`, whichever it is (there must be one only).
    pub fn by_name(name: &str) -> IioSelector {
        IioSelector {
            name: name.to_string(),
            ..Default::default()
        }
    }

    /// Whether `candidate` is the device meant.
    pub fn matches(&self, candidate: &IioCandidate) -> bool {
        candidate.name == self.name
            && self
                .label
                .as_ref()
                .is_none_or(|l| candidate.label.as_ref() == Some(l))
            && self
                .bus_device
                .as_ref()
                .is_none_or(|b| candidate.bus_device.as_ref() == Some(b))
            && self.index.is_none_or(|i| candidate.index == i)
    }

    /// `adis16470, label imu_b, on spi1.0, iio:device1`: what is asked for.
    pub fn describe(&self) -> String {
        let mut s = self.name.clone();
        if let Some(l) = &self.label {
            s.push_str(&format!(", label {l}"));
        }
        if let Some(b) = &self.bus_device {
            s.push_str(&format!(", on {b}"));
        }
        if let Some(i) = self.index {
            s.push_str(&format!(", iio:device{i}"));
        }
        s
    }
}

/// One `iio:deviceN` as sysfs describes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IioCandidate {
    /// N.
    pub index: u32,
    /// `iio:deviceN`.
    pub entry: String,
    /// `<sys>/bus/iio/devices/iio:deviceN`.
    pub dir: PathBuf,
    /// The `name` file.
    pub name: String,
    /// The `label` file, when the device has one.
    pub label: Option<String>,
    /// The directory `iio:deviceN` sits in under `/sys/devices`, when it is a link there.
    pub bus_device: Option<String>,
}

impl IioCandidate {
    /// `adis16470 (iio:device0, label imu_a, on spi0.0)`.
    pub fn describe(&self) -> String {
        let mut s = format!("{} ({}", self.name, self.entry);
        if let Some(l) = &self.label {
            s.push_str(&format!(", label {l}"));
        }
        if let Some(b) = &self.bus_device {
            s.push_str(&format!(", on {b}"));
        }
        s.push(')');
        s
    }
}

/// Every `iio:deviceN` under `root` (`<sys>/bus/iio/devices`), in increasing N.
pub fn candidates(root: &Path) -> Result<Vec<IioCandidate>> {
    let entries = if root.is_dir() {
        sysfs::list_dir(root)?
    } else {
        Vec::new()
    };
    let mut out = Vec::new();
    for entry in entries {
        let Some(index) = sysfs::index_after(&entry, "iio:device") else {
            continue;
        };
        let dir = root.join(&entry);
        let label_path = dir.join("label");
        let label = if label_path.exists() {
            Some(sysfs::read_trimmed(&label_path)?)
        } else {
            None
        };
        out.push(IioCandidate {
            index,
            name: sysfs::read_trimmed(&dir.join("name"))?,
            label,
            bus_device: bus_device_of(&dir),
            entry,
            dir,
        });
    }
    out.sort_by_key(|c| c.index);
    Ok(out)
}

/// The parent directory's name of what `dir` links to, when it links into a `devices`
/// tree (the kernel's `/sys/bus/iio/devices/iio:deviceN -> ../../../devices/.../spi0.0/iio:deviceN`).
fn bus_device_of(dir: &Path) -> Option<String> {
    if !dir.symlink_metadata().ok()?.file_type().is_symlink() {
        return None;
    }
    let real = std::fs::canonicalize(dir).ok()?;
    Some(real.parent()?.file_name()?.to_string_lossy().into_owned())
}

/// The one candidate under `root` that `selector` matches.
pub fn select(root: &Path, selector: &IioSelector) -> Result<IioCandidate> {
    let all = candidates(root)?;
    let mut matching: Vec<IioCandidate> = all
        .iter()
        .filter(|c| selector.matches(c))
        .cloned()
        .collect();
    match matching.len() {
        1 => Ok(matching.remove(0)),
        0 => Err(DriverError::DeviceNotFound {
            subsystem: "iio",
            wanted: selector.describe(),
            root: root.to_path_buf(),
            found: all.iter().map(IioCandidate::describe).collect(),
        }),
        _ => Err(DriverError::InvalidArgument(format!(
            "{} IIO devices under {} match {}: {}. Tell them apart in the scenario by \
             `label`, `bus_device` or `index`",
            matching.len(),
            root.display(),
            selector.describe(),
            matching
                .iter()
                .map(IioCandidate::describe)
                .collect::<Vec<_>>()
                .join(", ")
        ))),
    }
}
