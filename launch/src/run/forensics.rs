//! After a run: each missed deadline's timeline across the hops that made the sample, joined
//! by sample index from the processes' hop records (`forensics/<process>.bin`), classified by
//! its first cause ([`dimu_core::forensics::classify`], the rule written there and in the
//! README's "Why a sample missed"), counted by cause and by process, with the probe's
//! lateness at the same instant where it ran. Writes `forensics/misses.json` and the SVG
//! timeline of the worst misses.

use super::probe::ProbeOutcome;
use dimu_core::forensics::{Attribution, Busy, Cause, Hop, Segment, SegmentsNs, classify};
use dimu_core::scenario::Scenario;
use dimu_runtime::forensics::{HopRecord, forensics_dir, read_records, records_path};
use dimu_runtime::graph::ProcessId;
use serde::Serialize;
use serde_json::{Value, json};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// Misses drawn in the SVG timeline, the worst first.
const PLOTTED_MISSES: usize = 6;
/// Misses kept whole (with their timelines) for `misses.json`: the worst by end-to-end
/// latency. Every miss is still classified and counted by cause and by process; a run with
/// 87k misses had made a 35 MB file and 575 MB of launcher memory (issue 24), and on a small
/// disk such a file took the room the report needed.
pub const MISSES_KEPT: usize = 256;
/// How far (in samples) an upstream record's index may be from the end's.
const JOIN_REACH: u64 = 64;
/// Samples either side of a miss whose records give the siblings' busy intervals.
const BUSY_NEIGHBOURS: u64 = 8;

/// One process's records by sample index (a restarted process's later record wins).
pub type Records = HashMap<u64, HopRecord>;

/// One missed sample, classified.
#[derive(Debug, Clone, Serialize)]
pub struct Miss {
    pub sample_index: u64,
    pub end_to_end_us: f64,
    pub cause: Cause,
    /// Where the time was lost.
    pub process: Option<String>,
    pub segment: Option<Segment>,
    /// The sibling that held the core, or the process waited for.
    pub holder: Option<String>,
    pub excess_us: f64,
    /// The hops, times in us after the sample's instant.
    pub hops: Vec<Value>,
    /// The probe's worst lateness on the cause's core around the miss, us (`None`: no probe,
    /// or no probe wake-up late by more than its margin there).
    pub probe_late_us: Option<f64>,
    /// For the plot: the hops and the siblings' busy intervals.
    #[serde(skip)]
    pub timeline: Vec<Bar>,
    #[serde(skip)]
    pub sample_time_ns: u64,
}

/// One bar of the timeline: a process busy (or late: `lateness`) on a core.
#[derive(Debug, Clone)]
pub struct Bar {
    pub process: &'static str,
    pub core: Option<usize>,
    pub start_ns: u64,
    pub end_ns: u64,
    /// A hop's wake-up lateness (due to wake), not work.
    pub lateness: bool,
}

/// Everything the report takes from the forensics.
#[derive(Debug, Clone, Default)]
pub struct Forensics {
    /// The worst misses, at most [`MISSES_KEPT`], in sample order.
    pub misses: Vec<Miss>,
    /// Misses classified from the records (each counted in `by_cause`, `by_process`).
    pub classified: u64,
    /// Misses counted by the latency accounting (the total the causes add up to).
    pub total_misses: u64,
    pub by_cause: BTreeMap<&'static str, u64>,
    pub by_process: BTreeMap<String, u64>,
    /// The chain's baselines (on-time medians), us, per process.
    pub baselines: Vec<(String, SegmentsNs)>,
    pub deadline_ns: u64,
}

impl Forensics {
    /// The `summary.json` entry.
    pub fn to_json(&self) -> Value {
        let baselines: serde_json::Map<String, Value> = self
            .baselines
            .iter()
            .map(|(p, b)| {
                (
                    p.clone(),
                    json!({"wake_us": us(b.wake_ns), "queue_us": us(b.queue_ns),
                           "wait_us": us(b.wait_ns), "work_us": us(b.work_ns)}),
                )
            })
            .collect();
        json!({
            "misses": self.total_misses,
            "by_cause": self.by_cause,
            "by_process": self.by_process,
            "on_time_baseline_medians": baselines,
            "rule": "README, Why a sample missed; dimu_core::forensics",
        })
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

/// Reads every process's records in `run_dir` (missing files are no records).
pub fn read_all(run_dir: &Path) -> HashMap<ProcessId, Records> {
    let dir = forensics_dir(run_dir);
    let mut all = HashMap::new();
    for p in ProcessId::ALL {
        let path = records_path(&dir, p.name());
        if !path.exists() {
            continue;
        }
        match read_records(&path) {
            Ok(records) => {
                let by_index = records.into_iter().map(|r| (r.sample_index, r)).collect();
                all.insert(p, by_index);
            }
            Err(e) => dimu_runtime::log_line!("warning: hop records: {e}"),
        }
    }
    all
}

/// The chain of hops a sample of `process` goes through, source first: each process's
/// first input's publisher, up to the run's clock.
pub fn chain(process: ProcessId) -> Vec<ProcessId> {
    let mut chain = vec![process];
    let mut p = process;
    while !p.spec().clock {
        let Some(input) = p.spec().inputs.first() else {
            break;
        };
        p = input.publisher();
        if chain.contains(&p) {
            break;
        }
        chain.push(p);
    }
    chain.reverse();
    chain
}

fn first_input_publisher(p: ProcessId) -> Option<ProcessId> {
    p.spec().inputs.first().map(|t| t.publisher())
}

fn hop_of(p: ProcessId, r: &HopRecord, baseline: SegmentsNs) -> Hop<ProcessId> {
    let input = first_input_publisher(p);
    Hop {
        process: p,
        core: r.core(),
        due_ns: r.due_ns,
        wake_ns: r.wake_ns,
        receive_ns: r.receive_ns,
        work_start_ns: r.work_start_ns,
        publish_ns: r.publish_ns,
        run_delay_ns: r.run_delay_ns,
        on_cpu_ns: Some(r.on_cpu_ns),
        waits_for: input.filter(|_| p.spec().clock),
        upstream: input.filter(|_| !p.spec().clock),
        baseline,
    }
}

fn median(mut v: Vec<u64>) -> u64 {
    if v.is_empty() {
        return 0;
    }
    v.sort_unstable();
    v[v.len() / 2]
}

/// Each segment's median over the samples `on_time` for process `p`.
fn baseline(p: ProcessId, records: &Records, on_time: &[u64]) -> SegmentsNs {
    let segs: Vec<SegmentsNs> = on_time
        .iter()
        .filter_map(|k| records.get(k))
        .map(|r| hop_of(p, r, SegmentsNs::default()).segments())
        .collect();
    SegmentsNs {
        wake_ns: median(segs.iter().map(|s| s.wake_ns).collect()),
        queue_ns: median(segs.iter().map(|s| s.queue_ns).collect()),
        wait_ns: median(segs.iter().map(|s| s.wait_ns).collect()),
        work_ns: median(segs.iter().map(|s| s.work_ns).collect()),
    }
}

/// Joins, classifies and counts the misses of the run in `run_dir`; `total_misses` is the
/// latency accounting's count (misses beyond the records are counted unrecorded).
pub fn analyse(
    scenario: &Scenario,
    run_dir: &Path,
    total_misses: u64,
    probe: Option<&ProbeOutcome>,
) -> Forensics {
    let all = read_all(run_dir);
    let deadline_ns = scenario.timing().deadline_ns();
    let mut out = Forensics {
        total_misses,
        deadline_ns,
        ..Forensics::default()
    };
    let Some(deadline_process) = ProcessId::ALL.into_iter().find(|p| p.spec().has_deadline) else {
        return out;
    };
    let chain = chain(deadline_process);
    let empty = Records::new();
    let last = all.get(&deadline_process).unwrap_or(&empty);
    let mut missed: Vec<u64> = last
        .values()
        .filter(|r| r.missed != 0)
        .map(|r| r.sample_index)
        .collect();
    missed.sort_unstable();
    let on_time: Vec<u64> = last
        .values()
        .filter(|r| r.missed == 0)
        .map(|r| r.sample_index)
        .collect();
    let baselines: HashMap<ProcessId, SegmentsNs> = chain
        .iter()
        .map(|p| (*p, baseline(*p, all.get(p).unwrap_or(&empty), &on_time)))
        .collect();
    out.baselines = chain
        .iter()
        .map(|p| (p.name().to_string(), baselines[p]))
        .collect();
    let period_ns = scenario.timing().wall_period_ns;
    for &k in &missed {
        let end = &last[&k];
        let records = join(&all, &chain, end);
        let hops: Vec<Hop<ProcessId>> = records
            .iter()
            .map(|(p, r)| hop_of(*p, r, baselines[p]))
            .collect();
        let sample_time_ns = end.sample_time_ns;
        let busy = busy_around(&all, k);
        let a = classify(sample_time_ns, deadline_ns, &hops, &busy);
        let timeline = bars(&hops, &busy);
        let probe_late_us = probe.and_then(|p| {
            let hop = hops.iter().find(|h| Some(h.process) == a.process)?;
            p.worst_late_ns(
                hop.core?,
                hop.due_ns.saturating_sub(period_ns),
                hop.publish_ns,
            )
            .map(us)
        });
        let m = miss(k, sample_time_ns, end, &a, &hops, timeline, probe_late_us);
        *out.by_cause.entry(m.cause.name()).or_default() += 1;
        let p = m.process.clone().unwrap_or_else(|| "-".into());
        *out.by_process.entry(p).or_default() += 1;
        out.classified += 1;
        keep_worst(&mut out.misses, m);
    }
    out.misses.sort_by_key(|m| m.sample_index);
    // Misses counted but not recorded (forensics off, or a process's file lost).
    let unrecorded = total_misses.saturating_sub(out.classified);
    if unrecorded > 0 {
        *out.by_cause.entry(Cause::Unrecorded.name()).or_default() += unrecorded;
        *out.by_process.entry("-".into()).or_default() += unrecorded;
    }
    out
}

/// Adds `m` to `kept`, which holds at most [`MISSES_KEPT`]: the worst by end to end.
fn keep_worst(kept: &mut Vec<Miss>, m: Miss) {
    if kept.len() < MISSES_KEPT {
        kept.push(m);
        return;
    }
    let least = kept
        .iter()
        .enumerate()
        .min_by(|(_, a), (_, b)| a.end_to_end_us.total_cmp(&b.end_to_end_us))
        .map(|(i, _)| i);
    if let Some(i) = least
        && kept[i].end_to_end_us < m.end_to_end_us
    {
        kept[i] = m;
    }
}

fn miss(
    k: u64,
    sample_time_ns: u64,
    end: &HopRecord,
    a: &Attribution<ProcessId>,
    hops: &[Hop<ProcessId>],
    timeline: Vec<Bar>,
    probe_late_us: Option<f64>,
) -> Miss {
    let rel = |t: u64| (t as f64 - sample_time_ns as f64) / 1e3;
    let hops = hops
        .iter()
        .map(|h| {
            let s = h.segments();
            json!({
                "process": h.process.name(), "core": h.core,
                "due_us": rel(h.due_ns), "wake_us": rel(h.wake_ns), "receive_us": rel(h.receive_ns),
                "work_start_us": rel(h.work_start_ns), "publish_us": rel(h.publish_ns),
                "wake_late_us": us(s.wake_ns), "queue_us": us(s.queue_ns), "wait_us": us(s.wait_ns),
                "work_us": us(s.work_ns), "run_delay_us": us(h.run_delay_ns),
                "on_cpu_us": h.on_cpu_ns.map(us),
            })
        })
        .collect();
    Miss {
        sample_index: k,
        end_to_end_us: us(end.publish_ns.saturating_sub(sample_time_ns)),
        cause: a.cause,
        process: a.process.map(|p| p.name().to_string()),
        segment: a.segment,
        holder: a.holder.map(|p| p.name().to_string()),
        excess_us: us(a.excess_ns),
        hops,
        probe_late_us,
        timeline,
        sample_time_ns,
    }
}

/// The records of `end`'s sample along `chain`, source first: each upstream record is the
/// one whose publish is the next hop's due instant (the same sample index, or near it where
/// a stage delays its samples); the chain stops where one is missing.
fn join(
    all: &HashMap<ProcessId, Records>,
    chain: &[ProcessId],
    end: &HopRecord,
) -> Vec<(ProcessId, HopRecord)> {
    let Some((&last, upstream)) = chain.split_last() else {
        return Vec::new();
    };
    let mut joined = vec![(last, *end)];
    let k = end.sample_index;
    for p in upstream.iter().rev() {
        let due_ns = joined.last().map_or(0, |(_, r)| r.due_ns);
        let found = all.get(p).and_then(|records| {
            (k.saturating_sub(JOIN_REACH)..=k + JOIN_REACH)
                .filter_map(|j| records.get(&j))
                .find(|r| r.publish_ns == due_ns)
        });
        match found {
            Some(r) => joined.push((*p, *r)),
            None => break,
        }
    }
    joined.reverse();
    joined
}

/// Every recorded process's work on its core for the samples around `k`.
fn busy_around(all: &HashMap<ProcessId, Records>, k: u64) -> Vec<Busy<ProcessId>> {
    let mut busy = Vec::new();
    for (p, records) in all {
        for j in k.saturating_sub(BUSY_NEIGHBOURS)..=k + BUSY_NEIGHBOURS {
            if let Some(r) = records.get(&j)
                && let Some(core) = r.core()
            {
                busy.push(Busy {
                    process: *p,
                    core,
                    start_ns: r.work_start_ns,
                    end_ns: r.publish_ns,
                });
            }
        }
    }
    busy
}

fn bars(hops: &[Hop<ProcessId>], busy: &[Busy<ProcessId>]) -> Vec<Bar> {
    let mut bars: Vec<Bar> = busy
        .iter()
        .map(|b| Bar {
            process: b.process.name(),
            core: Some(b.core),
            start_ns: b.start_ns,
            end_ns: b.end_ns,
            lateness: false,
        })
        .collect();
    for h in hops.iter().filter(|h| h.wake_ns > h.due_ns) {
        bars.push(Bar {
            process: h.process.name(),
            core: h.core,
            start_ns: h.due_ns,
            end_ns: h.wake_ns,
            lateness: true,
        });
    }
    bars
}

/// Writes `forensics/misses.json` and, where there are misses, `forensics_timeline.svg`;
/// returns the SVG's path if written.
pub fn write(run_dir: &Path, f: &Forensics) -> Option<std::path::PathBuf> {
    let dir = forensics_dir(run_dir);
    let body = json!({
        "summary": f.to_json(),
        "misses_kept_at_most": MISSES_KEPT,
        "misses_left_out": f.classified.saturating_sub(f.misses.len() as u64),
        "misses": f.misses,
    });
    // One line: a person reads it with jq; the size matters on a small disk.
    if let Err(e) = std::fs::create_dir_all(&dir).and_then(|()| {
        std::fs::write(
            dir.join("misses.json"),
            serde_json::to_string(&body).unwrap_or_default(),
        )
    }) {
        dimu_runtime::log_line!("warning: forensics/misses.json not written: {e}");
    }
    if f.misses.is_empty() {
        return None;
    }
    let mut worst: Vec<&Miss> = f.misses.iter().collect();
    worst.sort_by(|a, b| b.end_to_end_us.total_cmp(&a.end_to_end_us));
    worst.truncate(PLOTTED_MISSES);
    let path = run_dir.join("forensics_timeline.svg");
    match super::forensics_plot::timeline(&path, &worst, f.deadline_ns) {
        Ok(()) => Some(path),
        Err(e) => {
            dimu_runtime::log_line!("warning: no forensics timeline: {e:#}");
            None
        }
    }
}

/// The table rows of the report: misses by cause, then by process.
pub fn print(f: &Forensics) {
    if f.total_misses == 0 {
        return;
    }
    let causes: Vec<String> = f.by_cause.iter().map(|(c, n)| format!("{c} {n}")).collect();
    let processes: Vec<String> = f
        .by_process
        .iter()
        .map(|(p, n)| format!("{p} {n}"))
        .collect();
    println!(
        "Deadline misses by first cause (README, \"Why a sample missed\"): {} of {}; by \
         process: {}. Each miss's timeline: forensics/misses.json, the worst drawn in \
         forensics_timeline.svg.",
        causes.join(", "),
        f.total_misses,
        processes.join(", ")
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_filter_s_chain_runs_from_the_sim_through_the_acquisition() {
        assert_eq!(
            chain(ProcessId::Filter),
            vec![ProcessId::Sim, ProcessId::Acquisition, ProcessId::Filter]
        );
    }
}
