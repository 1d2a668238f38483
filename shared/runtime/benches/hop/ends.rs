//! The two ends of one measured hop: the paced sender and the recording receiver, for every
//! transport. Each end runs in its own child process (role `tx` / `rx`), except the crossbeam
//! baseline, whose two ends are two threads of one child process (role `inproc`).
//!
//! Child protocol (stdout, one line each, everything else is passed through to stderr):
//! `HOP READY` (receiver set up, start the sender), `HOP RT <json>` (what `rt::apply` did),
//! `HOP RESULT <json>` (the receiver's statistics), `HOP ERROR <text>`.

use core::mem::MaybeUninit;
use std::error::Error;
use std::io;
use std::os::fd::RawFd;
use std::time::{Duration, Instant};

use dimu_runtime::ipc::{
    IpcNode, Message, ServiceNames, TopicPublisher, TopicQos, TopicSubscriber, WaitOutcome, Waiter,
    WakeMode, monotonic_now_ns,
};
use dimu_runtime::messages::{EstimateMsg, SensorSampleMsg, flags};
use dimu_runtime::rt::{self, RtOutcome, RtRequest};
use hdrhistogram::Histogram;
use iceoryx2::prelude::{BackpressureStrategy, NodeBuilder, NodeName};
use serde_json::{Value, json};

use crate::semaphore_service::SemaphoreIpc;

pub type BoxResult<T> = Result<T, Box<dyn Error>>;

/// The iceoryx2 service flavour of the pipeline (`dimu_runtime::ipc` uses the same).
type Svc = iceoryx2::service::ipc::Service;

/// A receiver that sees nothing for this long gives up (the sender died or never started).
const STALL: Duration = Duration::from_secs(5);
/// The sender starts pacing this long after it is set up.
const START_DELAY_NS: u64 = 5_000_000;
/// Histogram range: 1 ns .. 10 s, 3 significant digits.
const HIGHEST_TRACKABLE_NS: u64 = 10_000_000_000;
/// The file descriptor an fd transport's end is handed on (the child's stdin).
const HOP_FD: RawFd = 0;

/// The transports measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// Plain iceoryx2 publisher/subscriber, receiver spinning on `receive()`.
    RawBusy,
    /// `TopicPublisher` / `TopicSubscriber` with a `Waiter` in `WakeMode::BusyPoll`.
    HopBusy,
    /// Plain iceoryx2 publisher + notifier, receiver blocking in `Listener::timed_wait`.
    RawEvent,
    /// `TopicPublisher` / `TopicSubscriber` with a `Waiter` in `WakeMode::Event`.
    HopEvent,
    /// As `HopEvent`, the message written in its loaned slot and read where it lies
    /// (`loan` / `send`, `take`): the pipeline's way since zero copy.
    HopEventInPlace,
    /// As `HopEvent` (copied in and out), with the 6 KB `EstimateMsg`.
    HopEventEstimate,
    /// As `HopEventInPlace`, with the 6 KB `EstimateMsg`.
    HopEventEstimateInPlace,
    /// As `RawEvent`, with the listener woken through a shared-memory semaphore (a futex)
    /// instead of iceoryx2's Unix datagram socket: [`SemaphoreIpc`].
    RawSemaphoreEvent,
    /// `socketpair(AF_UNIX, SOCK_SEQPACKET)`, blocking `read`.
    Uds,
    /// `pipe2`, blocking `read`.
    Pipe,
    /// `crossbeam::channel::bounded`, two threads of one process, blocking `recv`.
    Crossbeam,
}

impl Transport {
    pub const ALL: [Transport; 11] = [
        Transport::RawBusy,
        Transport::HopBusy,
        Transport::RawEvent,
        Transport::HopEvent,
        Transport::HopEventInPlace,
        Transport::HopEventEstimate,
        Transport::HopEventEstimateInPlace,
        Transport::RawSemaphoreEvent,
        Transport::Uds,
        Transport::Pipe,
        Transport::Crossbeam,
    ];

    /// Short name, used on the command line and in the JSON output.
    pub fn key(self) -> &'static str {
        match self {
            Transport::RawBusy => "iox-raw-busy",
            Transport::HopBusy => "iox-hop-busy",
            Transport::RawEvent => "iox-raw-event",
            Transport::HopEvent => "iox-hop-event",
            Transport::HopEventInPlace => "iox-hop-event-inplace",
            Transport::HopEventEstimate => "iox-hop-event-6k",
            Transport::HopEventEstimateInPlace => "iox-hop-event-6k-inplace",
            Transport::RawSemaphoreEvent => "iox-raw-sem",
            Transport::Uds => "uds",
            Transport::Pipe => "pipe",
            Transport::Crossbeam => "crossbeam",
        }
    }

    /// Name in the table.
    pub fn label(self) -> &'static str {
        match self {
            Transport::RawBusy => "iceoryx2 alone, busy-poll",
            Transport::HopBusy => "our hop, WakeMode::BusyPoll, copied",
            Transport::RawEvent => "iceoryx2 alone, event",
            Transport::HopEvent => "our hop, WakeMode::Event, copied",
            Transport::HopEventInPlace => "our hop, event, in place",
            Transport::HopEventEstimate => "our hop, event, 6 KB estimate, copied",
            Transport::HopEventEstimateInPlace => "our hop, event, 6 KB estimate, in place",
            Transport::RawSemaphoreEvent => "iceoryx2 alone, semaphore event",
            Transport::Uds => "unix socket (seqpacket)",
            Transport::Pipe => "pipe",
            Transport::Crossbeam => "crossbeam (threads)",
        }
    }

    pub fn from_key(key: &str) -> Option<Transport> {
        Transport::ALL.into_iter().find(|t| t.key() == key)
    }

    /// The receiver spins instead of blocking.
    pub fn busy_polls(self) -> bool {
        matches!(self, Transport::RawBusy | Transport::HopBusy)
    }

    /// Carried over a file descriptor pair that the parent creates.
    pub fn fd_kind(self) -> Option<FdKind> {
        match self {
            Transport::Uds => Some(FdKind::SeqPacket),
            Transport::Pipe => Some(FdKind::Pipe),
            _ => None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FdKind {
    SeqPacket,
    Pipe,
}

/// What both ends of one case need to know.
#[derive(Debug, Clone)]
pub struct EndConfig {
    pub transport: Transport,
    /// `ServiceNames` prefix of the run.
    pub prefix: String,
    /// Topic (service) of this case.
    pub topic: String,
    pub samples: u64,
    pub warmup: u64,
    pub period_ns: u64,
    pub fifo_priority: Option<i32>,
    pub lock_memory: bool,
}

impl EndConfig {
    fn total(&self) -> u64 {
        self.warmup + self.samples
    }

    fn rt_request(&self, core: Option<usize>) -> RtRequest {
        RtRequest {
            core,
            fifo_priority: self.fifo_priority,
            lock_memory: self.lock_memory,
        }
    }
}

pub fn rt_json(outcome: &RtOutcome) -> Value {
    json!({ "applied": outcome.to_string(), "warnings": outcome.warnings })
}

fn announce_rt(outcome: &RtOutcome) {
    println!("HOP RT {}", rt_json(outcome));
}

fn ready() {
    println!("HOP READY");
}

/// A message the hop cases can carry: stamped with its index (and the run's end) by the
/// sender, read back by the receiver.
pub trait HopMessage: Message + Default + Copy + std::fmt::Debug + 'static {
    fn stamp(&mut self, index: u64, last: bool);
    fn index(&self) -> u64;
    fn last(&self) -> bool;
}

macro_rules! hop_message {
    ($($t:ty),*) => {$(
        impl HopMessage for $t {
            fn stamp(&mut self, index: u64, last: bool) {
                self.sample_index = index;
                self.flags = if last { flags::END_OF_RUN } else { 0 };
            }
            fn index(&self) -> u64 {
                self.sample_index
            }
            fn last(&self) -> bool {
                self.flags & flags::END_OF_RUN != 0
            }
        }
    )*};
}
hop_message!(SensorSampleMsg, EstimateMsg);

// ------------------------------------------------------------------------------------------
// Sender

/// Sends `warmup + samples` messages, one per period at absolute deadlines, each stamped with
/// `monotonic_now_ns()` in `header.sample_time_ns` right before it is handed to `send`. The
/// last one carries `END_OF_RUN`.
fn pace(cfg: &EndConfig, mut send: impl FnMut(SensorSampleMsg) -> BoxResult<()>) -> BoxResult<()> {
    let total = cfg.total();
    let start = monotonic_now_ns() + START_DELAY_NS;
    for i in 0..total {
        rt::sleep_until_ns(start + i * cfg.period_ns);
        let mut msg = SensorSampleMsg {
            sample_index: i,
            time_s: (i * cfg.period_ns) as f64 * 1e-9,
            flags: if i + 1 == total { flags::END_OF_RUN } else { 0 },
            ..SensorSampleMsg::default()
        };
        msg.header.sample_time_ns = monotonic_now_ns();
        send(msg)?;
    }
    Ok(())
}

/// Paces `warmup + samples` sends at absolute deadlines; `send(index, last)` stamps the
/// message's `sample_time_ns` itself, right before handing it over.
fn pace_indices(
    cfg: &EndConfig,
    mut send: impl FnMut(u64, bool) -> BoxResult<()>,
) -> BoxResult<()> {
    let total = cfg.total();
    let start = monotonic_now_ns() + START_DELAY_NS;
    for i in 0..total {
        rt::sleep_until_ns(start + i * cfg.period_ns);
        send(i, i + 1 == total)?;
    }
    Ok(())
}

/// The sending end over our topic with message `M`: built on the stack and copied into the
/// slot (`send_copy`), or written in the loaned slot (`in_place`).
fn hop_tx<M: HopMessage>(cfg: &EndConfig, in_place: bool) -> BoxResult<()> {
    let node = IpcNode::new("hop_tx", ServiceNames::new(&cfg.prefix)?)?;
    let mut publisher = TopicPublisher::<M>::new(&node, &cfg.topic, &TopicQos::default())?;
    pace_indices(cfg, |index, last| {
        if in_place {
            let mut slot = publisher.loan()?;
            slot.stamp(index, last);
            slot.header_mut().sample_time_ns = monotonic_now_ns();
            publisher.send(slot)?;
        } else {
            let mut msg = M::default();
            msg.stamp(index, last);
            msg.header_mut().sample_time_ns = monotonic_now_ns();
            publisher.send_copy(msg)?;
        }
        Ok(())
    })
}

/// The receiving end over our topic with message `M`: copied out (`take_copy`) or read
/// where it lies (`in_place`: `take`, released after).
fn hop_rx<M: HopMessage>(
    cfg: &EndConfig,
    rec: &mut Recorder,
    mode: WakeMode,
    in_place: bool,
) -> BoxResult<()> {
    let node = IpcNode::new("hop_rx", ServiceNames::new(&cfg.prefix)?)?;
    let subscriber = TopicSubscriber::<M>::new(&node, &cfg.topic, &TopicQos::default())?;
    let waiter = Waiter::new(&node, mode)?;
    let inputs = waiter.attach(&[&subscriber])?;
    ready();
    loop {
        match inputs.wait(STALL)? {
            WaitOutcome::Ready => {}
            WaitOutcome::Timeout => {
                rec.stalled = true;
                return Ok(());
            }
            WaitOutcome::Terminate => return Ok(()),
        }
        loop {
            let done = if in_place {
                let Some(msg) = subscriber.take()? else { break };
                let now = monotonic_now_ns();
                rec.record_parts(msg.index(), msg.header().sample_time_ns, msg.last(), now)
            } else {
                let Some(msg) = subscriber.take_copy()? else {
                    break;
                };
                let now = monotonic_now_ns();
                rec.record_parts(msg.index(), msg.header().sample_time_ns, msg.last(), now)
            };
            if done {
                return Ok(());
            }
        }
    }
}

/// Role `tx`: the sending process of a two-process case.
pub fn run_tx(cfg: &EndConfig, core: usize) -> BoxResult<()> {
    let outcome = rt::apply(&cfg.rt_request(Some(core)));
    announce_rt(&outcome);
    match cfg.transport {
        Transport::HopBusy | Transport::HopEvent => hop_tx::<SensorSampleMsg>(cfg, false),
        Transport::HopEventInPlace => hop_tx::<SensorSampleMsg>(cfg, true),
        Transport::HopEventEstimate => hop_tx::<EstimateMsg>(cfg, false),
        Transport::HopEventEstimateInPlace => hop_tx::<EstimateMsg>(cfg, true),
        Transport::RawBusy | Transport::RawEvent => {
            raw_tx::<Svc>(cfg, cfg.transport == Transport::RawEvent)
        }
        Transport::RawSemaphoreEvent => raw_tx::<SemaphoreIpc>(cfg, true),
        Transport::Uds | Transport::Pipe => pace(cfg, |msg| Ok(write_msg(HOP_FD, &msg)?)),
        Transport::Crossbeam => Err("crossbeam runs in one process (role inproc)".into()),
    }
}

/// The sending end over plain iceoryx2 of service type `S`, notifying if `with_event`.
fn raw_tx<S: iceoryx2::service::Service>(cfg: &EndConfig, with_event: bool) -> BoxResult<()> {
    let raw = RawTopic::<S>::open(cfg, "hop_raw_tx", with_event)?;
    let publisher = raw
        .pubsub
        .publisher_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()?;
    let notifier = match &raw.event {
        Some(event) => Some(event.notifier_builder().create()?),
        None => None,
    };
    pace(cfg, |msg| {
        publisher.loan_uninit()?.write_payload(msg).send()?;
        if let Some(notifier) = &notifier {
            notifier.notify()?;
        }
        Ok(())
    })
}

// ------------------------------------------------------------------------------------------
// Receiver

/// One-way latencies of the measured (post-warm-up) samples, and what went missing.
pub struct Recorder {
    histogram: Histogram<u64>,
    warmup: u64,
    last_index: u64,
    previous: Option<u64>,
    received: u64,
    first_index: Option<u64>,
    lost: u64,
    lost_measured: u64,
    negative: u64,
    min_ns: u64,
    max_ns: u64,
    sum_ns: u64,
    stalled: bool,
}

impl Recorder {
    fn new(cfg: &EndConfig) -> Self {
        Self {
            histogram: Histogram::new_with_bounds(1, HIGHEST_TRACKABLE_NS, 3)
                .expect("constant histogram bounds are valid"),
            warmup: cfg.warmup,
            last_index: cfg.total() - 1,
            previous: None,
            received: 0,
            first_index: None,
            lost: 0,
            lost_measured: 0,
            negative: 0,
            min_ns: u64::MAX,
            max_ns: 0,
            sum_ns: 0,
            stalled: false,
        }
    }

    /// Records `msg`, received at `now_ns`; true once the last message of the run arrived.
    #[inline]
    fn record(&mut self, msg: &SensorSampleMsg, now_ns: u64) -> bool {
        self.record_parts(
            msg.sample_index,
            msg.header.sample_time_ns,
            msg.flags & flags::END_OF_RUN != 0,
            now_ns,
        )
    }

    /// Records the message of `index` stamped `sample_time_ns` (the run's last if `last`),
    /// received at `now_ns`; true once the last message of the run arrived.
    #[inline]
    fn record_parts(&mut self, index: u64, sample_time_ns: u64, last: bool, now_ns: u64) -> bool {
        let expected = self.previous.map_or(0, |p| p + 1);
        if index > expected {
            self.lost += index - expected;
            // Losses among the measured messages (after the warm-up).
            self.lost_measured += index - expected.max(self.warmup).min(index);
        }
        self.first_index.get_or_insert(index);
        self.previous = Some(index);
        self.received += 1;
        if index >= self.warmup {
            let latency = match now_ns.checked_sub(sample_time_ns) {
                Some(v) => v,
                None => {
                    self.negative += 1;
                    0
                }
            };
            self.min_ns = self.min_ns.min(latency);
            self.max_ns = self.max_ns.max(latency);
            self.sum_ns = self.sum_ns.saturating_add(latency);
            self.histogram
                .saturating_record(latency.min(HIGHEST_TRACKABLE_NS));
        }
        index >= self.last_index || last
    }

    /// The receiver's report: counters and the whole histogram (V2 encoding, hex), so that the
    /// parent can merge the rounds of a case.
    fn result(&self, outcome: &RtOutcome) -> BoxResult<Value> {
        use hdrhistogram::serialization::{Serializer, V2Serializer};
        let mut encoded = Vec::new();
        V2Serializer::new().serialize(&self.histogram, &mut encoded)?;
        let hex: String = encoded.iter().map(|b| format!("{b:02x}")).collect();
        Ok(json!({
            "count": self.histogram.len(),
            "received": self.received,
            "lost": self.lost_measured,
            "lost_incl_warmup": self.lost,
            "first_index": self.first_index,
            "negative": self.negative,
            "stalled": self.stalled,
            "min_ns": self.min_ns,
            "max_ns": self.max_ns,
            "sum_ns": self.sum_ns,
            "histogram": hex,
            "rt": rt_json(outcome),
        }))
    }
}

/// Role `rx`: the receiving process of a two-process case.
pub fn run_rx(cfg: &EndConfig, core: usize) -> BoxResult<()> {
    let outcome = rt::apply(&cfg.rt_request(Some(core)));
    announce_rt(&outcome);
    let mut rec = Recorder::new(cfg);
    match cfg.transport {
        Transport::HopBusy => hop_rx::<SensorSampleMsg>(cfg, &mut rec, WakeMode::BusyPoll, false)?,
        Transport::HopEvent => hop_rx::<SensorSampleMsg>(cfg, &mut rec, WakeMode::Event, false)?,
        Transport::HopEventInPlace => {
            hop_rx::<SensorSampleMsg>(cfg, &mut rec, WakeMode::Event, true)?
        }
        Transport::HopEventEstimate => {
            hop_rx::<EstimateMsg>(cfg, &mut rec, WakeMode::Event, false)?
        }
        Transport::HopEventEstimateInPlace => {
            hop_rx::<EstimateMsg>(cfg, &mut rec, WakeMode::Event, true)?
        }
        Transport::RawBusy => {
            let raw = RawTopic::<Svc>::open(cfg, "hop_raw_rx", false)?;
            let subscriber = raw.subscriber()?;
            ready();
            let mut last = Instant::now();
            let mut spins: u32 = 0;
            loop {
                if let Some(sample) = subscriber.receive()? {
                    let msg = *sample.payload();
                    drop(sample);
                    let now = monotonic_now_ns();
                    if rec.record(&msg, now) {
                        break;
                    }
                    last = Instant::now();
                    continue;
                }
                spins = spins.wrapping_add(1);
                if spins.is_multiple_of(1024) && last.elapsed() > STALL {
                    rec.stalled = true;
                    break;
                }
                core::hint::spin_loop();
            }
        }
        Transport::RawEvent => raw_event_rx::<Svc>(cfg, &mut rec, false)?,
        Transport::RawSemaphoreEvent => raw_event_rx::<SemaphoreIpc>(cfg, &mut rec, true)?,
        Transport::Uds | Transport::Pipe => {
            ready();
            while let Some(msg) = read_msg(HOP_FD)? {
                let now = monotonic_now_ns();
                if rec.record(&msg, now) {
                    break;
                }
            }
        }
        Transport::Crossbeam => return Err("crossbeam runs in one process (role inproc)".into()),
    }
    println!("HOP RESULT {}", rec.result(&outcome)?);
    Ok(())
}

/// The receiving end over plain iceoryx2 of service type `S`, blocking in the listener.
fn raw_event_rx<S: iceoryx2::service::Service>(
    cfg: &EndConfig,
    rec: &mut Recorder,
    blocking: bool,
) -> BoxResult<()> {
    let raw = RawTopic::<S>::open(cfg, "hop_raw_rx", true)?;
    let subscriber = raw.subscriber()?;
    let listener = raw
        .event
        .as_ref()
        .expect("opened with the event service")
        .listener_builder()
        .create()?;
    ready();
    let mut last = Instant::now();
    'run: loop {
        while let Some(sample) = subscriber.receive()? {
            let msg = *sample.payload();
            drop(sample);
            let now = monotonic_now_ns();
            if rec.record(&msg, now) {
                break 'run;
            }
            last = Instant::now();
        }
        if last.elapsed() > STALL {
            rec.stalled = true;
            break;
        }
        // iceoryx2's semaphore `timed_wait` on the monotonic clock is an adaptive
        // spin-yield-sleep poll (1.8 us across cores here, at the price of a busy core), not a
        // sleep in the kernel; `blocking_wait` is `sem_wait`, a futex sleep, the like of the
        // socket's blocking read. The parent kills a receiver whose sender died.
        if blocking {
            listener.blocking_wait(|_| {})?;
        } else {
            listener.timed_wait(|_| {}, STALL)?;
        }
    }
    Ok(())
}

/// Role `inproc`: the crossbeam baseline, sender and receiver threads of this process.
pub fn run_inproc(cfg: &EndConfig, tx_core: usize, rx_core: usize) -> BoxResult<()> {
    // Memory locking is per process, the scheduling policy is inherited by the threads.
    let process = rt::apply(&cfg.rt_request(None));
    announce_rt(&process);
    let thread_cfg = EndConfig {
        lock_memory: false,
        ..cfg.clone()
    };
    let (tx, rx) =
        crossbeam::channel::bounded::<SensorSampleMsg>(TopicQos::default().subscriber_buffer);
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();

    let receiver = {
        let cfg = thread_cfg.clone();
        std::thread::Builder::new()
            .name("hop_rx".into())
            .spawn(move || {
                let mut outcome = rt::apply(&cfg.rt_request(Some(rx_core)));
                outcome.memory_locked = process.memory_locked;
                let mut rec = Recorder::new(&cfg);
                let _ = ready_tx.send(());
                while let Ok(msg) = rx.recv() {
                    let now = monotonic_now_ns();
                    if rec.record(&msg, now) {
                        break;
                    }
                }
                rec.result(&outcome)
                    .map(|result| (result, outcome))
                    .map_err(|e| e.to_string())
            })?
    };
    ready_rx.recv()?;
    let sender = std::thread::Builder::new().name("hop_tx".into()).spawn(
        move || -> Result<RtOutcome, String> {
            let mut outcome = rt::apply(&thread_cfg.rt_request(Some(tx_core)));
            outcome.memory_locked = process.memory_locked;
            pace(&thread_cfg, |msg| Ok(tx.send(msg)?)).map_err(|e| e.to_string())?;
            Ok(outcome)
        },
    )?;
    let sender_outcome = sender.join().map_err(|_| "sender thread panicked")??;
    let (result, receiver_outcome) = receiver.join().map_err(|_| "receiver thread panicked")??;
    // The threads' placements, after the process-wide line.
    announce_rt(&receiver_outcome);
    announce_rt(&sender_outcome);
    println!("HOP RESULT {result}");
    Ok(())
}

// ------------------------------------------------------------------------------------------
// Plain iceoryx2, without our wrapper

/// The services of a topic opened with the same limits `TopicPublisher`/`TopicSubscriber` use.
struct RawTopic<S: iceoryx2::service::Service> {
    _node: iceoryx2::node::Node<S>,
    pubsub: iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, SensorSampleMsg, ()>,
    event: Option<iceoryx2::service::port_factory::event::PortFactory<S>>,
}

impl<S: iceoryx2::service::Service> RawTopic<S> {
    /// A subscriber with the queue depth `TopicSubscriber` uses.
    fn subscriber(
        &self,
    ) -> BoxResult<iceoryx2::port::subscriber::Subscriber<S, SensorSampleMsg, ()>> {
        Ok(self
            .pubsub
            .subscriber_builder()
            .buffer_size(TopicQos::default().subscriber_buffer)
            .create()?)
    }

    fn open(cfg: &EndConfig, node_name: &str, with_event: bool) -> BoxResult<Self> {
        let names = ServiceNames::new(&cfg.prefix)?;
        let qos = TopicQos::default();
        let node = NodeBuilder::new()
            .name(&NodeName::new(node_name)?)
            .config(&names.iceoryx_config()?)
            .create::<S>()?;
        let service_name = names.service_name(&cfg.topic)?;
        let pubsub = node
            .service_builder(&service_name)
            .publish_subscribe::<SensorSampleMsg>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(qos.max_subscriber_buffer)
            .history_size(qos.history)
            .max_publishers(qos.max_publishers)
            .max_subscribers(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()?;
        let event = if with_event {
            Some(
                node.service_builder(&service_name)
                    .event()
                    .max_notifiers(qos.max_publishers)
                    .max_listeners(qos.max_subscribers)
                    .max_nodes(qos.max_nodes)
                    .open_or_create()?,
            )
        } else {
            None
        };
        Ok(Self {
            _node: node,
            pubsub,
            event,
        })
    }
}

// ------------------------------------------------------------------------------------------
// Unix socket and pipe: the message's bytes, blocking reads

/// Creates the connected pair of `kind`, close-on-exec: `(receiving end, sending end)`.
pub fn fd_pair(kind: FdKind) -> io::Result<(std::os::fd::OwnedFd, std::os::fd::OwnedFd)> {
    use std::os::fd::FromRawFd;
    let mut fds: [libc::c_int; 2] = [-1, -1];
    // SAFETY: `fds` is a valid, writable array of two ints.
    let rc = unsafe {
        match kind {
            FdKind::SeqPacket => libc::socketpair(
                libc::AF_UNIX,
                libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC,
                0,
                fds.as_mut_ptr(),
            ),
            FdKind::Pipe => libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC),
        }
    };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: both descriptors were just created and are owned by nobody else. For a pipe
    // fds[0] is the read end; a socket pair is symmetric.
    Ok(unsafe {
        (
            std::os::fd::OwnedFd::from_raw_fd(fds[0]),
            std::os::fd::OwnedFd::from_raw_fd(fds[1]),
        )
    })
}

const MSG_BYTES: usize = size_of::<SensorSampleMsg>();

fn write_msg(fd: RawFd, msg: &SensorSampleMsg) -> io::Result<()> {
    let base = (msg as *const SensorSampleMsg).cast::<u8>();
    let mut done = 0;
    while done < MSG_BYTES {
        // SAFETY: `base + done .. base + MSG_BYTES` lies inside `*msg`, which outlives the call;
        // the kernel only reads it.
        let rc = unsafe { libc::write(fd, base.add(done).cast(), MSG_BYTES - done) };
        if rc < 0 {
            let err = io::Error::last_os_error();
            if err.kind() == io::ErrorKind::Interrupted {
                continue;
            }
            return Err(err);
        }
        done += rc as usize;
    }
    Ok(())
}

/// Reads one whole message; `None` at end of stream (the sender closed its end).
fn read_msg(fd: RawFd) -> io::Result<Option<SensorSampleMsg>> {
    let mut msg = MaybeUninit::<SensorSampleMsg>::uninit();
    let base = msg.as_mut_ptr().cast::<u8>();
    let mut done = 0;
    while done < MSG_BYTES {
        // SAFETY: `base + done .. base + MSG_BYTES` lies inside `msg`, which is writable.
        let rc = unsafe { libc::read(fd, base.add(done).cast(), MSG_BYTES - done) };
        if rc < 0 {
            let err = io::Error::last_os_error();
            if err.kind() == io::ErrorKind::Interrupted {
                continue;
            }
            return Err(err);
        }
        if rc == 0 {
            return if done == 0 {
                Ok(None)
            } else {
                Err(io::Error::new(
                    io::ErrorKind::UnexpectedEof,
                    "stream ended inside a message",
                ))
            };
        }
        done += rc as usize;
    }
    // SAFETY: all MSG_BYTES bytes were written by `read`, and every bit pattern is a valid
    // SensorSampleMsg (only integers and floats).
    Ok(Some(unsafe { msg.assume_init() }))
}
