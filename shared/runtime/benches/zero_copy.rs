//! What zero copy saves per hop: one message through one of our topics, publisher and
//! subscriber in this process (no wake-up, no scheduler: the cost of the hop's own work),
//! for the 136 B sensor sample and the 6 KB estimate, each way:
//!
//! * `copy`: the message is built in the producer's memory, copied into a slot
//!   (`TopicPublisher::send_copy`, what `publish(value)` did before) and copied out of it by
//!   the consumer (`TopicSubscriber::take_copy`, what `try_take` did), which then reads it;
//! * `in place`: the producer loans a slot and builds the message there
//!   (`TopicPublisher::loan` → fill → `send`), and the consumer reads it where it is
//!   (`TopicSubscriber::take`).
//!
//! Both build the whole message (every field written once) and read one field of it.
//!
//!     cargo bench -p dimu-runtime --bench zero_copy

use criterion::{Criterion, criterion_group, criterion_main};
use dimu_runtime::ipc::{
    IpcNode, Message, RunFiles, ServiceNames, TopicPublisher, TopicQos, TopicSubscriber,
};
use dimu_runtime::messages::{EstimateMsg, SensorSampleMsg};
use std::hint::black_box;

/// Writes every field of a message of the pipeline's (as its producer would), from `k`.
trait Fill: Message + Default {
    fn fill(&mut self, k: u64);
    fn read(&self) -> f64;
}

impl Fill for SensorSampleMsg {
    fn fill(&mut self, k: u64) {
        let x = k as f64;
        self.sample_index = k;
        self.time_s = x * 1e-3;
        self.gyro_a_rad_s = [x, x + 1.0, x + 2.0];
        self.gyro_b_rad_s = [x + 3.0, x + 4.0, x + 5.0];
        self.encoder_a_rad = x * 0.5;
        self.encoder_b_rad = x * 0.25;
        self.encoder_variance_scale = [1.0, 1.0];
        self.alignment_age_s = 1e-3;
    }
    fn read(&self) -> f64 {
        self.gyro_b_rad_s[2]
    }
}

impl Fill for EstimateMsg {
    fn fill(&mut self, k: u64) {
        let x = k as f64;
        self.sample_index = k;
        self.time_s = x * 1e-3;
        for (i, s) in self.state.iter_mut().enumerate() {
            *s = x + i as f64;
        }
        for (i, p) in self.covariance.iter_mut().enumerate() {
            *p = x * i as f64;
        }
        self.nis = x;
    }
    fn read(&self) -> f64 {
        self.covariance[27 * 27 - 1]
    }
}

fn hop<T: Fill>(c: &mut Criterion, what: &str) {
    let names = ServiceNames::unique("dimu-bench-zero-copy").expect("service names");
    let _files = RunFiles::new(&names);
    let node = IpcNode::new("zero_copy", names).expect("node");
    let qos = TopicQos::default();
    let mut publisher = TopicPublisher::<T>::new(&node, what, &qos).expect("publisher");
    let subscriber = TopicSubscriber::<T>::new(&node, what, &qos).expect("subscriber");
    let mut k = 0_u64;
    let mut group = c.benchmark_group(format!("hop of {what} ({} B)", size_of::<T>()));
    group.bench_function("copy", |b| {
        b.iter(|| {
            k += 1;
            let mut message = T::default();
            message.fill(k);
            publisher.send_copy(message).expect("send");
            let received = subscriber.take_copy().expect("take").expect("a sample");
            black_box(received.read())
        })
    });
    group.bench_function("in place", |b| {
        b.iter(|| {
            k += 1;
            let mut slot = publisher.loan().expect("loan");
            slot.fill(k);
            publisher.send(slot).expect("send");
            let received = subscriber.take().expect("take").expect("a sample");
            black_box(received.read())
        })
    });
    group.finish();
}

fn hops(c: &mut Criterion) {
    hop::<SensorSampleMsg>(c, "sensor_sample");
    hop::<EstimateMsg>(c, "estimate");
}

criterion_group!(benches, hops);
criterion_main!(benches);
