//! End-to-end tests of the iceoryx2 IPC layer: real shared memory, real events.
//!
//! Every test uses its own [`ServiceNames::unique`] prefix (process id, clock, counter), so the
//! tests can run in parallel with each other and with a live pipeline.

use std::process::Command;
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use dimu_runtime::ipc::{
    Header, IpcNode, Message, RunFiles, ServiceNames, TopicPublisher, TopicQos, TopicSubscriber,
    WaitOutcome, Waiter, WakeMode, ZeroCopySend, monotonic_now_ns,
};

#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dimu_test_sample_v1")]
struct TestSample {
    header: Header,
    values: [f64; 8],
}

impl Message for TestSample {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
}

const TOPIC: &str = "samples";
const COUNT: u64 = 1000;
/// Generous: only reached if delivery is broken, never in a passing run.
const STALL: Duration = Duration::from_secs(5);

/// A queue that holds every sample of a test, so the result does not depend on scheduling.
fn deep_qos() -> TopicQos {
    TopicQos {
        subscriber_buffer: COUNT as usize,
        max_subscriber_buffer: COUNT as usize,
        ..TopicQos::default()
    }
}

fn sample(i: u64) -> TestSample {
    TestSample {
        header: Header {
            sample_time_ns: monotonic_now_ns(),
            ..Header::default()
        },
        values: core::array::from_fn(|k| i as f64 * 8.0 + k as f64 + 0.25),
    }
}

fn assert_intact(received: &TestSample, expected_sequence: u64) {
    assert_eq!(received.header.sequence, expected_sequence);
    assert_eq!(received.values, sample(expected_sequence).values);
    assert!(received.header.publish_time_ns >= received.header.sample_time_ns);
    assert!(received.header.publish_time_ns <= monotonic_now_ns());
}

/// Publishes `COUNT` samples from this thread; another thread receives them through a
/// [`Waiter`] in `mode` and checks order and content.
fn roundtrip(mode: WakeMode) {
    let names = ServiceNames::unique("dimu_test").unwrap();
    let _files = RunFiles::new(&names);
    let (ready_tx, ready_rx) = mpsc::channel();

    let receiver = {
        let names = names.clone();
        thread::spawn(move || {
            let node = IpcNode::new("receiver", names).unwrap();
            let subscriber = TopicSubscriber::<TestSample>::new(&node, TOPIC, &deep_qos()).unwrap();
            let waiter = Waiter::new(&node, mode).unwrap();
            let inputs = waiter.attach(&[&subscriber]).unwrap();
            ready_tx.send(()).unwrap();

            let mut next = 0;
            let mut wakeups = 0;
            while next < COUNT {
                match inputs.wait(STALL).unwrap() {
                    WaitOutcome::Ready => wakeups += 1,
                    other => panic!("{other:?} after {next} of {COUNT} samples"),
                }
                while let Some(received) = subscriber.take_copy().unwrap() {
                    assert_intact(&received, next);
                    next += 1;
                }
            }
            assert_eq!(subscriber.received_samples(), COUNT);
            assert_eq!(subscriber.lost_samples(), 0);
            assert!((1..=COUNT).contains(&wakeups));
        })
    };

    // The subscriber must exist before the first sample: there is no history.
    ready_rx.recv().unwrap();
    let node = IpcNode::new("sender", names).unwrap();
    let mut publisher = TopicPublisher::<TestSample>::new(&node, TOPIC, &deep_qos()).unwrap();
    for i in 0..COUNT {
        publisher.send_copy(sample(i)).unwrap();
    }
    assert_eq!(publisher.published(), COUNT);
    receiver.join().unwrap();
}

#[test]
fn event_mode_delivers_every_sample_in_order() {
    roundtrip(WakeMode::Event);
}

#[test]
fn busy_poll_mode_delivers_every_sample_in_order() {
    roundtrip(WakeMode::BusyPoll);
}

#[test]
fn different_prefixes_do_not_see_each_other() {
    let names_node_a = ServiceNames::unique("dimu_test").unwrap();
    let _files_node_a = RunFiles::new(&names_node_a);
    let node_a = IpcNode::new("run_a", names_node_a).unwrap();
    let names_node_b = ServiceNames::unique("dimu_test").unwrap();
    let _files_node_b = RunFiles::new(&names_node_b);
    let node_b = IpcNode::new("run_b", names_node_b).unwrap();
    let qos = TopicQos::default();
    let sub_a = TopicSubscriber::<TestSample>::new(&node_a, TOPIC, &qos).unwrap();
    let sub_b = TopicSubscriber::<TestSample>::new(&node_b, TOPIC, &qos).unwrap();
    let mut pub_a = TopicPublisher::<TestSample>::new(&node_a, TOPIC, &qos).unwrap();
    let mut pub_b = TopicPublisher::<TestSample>::new(&node_b, TOPIC, &qos).unwrap();
    assert_ne!(pub_a.service_name(), pub_b.service_name());

    let waiter_a = Waiter::new(&node_a, WakeMode::Event).unwrap();
    let waiter_b = Waiter::new(&node_b, WakeMode::Event).unwrap();
    let wait_a = waiter_a.attach(&[&sub_a]).unwrap();
    let wait_b = waiter_b.attach(&[&sub_b]).unwrap();
    let short = Duration::from_millis(20);

    // Delivery is synchronous: once `publish` returns, the sample is in the subscriber queues.
    for i in 0..10 {
        pub_a.send_copy(sample(i)).unwrap();
    }
    assert_eq!(wait_b.wait(short).unwrap(), WaitOutcome::Timeout);
    assert!(sub_b.take_copy().unwrap().is_none());
    assert_eq!(wait_a.wait(short).unwrap(), WaitOutcome::Ready);
    for i in 0..10 {
        assert_intact(&sub_a.take_copy().unwrap().unwrap(), i);
    }
    assert!(sub_a.take_copy().unwrap().is_none());

    for i in 0..5 {
        pub_b.send_copy(sample(i)).unwrap();
    }
    assert_eq!(wait_a.wait(short).unwrap(), WaitOutcome::Timeout);
    assert!(sub_a.take_copy().unwrap().is_none());
    assert_eq!(wait_b.wait(short).unwrap(), WaitOutcome::Ready);
    for i in 0..5 {
        assert_intact(&sub_b.take_copy().unwrap().unwrap(), i);
    }
    assert!(sub_b.take_copy().unwrap().is_none());
}

#[test]
fn full_queue_drops_oldest_without_blocking_and_counts_the_loss() {
    let names_node = ServiceNames::unique("dimu_test").unwrap();
    let _files_node = RunFiles::new(&names_node);
    let node = IpcNode::new("overflow", names_node).unwrap();
    let qos = TopicQos {
        subscriber_buffer: 4,
        ..TopicQos::default()
    };
    let subscriber = TopicSubscriber::<TestSample>::new(&node, TOPIC, &qos).unwrap();
    let mut publisher = TopicPublisher::<TestSample>::new(&node, TOPIC, &qos).unwrap();

    publisher.send_copy(sample(0)).unwrap();
    assert_intact(&subscriber.take_copy().unwrap().unwrap(), 0);
    // Nobody reads while 10 more arrive: the publisher must not block, the queue keeps the
    // newest 4.
    for i in 1..=10 {
        publisher.send_copy(sample(i)).unwrap();
    }
    for i in 7..=10 {
        assert_intact(&subscriber.take_copy().unwrap().unwrap(), i);
    }
    assert!(subscriber.take_copy().unwrap().is_none());
    assert_eq!(subscriber.received_samples(), 5);
    assert_eq!(subscriber.lost_samples(), 6);
}

#[test]
fn qos_mismatch_is_reported_with_the_service_name() {
    let names_node = ServiceNames::unique("dimu_test").unwrap();
    let _files_node = RunFiles::new(&names_node);
    let node = IpcNode::new("mismatch", names_node).unwrap();
    let _publisher = TopicPublisher::<TestSample>::new(&node, TOPIC, &TopicQos::default()).unwrap();
    let bigger = TopicQos {
        max_subscribers: TopicQos::default().max_subscribers + 1,
        ..TopicQos::default()
    };
    let error = TopicSubscriber::<TestSample>::new(&node, TOPIC, &bigger).unwrap_err();
    assert_eq!(
        error.service(),
        Some(node.names().full_name(TOPIC).as_str())
    );
}

/// Set for the child process of [`sigint_is_reported_as_terminate`].
const CHILD_ENV: &str = "DIMU_IPC_TERMINATION_CHILD";

/// A termination request is sticky for the whole process, so it is tested in a child process
/// that runs only [`termination_child`].
#[test]
fn sigint_is_reported_as_terminate() {
    let output = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "termination_child",
            "--ignored",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, "1")
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "child failed:\n{}\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(String::from_utf8_lossy(&output.stdout).contains("1 passed"));
}

#[test]
#[ignore = "run by sigint_is_reported_as_terminate in a child process"]
fn termination_child() {
    if std::env::var_os(CHILD_ENV).is_none() {
        return;
    }
    let names_node = ServiceNames::unique("dimu_test").unwrap();
    let _files_node = RunFiles::new(&names_node);
    let node = IpcNode::new("terminated", names_node).unwrap();
    let subscriber =
        TopicSubscriber::<TestSample>::new(&node, TOPIC, &TopicQos::default()).unwrap();
    let event = Waiter::new(&node, WakeMode::Event).unwrap();
    let event_wait = event.attach(&[&subscriber]).unwrap();
    let spin = Waiter::new(&node, WakeMode::BusyPoll).unwrap();
    let spin_wait = spin.attach(&[&subscriber]).unwrap();
    let short = Duration::from_millis(10);
    assert_eq!(event_wait.wait(short).unwrap(), WaitOutcome::Timeout);
    assert_eq!(spin_wait.wait(short).unwrap(), WaitOutcome::Timeout);
    assert!(!node.termination_requested());

    // SAFETY: raise has no preconditions; IpcNode::new installed iceoryx2's handler, which
    // records the signal instead of terminating the process.
    assert_eq!(unsafe { libc::raise(libc::SIGINT) }, 0);

    let start = Instant::now();
    assert_eq!(event_wait.wait(STALL).unwrap(), WaitOutcome::Terminate);
    assert!(start.elapsed() < Duration::from_secs(1));
    // Sticky, and seen by every way of asking.
    assert_eq!(event_wait.wait(STALL).unwrap(), WaitOutcome::Terminate);
    assert_eq!(spin_wait.wait(STALL).unwrap(), WaitOutcome::Terminate);
    assert!(node.termination_requested());
}
