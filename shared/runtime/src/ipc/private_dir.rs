//! The folder a user's runs keep their iceoryx2 files in (service descriptions, node
//! records, sockets): `/tmp/dimu-<uid>`, mode 0700, owned by the user, iceoryx2's root in
//! its `iceoryx2/`. iceoryx2's own default, `/tmp/iceoryx2`, is used by whoever made it
//! first: a local user who creates it owns the folder a root run would put its files in,
//! and may delete them under the run (issue 28). This folder is refused unless it is a real
//! folder (no symbolic link) of this user that nobody else may enter.
//!
//! `$DIMU_IPC_DIR` names another folder (tests, a board whose /tmp is not private); the
//! launcher records the folder in the run's `ipc.json`, and hands it to every process it
//! starts, so that a run's participants agree on it whoever reads it later.

use std::os::unix::fs::{DirBuilderExt, MetadataExt};
use std::path::{Path, PathBuf};

use super::IpcError;

/// Names the folder instead of `/tmp/dimu-<uid>`.
pub const IPC_DIR_ENV: &str = "DIMU_IPC_DIR";

/// `$DIMU_IPC_DIR`, or `/tmp/dimu-<effective uid>`.
pub fn default_ipc_dir() -> PathBuf {
    match std::env::var_os(IPC_DIR_ENV) {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        // SAFETY: geteuid has no preconditions and cannot fail.
        _ => PathBuf::from(format!("/tmp/dimu-{}", unsafe { libc::geteuid() })),
    }
}

/// iceoryx2's root folder inside `dir` (with the trailing slash iceoryx2 expects).
pub fn iceoryx_root(dir: &Path) -> String {
    format!("{}/iceoryx2/", dir.display())
}

/// Makes `dir` (mode 0700) if it is not there, and checks that it is private to this user:
/// a folder, not a link, owned by the effective uid, with no permission for group or others.
pub fn ensure_private_dir(dir: &Path) -> Result<(), IpcError> {
    let refuse = |reason: String| IpcError::UnsafeIpcDir {
        path: dir.to_path_buf(),
        reason,
    };
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(refuse(format!("cannot be created: {e}"))),
    }
    let meta =
        std::fs::symlink_metadata(dir).map_err(|e| refuse(format!("cannot be read: {e}")))?;
    // SAFETY: geteuid has no preconditions and cannot fail.
    let me = unsafe { libc::geteuid() };
    check_private(meta.is_dir(), meta.uid(), meta.mode(), me).map_err(refuse)
}

/// Why a folder of `owner` with `mode` is not private to `me`, if it is not.
fn check_private(is_dir: bool, owner: u32, mode: u32, me: u32) -> Result<(), String> {
    if !is_dir {
        return Err("is not a folder (a file or a symbolic link)".into());
    }
    if owner != me {
        return Err(format!(
            "belongs to uid {owner}, not to this user (uid {me}): another user could read or \
             delete the run's IPC files; remove it, or name another folder in ${IPC_DIR_ENV}"
        ));
    }
    if mode & 0o077 != 0 {
        return Err(format!(
            "has mode {:o}: others may enter it; it must be 0700 (chmod 700 it, or remove it)",
            mode & 0o777
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn only_a_folder_of_this_user_closed_to_others_is_taken() {
        assert!(check_private(true, 1000, 0o40700, 1000).is_ok());
        let other = check_private(true, 1001, 0o40700, 1000).unwrap_err();
        assert!(other.contains("belongs to uid 1001"), "{other}");
        let open = check_private(true, 1000, 0o40755, 1000).unwrap_err();
        assert!(open.contains("mode 755"), "{open}");
        assert!(check_private(false, 1000, 0o120777, 1000).is_err());
    }

    #[test]
    fn a_missing_folder_is_made_private_and_a_wide_one_refused() {
        let dir = std::env::temp_dir().join(format!("dimu-ipc-dir-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        ensure_private_dir(&dir).unwrap();
        let mode = std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);
        ensure_private_dir(&dir).expect("taken again");
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        let error = ensure_private_dir(&dir).unwrap_err().to_string();
        assert!(
            error.contains("mode 755") && error.contains(&dir.display().to_string()),
            "{error}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
