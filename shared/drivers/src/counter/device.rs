//! A counter device in sysfs: `<sys>/bus/counter/devices/counterN/` with `name` and
//! `countY/{count,function,ceiling,enable}` (Documentation/ABI/testing/sysfs-bus-counter),
//! and its char device `<dev>/counterN`.

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::counter::event::EventReader;
use crate::counter::function::CountFunction;
use crate::error::{DriverError, Result};
use crate::sysfs;

/// `<sys>/bus/counter/devices`.
pub fn counter_devices_dir(sys_root: &Path) -> PathBuf {
    sys_root.join("bus/counter/devices")
}

/// A counter device found in sysfs.
#[derive(Debug, Clone)]
pub struct CounterDevice {
    name: String,
    index: u32,
    sysfs_dir: PathBuf,
    char_dev: PathBuf,
}

impl CounterDevice {
    /// The device whose `name` reads `name`, among `<sys_root>/bus/counter/devices/counter*`.
    pub fn find(sys_root: &Path, dev_root: &Path, name: &str) -> Result<CounterDevice> {
        let root = counter_devices_dir(sys_root);
        let mut found = Vec::new();
        for (index, entry) in list_counters(&root)? {
            let dir = root.join(&entry);
            let this = sysfs::read_trimmed(&dir.join("name"))?;
            if this == name {
                return Ok(CounterDevice {
                    name: this,
                    index,
                    sysfs_dir: dir,
                    char_dev: dev_root.join(&entry),
                });
            }
            found.push(format!("{this} ({entry})"));
        }
        Err(DriverError::DeviceNotFound {
            subsystem: "counter",
            wanted: name.to_string(),
            root,
            found,
        })
    }

    /// The device `counter<index>`.
    pub fn at_index(sys_root: &Path, dev_root: &Path, index: u32) -> Result<CounterDevice> {
        let root = counter_devices_dir(sys_root);
        let entry = format!("counter{index}");
        let dir = root.join(&entry);
        if !dir.is_dir() {
            return Err(DriverError::DeviceNotFound {
                subsystem: "counter",
                wanted: entry,
                root: root.clone(),
                found: list_counters(&root)?.into_iter().map(|(_, e)| e).collect(),
            });
        }
        Ok(CounterDevice {
            name: sysfs::read_trimmed(&dir.join("name"))?,
            index,
            sysfs_dir: dir,
            char_dev: dev_root.join(entry),
        })
    }

    /// The device's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// N of `counterN`.
    pub fn index(&self) -> u32 {
        self.index
    }

    /// `<sys>/bus/counter/devices/counterN`.
    pub fn sysfs_dir(&self) -> &Path {
        &self.sysfs_dir
    }

    /// `<dev>/counterN`.
    pub fn char_dev_path(&self) -> &Path {
        &self.char_dev
    }

    /// Count `countY`.
    pub fn count(&self, id: u32) -> Result<Count> {
        let dir = self.sysfs_dir.join(format!("count{id}"));
        if !dir.is_dir() {
            let available = sysfs::list_dir(&self.sysfs_dir)?
                .into_iter()
                .filter(|n| sysfs::index_after(n, "count").is_some())
                .collect();
            return Err(DriverError::ChannelNotFound {
                device: self.name.clone(),
                channel: format!("count{id}"),
                dir: self.sysfs_dir.clone(),
                available,
            });
        }
        Ok(Count { dir, id })
    }

    /// Opens the char device for `struct counter_event`s. The kernel queues none until a
    /// watch is set up on it ([`super::watch::set_up_watch`]).
    pub fn open_events(&self) -> Result<EventReader<File>> {
        let file =
            File::open(&self.char_dev).map_err(|e| DriverError::io("open", &self.char_dev, e))?;
        Ok(EventReader::new(file, self.char_dev.clone()))
    }
}

/// One count of a counter device: `countY/`.
#[derive(Debug, Clone)]
pub struct Count {
    dir: PathBuf,
    id: u32,
}

impl Count {
    /// Y of `countY`.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// `countY/`.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `countY/count`.
    pub fn read(&self) -> Result<u64> {
        sysfs::read_parsed(&self.dir.join("count"), "a count (unsigned integer)")
    }

    /// Writes `countY/count` (presets the count).
    pub fn write(&self, count: u64) -> Result<()> {
        sysfs::write_attr(&self.dir.join("count"), &count.to_string())
    }

    /// `countY/enable` = 1.
    pub fn enable(&self) -> Result<()> {
        sysfs::write_attr(&self.dir.join("enable"), "1")
    }

    /// `countY/enable` = 0.
    pub fn disable(&self) -> Result<()> {
        sysfs::write_attr(&self.dir.join("enable"), "0")
    }

    /// `countY/enable`.
    pub fn is_enabled(&self) -> Result<bool> {
        sysfs::read_bool(&self.dir.join("enable"))
    }

    /// `countY/ceiling`: the count's upper limit (it wraps or stops there, by count mode).
    pub fn ceiling(&self) -> Result<u64> {
        sysfs::read_parsed(&self.dir.join("ceiling"), "a ceiling (unsigned integer)")
    }

    /// Writes `countY/ceiling`.
    pub fn set_ceiling(&self, ceiling: u64) -> Result<()> {
        sysfs::write_attr(&self.dir.join("ceiling"), &ceiling.to_string())
    }

    /// `countY/function`.
    pub fn function(&self) -> Result<CountFunction> {
        Ok(CountFunction::parse(&sysfs::read_trimmed(
            &self.dir.join("function"),
        )?))
    }

    /// Writes `countY/function`.
    pub fn set_function(&self, function: &CountFunction) -> Result<()> {
        sysfs::write_attr(&self.dir.join("function"), function.as_str())
    }
}

fn list_counters(root: &Path) -> Result<Vec<(u32, String)>> {
    if !root.is_dir() {
        return Ok(Vec::new());
    }
    Ok(sysfs::list_dir(root)?
        .into_iter()
        .filter_map(|e| sysfs::index_after(&e, "counter").map(|i| (i, e)))
        .collect())
}
