//! How the kernel's IIO core judges the writes that start a buffer
//! (drivers/iio/industrialio-buffer.c, industrialio-trigger.c): the fake's model of what a
//! board refuses, since a file in a fake tree takes any write in any order. The drivers'
//! plan ([`crate::iio::IioDevice::buffer_writes`]) is checked against it.

use std::collections::BTreeSet;

use crate::error::Result;
use crate::fake::FakeIio;
use crate::iio::AttrWrite;
use crate::iio::trigger::registered_triggers;
use crate::sysfs;

/// The part of a device's state the rules look at.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct IioBufferState {
    /// `buffer/enable`.
    pub enabled: bool,
    /// `trigger/current_trigger` (empty: none).
    pub current_trigger: String,
    /// The scan elements enabled.
    pub scan_enabled: BTreeSet<String>,
}

impl IioBufferState {
    /// The state of `fake` as its files say.
    pub fn of(fake: &FakeIio) -> Result<IioBufferState> {
        let mut scan_enabled = BTreeSet::new();
        let dir = fake.sysfs_dir.join("scan_elements");
        for file in sysfs::list_dir(&dir)? {
            if let Some(name) = file.strip_prefix("in_").and_then(|f| f.strip_suffix("_en"))
                && sysfs::read_bool(&dir.join(&file))?
            {
                scan_enabled.insert(name.to_string());
            }
        }
        Ok(IioBufferState {
            enabled: sysfs::read_bool(&fake.sysfs_dir.join("buffer/enable"))?,
            current_trigger: fake.attr("trigger/current_trigger")?,
            scan_enabled,
        })
    }
}

/// The IIO core's rules for a triggered buffer (`INDIO_BUFFER_TRIGGERED`, the ADIS and
/// bmg160 drivers' mode).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IioCoreRules {
    /// The triggers registered (`/sys/bus/iio/devices/triggerM/name`).
    pub triggers: Vec<String>,
}

/// A write the core refused, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IioRefused {
    /// The write.
    pub write: AttrWrite,
    /// `EINVAL` or `EBUSY`.
    pub errno: &'static str,
    /// The kernel's reason.
    pub why: &'static str,
}

impl IioCoreRules {
    /// The rules of the tree `fake` is in (its registered triggers).
    pub fn of_tree(fake: &FakeIio) -> Result<IioCoreRules> {
        let devices = fake
            .sysfs_dir
            .parent()
            .map(|p| p.to_path_buf())
            .unwrap_or_default();
        Ok(IioCoreRules {
            triggers: registered_triggers(&devices)?
                .into_iter()
                .map(|(n, _)| n)
                .collect(),
        })
    }

    /// The state `write` makes of `state`, or the kernel's refusal.
    pub fn apply(
        &self,
        mut state: IioBufferState,
        write: &AttrWrite,
    ) -> std::result::Result<IioBufferState, IioRefused> {
        let refuse = |errno, why| IioRefused {
            write: write.clone(),
            errno,
            why,
        };
        let busy = state.enabled && write.attr != "buffer/enable";
        if let Some(name) = write
            .attr
            .strip_prefix("scan_elements/in_")
            .and_then(|a| a.strip_suffix("_en"))
        {
            if busy {
                return Err(refuse("EBUSY", "iio_scan_el_store: the buffer is enabled"));
            }
            if write.value.trim_matches(['\n', '\0']) == "1" {
                state.scan_enabled.insert(name.to_string());
            } else {
                state.scan_enabled.remove(name);
            }
            return Ok(state);
        }
        match write.attr.as_str() {
            "trigger/current_trigger" => {
                if busy {
                    return Err(refuse(
                        "EBUSY",
                        "iio_trigger_write_current: the buffer runs on the trigger",
                    ));
                }
                // An unknown name sets no trigger (iio_trigger_acquire_by_name gives NULL).
                let name = write.value.trim_matches(['\n', '\0']).to_string();
                state.current_trigger = if self.triggers.contains(&name) {
                    name
                } else {
                    String::new()
                };
            }
            "buffer/length" | "buffer/watermark" if busy => {
                return Err(refuse("EBUSY", "the buffer is enabled"));
            }
            "buffer/enable" => {
                let on = write.value.trim_matches(['\n', '\0']) == "1";
                if on && !state.enabled {
                    if state.current_trigger.is_empty() {
                        return Err(refuse(
                            "EINVAL",
                            "iio_verify_update: Buffer not started: no trigger",
                        ));
                    }
                    if state.scan_enabled.is_empty() {
                        return Err(refuse(
                            "EINVAL",
                            "iio_verify_update: no scan element enabled",
                        ));
                    }
                }
                state.enabled = on;
            }
            _ => {}
        }
        Ok(state)
    }

    /// Every write of `plan` from `state`, in order: the state at the end, or the first
    /// refusal.
    pub fn run(
        &self,
        state: IioBufferState,
        plan: &[AttrWrite],
    ) -> std::result::Result<IioBufferState, IioRefused> {
        plan.iter().try_fold(state, |s, w| self.apply(s, w))
    }
}
