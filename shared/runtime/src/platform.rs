//! What the machine itself takes from the pipeline: the hypervisor's steal time per core
//! (`/proc/stat`), and wake-ups that came late on several cores at once.
//!
//! On a virtual machine a deadline can be missed because the hypervisor did not run the
//! virtual CPU at all; the guest only learns of it from the steal counter, and from several
//! cores being late over the same stretch of time. Reports use both to say whether a miss
//! was the code's or the machine's.

/// The CPUs of a kernel CPU list (`/sys/devices/system/cpu/online`, `isolated`, `nohz_full`,
/// `isolcpus=`): `"0-3,8,10-11"`, ascending and without repeats; an empty text is no CPU.
/// The error names the part that is not a CPU number or range.
pub fn parse_cpu_list(text: &str) -> Result<Vec<usize>, String> {
    let mut cpus = Vec::new();
    for part in text
        .trim()
        .split(',')
        .map(str::trim)
        .filter(|p| !p.is_empty())
    {
        // `isolcpus=` may carry flags before the list (`managed_irq,domain,1-3`).
        if part.bytes().all(|b| b.is_ascii_alphabetic() || b == b'_') {
            continue;
        }
        let number = |t: &str| {
            t.trim()
                .parse::<usize>()
                .map_err(|_| format!("`{part}` is not a CPU number or range in `{}`", text.trim()))
        };
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (number(a)?, number(b)?);
                if a > b || b - a > 65_536 {
                    return Err(format!("`{part}` is not an ascending CPU range"));
                }
                cpus.extend(a..=b);
            }
            None => cpus.push(number(part)?),
        }
    }
    cpus.sort_unstable();
    cpus.dedup();
    Ok(cpus)
}

/// Formats CPUs as a kernel CPU list: `[0, 1, 2, 5]` as `"0-2,5"`.
pub fn format_cpu_list(cpus: &[usize]) -> String {
    let mut sorted = cpus.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let start = sorted[i];
        let mut end = start;
        while i + 1 < sorted.len() && sorted[i + 1] == end + 1 {
            i += 1;
            end = sorted[i];
        }
        parts.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    parts.join(",")
}

/// Cumulative steal time of every core, from one reading of `/proc/stat`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct StealReading {
    /// Machine-wide steal, clock ticks.
    total_ticks: u64,
    /// `(core, steal in clock ticks)` for every `cpuN` line.
    per_core_ticks: Vec<(usize, u64)>,
}

impl StealReading {
    /// Reads `/proc/stat` now; `None` where it is not readable (not Linux, no procfs).
    pub fn now() -> Option<Self> {
        Self::parse(&std::fs::read_to_string("/proc/stat").ok()?)
    }

    /// Parses the `cpu` lines of a `/proc/stat` text; `None` without a machine-wide line.
    /// Kernels before 2.6.11 have no steal column: it counts as zero.
    pub fn parse(stat: &str) -> Option<Self> {
        let steal_of = |line: &str| -> Option<u64> {
            line.split_whitespace()
                .nth(8)
                .map_or(Ok(0), str::parse)
                .ok()
        };
        let mut total_ticks = None;
        let mut per_core_ticks = Vec::new();
        for line in stat.lines() {
            let Some(rest) = line.strip_prefix("cpu") else {
                continue;
            };
            if rest.starts_with(' ') {
                total_ticks = Some(steal_of(line)?);
            } else if let Some((core, _)) = rest.split_once(' ')
                && let Ok(core) = core.parse::<usize>()
            {
                per_core_ticks.push((core, steal_of(line)?));
            }
        }
        Some(Self {
            total_ticks: total_ticks?,
            per_core_ticks,
        })
    }

    /// The cores this reading has a line for.
    pub fn cores(&self) -> Vec<usize> {
        self.per_core_ticks.iter().map(|(c, _)| *c).collect()
    }

    /// Steal of every core between `earlier` and this reading, milliseconds.
    pub fn per_core_ms_since(&self, earlier: &Self) -> Vec<(usize, f64)> {
        self.cores()
            .into_iter()
            .filter_map(|c| Some((c, self.core_ms_since(earlier, c)?)))
            .collect()
    }

    /// Steal between `earlier` and this reading, milliseconds, whole machine.
    pub fn total_ms_since(&self, earlier: &Self) -> f64 {
        ticks_to_ms(self.total_ticks.saturating_sub(earlier.total_ticks))
    }

    /// Steal between `earlier` and this reading on `core`, milliseconds; `None` if either
    /// reading lacks the core.
    pub fn core_ms_since(&self, earlier: &Self, core: usize) -> Option<f64> {
        let find = |r: &Self| {
            r.per_core_ticks
                .iter()
                .find(|(c, _)| *c == core)
                .map(|x| x.1)
        };
        Some(ticks_to_ms(find(self)?.saturating_sub(find(earlier)?)))
    }
}

/// Clock ticks per second of `/proc/stat` (`_SC_CLK_TCK`, 100 on Linux).
pub fn clock_ticks_per_s() -> u64 {
    // SAFETY: sysconf only reads a system constant.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if ticks > 0 { ticks as u64 } else { 100 }
}

fn ticks_to_ms(ticks: u64) -> f64 {
    ticks as f64 * 1000.0 / clock_ticks_per_s() as f64
}

/// One wake-up that came later than allowed: the stretch of time the thread did not run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LateWakeup {
    /// The core the thread was pinned to.
    pub core: usize,
    /// When it should have woken (monotonic ns).
    pub due_ns: u64,
    /// When it did (monotonic ns).
    pub woke_ns: u64,
}

/// How the late wake-ups of several cores measured at once relate to each other.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StallSummary {
    /// Stalls (overlapping late wake-ups merged) that every measured core saw at once: the
    /// whole machine stopped, which is the hypervisor's doing (or a machine-wide lock).
    pub on_every_core: usize,
    /// Stalls only some of the cores saw: a core taken by something else (an interrupt, a
    /// kernel thread that cannot be preempted, the hypervisor running one virtual CPU).
    pub on_some_cores: usize,
    /// Per core: the median time between the starts of its late wake-ups, seconds (`None`
    /// with fewer than two). A steady value points at a periodic offender.
    pub median_spacing_s: Vec<(usize, Option<f64>)>,
}

/// Groups late wake-ups of `cores` into stalls: wake-ups whose late stretches
/// `[due_ns, woke_ns]` overlap belong to one stall.
pub fn summarize_stalls(cores: &[usize], late: &[LateWakeup]) -> StallSummary {
    let mut sorted: Vec<LateWakeup> = late.to_vec();
    sorted.sort_by_key(|w| w.due_ns);
    let mut summary = StallSummary::default();
    let mut current: Option<(u64, Vec<usize>)> = None;
    let close = |stall: (u64, Vec<usize>), summary: &mut StallSummary| {
        if cores.iter().all(|c| stall.1.contains(c)) {
            summary.on_every_core += 1;
        } else {
            summary.on_some_cores += 1;
        }
    };
    for w in &sorted {
        match &mut current {
            Some((end, seen)) if w.due_ns <= *end => {
                *end = (*end).max(w.woke_ns);
                if !seen.contains(&w.core) {
                    seen.push(w.core);
                }
            }
            _ => {
                if let Some(stall) = current.take() {
                    close(stall, &mut summary);
                }
                current = Some((w.woke_ns, vec![w.core]));
            }
        }
    }
    if let Some(stall) = current {
        close(stall, &mut summary);
    }
    summary.median_spacing_s = cores
        .iter()
        .map(|&core| {
            let starts: Vec<u64> = sorted
                .iter()
                .filter(|w| w.core == core)
                .map(|w| w.due_ns)
                .collect();
            let mut gaps: Vec<u64> = starts.windows(2).map(|p| p[1] - p[0]).collect();
            gaps.sort_unstable();
            (core, gaps.get(gaps.len() / 2).map(|&g| g as f64 / 1e9))
        })
        .collect();
    summary
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAT: &str = "cpu  1968120 0 293282 1696587 18964 0 2212 16303 0 0\n\
                        cpu0 958832 0 176587 837134 8641 0 123 6740 0 0\n\
                        cpu1 1009288 0 116695 859453 10323 0 2088 9562 0 0\n\
                        intr 1 2 3\n";

    #[test]
    fn steal_is_the_eighth_column() {
        let before = StealReading::parse(STAT).unwrap();
        let after = StealReading::parse(
            &STAT
                .replace(" 16303 ", " 16313 ")
                .replace(" 9562 ", " 9572 "),
        )
        .unwrap();
        let tick_ms = 1000.0 / clock_ticks_per_s() as f64;
        assert_eq!(after.total_ms_since(&before), 10.0 * tick_ms);
        assert_eq!(after.core_ms_since(&before, 1), Some(10.0 * tick_ms));
        assert_eq!(after.core_ms_since(&before, 0), Some(0.0));
        assert_eq!(after.core_ms_since(&before, 2), None);
        assert_eq!(
            after.per_core_ms_since(&before),
            vec![(0, 0.0), (1, 10.0 * tick_ms)]
        );
        assert_eq!(StealReading::parse("intr 1 2\n"), None);
    }

    #[test]
    fn cpu_lists_parse_as_the_kernel_writes_them() {
        assert_eq!(
            parse_cpu_list("0-3,8,10-11\n"),
            Ok(vec![0, 1, 2, 3, 8, 10, 11])
        );
        assert_eq!(parse_cpu_list(""), Ok(vec![]));
        assert_eq!(parse_cpu_list("\n"), Ok(vec![]));
        assert_eq!(parse_cpu_list("1,1,0"), Ok(vec![0, 1]));
        assert_eq!(parse_cpu_list("managed_irq,domain,2-3"), Ok(vec![2, 3]));
        assert!(parse_cpu_list("0-x").unwrap_err().contains("0-x"));
        assert!(parse_cpu_list("3-1").is_err());
        assert_eq!(format_cpu_list(&[5, 0, 1, 2]), "0-2,5");
        assert_eq!(format_cpu_list(&[]), "");
        assert_eq!(format_cpu_list(&[1]), "1");
    }

    fn late(core: usize, due_ms: u64, late_ms: u64) -> LateWakeup {
        LateWakeup {
            core,
            due_ns: due_ms * 1_000_000,
            woke_ns: (due_ms + late_ms) * 1_000_000,
        }
    }

    #[test]
    fn overlapping_late_wakeups_of_all_cores_are_one_machine_stall() {
        let events = [
            late(0, 100, 5),
            late(1, 102, 2), // inside core 0's stretch: the same stall
            late(0, 1100, 2),
            late(0, 2100, 2),
            late(1, 5000, 3),
        ];
        let s = summarize_stalls(&[0, 1], &events);
        assert_eq!(s.on_every_core, 1);
        assert_eq!(s.on_some_cores, 3);
        assert_eq!(s.median_spacing_s, vec![(0, Some(1.0)), (1, Some(4.898))]);
    }

    #[test]
    fn no_late_wakeups_no_stalls() {
        let s = summarize_stalls(&[0, 1], &[]);
        assert_eq!((s.on_every_core, s.on_some_cores), (0, 0));
        assert_eq!(s.median_spacing_s, vec![(0, None), (1, None)]);
    }
}
