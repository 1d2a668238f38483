//! A scenario's scheduled pipeline faults as [`FaultSpec`]s: the core has read and checked
//! every `[[fault]]` table ([`dimu_core::faults`]) and keeps a pipeline fault's topic or
//! process by name; here the names are resolved to the graph's ids, and an error names the
//! table and the field. (Its device faults are the simulator's.)

use super::FaultSpec;
use dimu_core::faults::Fault;
use dimu_core::scenario::{Scenario, ScenarioError};

/// The scenario's scheduled pipeline faults, in order, their topics and processes those of
/// the graph.
pub fn scheduled(scenario: &Scenario) -> Result<Vec<FaultSpec>, ScenarioError> {
    let mut specs = Vec::new();
    for (i, fault) in scenario.faults.iter().enumerate() {
        if let Fault::Pipeline(named) = fault {
            let spec = named
                .resolve()
                .map_err(|e| e.about(named.label()).in_table(i + 1))?;
            specs.push(spec);
        }
    }
    Ok(specs)
}
