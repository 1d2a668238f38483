//! The command line every pipeline process takes from the launcher.

use std::path::PathBuf;

/// `--prefix P --run-dir D [--instance N]`. The scenario is `D/scenario.toml`; placement
/// (core, priority, busy-poll) comes from its `[pipeline]` section.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessArgs {
    /// Service-name prefix of the run.
    pub prefix: String,
    /// Folder of the run: scenario in, latency files and logs out.
    pub run_dir: PathBuf,
    /// A restarted filter resumes from this estimate file (see `pipeline::resume`).
    pub resume: Option<PathBuf>,
    /// The run's private folder of iceoryx2 files (`crate::ipc::default_ipc_dir` if none).
    pub ipc_dir: Option<PathBuf>,
}

impl ProcessArgs {
    pub const USAGE: &'static str =
        "usage: <process> --prefix <service prefix> --run-dir <run folder> [--ipc-dir <folder>]";

    pub fn parse(args: impl IntoIterator<Item = String>) -> Result<ProcessArgs, String> {
        let mut prefix = None;
        let mut run_dir = None;
        let mut resume = None;
        let mut ipc_dir = None;
        let mut args = args.into_iter();
        while let Some(arg) = args.next() {
            let mut value = |name: &str| {
                args.next()
                    .ok_or_else(|| format!("{name} needs a value; {}", Self::USAGE))
            };
            match arg.as_str() {
                "--prefix" => prefix = Some(value("--prefix")?),
                "--run-dir" => run_dir = Some(PathBuf::from(value("--run-dir")?)),
                "--resume" => resume = Some(PathBuf::from(value("--resume")?)),
                "--ipc-dir" => ipc_dir = Some(PathBuf::from(value("--ipc-dir")?)),
                other => return Err(format!("unknown argument `{other}`; {}", Self::USAGE)),
            }
        }
        Ok(ProcessArgs {
            prefix: prefix.ok_or_else(|| format!("--prefix is missing; {}", Self::USAGE))?,
            run_dir: run_dir.ok_or_else(|| format!("--run-dir is missing; {}", Self::USAGE))?,
            resume,
            ipc_dir,
        })
    }

    /// The arguments as the launcher passes them.
    pub fn to_args(&self) -> Vec<String> {
        let mut args = vec![
            "--prefix".into(),
            self.prefix.clone(),
            "--run-dir".into(),
            self.run_dir.display().to_string(),
        ];
        if let Some(resume) = &self.resume {
            args.extend(["--resume".into(), resume.display().to_string()]);
        }
        if let Some(dir) = &self.ipc_dir {
            args.extend(["--ipc-dir".into(), dir.display().to_string()]);
        }
        args
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_rejects_unknown() {
        let mut args = ProcessArgs {
            prefix: "dimu/r1".into(),
            run_dir: "/tmp/r1".into(),
            resume: None,
            ipc_dir: None,
        };
        assert_eq!(ProcessArgs::parse(args.to_args()).unwrap(), args);
        args.resume = Some("/tmp/r1/resume.json".into());
        assert_eq!(ProcessArgs::parse(args.to_args()).unwrap(), args);
        args.ipc_dir = Some("/tmp/dimu-1000".into());
        assert_eq!(ProcessArgs::parse(args.to_args()).unwrap(), args);
        assert!(
            ProcessArgs::parse(["--prefix".into()])
                .unwrap_err()
                .contains("needs a value")
        );
        assert!(
            ProcessArgs::parse(["--bogus".into()])
                .unwrap_err()
                .contains("unknown argument")
        );
        assert!(
            ProcessArgs::parse(["--prefix".into(), "p".into()])
                .unwrap_err()
                .contains("--run-dir")
        );
    }
}
