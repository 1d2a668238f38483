//! `dimu ground`: the ground station's end of the telemetry link. Zenoh lives in its own
//! executable, `dimu-ground` (package `dimu-telemetry`), so that `dimu` links none: this
//! replaces the `dimu` process with `dimu-ground` from the same folder, arguments passed on.

use anyhow::{Result, bail};
use std::os::unix::process::CommandExt;
use std::process::Command;

pub const GROUND_EXE: &str = "dimu-ground";

pub fn run(args: &[String]) -> Result<bool> {
    let exe = crate::run::beside_dimu(GROUND_EXE);
    if !exe.is_file() {
        bail!(
            "`dimu ground` runs {}, which is missing (build it: cargo build --release -p dimu-telemetry)",
            exe.display()
        );
    }
    // exec only returns on failure.
    let error = Command::new(&exe).args(args).exec();
    bail!("`dimu ground` could not run {}: {error}", exe.display())
}
