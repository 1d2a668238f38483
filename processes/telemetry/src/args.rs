//! The telemetry's command line: a plain function of its inputs. Everything else it reads
//! from the run's `scenario.toml` (`[telemetry]`).

use std::path::PathBuf;

/// `--run-dir DIR`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TelemetryArgs {
    /// The folder of the running pipeline (`ipc.json`, `scenario.toml`).
    pub run_dir: PathBuf,
}

impl TelemetryArgs {
    pub const USAGE: &'static str =
        "usage: dimu-telemetry --run-dir <run folder of a running `dimu run`>";

    pub fn parse(args: impl IntoIterator<Item = String>) -> Result<TelemetryArgs, String> {
        let mut run_dir = None;
        let mut args = args.into_iter();
        while let Some(arg) = args.next() {
            match arg.as_str() {
                "--run-dir" => {
                    let dir = args
                        .next()
                        .ok_or_else(|| format!("--run-dir needs a value; {}", Self::USAGE))?;
                    run_dir = Some(PathBuf::from(dir));
                }
                other => return Err(format!("unknown argument `{other}`; {}", Self::USAGE)),
            }
        }
        Ok(TelemetryArgs {
            run_dir: run_dir.ok_or_else(|| format!("--run-dir is missing; {}", Self::USAGE))?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_run_folder_is_required_and_mistakes_are_named() {
        let args = TelemetryArgs::parse(["--run-dir".to_string(), "r".into()]).unwrap();
        assert_eq!(args.run_dir, PathBuf::from("r"));
        let e = TelemetryArgs::parse(Vec::<String>::new()).unwrap_err();
        assert!(e.contains("--run-dir is missing"), "{e}");
        let e = TelemetryArgs::parse(["--fast".to_string()]).unwrap_err();
        assert!(e.contains("`--fast`"), "{e}");
    }
}
