//! How much of `/dev/shm` a run takes, from how the pipeline sizes its iceoryx2 services.
//!
//! iceoryx2 gives every publisher a data segment preallocated for the worst case: every
//! subscriber the service allows with a full queue and its borrowed samples, the history,
//! and the publisher's own loans. With the pipeline's QoS (8 subscribers of up to 1024
//! samples) that is 8210 samples per publisher, whatever the subscribers ask for; the
//! estimate's segment alone (a 6 KB message) is about 51 MB. And since the flight processes
//! lock their memory (`mlockall(MCL_FUTURE)`), every segment they map is faulted in whole:
//! the run uses the apparent size, not only the pages written.
//!
//! Measured on this machine (a default run, `ls -l /dev/shm` while it ran): 83.7 MB in 141
//! files, 83.1 MB of them data segments; [`run_shm_estimate_bytes`] says 86.2 MB (the data
//! segments as iceoryx2 sizes them, and 3 MiB for the rest).

use crate::graph::{ProcessId, TOPICS};
use crate::ipc::TopicQos;
use crate::messages::{ControlMsg, FaultCommandMsg, FaultEventMsg, StatusMsg};

use super::context::pipeline_qos;
use super::fault_hub::fault_qos;

/// iceoryx2's defaults (`Config::defaults.publish_subscribe`): samples a subscriber may
/// borrow at once, and a publisher may loan.
const SUBSCRIBER_MAX_BORROWED_SAMPLES: usize = 2;
const PUBLISHER_MAX_LOANED_SAMPLES: usize = 2;

/// Bytes iceoryx2 keeps per sample beside the message, and per data segment: read off the
/// segments of a default run (every one was `150 + samples x (message + 52)` bytes, for
/// messages of 72 to 6136 bytes; the test checks it against iceoryx2).
const CHUNK_OVERHEAD_BYTES: usize = 52;
const SEGMENT_HEADER_BYTES: u64 = 150;

/// The rest of a run's files: connections (one per publisher-subscriber pair, 2 to 25 KB),
/// service and event management (2 to 4 KB each); 1.5 MB measured, with headroom.
const MANAGEMENT_BYTES: u64 = 3 << 20;

/// Samples preallocated in one publisher's data segment of a service with `qos`.
pub fn samples_per_publisher(qos: &TopicQos) -> usize {
    qos.max_subscribers * (qos.max_subscriber_buffer + SUBSCRIBER_MAX_BORROWED_SAMPLES)
        + qos.history
        + PUBLISHER_MAX_LOANED_SAMPLES
}

/// Bytes of one publisher's data segment for messages of `message_bytes`.
pub fn data_segment_bytes(qos: &TopicQos, message_bytes: usize) -> u64 {
    let chunk = message_bytes + CHUNK_OVERHEAD_BYTES;
    (samples_per_publisher(qos) * chunk) as u64 + SEGMENT_HEADER_BYTES
}

/// One publisher of a run, with the size of its data segment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PublisherFootprint {
    /// The service (topic) it publishes.
    pub service: String,
    pub message_bytes: usize,
    pub segment_bytes: u64,
}

/// Every publisher a run of the pipeline creates: the data topics, each process's status
/// and fault events, the launcher's control and fault commands.
pub fn run_publishers() -> Vec<PublisherFootprint> {
    let data = pipeline_qos();
    let faults = fault_qos();
    let one = |service: String, qos: &TopicQos, message_bytes: usize| PublisherFootprint {
        service,
        message_bytes,
        segment_bytes: data_segment_bytes(qos, message_bytes),
    };
    let mut all: Vec<PublisherFootprint> = TOPICS
        .iter()
        .map(|t| one(t.name.to_string(), &data, t.size))
        .collect();
    for p in ProcessId::ALL {
        all.push(one(
            super::status_topic(p),
            &data,
            std::mem::size_of::<StatusMsg>(),
        ));
        all.push(one(
            super::fault_hub::fault_events_topic(p),
            &faults,
            std::mem::size_of::<FaultEventMsg>(),
        ));
    }
    all.push(one(
        crate::graph::control_topic::CONTROL.into(),
        &data,
        std::mem::size_of::<ControlMsg>(),
    ));
    all.push(one(
        crate::graph::control_topic::FAULT_COMMANDS.into(),
        &faults,
        std::mem::size_of::<FaultCommandMsg>(),
    ));
    all
}

/// What one run takes in `/dev/shm`, bytes: every publisher's data segment and the
/// management files. A restarted process's new publisher adds its segment again while its
/// dead predecessor's is cleaned up.
pub fn run_shm_estimate_bytes() -> u64 {
    run_publishers()
        .iter()
        .map(|p| p.segment_bytes)
        .sum::<u64>()
        + MANAGEMENT_BYTES
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::{IpcNode, RunFiles, ServiceNames, TopicPublisher};
    use crate::messages::EstimateMsg;

    #[test]
    fn the_pipeline_qos_preallocates_8210_samples() {
        assert_eq!(samples_per_publisher(&pipeline_qos()), 8 * 1026 + 2);
        assert_eq!(samples_per_publisher(&fault_qos()), 16 * 66 + 2);
        let total = run_shm_estimate_bytes();
        assert!((70e6..100e6).contains(&(total as f64)), "{total}");
    }

    /// The model against iceoryx2 itself: the estimate topic's data segment in /dev/shm, as
    /// a publisher with the pipeline's QoS creates it, to the byte.
    #[test]
    fn the_estimate_segment_is_what_iceoryx2_allocates() {
        let names = ServiceNames::unique("footprint").unwrap();
        let _files = RunFiles::new(&names);
        let node = IpcNode::new("footprint", names.clone()).unwrap();
        let _publisher =
            TopicPublisher::<EstimateMsg>::new(&node, "estimate", &pipeline_qos()).unwrap();
        let prefix = names.file_prefix();
        let largest = std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .filter(|e| e.file_name().to_string_lossy().ends_with(".data"))
            .filter_map(|e| e.metadata().ok().map(|m| m.len()))
            .max()
            .expect("the publisher's data segment in /dev/shm");
        let model = data_segment_bytes(&pipeline_qos(), std::mem::size_of::<EstimateMsg>());
        assert_eq!(
            largest, model,
            "the data segment in /dev/shm against the model"
        );
    }
}
