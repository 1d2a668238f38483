//! What per-sample forensics costs each flight process per sample: reading its thread's
//! counters (a `pread` of `/proc/thread-self/schedstat` and `getrusage(RUSAGE_THREAD)`),
//! and a whole ring push (the same reading plus storing the record).
//!
//!     cargo bench -p dimu-runtime --bench forensics

use criterion::{Criterion, criterion_group, criterion_main};
use dimu_runtime::forensics::{HopRecord, HopRing, ThreadCounters};
use std::hint::black_box;

fn counters(c: &mut Criterion) {
    let counters = ThreadCounters::open();
    c.bench_function("thread counters read (schedstat + getrusage)", |b| {
        b.iter(|| black_box(counters.read()))
    });
    let mut ring = HopRing::new(65_536);
    let mut k = 0_u64;
    c.bench_function("hop ring push", |b| {
        b.iter(|| {
            k += 1;
            ring.push(black_box(HopRecord {
                sample_index: k,
                ..HopRecord::default()
            }))
        })
    });
}

criterion_group!(benches, counters);
criterion_main!(benches);
