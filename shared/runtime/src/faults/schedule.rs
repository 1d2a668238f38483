//! A scenario's `[[fault]]` tables read as [`FaultSpec`]s: the core carries them as written,
//! since they name the pipeline's topics and processes; here they are parsed and checked,
//! and the error names the table and the field.

use super::FaultSpec;
use dimu_core::devices::faults::is_device_fault;
use dimu_core::scenario::{Scenario, ScenarioError};
use serde::Deserialize;

/// The scenario's scheduled faults, each parsed and checked (a scheduled fault needs its
/// start time).
pub fn scheduled(scenario: &Scenario) -> Result<Vec<FaultSpec>, ScenarioError> {
    scenario
        .faults
        .iter()
        .enumerate()
        // A `device` fault is the simulator's (`dimu_core::devices::faults`).
        .filter(|(_, table)| !is_device_fault(table))
        .map(|(i, table)| {
            let invalid = |reason: String| ScenarioError::Invalid {
                field: "fault",
                reason: format!("[[fault]] number {}: {reason}", i + 1),
            };
            let spec = FaultSpec::deserialize(toml::Value::Table(table.clone()))
                .map_err(|e| invalid(e.message().to_string()))?;
            let problem = match spec.validate() {
                Err(e) => Some(e.to_string()),
                Ok(()) if spec.start_s.is_none() => {
                    Some("fault.start_s: a scheduled fault needs its start time".into())
                }
                Ok(()) => None,
            };
            match problem {
                Some(reason) => Err(invalid(format!(
                    "({} {}): {reason}",
                    spec.target(),
                    spec.kind.name()
                ))),
                None => Ok(spec),
            }
        })
        .collect()
}

/// Adds `spec` to the scenario's schedule, as a `[[fault]]` table would.
pub fn schedule(scenario: &mut Scenario, spec: &FaultSpec) {
    let table = toml::Table::try_from(spec).expect("a fault spec always serialises");
    scenario.faults.push(table);
}
