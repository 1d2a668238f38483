//! What makes a buffered IIO device take its scans: its trigger
//! (Documentation/ABI/testing/sysfs-bus-iio, `trigger/current_trigger`; the triggers are
//! `/sys/bus/iio/devices/triggerM/name`). The kernel enables a triggered buffer only with a
//! trigger set (`iio_verify_update`: "Buffer not started: no trigger", EINVAL), and neither
//! the ADIS16475 family's driver nor bmg160 sets one: they register a data-ready trigger
//! named `<name>-dev<N>` (`devm_iio_trigger_alloc(dev, "%s-dev%d", ...)`) and leave
//! `current_trigger` empty. Without a data-ready line, an hrtimer trigger
//! (Documentation/iio/iio_configfs.rst: `mkdir <configfs>/iio/triggers/hrtimer/<name>`)
//! fires at the rate written to its `sampling_frequency`.

use std::path::{Path, PathBuf};

use crate::error::{DriverError, Result};
use crate::sysfs;

/// Which trigger a gyro's scenario asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TriggerChoice {
    /// The device's own data-ready trigger, `<name>-dev<N>`.
    DataReady,
    /// An hrtimer trigger created through configfs at the device's rate.
    Hrtimer,
    /// A trigger registered under this name.
    Named(String),
}

impl TriggerChoice {
    /// The scenario's `trigger`: absent, `"hrtimer"`, or a name.
    pub fn from_config(trigger: Option<&str>) -> TriggerChoice {
        match trigger {
            None => TriggerChoice::DataReady,
            Some("hrtimer") => TriggerChoice::Hrtimer,
            Some(name) => TriggerChoice::Named(name.to_string()),
        }
    }
}

/// The name the ADIS and bmg160 drivers give the data-ready trigger of `iio:device<index>`.
pub fn data_ready_trigger_name(device_name: &str, index: u32) -> String {
    format!("{device_name}-dev{index}")
}

/// The name of the hrtimer trigger this crate creates for `iio:device<index>`.
pub fn hrtimer_trigger_name(index: u32) -> String {
    format!("dimu-hrtimer-dev{index}")
}

/// A registered trigger, `<sys>/bus/iio/devices/triggerM`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IioTrigger {
    /// Its `name`.
    pub name: String,
    /// Its directory.
    pub dir: PathBuf,
    /// The configfs directory made for it (an hrtimer this crate created).
    pub created: Option<PathBuf>,
}

/// Every registered trigger under `<sys>/bus/iio/devices`: (name, directory).
pub fn registered_triggers(devices_dir: &Path) -> Result<Vec<(String, PathBuf)>> {
    if !devices_dir.is_dir() {
        return Ok(Vec::new());
    }
    let mut out = Vec::new();
    for entry in sysfs::list_dir(devices_dir)? {
        if sysfs::index_after(&entry, "trigger").is_none() {
            continue;
        }
        let dir = devices_dir.join(&entry);
        out.push((sysfs::read_trimmed(&dir.join("name"))?, dir));
    }
    Ok(out)
}

fn find(devices_dir: &Path, name: &str) -> Result<Option<PathBuf>> {
    Ok(registered_triggers(devices_dir)?
        .into_iter()
        .find(|(n, _)| n == name)
        .map(|(_, dir)| dir))
}

fn not_registered(devices_dir: &Path, name: &str, hint: &str) -> Result<DriverError> {
    let names: Vec<String> = registered_triggers(devices_dir)?
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    Ok(DriverError::DeviceNotFound {
        subsystem: "iio trigger",
        wanted: format!("{name} ({hint})"),
        root: devices_dir.to_path_buf(),
        found: names,
    })
}

/// The trigger `choice` means for the device `device_name` = `iio:device<index>`, made if
/// it is an hrtimer (its rate set to `rate_hz` and read back).
pub fn resolve_trigger(
    devices_dir: &Path,
    config_root: &Path,
    device_name: &str,
    index: u32,
    choice: &TriggerChoice,
    rate_hz: f64,
) -> Result<IioTrigger> {
    let registered = |name: String, hint: &str, created: Option<PathBuf>| -> Result<IioTrigger> {
        match find(devices_dir, &name)? {
            Some(dir) => Ok(IioTrigger { name, dir, created }),
            None => Err(not_registered(devices_dir, &name, hint)?),
        }
    };
    match choice {
        TriggerChoice::DataReady => registered(
            data_ready_trigger_name(device_name, index),
            "the device's data-ready trigger: its interrupt line is missing from the device \
             tree, or give `trigger = \"hrtimer\"`",
            None,
        ),
        TriggerChoice::Named(name) => registered(name.clone(), "the scenario's `trigger`", None),
        TriggerChoice::Hrtimer => {
            let hrtimers = config_root.join("iio/triggers/hrtimer");
            if !hrtimers.is_dir() {
                return Err(DriverError::MissingAttribute {
                    what: "the configfs directory of hrtimer triggers (mount configfs at \
                           [hardware] config_root and `modprobe iio-trig-hrtimer`)"
                        .into(),
                    candidates: vec![hrtimers],
                });
            }
            let name = hrtimer_trigger_name(index);
            let made = hrtimers.join(&name);
            match std::fs::create_dir(&made) {
                Ok(()) => {}
                // Left by a run that did not end cleanly: the same trigger.
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(DriverError::io("create", &made, e)),
            }
            let trigger = registered(
                name,
                "configfs made the directory but the kernel registered no trigger",
                Some(made),
            )?;
            set_trigger_rate(&trigger.dir, rate_hz)?;
            Ok(trigger)
        }
    }
}

/// Writes an hrtimer trigger's `sampling_frequency` and checks what it took.
fn set_trigger_rate(trigger_dir: &Path, rate_hz: f64) -> Result<()> {
    let path = trigger_dir.join("sampling_frequency");
    sysfs::write_attr(&path, &crate::iio::device::format_hz(rate_hz))?;
    let taken: f64 = sysfs::read_parsed(&path, "a rate in Hz")?;
    crate::iio::device::check_rate_taken(&path, rate_hz, taken).map(|_| ())
}

/// Removes a trigger this crate made in configfs (best effort: the kernel refuses while a
/// device still uses it).
pub fn remove_created(trigger: &IioTrigger) {
    if let Some(dir) = &trigger.created {
        let _ = std::fs::remove_dir(dir);
    }
}
