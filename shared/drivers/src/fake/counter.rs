//! Fake counter devices: `<sys>/bus/counter/devices/counterN/` (sysfs-bus-counter) and
//! `<dev>/counterN`.

use std::path::PathBuf;

use crate::counter::{CounterEvent, counter_devices_dir};
use crate::error::Result;
use crate::fake::{CharDevKind, FakeTree, append_bytes, make_fifo, next_index, write_file};
use crate::sysfs;

/// A fake counter device in a tree.
#[derive(Debug, Clone)]
pub struct FakeCounter {
    /// N of `counterN`.
    pub index: u32,
    /// `<sys>/bus/counter/devices/counterN`.
    pub sysfs_dir: PathBuf,
    /// `<dev>/counterN` (a regular file or a FIFO).
    pub char_dev: PathBuf,
}

impl FakeCounter {
    /// Sets `count0/count` (as the hardware would move it).
    pub fn set_count(&self, count: u64) -> Result<()> {
        write_file(&self.sysfs_dir.join("count0/count"), &format!("{count}\n"))
    }

    /// Appends `event` to the char device.
    pub fn append_event(&self, event: &CounterEvent) -> Result<()> {
        append_bytes(&self.char_dev, &event.to_bytes())
    }

    /// The trimmed text of attribute `rel` (e.g. `count0/ceiling`).
    pub fn attr(&self, rel: &str) -> Result<String> {
        sysfs::read_trimmed(&self.sysfs_dir.join(rel))
    }
}

impl FakeTree {
    /// Adds a quadrature counter with one count and two signals: `name`, `num_counts`,
    /// `num_signals`, `events_queue_size`, `count0/{count,name,function,function_available,
    /// ceiling,floor,enable,direction,signal0_action,signal1_action}` (function
    /// `quadrature x4`, ceiling 4294967295, disabled), `signal{0,1}/{name,signal}`, and
    /// `<dev>/counterN`.
    pub fn add_counter(&self, name: &str, initial_count: u64) -> Result<FakeCounter> {
        self.add_counter_with(name, initial_count, CharDevKind::RegularFile)
    }

    /// [`FakeTree::add_counter`] with its char device a FIFO or a regular file (a FIFO
    /// holds what is not read yet, a file all of it).
    pub fn add_counter_with(
        &self,
        name: &str,
        initial_count: u64,
        char_dev_kind: CharDevKind,
    ) -> Result<FakeCounter> {
        let root = counter_devices_dir(self.sys_root());
        let index = next_index(&root, "counter")?;
        let entry = format!("counter{index}");
        let dir = root.join(&entry);
        let count_dir = dir.join("count0");
        let files: Vec<(PathBuf, String)> = vec![
            (dir.join("name"), name.to_string()),
            (dir.join("num_counts"), "1".into()),
            (dir.join("num_signals"), "2".into()),
            (dir.join("events_queue_size"), "64".into()),
            (count_dir.join("count"), initial_count.to_string()),
            (count_dir.join("name"), "Count 0".into()),
            (count_dir.join("function"), "quadrature x4".into()),
            (
                count_dir.join("function_available"),
                "increase\ndecrease\npulse-direction\nquadrature x1 a\nquadrature x1 b\n\
                 quadrature x2 a\nquadrature x2 b\nquadrature x4"
                    .into(),
            ),
            (count_dir.join("ceiling"), "4294967295".into()),
            (count_dir.join("floor"), "0".into()),
            (count_dir.join("enable"), "0".into()),
            (count_dir.join("direction"), "forward".into()),
            (count_dir.join("signal0_action"), "both edges".into()),
            (count_dir.join("signal1_action"), "both edges".into()),
            (dir.join("signal0/name"), "Channel A".into()),
            (dir.join("signal1/name"), "Channel B".into()),
            (dir.join("signal0/signal"), "low".into()),
            (dir.join("signal1/signal"), "low".into()),
        ];
        for (path, text) in &files {
            write_file(path, &format!("{text}\n"))?;
        }
        let char_dev = self.dev_root().join(&entry);
        match char_dev_kind {
            CharDevKind::Fifo => make_fifo(&char_dev)?,
            CharDevKind::RegularFile => write_file(&char_dev, "")?,
        }
        Ok(FakeCounter {
            index,
            sysfs_dir: dir,
            char_dev,
        })
    }
}
