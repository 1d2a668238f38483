//! Why a sample missed its deadline: the attribution rule, as a pure function of the
//! sample's timeline across the pipeline's hops (no IPC, no files, no clock).
//!
//! # The rule
//!
//! A missed sample's time, from the instant it was due (`sample_time_ns`) to the last hop's
//! publish, is cut into segments, in the order they happened. Per hop:
//!
//! * **wake**: from the instant the sample was due at the hop (the source: its deadline;
//!   any other hop: its input's publish) to the hop's wake-up (0 where it was already awake,
//!   draining earlier samples);
//! * **queue**: from then to taking the sample (it waited behind earlier samples of the same
//!   wake-up: a catch-up burst);
//! * **wait**: from taking it to starting the work (the source waiting for its command);
//! * **work**: from starting the work to publishing.
//!
//! Where the first hop is not the source (its upstream hops were not recorded), the span from
//! the sample's instant to that hop's due instant is one more segment, first, of the
//! upstream's.
//!
//! Each segment has a baseline (its median over on-time samples); its excess is what it took
//! beyond that. The miss's **first cause** is the first segment, in time order, whose excess
//! is at least the larger of [`MARGIN_DIVISOR`]th of the deadline and half the overshoot
//! (end to end minus deadline: a segment that explains less than half of the miss is not
//! its cause, however early); where none is (the lateness was spread over many small
//! excesses), the segment with the largest excess. That segment's kind gives the cause:
//!
//! * wake: [`Cause::Sibling`] when another process of the pipeline on the same core was busy
//!   for at least half of the excess ([`Busy`] intervals), else [`Cause::Platform`] (the core
//!   was stalled or held by something not ours: the hypervisor, the kernel, another task);
//! * queue: [`Cause::Queue`];
//! * wait, and the unrecorded upstream span: [`Cause::Upstream`];
//! * work: [`Cause::Sibling`] as for wake (it was preempted by a sibling), else
//!   [`Cause::Platform`] when the hop was off its CPU for at least half of the excess (its
//!   work span minus its time on a CPU since the previous sample: runnable but not run, or
//!   the CPU taken away by the hypervisor, which a guest with steal accounting does not count
//!   as the task's), else [`Cause::Work`] (its own work was long).
//!
//! A miss with no hop at all is [`Cause::Unrecorded`]. Every miss gets exactly one cause, so
//! the counts by cause add up to the misses.

use serde::{Deserialize, Serialize};

/// A segment's excess over its baseline makes it a cause from the deadline divided by this
/// (100 us of a 1 ms deadline), or from half the overshoot where that is more.
pub const MARGIN_DIVISOR: u64 = 10;

/// The first cause of a miss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cause {
    /// The platform stalled the core, or something not of the pipeline held it.
    Platform,
    /// Another process of the pipeline held the core.
    Sibling,
    /// An upstream process was late (the command the source waited for, or an unrecorded
    /// upstream hop).
    Upstream,
    /// The stage's own work was long.
    Work,
    /// The sample waited behind earlier ones (a catch-up burst).
    Queue,
    /// No hop of the sample was recorded.
    Unrecorded,
}

impl Cause {
    /// Every cause, in report order.
    pub const ALL: [Cause; 6] = [
        Cause::Platform,
        Cause::Sibling,
        Cause::Upstream,
        Cause::Work,
        Cause::Queue,
        Cause::Unrecorded,
    ];

    /// The name in reports and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Cause::Platform => "platform",
            Cause::Sibling => "sibling",
            Cause::Upstream => "upstream",
            Cause::Work => "work",
            Cause::Queue => "queue",
            Cause::Unrecorded => "unrecorded",
        }
    }
}

/// The kinds of segment a hop's time is cut into, in time order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Segment {
    /// Before the first recorded hop: an unrecorded upstream's.
    Upstream,
    Wake,
    Queue,
    Wait,
    Work,
}

/// Baseline durations of one hop's segments, ns (medians over on-time samples).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SegmentsNs {
    pub wake_ns: u64,
    pub queue_ns: u64,
    pub wait_ns: u64,
    pub work_ns: u64,
}

impl SegmentsNs {
    fn of(&self, segment: Segment) -> u64 {
        match segment {
            Segment::Upstream => 0,
            Segment::Wake => self.wake_ns,
            Segment::Queue => self.queue_ns,
            Segment::Wait => self.wait_ns,
            Segment::Work => self.work_ns,
        }
    }
}

/// One hop of a sample: a process's times for it, monotonic ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hop<P> {
    pub process: P,
    /// The core it runs on, if pinned.
    pub core: Option<usize>,
    /// When the sample was due here (the source's deadline, else the input's publish).
    pub due_ns: u64,
    /// The wake-up that led to taking the sample.
    pub wake_ns: u64,
    pub receive_ns: u64,
    pub work_start_ns: u64,
    pub publish_ns: u64,
    /// Time spent runnable but not running since the previous sample.
    pub run_delay_ns: u64,
    /// Time on a CPU since the previous sample (`None`: not measured).
    pub on_cpu_ns: Option<u64>,
    /// The process it waited for between receive and work start, if any (the source's
    /// command's publisher).
    pub waits_for: Option<P>,
    /// The process that published its input (for the unrecorded upstream span).
    pub upstream: Option<P>,
    /// This hop's baselines.
    pub baseline: SegmentsNs,
}

impl<P> Hop<P> {
    /// This hop's segment durations, ns.
    pub fn segments(&self) -> SegmentsNs {
        let woke_after_due = self.wake_ns.max(self.due_ns);
        SegmentsNs {
            wake_ns: self.wake_ns.saturating_sub(self.due_ns),
            queue_ns: self.receive_ns.saturating_sub(woke_after_due),
            wait_ns: self.work_start_ns.saturating_sub(self.receive_ns),
            work_ns: self.publish_ns.saturating_sub(self.work_start_ns),
        }
    }
}

/// A process of the pipeline busy on a core from `start_ns` to `end_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Busy<P> {
    pub process: P,
    pub core: usize,
    pub start_ns: u64,
    pub end_ns: u64,
}

/// What the rule found for one miss.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attribution<P> {
    pub cause: Cause,
    /// The process where the time was lost (None: unrecorded).
    pub process: Option<P>,
    /// The segment it was lost in.
    pub segment: Option<Segment>,
    /// Who held the core or was waited for (a sibling, the waited-for process).
    pub holder: Option<P>,
    /// The segment's excess over its baseline, ns.
    pub excess_ns: u64,
}

/// Classifies one missed sample by its first cause (the rule is the [module's](self)).
/// `hops` in the order the sample went through them; `busy`: the pipeline's processes'
/// busy intervals around it.
pub fn classify<P: Copy + PartialEq>(
    sample_time_ns: u64,
    deadline_ns: u64,
    hops: &[Hop<P>],
    busy: &[Busy<P>],
) -> Attribution<P> {
    let Some(first) = hops.first() else {
        return Attribution {
            cause: Cause::Unrecorded,
            process: None,
            segment: None,
            holder: None,
            excess_ns: 0,
        };
    };
    let end_ns = hops.last().map_or(0, |h| h.publish_ns);
    let overshoot_ns = end_ns
        .saturating_sub(sample_time_ns)
        .saturating_sub(deadline_ns);
    let threshold_ns = (deadline_ns / MARGIN_DIVISOR).max(overshoot_ns / 2);
    // (hop index, segment, excess), in time order.
    let mut segments: Vec<(usize, Segment, u64)> = Vec::with_capacity(1 + 4 * hops.len());
    let upstream_ns = first.due_ns.saturating_sub(sample_time_ns);
    if upstream_ns > 0 && first.upstream.is_some() {
        segments.push((0, Segment::Upstream, upstream_ns));
    }
    for (i, hop) in hops.iter().enumerate() {
        let d = hop.segments();
        for s in [Segment::Wake, Segment::Queue, Segment::Wait, Segment::Work] {
            segments.push((i, s, d.of(s).saturating_sub(hop.baseline.of(s))));
        }
    }
    let chosen = segments
        .iter()
        .find(|(_, _, excess)| *excess >= threshold_ns && *excess > 0)
        .or_else(|| {
            // Largest excess, the first of equals.
            segments.iter().rev().max_by_key(|(_, _, excess)| *excess)
        })
        .copied();
    let Some((i, segment, excess_ns)) = chosen else {
        unreachable!("a hop always has four segments")
    };
    let hop = &hops[i];
    let attribution = |cause, holder| Attribution {
        cause,
        process: Some(hop.process),
        segment: Some(segment),
        holder,
        excess_ns,
    };
    let span = match segment {
        Segment::Wake => (hop.due_ns, hop.wake_ns),
        _ => (hop.work_start_ns, hop.publish_ns),
    };
    let sibling = || sibling_holding(hop, span, excess_ns / 2, busy);
    match segment {
        Segment::Upstream => Attribution {
            cause: Cause::Upstream,
            process: hop.upstream,
            segment: Some(segment),
            holder: hop.upstream,
            excess_ns,
        },
        Segment::Queue => attribution(Cause::Queue, None),
        Segment::Wait => attribution(Cause::Upstream, hop.waits_for),
        Segment::Wake => match sibling() {
            Some(p) => attribution(Cause::Sibling, Some(p)),
            None => attribution(Cause::Platform, None),
        },
        Segment::Work => match sibling() {
            Some(p) => attribution(Cause::Sibling, Some(p)),
            None if off_cpu_ns(hop) >= excess_ns / 2 && off_cpu_ns(hop) > 0 => {
                attribution(Cause::Platform, None)
            }
            None => attribution(Cause::Work, None),
        },
    }
}

/// How long `hop` was off its CPU during its work: its work span minus its time on a CPU
/// since the previous sample (where measured), and at least its run delay.
fn off_cpu_ns<P>(hop: &Hop<P>) -> u64 {
    let span = hop.publish_ns.saturating_sub(hop.work_start_ns);
    let not_run = hop.on_cpu_ns.map_or(0, |on| span.saturating_sub(on));
    not_run.max(hop.run_delay_ns.min(span))
}

/// The sibling (another process on `hop`'s core) busy longest inside `span`, if at least
/// `min_ns` and more than 0.
fn sibling_holding<P: Copy + PartialEq>(
    hop: &Hop<P>,
    (from_ns, to_ns): (u64, u64),
    min_ns: u64,
    busy: &[Busy<P>],
) -> Option<P> {
    let core = hop.core?;
    // Several intervals of one sibling add up.
    let mut totals: Vec<(P, u64)> = Vec::new();
    for b in busy
        .iter()
        .filter(|b| b.core == core && b.process != hop.process)
    {
        let overlap = b.end_ns.min(to_ns).saturating_sub(b.start_ns.max(from_ns));
        match totals.iter_mut().find(|(p, _)| *p == b.process) {
            Some((_, ns)) => *ns += overlap,
            None => totals.push((b.process, overlap)),
        }
    }
    totals
        .into_iter()
        .rev()
        .max_by_key(|(_, ns)| *ns)
        .filter(|(_, ns)| *ns > 0 && *ns >= min_ns)
        .map(|(p, _)| p)
}

#[cfg(test)]
mod tests {
    use super::*;

    const US: u64 = 1_000;
    const DEADLINE: u64 = 1_000 * US;

    /// A hop of `process` on `core`, due at `due`, woken at `wake`, received and started at
    /// once, publishing after `work`; baselines: 20 us wake, 30 us work.
    fn hop(
        process: &'static str,
        core: usize,
        due: u64,
        wake: u64,
        work: u64,
    ) -> Hop<&'static str> {
        Hop {
            process,
            core: Some(core),
            due_ns: due,
            wake_ns: wake,
            receive_ns: wake,
            work_start_ns: wake,
            publish_ns: wake + work,
            run_delay_ns: 0,
            on_cpu_ns: None,
            waits_for: None,
            upstream: None,
            baseline: SegmentsNs {
                wake_ns: 20 * US,
                work_ns: 30 * US,
                ..SegmentsNs::default()
            },
        }
    }

    /// sim (core 0) -> acquisition (core 0) -> filter (core 1), each hop due at the one
    /// before's publish; `sim_wake` and `acq_work` shape the timeline.
    fn chain(sim_wake: u64, acq_work: u64) -> Vec<Hop<&'static str>> {
        let sim = hop("sim", 0, 0, sim_wake, 30 * US);
        let acq = hop(
            "acquisition",
            0,
            sim.publish_ns,
            sim.publish_ns + 20 * US,
            acq_work,
        );
        let filter = hop(
            "filter",
            1,
            acq.publish_ns,
            acq.publish_ns + 20 * US,
            30 * US,
        );
        vec![sim, acq, filter]
    }

    #[test]
    fn a_stall_on_core_0_before_the_sample_was_due_is_the_platform() {
        // The sim woke 1.2 ms after its deadline, and no sibling ran meanwhile.
        let hops = chain(1_200 * US, 30 * US);
        let a = classify(0, DEADLINE, &hops, &[]);
        assert_eq!(a.cause, Cause::Platform);
        assert_eq!(a.process, Some("sim"));
        assert_eq!(a.segment, Some(Segment::Wake));
        assert_eq!(a.excess_ns, 1_180 * US);
    }

    #[test]
    fn a_sibling_busy_on_the_core_while_the_hop_should_have_woken_is_the_sibling() {
        let hops = chain(1_200 * US, 30 * US);
        let recorder = Busy {
            process: "recorder",
            core: 0,
            start_ns: 100 * US,
            end_ns: 1_150 * US,
        };
        // Busy on the other core: not a holder.
        let attitude = Busy {
            process: "attitude",
            core: 1,
            start_ns: 0,
            end_ns: 2_000 * US,
        };
        let a = classify(0, DEADLINE, &hops, &[attitude, recorder]);
        assert_eq!(a.cause, Cause::Sibling);
        assert_eq!((a.process, a.holder), (Some("sim"), Some("recorder")));
        // Too short an overlap to explain the excess: the platform.
        let brief = Busy {
            end_ns: 200 * US,
            ..recorder
        };
        assert_eq!(
            classify(0, DEADLINE, &hops, &[brief]).cause,
            Cause::Platform
        );
    }

    #[test]
    fn a_long_work_step_is_the_stage_s_own_work() {
        let hops = chain(10 * US, 1_100 * US);
        let a = classify(0, DEADLINE, &hops, &[]);
        assert_eq!(a.cause, Cause::Work);
        assert_eq!(
            (a.process, a.segment),
            (Some("acquisition"), Some(Segment::Work))
        );
        assert_eq!(a.excess_ns, 1_070 * US);
        // The same time spent runnable but not running: preempted by something not ours.
        let mut preempted = hops.clone();
        preempted[1].run_delay_ns = 900 * US;
        assert_eq!(
            classify(0, DEADLINE, &preempted, &[]).cause,
            Cause::Platform
        );
    }

    #[test]
    fn a_late_upstream_is_upstream() {
        // The sim waited 1 ms for the motor's command.
        let mut hops = chain(10 * US, 30 * US);
        hops[0].work_start_ns += 1_000 * US;
        hops[0].publish_ns += 1_000 * US;
        hops[0].waits_for = Some("motor");
        let a = classify(0, DEADLINE, &hops, &[]);
        assert_eq!(a.cause, Cause::Upstream);
        assert_eq!((a.process, a.holder), (Some("sim"), Some("motor")));
        // Only the filter recorded: its input came 1.1 ms after the sample's instant.
        let mut filter = hop("filter", 1, 1_100 * US, 1_120 * US, 30 * US);
        filter.upstream = Some("acquisition");
        let a = classify(0, DEADLINE, &[filter], &[]);
        assert_eq!((a.cause, a.process), (Cause::Upstream, Some("acquisition")));
        assert_eq!(a.segment, Some(Segment::Upstream));
    }

    #[test]
    fn a_sample_behind_a_burst_is_a_queue() {
        // The acquisition woke for an earlier sample and took this one 900 us after it was
        // published, behind the samples before it.
        let mut hops = chain(100 * US, 30 * US);
        let acq = &mut hops[1];
        acq.wake_ns = acq.due_ns - 50 * US;
        acq.receive_ns = acq.due_ns + 900 * US;
        acq.work_start_ns = acq.receive_ns;
        acq.publish_ns = acq.receive_ns + 30 * US;
        let a = classify(0, DEADLINE, &hops, &[]);
        assert_eq!((a.cause, a.process), (Cause::Queue, Some("acquisition")));
        assert_eq!(hops[1].segments().wake_ns, 0);
    }

    #[test]
    fn the_first_cause_in_time_wins_and_spread_lateness_takes_the_largest() {
        // A sim stall first, then a long filter step: the stall is the first cause.
        let mut hops = chain(500 * US, 30 * US);
        hops[2].publish_ns += 600 * US;
        assert_eq!(classify(0, DEADLINE, &hops, &[]).process, Some("sim"));
        // Excesses of 90, 90 and 95 us, none over the 100 us allowance: the largest (the
        // filter's work) is the cause.
        let mut spread = chain(110 * US, 120 * US);
        spread[2].publish_ns += 95 * US;
        let a = classify(0, DEADLINE, &spread, &[]);
        assert_eq!((a.cause, a.process), (Cause::Work, Some("filter")));
        assert_eq!(a.excess_ns, 95 * US);
    }

    #[test]
    fn a_small_early_excess_is_not_the_cause_of_a_large_miss() {
        // The sim woke 120 us late (100 over its baseline), then the filter woke 3 ms late:
        // 2.2 ms over the deadline, of which the sim explains too little.
        let mut hops = chain(120 * US, 30 * US);
        hops[2].wake_ns += 3_000 * US;
        hops[2].receive_ns = hops[2].wake_ns;
        hops[2].work_start_ns = hops[2].wake_ns;
        hops[2].publish_ns = hops[2].wake_ns + 30 * US;
        let a = classify(0, DEADLINE, &hops, &[]);
        assert_eq!((a.cause, a.process), (Cause::Platform, Some("filter")));
        assert_eq!(a.segment, Some(Segment::Wake));
    }

    #[test]
    fn a_miss_without_hops_is_unrecorded() {
        let a = classify::<&str>(0, DEADLINE, &[], &[]);
        assert_eq!(a.cause, Cause::Unrecorded);
        assert_eq!(a.process, None);
    }
}
