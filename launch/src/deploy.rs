//! `dimu deploy systemd SCENARIO --out DIR`: the unit that runs the pipeline as a service
//! at boot. The launcher pins and prioritises its processes itself; the unit allows it
//! (`LimitRTPRIO=99`, `LimitMEMLOCK=infinity`, the scenario's cores in `CPUAffinity=`),
//! keeps systemd from removing the run's shared memory (`RemoveIPC=no`), and supervises it:
//! `Type=notify` (the launcher sends `READY=1` once every process is up), `WatchdogSec=`
//! (it sends `WATCHDOG=1` only while the pipeline meets its deadlines) and
//! `Restart=on-failure`.

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use dimu_core::scenario::Scenario;
use dimu_runtime::placement::{load_scenario, placements};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Args)]
pub struct DeployArgs {
    #[command(subcommand)]
    pub target: DeployTarget,
}

#[derive(Debug, Clone, Subcommand)]
pub enum DeployTarget {
    /// A systemd service unit for `dimu run SCENARIO`, written to `--out DIR`.
    Systemd(SystemdArgs),
}

#[derive(Debug, Clone, Args)]
pub struct SystemdArgs {
    /// The scenario the service runs (made an absolute path in the unit).
    pub scenario: PathBuf,
    /// Override one scenario value (repeatable); the unit passes them on to `dimu run`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Folder to write the unit to (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The `dimu` executable the unit starts (default: this one).
    #[arg(long, value_name = "PATH")]
    pub exe: Option<PathBuf>,
    /// Where runs go: the service's working directory (`runs/run-<time>-<pid>/` in it).
    #[arg(long, value_name = "DIR", default_value = "/var/lib/dimu")]
    pub working_dir: PathBuf,
    /// Run as this user instead of root (it then needs write access to
    /// /dev/cpu_dma_latency for `hold_cpu_dma_latency`, e.g. by a udev rule).
    #[arg(long)]
    pub user: Option<String>,
    /// `WatchdogSec=`: how long the pipeline may miss deadlines (or go unheard) before
    /// systemd restarts it.
    #[arg(long, default_value_t = 10)]
    pub watchdog_s: u32,
}

/// What goes into the unit.
#[derive(Debug, Clone, PartialEq)]
pub struct UnitSpec {
    /// The unit's file name, `dimu-<scenario stem>.service`.
    pub name: String,
    pub exe: PathBuf,
    pub scenario: PathBuf,
    pub overrides: Vec<String>,
    pub working_dir: PathBuf,
    pub user: Option<String>,
    /// The cores the scenario pins processes to (the launcher's `CPUAffinity=`).
    pub cores: Vec<usize>,
    pub max_fifo_priority: i32,
    pub watchdog_s: u32,
}

impl UnitSpec {
    /// The unit for `scenario` (at absolute path `scenario_path`) started by `exe`.
    pub fn new(
        args: &SystemdArgs,
        scenario: &Scenario,
        scenario_path: &Path,
        exe: &Path,
    ) -> Result<UnitSpec> {
        if !exe.is_absolute() || !scenario_path.is_absolute() || !args.working_dir.is_absolute() {
            bail!(
                "the unit needs absolute paths: executable {}, scenario {}, working directory {}",
                exe.display(),
                scenario_path.display(),
                args.working_dir.display()
            );
        }
        if args.watchdog_s == 0 {
            bail!("--watchdog-s must be at least 1 second");
        }
        let stem = scenario_path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "pipeline".into());
        let stem: String = stem
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '-'
                }
            })
            .collect();
        let mut cores: Vec<usize> = placements(scenario)
            .iter()
            .filter_map(|(_, p)| p.core)
            .collect();
        cores.sort_unstable();
        cores.dedup();
        Ok(UnitSpec {
            name: format!("dimu-{stem}.service"),
            exe: exe.to_path_buf(),
            scenario: scenario_path.to_path_buf(),
            overrides: args.overrides.clone(),
            working_dir: args.working_dir.clone(),
            user: args.user.clone(),
            cores,
            max_fifo_priority: placements(scenario)
                .iter()
                .map(|(_, p)| p.fifo_priority)
                .max()
                .unwrap_or(0),
            watchdog_s: args.watchdog_s,
        })
    }
}

/// Quotes one word of `ExecStart=` as systemd reads it (C-style double quotes where it has
/// spaces, quotes, backslashes, `$`, `%` or `;`).
fn quote(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .chars()
            .all(|c| !c.is_whitespace() && !matches!(c, '"' | '\'' | '\\' | '$' | '%' | ';'));
    if plain {
        return word.to_string();
    }
    let mut out = String::from("\"");
    for c in word.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '$' => out.push_str("$$"),
            '%' => out.push_str("%%"),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// The unit file's text.
pub fn unit_text(spec: &UnitSpec) -> String {
    let mut exec = vec![
        quote(&spec.exe.display().to_string()),
        "run".into(),
        quote(&spec.scenario.display().to_string()),
    ];
    for o in &spec.overrides {
        exec.push("--set".into());
        exec.push(quote(o));
    }
    let state_dir = spec
        .working_dir
        .strip_prefix("/var/lib")
        .ok()
        .filter(|rest| !rest.as_os_str().is_empty())
        .map(|rest| format!("StateDirectory={}\n", rest.display()));
    let affinity = if spec.cores.is_empty() {
        "# The scenario pins no process: no CPUAffinity=.\n".to_string()
    } else {
        format!(
            "# The launcher may use the scenario's cores (isolated ones too); it pins each\n# process itself.\nCPUAffinity={}\n",
            spec.cores
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(" ")
        )
    };
    let user = match &spec.user {
        Some(user) => format!("User={user}\n"),
        None => "# Runs as root (root may hold /dev/cpu_dma_latency); User= for another account.\n"
            .into(),
    };
    format!(
        "# Written by `dimu deploy systemd`: the dual rotating-IMU pipeline as a service.\n\
         # Install: copy to /etc/systemd/system/, then `systemctl daemon-reload` and\n\
         # `systemctl enable --now {name}`. Check the machine first: `dimu doctor {scenario}`.\n\
         [Unit]\n\
         Description=dimu real-time attitude pipeline ({scenario})\n\
         After=local-fs.target\n\
         \n\
         [Service]\n\
         # The launcher sends READY=1 once every process is up, and WATCHDOG=1 every half\n\
         # WatchdogSec only while the pipeline meets its deadlines.\n\
         Type=notify\n\
         NotifyAccess=main\n\
         WatchdogSec={watchdog}s\n\
         ExecStart={exec}\n\
         WorkingDirectory={working_dir}\n\
         {state_dir}\
         {user}\
         UMask=0027\n\
         Restart=on-failure\n\
         RestartSec=2s\n\
         TimeoutStartSec=60s\n\
         # SIGTERM to the launcher only: the run ends on its next sample as a timed run ends\n\
         # (a run until stopped counts that a success), the launcher writes the report,\n\
         # shuts its processes down and removes the run's shared memory; whatever is left\n\
         # after TimeoutStopSec is killed.\n\
         KillMode=mixed\n\
         TimeoutStopSec=30s\n\
         # systemd otherwise removes the shared memory of the service's user when it stops.\n\
         RemoveIPC=no\n\
         # The processes take SCHED_FIFO priorities up to {max_fifo} and lock their memory.\n\
         LimitRTPRIO=99\n\
         LimitMEMLOCK=infinity\n\
         {affinity}\
         # The launcher itself just above normal tasks, below every pipeline process; its\n\
         # children start on the normal scheduler and set their own priorities.\n\
         CPUSchedulingPolicy=fifo\n\
         CPUSchedulingPriority=1\n\
         CPUSchedulingResetOnFork=yes\n\
         OOMScoreAdjust=-900\n\
         \n\
         [Install]\n\
         WantedBy=multi-user.target\n",
        name = spec.name,
        scenario = spec.scenario.display(),
        watchdog = spec.watchdog_s,
        exec = exec.join(" "),
        working_dir = spec.working_dir.display(),
        state_dir = state_dir.unwrap_or_default(),
        max_fifo = spec.max_fifo_priority,
    )
}

/// Writes the unit for `args`; returns its path.
pub fn systemd(args: &SystemdArgs) -> Result<PathBuf> {
    let scenario_path = std::fs::canonicalize(&args.scenario)
        .with_context(|| format!("finding the scenario {}", args.scenario.display()))?;
    let scenario = load_scenario(Some(&scenario_path), &args.overrides)?;
    let exe = match &args.exe {
        Some(exe) => std::fs::canonicalize(exe)
            .with_context(|| format!("finding the executable {}", exe.display()))?,
        None => std::env::current_exe().context("finding this dimu executable")?,
    };
    let spec = UnitSpec::new(args, &scenario, &scenario_path, &exe)?;
    if !scenario.run.until_stopped() {
        println!(
            "Note: {} ends its run after {} s (run.duration_s) and the service then ends (a \
             clean end is not restarted); a flight runs until it is stopped: \
             --set run.duration_s=until_stopped (as shared/scenarios/onboard.toml does).",
            scenario_path.display(),
            scenario.run.duration_s
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let path = args.out.join(&spec.name);
    crate::common::write_file(&path, &unit_text(&spec))?;
    Ok(path)
}

pub fn run(args: &DeployArgs) -> Result<()> {
    match &args.target {
        DeployTarget::Systemd(systemd_args) => {
            let path = systemd(systemd_args)?;
            println!(
                "Wrote {}. Install it with:\n    sudo cp {} /etc/systemd/system/ && sudo systemctl daemon-reload && sudo systemctl enable --now {}",
                path.display(),
                path.display(),
                path.file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
            );
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;

    fn args(out: &Path, scenario: &Path) -> SystemdArgs {
        SystemdArgs {
            scenario: scenario.to_path_buf(),
            overrides: vec!["run.seed=7".into()],
            out: out.to_path_buf(),
            exe: None,
            working_dir: PathBuf::from("/var/lib/dimu"),
            user: None,
            watchdog_s: 10,
        }
    }

    fn onboard() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/scenarios/onboard.toml")
    }

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dimu-deploy-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn the_unit_says_what_the_pipeline_needs() {
        let out = temp("content");
        let path = systemd(&args(&out, &onboard())).unwrap();
        assert_eq!(path.file_name().unwrap(), "dimu-onboard.service");
        let text = std::fs::read_to_string(&path).unwrap();
        let scenario = std::fs::canonicalize(onboard()).unwrap();
        let exe = std::env::current_exe().unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let expected_exec = format!(
            "ExecStart={} run {} --set run.seed=7",
            exe.display(),
            scenario.display()
        );
        for line in [
            expected_exec.as_str(),
            "Type=notify",
            "WatchdogSec=10s",
            "Restart=on-failure",
            "RemoveIPC=no",
            "LimitRTPRIO=99",
            "LimitMEMLOCK=infinity",
            "CPUAffinity=0 1",
            "CPUSchedulingPolicy=fifo",
            "CPUSchedulingResetOnFork=yes",
            "WorkingDirectory=/var/lib/dimu",
            "StateDirectory=dimu",
            "WantedBy=multi-user.target",
        ] {
            assert!(lines.contains(&line), "no `{line}` in\n{text}");
        }
        std::fs::remove_dir_all(&out).unwrap();
    }

    /// `systemd-analyze verify` reads the unit as systemd would (it works without systemd
    /// as PID 1, as in this container): no error and no warning about it.
    #[test]
    fn systemd_analyze_verifies_the_unit() {
        let analyze = Path::new("/usr/bin/systemd-analyze");
        if !analyze.exists() {
            eprintln!("skipped: no {} on this machine", analyze.display());
            return;
        }
        let out = temp("verify");
        let mut a = args(&out, &onboard());
        a.user = Some("dimu-test".into());
        let path = systemd(&a).unwrap();
        let output = Command::new(analyze)
            .arg("verify")
            .arg(&path)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        let about_unit: Vec<&str> = stderr
            .lines()
            .filter(|l| l.contains("dimu-onboard.service"))
            .collect();
        assert!(
            output.status.success(),
            "systemd-analyze verify failed:\n{stderr}"
        );
        assert!(
            about_unit.is_empty(),
            "systemd-analyze found problems:\n{stderr}"
        );
        // And it does catch a broken unit: an executable that is not there.
        let broken = out.join("dimu-broken.service");
        std::fs::write(
            &broken,
            std::fs::read_to_string(&path).unwrap().replace(
                &format!("ExecStart={}", std::env::current_exe().unwrap().display()),
                "ExecStart=/nonexistent/dimu",
            ),
        )
        .unwrap();
        let output = Command::new(analyze)
            .arg("verify")
            .arg(&broken)
            .output()
            .unwrap();
        assert!(
            !output.status.success(),
            "a missing executable passed verify"
        );
        std::fs::remove_dir_all(&out).unwrap();
    }

    #[test]
    fn words_with_spaces_are_quoted_and_relative_paths_refused() {
        assert_eq!(quote("/opt/dimu/bin/dimu"), "/opt/dimu/bin/dimu");
        assert_eq!(quote("/my scenarios/a.toml"), "\"/my scenarios/a.toml\"");
        assert_eq!(
            quote("pipeline.filter={ core = 1 }"),
            "\"pipeline.filter={ core = 1 }\""
        );
        assert_eq!(quote("100%"), "\"100%%\"");
        let scenario = Scenario::default();
        let a = args(Path::new("/tmp"), Path::new("x.toml"));
        let e = UnitSpec::new(
            &a,
            &scenario,
            Path::new("x.toml"),
            Path::new("/usr/bin/dimu"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("absolute paths"), "{e}");
    }
}
