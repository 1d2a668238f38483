//! Reading and writing sysfs attributes (Documentation/filesystems/sysfs.rst): one value
//! per file, as text, usually with a trailing newline on read.

use std::fs::{self, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::error::{DriverError, Result};

/// The attribute's text with surrounding whitespace (the kernel's trailing newline) removed.
pub fn read_trimmed(path: &Path) -> Result<String> {
    fs::read_to_string(path)
        .map(|s| s.trim().to_string())
        .map_err(|e| DriverError::io("read", path, e))
}

/// The attribute parsed as `T`; `what` names the expected form in the error.
pub fn read_parsed<T: FromStr>(path: &Path, what: &'static str) -> Result<T> {
    let text = read_trimmed(path)?;
    parse_text(path, &text, what)
}

/// `text` (from `path`) parsed as `T`.
pub fn parse_text<T: FromStr>(path: &Path, text: &str, what: &'static str) -> Result<T> {
    text.parse().map_err(|_| DriverError::BadValue {
        path: path.to_path_buf(),
        text: text.to_string(),
        what,
    })
}

/// An IIO boolean attribute (`0`/`1`, e.g. `in_*_en`, `buffer/enable`).
pub fn read_bool(path: &Path) -> Result<bool> {
    match read_trimmed(path)?.as_str() {
        "0" => Ok(false),
        "1" => Ok(true),
        other => Err(DriverError::BadValue {
            path: path.to_path_buf(),
            text: other.to_string(),
            what: "0 or 1",
        }),
    }
}

/// Writes `value` to an existing attribute, as `echo -n value > path` does. Never creates
/// the file: an attribute the kernel does not expose is an error (`NotFound`), in a real
/// tree and in a fake one alike.
pub fn write_attr(path: &Path, value: &str) -> Result<()> {
    let mut file = OpenOptions::new()
        .write(true)
        .truncate(true)
        .open(path)
        .map_err(|e| DriverError::io("open", path, e))?;
    file.write_all(value.as_bytes())
        .map_err(|e| DriverError::io("write", path, e))
}

/// The names of the entries of a directory, sorted.
pub fn list_dir(path: &Path) -> Result<Vec<String>> {
    let entries = fs::read_dir(path).map_err(|e| DriverError::io("list", path, e))?;
    let mut names = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| DriverError::io("list", path, e))?;
        names.push(entry.file_name().to_string_lossy().into_owned());
    }
    names.sort();
    Ok(names)
}

/// The first of `candidates` that exists.
pub fn first_existing(candidates: &[PathBuf]) -> Option<&PathBuf> {
    candidates.iter().find(|p| p.exists())
}

/// The numeric suffix of `name` after `prefix` (`iio:device3` → 3).
pub fn index_after(name: &str, prefix: &str) -> Option<u32> {
    name.strip_prefix(prefix)?.parse().ok()
}
