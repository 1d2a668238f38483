//! `dimu campaign`: every topic fault on every topic and every process fault on every
//! process, each in its own sped-up run of the scenario, and one table of what happened;
//! then every device fault on every part, each in its own offline run with the spare on
//! and off, and a second table: who was blamed, how soon, what the attitude lost.

use crate::common::{ScenarioArgs, table, write_file};
use crate::run::fault_report::{COLUMNS, cells};
use crate::run::{Output, execute};
use anyhow::{Context, Result};
use clap::Args;
use dimu_core::analysis::device_campaign::{
    CaseRun, DeviceCaseRow, Isolation, device_campaign, every_device_fault,
};
use dimu_core::devices::faults::DeviceFaultSpec;
use dimu_core::scenario::{ProcessConfig, RestartPolicy, Scenario};
use dimu_recording::assess::FaultOutcome;
use dimu_runtime::faults::{FaultKind, FaultSpec};
use dimu_runtime::graph::ProcessId;
use dimu_runtime::graph::TopicId;
use dimu_runtime::placement::{place, placement};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, Clone, Args)]
pub struct CampaignArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Sample time of each run, s.
    #[arg(long, default_value_t = 20.0)]
    pub duration_s: f64,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 5.0)]
    pub time_scale: f64,
    /// When each fault begins, s of sample time.
    #[arg(long, default_value_t = 8.0)]
    pub fault_at_s: f64,
    /// How long each fault lasts, s of sample time.
    #[arg(long, default_value_t = 2.0)]
    pub fault_duration_s: f64,
    /// Keep each run's `recorder_log.bin` (about 120 MB per run: the full estimate of every
    /// sample); by default it is deleted once the run's report is written.
    #[arg(long)]
    pub keep_logs: bool,
    /// Only the faults whose "`<topic or process> <kind>`" (or "`<part> <kind>`")
    /// contains this text.
    #[arg(long)]
    pub only: Option<String>,
    /// Only the device faults (offline runs, about a minute), not the pipeline's.
    #[arg(long)]
    pub devices: bool,
}

/// One run of the campaign.
#[derive(Debug, serde::Serialize)]
struct CampaignRow {
    fault: String,
    run_dir: PathBuf,
    /// How the run ended, as its summary says.
    ending: String,
    outcome: Option<FaultOutcome>,
}

/// Every fault of the campaign: topic kinds on every topic, process kinds on every process.
pub fn faults(at_s: f64, duration_s: f64) -> Vec<FaultSpec> {
    let topics = TopicId::faultable_topics().flat_map(|topic| {
        FaultKind::TOPIC_KINDS
            .into_iter()
            .map(move |kind| FaultSpec::on_topic(topic, kind, at_s, duration_s))
    });
    let processes = ProcessId::ALL.into_iter().flat_map(|process| {
        FaultKind::PROCESS_KINDS
            .into_iter()
            .map(move |kind| FaultSpec::on_process(process, kind, at_s, duration_s))
    });
    topics.chain(processes).collect()
}

/// The scenario of one campaign run: sped up, shortened, every restartable process
/// restarted when it fails, and this one fault.
fn campaign_scenario(base: &Scenario, args: &CampaignArgs, fault: FaultSpec) -> Scenario {
    let mut s = base.clone();
    s.run.duration_s = args.duration_s;
    s.pipeline.time_scale = args.time_scale;
    for process in ProcessId::ALL.into_iter().filter(|p| p.spec().restartable) {
        let config = ProcessConfig {
            restart: RestartPolicy::OnFailure,
            ..placement(&s, process)
        };
        place(&mut s, process, config);
    }
    s.faults.clear();
    s.schedule(fault);
    s
}

pub fn run(args: &CampaignArgs) -> Result<bool> {
    let base = args.scenario.load()?;
    let root = args.scenario.out.clone().unwrap_or_else(|| {
        let stamp = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        PathBuf::from("runs").join(format!("campaign-{stamp}"))
    });
    // Made first: every table is written into it, whichever runs are chosen (`--only` may
    // choose no pipeline run at all).
    std::fs::create_dir_all(&root)
        .with_context(|| format!("creating the campaign's folder {}", root.display()))?;
    if args.devices {
        return run_devices(args, &base, &root);
    }
    let pipeline_ok = run_pipeline(args, &base, &root)?;
    let devices_ok = run_devices(args, &base, &root)?;
    Ok(pipeline_ok && devices_ok)
}

/// The device table: offline runs of the scenario, shortened to the campaign's length.
fn run_devices(args: &CampaignArgs, base: &Scenario, root: &Path) -> Result<bool> {
    let mut scenario = base.clone();
    scenario.run.duration_s = args.duration_s;
    scenario.faults.clear();
    let faults: Vec<DeviceFaultSpec> = every_device_fault(args.fault_at_s, args.fault_duration_s)
        .into_iter()
        .filter(|f| {
            args.only
                .as_ref()
                .is_none_or(|o| f.label().contains(o.as_str()))
        })
        .collect();
    let started = Instant::now();
    let (clean, rows) = device_campaign(&scenario, &faults);
    let text = render_devices(&clean, &rows);
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "clean_attitude_end_mrad": clean.attitude_end_mrad,
        "rows": rows,
    }))?;
    std::fs::create_dir_all(root).with_context(|| format!("creating {}", root.display()))?;
    write_file(&root.join("devices.txt"), &text)?;
    write_file(&root.join("devices.json"), &json)?;
    if args.scenario.json {
        println!("{json}");
    } else {
        println!("{text}");
        println!(
            "{} device faults, each run with the spare and without, offline, in {:.0} s; in {}/devices.txt and devices.json.",
            rows.len(),
            started.elapsed().as_secs_f64(),
            root.display()
        );
    }
    Ok(rows.iter().all(|r| r.isolation != Isolation::WrongUnit))
}

fn render_devices(clean: &CaseRun, rows: &[DeviceCaseRow]) -> String {
    let mut out = vec![
        [
            "device fault",
            "isolation",
            "found after, s",
            "attitude during / end, mrad, spare",
            "without spare",
        ]
        .map(String::from)
        .to_vec(),
    ];
    for r in rows {
        out.push(vec![
            r.fault.clone(),
            r.isolation.name().into(),
            r.time_to_isolate_s
                .map_or("-".into(), |t| format!("{t:.3}")),
            format!(
                "{:.1} / {:.1}",
                r.with_spare.attitude_during_max_mrad, r.with_spare.attitude_end_mrad
            ),
            format!(
                "{:.1} / {:.1}",
                r.without_spare.attitude_during_max_mrad, r.without_spare.attitude_end_mrad
            ),
        ]);
    }
    format!(
        "{}\nClean run, same seed: attitude error {:.1} mrad at the end. Each fault's health \
         events are in devices.json.",
        table(&out),
        clean.attitude_end_mrad
    )
}

fn run_pipeline(args: &CampaignArgs, base: &Scenario, root: &Path) -> Result<bool> {
    let all = faults(args.fault_at_s, args.fault_duration_s);
    let chosen: Vec<FaultSpec> = all
        .into_iter()
        .filter(|f| {
            args.only
                .as_ref()
                .is_none_or(|o| format!("{} {}", f.target(), f.kind.name()).contains(o.as_str()))
        })
        .collect();
    let started = Instant::now();
    let mut rows = Vec::new();
    for (i, fault) in chosen.iter().enumerate() {
        let label = format!("{} {}", fault.target(), fault.kind.name());
        let scenario = campaign_scenario(base, args, fault.clone());
        scenario.validate()?;
        let dir = root.join(format!("{:02}-{}", i + 1, label.replace(' ', "-")));
        let mut run_args = args.scenario.clone();
        run_args.out = Some(dir.clone());
        let dir = run_args.output_dir_at(dir, &scenario)?;
        eprintln!(
            "[{}/{}] {label} ({:.0} s so far)",
            i + 1,
            chosen.len(),
            started.elapsed().as_secs_f64()
        );
        // One run that cannot even start is reported in its row; the campaign goes on.
        match execute(&scenario, &dir, Output::Silent) {
            Ok(_) => {
                rows.push(read_row(&label, &dir));
                if !args.keep_logs {
                    remove_logs(&dir);
                }
            }
            Err(e) => rows.push(CampaignRow {
                fault: label.clone(),
                run_dir: dir.clone(),
                ending: format!("error: {e:#}"),
                outcome: None,
            }),
        }
    }
    let text = render(&rows);
    let json = serde_json::to_string_pretty(&rows)?;
    write_file(&root.join("campaign.txt"), &text)?;
    write_file(&root.join("campaign.json"), &json)?;
    if args.scenario.json {
        println!("{json}");
        return Ok(rows.iter().all(|r| r.outcome.is_some()));
    }
    println!("{text}");
    println!(
        "{} runs in {:.0} s; each run's files are in {}/<NN-fault>/, this table in campaign.txt and campaign.json.",
        rows.len(),
        started.elapsed().as_secs_f64(),
        root.display()
    );
    Ok(rows.iter().all(|r| r.outcome.is_some()))
}

/// Deletes the run's recorder logs (its report, CSVs and JSON stay).
fn remove_logs(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        if name.to_string_lossy().starts_with("recorder_log.bin") {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

fn read_row(label: &str, dir: &Path) -> CampaignRow {
    let read = |name: &str| -> Option<serde_json::Value> {
        serde_json::from_str(&std::fs::read_to_string(dir.join(name)).ok()?).ok()
    };
    let summary = read("summary.json");
    let ending = summary
        .as_ref()
        .and_then(|s| s["ending"].as_str().map(String::from))
        .unwrap_or_else(|| "no summary".into());
    let outcome = summary
        .and_then(|s| serde_json::from_value::<Vec<FaultOutcome>>(s["faults"].clone()).ok())
        .and_then(|o| o.into_iter().next());
    CampaignRow {
        fault: label.to_string(),
        run_dir: dir.to_path_buf(),
        ending,
        outcome,
    }
}

fn render(rows: &[CampaignRow]) -> String {
    let mut header = vec!["fault".to_string(), "run".to_string()];
    header.extend(COLUMNS.map(String::from));
    let mut out = vec![header];
    for r in rows {
        let mut row = vec![r.fault.clone(), r.ending.clone()];
        match &r.outcome {
            Some(o) => row.extend(cells(o)),
            None => row.push("no report".into()),
        }
        out.push(row);
    }
    table(&out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_meets_every_target_once() {
        let all = faults(8.0, 2.0);
        assert_eq!(all.len(), 5 * 10 + 6 * 4);
        assert!(all.iter().all(|f| f.validate().is_ok()));
        let labels: std::collections::HashSet<String> = all
            .iter()
            .map(|f| format!("{} {}", f.target(), f.kind.name()))
            .collect();
        assert_eq!(labels.len(), all.len());
    }
}
