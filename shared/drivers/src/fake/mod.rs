//! A fake sysfs and /dev tree for tests (here and in other crates): `<root>/sys` and
//! `<root>/dev` laid out as the kernel lays out the real ones for the devices added, so the
//! drivers run unchanged against it. A fake tree cannot react to writes (no `export`, no
//! buffer filling): tests pre-create what the kernel would create and append the bytes the
//! kernel would deliver, and check the drivers' writes against models of what the kernel
//! refuses ([`IioCoreRules`], [`PwmCoreRules`]).

mod counter;
mod iio;
mod iio_rules;
mod pwm;

use std::fs::{self, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

pub use counter::FakeCounter;
pub use iio::{CharDevKind, FakeIio, FakeIioChannel, FakeIioSpec, ScaleSharing};
pub use iio_rules::{IioBufferState, IioCoreRules, IioRefused};
pub use pwm::{FakePwmChip, PwmCoreRules, Refused};

use crate::counter::CounterEvent;
use crate::error::{DriverError, Result};
use crate::iio::ScanLayout;
pub use crate::sysfs::read_trimmed;

/// A fake tree under a root directory.
#[derive(Debug, Clone)]
pub struct FakeTree {
    root: PathBuf,
    sys: PathBuf,
    dev: PathBuf,
}

impl FakeTree {
    /// Creates `<root>/sys` and `<root>/dev` (and `root`) if absent. Device numbers are
    /// allocated from what is already in the tree, so several handles on one root agree.
    pub fn new(root: &Path) -> Result<FakeTree> {
        let sys = root.join("sys");
        let dev = root.join("dev");
        for d in [&sys, &dev] {
            fs::create_dir_all(d).map_err(|e| DriverError::io("create", d, e))?;
        }
        Ok(FakeTree {
            root: root.to_path_buf(),
            sys,
            dev,
        })
    }

    /// The root.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `<root>/sys`: pass as the sysfs root.
    pub fn sys_root(&self) -> &Path {
        &self.sys
    }

    /// `<root>/dev`: pass as the /dev root.
    pub fn dev_root(&self) -> &Path {
        &self.dev
    }

    /// Adds a legacy sysfs GPIO (Documentation/ABI/obsolete/sysfs-gpio)
    /// `<sys>/class/gpio/gpio<n>/{value,direction}`, an output at 0; returns the `value`
    /// path (for a motor's direction output).
    pub fn add_gpio(&self, n: u32) -> Result<PathBuf> {
        let dir = self.sys.join(format!("class/gpio/gpio{n}"));
        write_file(&dir.join("direction"), "out\n")?;
        write_file(&dir.join("active_low"), "0\n")?;
        let value = dir.join("value");
        write_file(&value, "0\n")?;
        Ok(value)
    }
}

/// One scan of `layout` with the named channels' values (every repeat of a channel gets
/// the value; unnamed channels are 0). Errors on a name not in the layout or a value that
/// does not fit.
pub fn encode_scan(layout: &ScanLayout, named: &[(&str, i64)]) -> Result<Vec<u8>> {
    let mut values = vec![0i64; layout.value_count()];
    for (name, value) in named {
        let e = layout.element(name).ok_or_else(|| {
            DriverError::InvalidArgument(format!("channel `{name}` is not in the scan layout"))
        })?;
        for v in values
            .iter_mut()
            .skip(e.first_value)
            .take(e.scan_type.repeat as usize)
        {
            *v = *value;
        }
    }
    layout.encode(&values)
}

/// The record of `event` as the counter char device delivers it.
pub fn encode_counter_event(event: &CounterEvent) -> [u8; CounterEvent::SIZE] {
    event.to_bytes()
}

/// Appends `bytes` to `path` (a FIFO blocks here until a reader opens it).
pub fn append_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(|e| DriverError::io("open", path, e))?;
    f.write_all(bytes)
        .map_err(|e| DriverError::io("write", path, e))
}

/// Creates (or replaces) a file with `text`, creating its directory.
pub(crate) fn write_file(path: &Path, text: &str) -> Result<()> {
    if let Some(parent) = path.parent() {
        fs::create_dir_all(parent).map_err(|e| DriverError::io("create", parent, e))?;
    }
    fs::write(path, text).map_err(|e| DriverError::io("create", path, e))
}

/// The next free N for `<dir>/<prefix>N`.
pub(crate) fn next_index(dir: &Path, prefix: &str) -> Result<u32> {
    if !dir.is_dir() {
        return Ok(0);
    }
    let used = crate::sysfs::list_dir(dir)?
        .iter()
        .filter_map(|n| crate::sysfs::index_after(n, prefix))
        .max();
    Ok(used.map_or(0, |m| m + 1))
}

/// Creates a FIFO at `path` (mkfifo(3), mode 0660).
#[allow(unsafe_code)]
pub(crate) fn make_fifo(path: &Path) -> Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).map_err(|_| {
        DriverError::InvalidArgument(format!("path {} contains a NUL byte", path.display()))
    })?;
    // SAFETY: `c` is a valid NUL-terminated path for the duration of the call.
    let rc = unsafe { libc::mkfifo(c.as_ptr(), 0o660) };
    if rc != 0 {
        return Err(DriverError::io(
            "create",
            path,
            std::io::Error::last_os_error(),
        ));
    }
    Ok(())
}
