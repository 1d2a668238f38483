//! Where each process runs: the scenario's `[pipeline]` placements resolved against the
//! graph (a process the scenario does not place takes its default there), checked as a
//! whole, and the one way to load a scenario for a pipeline run.

use crate::faults::schedule::scheduled;
use crate::graph::ProcessId;
use dimu_core::scenario::{ProcessConfig, RestartPolicy, Scenario, ScenarioError};
use std::path::Path;

/// The placement of `process`: the scenario's, or the graph's default.
pub fn placement(scenario: &Scenario, process: ProcessId) -> ProcessConfig {
    match scenario.pipeline.placements.get(process.name()) {
        Some(p) => p.clone(),
        None => {
            let d = process.spec().default_placement;
            ProcessConfig {
                restart: RestartPolicy::Never,
                ..ProcessConfig::on(d.core, d.fifo_priority)
            }
        }
    }
}

/// Every process's placement, in start order.
pub fn placements(scenario: &Scenario) -> Vec<(ProcessId, ProcessConfig)> {
    ProcessId::ALL
        .into_iter()
        .map(|p| (p, placement(scenario, p)))
        .collect()
}

/// Sets the placement of `process` (as `--set pipeline.<process>={...}` would).
pub fn place(scenario: &mut Scenario, process: ProcessId, config: ProcessConfig) {
    scenario
        .pipeline
        .placements
        .insert(process.name().to_string(), config);
}

/// Checks the placements as a whole: every name is a process of the graph, and a busy
/// poller has its core to itself (two on one core livelock; one starves whatever else
/// shares its core).
pub fn check(scenario: &Scenario) -> Result<(), ScenarioError> {
    for name in scenario.pipeline.placements.keys() {
        if ProcessId::from_name(name).is_none() {
            return Err(ScenarioError::Invalid {
                field: "pipeline.<process>",
                reason: format!(
                    "`{name}` is neither a pipeline setting nor a process (processes: {})",
                    ProcessId::names()
                ),
            });
        }
    }
    let all = placements(scenario);
    for (name, p) in &all {
        p.validate(name.name())?;
        let Some(core) = p.core.filter(|_| p.busy_poll) else {
            continue;
        };
        if let Some((other, _)) = all
            .iter()
            .find(|(other, q)| other != name && q.core == Some(core))
        {
            return Err(ScenarioError::Invalid {
                field: "pipeline.<process>.busy_poll",
                reason: format!(
                    "{} busy-polls on core {core}, which {} shares: a busy poller needs a core to itself",
                    name.name(),
                    other.name()
                ),
            });
        }
    }
    Ok(())
}

/// Checks that every pinned process is placed on a core in `allowed` (the launcher's
/// [`placeable_cores`](crate::rt::placeable_cores)): a core that is not there, or not
/// allowed, is refused before anything starts, with the process, the core and the allowed
/// set, rather than run unpinned with a warning in the process's log.
pub fn check_cores(scenario: &Scenario, allowed: &[usize]) -> Result<(), ScenarioError> {
    for (process, p) in placements(scenario) {
        let Some(core) = p.core else {
            continue;
        };
        if !allowed.contains(&core) {
            return Err(ScenarioError::Invalid {
                field: "pipeline.<process>.core",
                reason: format!(
                    "{} is placed on core {core}, which this machine does not let the launcher \
                     use (allowed: {}); place it on one of those (pipeline.{}={{ core = N, ... }})",
                    process.name(),
                    if allowed.is_empty() {
                        "none".to_string()
                    } else {
                        crate::platform::format_cpu_list(allowed)
                    },
                    process.name(),
                ),
            });
        }
    }
    Ok(())
}

/// Loads a scenario for a pipeline run: the core's checks, then the placements and the
/// fault schedule, so that every mistake is reported when the file is read.
pub fn load_scenario(path: Option<&Path>, overrides: &[String]) -> Result<Scenario, ScenarioError> {
    let scenario = Scenario::load(path, overrides)?;
    check(&scenario)?;
    scheduled(&scenario)?;
    Ok(scenario)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unplaced_processes_take_the_graph_default() {
        let s = Scenario::default();
        for (p, config) in placements(&s) {
            let d = p.spec().default_placement;
            assert_eq!(
                (config.core, config.fifo_priority),
                (Some(d.core), d.fifo_priority)
            );
        }
    }

    #[test]
    fn a_core_outside_the_allowed_set_is_refused_by_name() {
        let s = Scenario::load(
            None,
            &["pipeline.filter={ core = 7, fifo_priority = 70 }".into()],
        )
        .unwrap();
        let e = check_cores(&s, &[0, 1]).unwrap_err().to_string();
        assert!(e.contains("filter is placed on core 7"), "{e}");
        assert!(e.contains("allowed: 0-1"), "{e}");
        assert!(check_cores(&Scenario::default(), &[0, 1]).is_ok());
        let e = check_cores(&Scenario::default(), &[1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("on core 0") && e.contains("allowed: 1"), "{e}");
    }

    #[test]
    fn bad_placements_are_named() {
        let load = |set: &str| {
            let s = Scenario::load(None, &[set.to_string()]).unwrap();
            check(&s).unwrap_err().to_string()
        };
        assert!(load("pipeline.navigator={ core = 0 }").contains("navigator"));
        let e = load("pipeline.filter={ core = 0, fifo_priority = 70, busy_poll = true }");
        assert!(e.contains("filter busy-polls on core 0"), "{e}");
    }
}
