//! What a fault is, in the runtime: the one fault vocabulary of the core
//! ([`dimu_core::faults`]), its topic and process resolved to the graph's ids. A
//! [`FaultSpec`] comes from a scenario's `[[fault]]` table ([`super::schedule`]), from
//! `dimu inject` on a live run ([`parse_words`]) or from a fault command ([`super::wire`]),
//! all through the core's one parser; [`FaultSpec::validate`] names what is wrong.

use crate::graph::{ProcessId, TopicId};
pub use dimu_core::faults::{FaultError, FaultKind, FaultParams, FaultTarget, PipelineName};
use dimu_core::faults::{FaultTable, PipelineFault};

/// One pipeline fault, on a topic or a process of the graph: `[[fault]]` in a scenario, or
/// the arguments of `dimu inject`. Parameters left out take the kind's default
/// ([`PipelineFault::params`]).
pub type FaultSpec = PipelineFault<TopicId, ProcessId>;

impl PipelineName for TopicId {
    /// A faultable topic of the graph (never the truth: it is what faults are judged
    /// against).
    fn resolve(name: &str) -> Result<TopicId, String> {
        let faultable = || {
            TopicId::faultable_topics()
                .map(TopicId::name)
                .collect::<Vec<_>>()
                .join(", ")
        };
        match TopicId::from_name(name) {
            Some(t) if t.faultable() => Ok(t),
            Some(t) => Err(format!(
                "no faults on topic {}: it is what faults are judged against (faultable: {})",
                t.name(),
                faultable()
            )),
            None => Err(format!(
                "no topic `{name}` in the graph (faultable: {})",
                faultable()
            )),
        }
    }

    fn name(&self) -> &str {
        TopicId::name(*self)
    }
}

impl PipelineName for ProcessId {
    fn resolve(name: &str) -> Result<ProcessId, String> {
        ProcessId::from_name(name).ok_or_else(|| {
            format!(
                "no process `{name}` in the graph (processes: {})",
                ProcessId::names()
            )
        })
    }

    fn name(&self) -> &str {
        ProcessId::name(*self)
    }
}

/// The process that applies the fault: a topic's publisher, or the launcher (`None`) for
/// crash, hang and hog; a slowed loop is applied by the process itself.
pub fn applied_by(spec: &FaultSpec) -> Option<ProcessId> {
    match (spec.target, spec.kind) {
        (FaultTarget::Topic(t), _) => Some(t.publisher()),
        (FaultTarget::Process(p), FaultKind::SlowLoop) => Some(p),
        _ => None,
    }
}

/// Parses a fault given as `key=value` words, the keys of a `[[fault]]` table, e.g.
/// `topic=sensor_sample kind=stuck duration_s=2` (`dimu inject`'s arguments), with the
/// parser and checks of a scenario's tables.
pub fn parse_words<S: AsRef<str>>(words: &[S]) -> Result<FaultSpec, FaultError> {
    FaultSpec::try_from(FaultTable::from_words(words)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_parse_into_a_spec_or_a_named_error() {
        let spec = parse_words(&["topic=estimate", "kind=delayed", "delay_ms=20"]).unwrap();
        assert_eq!(spec.topic().copied(), Some(TopicId::Estimate));
        assert_eq!(spec.delay_ms, Some(20.0));
        assert_eq!(spec.start_s, None, "a live fault begins at once");
        let spec = parse_words(&["process=filter", "kind=crash"]).unwrap();
        assert_eq!(spec.process().copied(), Some(ProcessId::Filter));
        let e = parse_words(&["process=navigator", "kind=hang"]).unwrap_err();
        assert!(e.reason.contains("navigator"), "{e}");
        let e = parse_words(&["topic=truth", "kind=stuck"]).unwrap_err();
        assert_eq!(e.field, "topic", "{e}");
        let e = parse_words(&["topic=estimate", "kind=melt"]).unwrap_err();
        assert!(e.reason.contains("melt"), "{e}");
        let e = parse_words(&["topic=estimate", "kind=stuck", "colour=red"]).unwrap_err();
        assert!(e.reason.contains("colour"), "{e}");
        let e = parse_words(&["topic=estimate", "kind"]).unwrap_err();
        assert!(e.reason.contains("key=value"), "{e}");
        let e = parse_words(&["process=filter", "kind=hang", "duration_s=nan"]).unwrap_err();
        assert_eq!(e.field, "arguments", "{e}");
    }

    #[test]
    fn codes_round_trip() {
        for k in FaultKind::TOPIC_KINDS
            .into_iter()
            .chain(FaultKind::PROCESS_KINDS)
        {
            assert_eq!(FaultKind::from_code(k.code()), Some(k));
            assert_eq!(FaultKind::from_name(k.name()), Some(k));
        }
    }

    #[test]
    fn validation_names_the_field() {
        let mut spec = FaultSpec::on_topic(TopicId::Estimate, FaultKind::Crash, 1.0, 1.0);
        assert_eq!(spec.validate().unwrap_err().field, "kind");
        spec.kind = FaultKind::Stuck;
        assert!(spec.validate().is_ok());
        spec.drop_probability = Some(1.5);
        assert_eq!(spec.validate().unwrap_err().field, "drop_probability");
        let spec = FaultSpec::on_process(ProcessId::Filter, FaultKind::Hang, 1.0, -1.0);
        assert_eq!(spec.validate().unwrap_err().field, "duration_s");
    }
}
