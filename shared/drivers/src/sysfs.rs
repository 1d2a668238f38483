//! Reading and writing sysfs attributes (Documentation/filesystems/sysfs.rst): one value
//! per file, as text, usually with a trailing newline on read.

use std::fs::{self, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::error::{DriverError, Result};

/// The attribute's text with surrounding whitespace (the kernel's trailing newline) and NULs
/// removed. The kernel re-renders what it stores; a file of a fake tree holds what was
/// written, and libiio writes C strings (`"0\0"`), which the kernel's parsers take as `0`.
pub fn read_trimmed(path: &Path) -> Result<String> {
    fs::read_to_string(path)
        .map(|s| {
            s.trim_matches(|c: char| c.is_whitespace() || c == '\0')
                .to_string()
        })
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

#[cfg(test)]
mod tests {
    use super::*;

    /// What libiio's `iio_attr` leaves in a fake tree's file (a C string) reads as the
    /// kernel would render it (issue 25: `read_bool` refused `"0\0"`).
    #[test]
    fn a_value_written_as_a_c_string_reads_as_the_kernel_renders_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("enable");
        for (written, read) in [("0\0", false), ("1\n", true), ("1\0\n", true)] {
            std::fs::write(&path, written).unwrap();
            assert_eq!(read_bool(&path).unwrap(), read, "{written:?}");
        }
        std::fs::write(&path, "2\0").unwrap();
        assert!(read_bool(&path).is_err());
    }
}
