//! The recorder's binary log: round trip, and damage (truncation, corruption, random bytes)
//! that must never panic the reader nor cost a record written before the damage.

use dimu_recording::log::{FORMAT_VERSION, LogContents, LogHeader, LogProblem, read_log_from};
use dimu_recording::{LogReader, LogWriter, Record, read_log};
use dimu_runtime::graph::TopicId;
use dimu_runtime::messages::{AttitudeMsg, EstimateMsg, TruthMsg, flags};
use proptest::prelude::*;
use std::path::PathBuf;

const NAME: &str = "/runs/test/recorder_log.bin";

fn temp_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dimu-recorder-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A message of `kind` whose bytes are filled from `seed` and `value`: every aligned 8-byte
/// word alternates `value`'s bits (NaN payloads and signed zeros included) with a
/// pseudo-random word. Made from the kind's size alone, so that a topic appended to the graph
/// is covered here without a line of its own.
fn record(kind: TopicId, seed: u64, value: f64) -> Record {
    let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut bytes = Vec::with_capacity(kind.size());
    for word in 0..kind.size().div_ceil(8) {
        let w = if word % 2 == 1 {
            value.to_bits()
        } else {
            splitmix64(&mut state)
        };
        bytes.extend_from_slice(&w.to_le_bytes());
    }
    bytes.truncate(kind.size());
    Record::decode(kind, &bytes).expect("a message of its kind's size decodes")
}

fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// One record of every kind, then a few more.
fn sample_records() -> Vec<Record> {
    let mut records: Vec<Record> = TopicId::ALL
        .into_iter()
        .enumerate()
        .map(|(i, k)| record(k, i as u64, i as f64 * 0.5 - 1.0))
        .collect();
    records.push(record(TopicId::Attitude, 99, f64::NAN));
    records.push(record(TopicId::MotorCommand, 100, -0.0));
    records
}

fn encode(records: &[Record]) -> Vec<u8> {
    let mut w = LogWriter::new(Vec::new(), NAME).unwrap();
    for r in records {
        w.write(r).unwrap();
    }
    w.into_inner().unwrap()
}

/// Byte offsets where each record starts, and where the log ends.
fn boundaries(bytes: &[u8], records: &[Record]) -> Vec<usize> {
    let header_len = bytes.len() - records.iter().map(|r| 9 + r.kind().size()).sum::<usize>();
    let mut at = vec![header_len];
    for r in records {
        at.push(at.last().unwrap() + 9 + r.kind().size());
    }
    at
}

/// Bitwise comparison (NaN payloads included).
fn bits(records: &[Record]) -> Vec<Vec<u8>> {
    records
        .iter()
        .map(|r| {
            let mut b = vec![r.kind().record_code()];
            r.encode(&mut b);
            b
        })
        .collect()
}

/// The reader's contract on damaged input: it returned a prefix of what was written, with at
/// least the records that end at or before `intact_until`, and an error unless the input is
/// a whole log.
fn assert_prefix(contents: &LogContents, written: &[Record], intact: usize) {
    let got = bits(&contents.records);
    let want = bits(written);
    assert!(got.len() <= want.len(), "more records than written");
    assert_eq!(
        got[..],
        want[..got.len()],
        "a returned record differs from the written one"
    );
    assert!(
        got.len() >= intact,
        "lost a record before the damage: {} of {intact}",
        got.len()
    );
}

#[test]
fn round_trip_through_a_file() {
    let path = temp_path("round_trip.log");
    let records = sample_records();
    let mut w = LogWriter::create(&path).unwrap();
    for r in &records {
        w.write(r).unwrap();
    }
    w.write_message(&TruthMsg {
        sample_index: 1234,
        ..Default::default()
    })
    .unwrap();
    assert_eq!(w.records_written(), records.len() as u64 + 1);
    w.sync().unwrap();
    let expected_len = w.bytes_written();
    drop(w);
    assert_eq!(std::fs::metadata(&path).unwrap().len(), expected_len);

    let contents = read_log(&path);
    assert!(contents.error.is_none(), "{}", contents.error.unwrap());
    let header = contents.header.unwrap();
    assert_eq!(header, LogHeader::current());
    assert_eq!(header.version, FORMAT_VERSION);
    assert!(
        header
            .types
            .iter()
            .any(|t| t.type_name == "dimu_estimate_v1"
                && t.size as usize == size_of::<EstimateMsg>()
                && t.topic == "estimate")
    );
    assert_eq!(bits(&contents.records[..records.len()]), bits(&records));
    assert_eq!(contents.records.last().unwrap().sample_index(), 1234);

    // Streaming gives the same, and ends cleanly.
    let mut reader = LogReader::open(&path).unwrap();
    assert_eq!(
        reader.by_ref().filter(|r| r.is_ok()).count(),
        records.len() + 1
    );
    assert_eq!(reader.offset(), expected_len);
    assert!(reader.next().is_none());
}

#[test]
fn truncation_at_every_byte_keeps_every_whole_record() {
    let records = sample_records();
    let bytes = encode(&records);
    let at = boundaries(&bytes, &records);
    for cut in 0..=bytes.len() {
        let contents = read_log_from(&bytes[..cut], NAME);
        let whole = at.iter().filter(|&&b| b <= cut).count().saturating_sub(1);
        assert_prefix(&contents, &records, whole);
        assert_eq!(contents.records.len(), whole, "cut at {cut}");
        match (&contents.error, at.contains(&cut)) {
            (None, true) => {}
            (Some(e), false) if cut < at[0] => assert!(
                matches!(e.problem, LogProblem::TruncatedHeader { .. }),
                "cut at {cut}: {e}"
            ),
            (Some(e), false) => {
                assert!(
                    matches!(e.problem, LogProblem::TruncatedRecord { .. }),
                    "cut at {cut}: {e}"
                );
                assert_eq!(
                    e.offset as usize, at[whole],
                    "the error points at the cut record"
                );
                assert!(
                    e.to_string()
                        .starts_with(&format!("{NAME}: at byte {}: truncated record", at[whole])),
                    "{e}"
                );
            }
            (e, _) => panic!("cut at {cut}: unexpected {e:?}"),
        }
    }
}

#[test]
fn corruption_of_any_byte_is_detected_at_its_record() {
    let records = sample_records();
    let bytes = encode(&records);
    let at = boundaries(&bytes, &records);
    for pos in 0..bytes.len() {
        for flip in [0x01u8, 0x80, 0xFF] {
            let mut damaged = bytes.clone();
            damaged[pos] ^= flip;
            let contents = read_log_from(damaged.as_slice(), NAME);
            let e = contents
                .error
                .as_ref()
                .unwrap_or_else(|| panic!("flip {flip:#x} at {pos} went unnoticed"));
            if pos < at[0] {
                assert!(contents.records.is_empty());
                continue;
            }
            let damaged_record = at.iter().rposition(|&b| b <= pos).unwrap();
            assert_prefix(&contents, &records, damaged_record);
            assert_eq!(contents.records.len(), damaged_record, "flip at {pos}");
            assert_eq!(e.offset as usize, at[damaged_record], "flip at {pos}: {e}");
        }
    }
}

#[test]
fn each_kind_of_damage_is_named() {
    let records = sample_records();
    let bytes = encode(&records);
    let at = boundaries(&bytes, &records);
    let problem = |edit: &dyn Fn(&mut Vec<u8>)| {
        let mut b = bytes.clone();
        edit(&mut b);
        read_log_from(b.as_slice(), NAME).error.expect("an error")
    };

    let e = problem(&|b| b[0] = b'X');
    assert!(
        matches!(e.problem, LogProblem::BadMagic { .. }) && e.offset == 0,
        "{e}"
    );
    let e = problem(&|b| b[8] = 2);
    assert!(
        matches!(e.problem, LogProblem::UnknownVersion { found: 2 }) && e.offset == 8,
        "{e}"
    );
    assert!(e.to_string().contains("unknown format version 2"), "{e}");
    let e = problem(&|b| b[20] ^= 1);
    assert!(
        matches!(
            e.problem,
            LogProblem::ChecksumMismatch {
                what: "file header",
                ..
            }
        ),
        "{e}"
    );
    let e = problem(&|b| b[at[2]] = 42);
    assert!(
        matches!(e.problem, LogProblem::UnknownKind { code: 42 }) && e.offset as usize == at[2],
        "{e}"
    );
    let e = problem(&|b| b[at[3] + 1] ^= 4);
    assert!(
        matches!(e.problem, LogProblem::LengthMismatch { .. }),
        "{e}"
    );
    let e = problem(&|b| b[at[4] + 20] ^= 4);
    assert!(
        matches!(
            e.problem,
            LogProblem::ChecksumMismatch { what: "record", .. }
        ),
        "{e}"
    );
    assert!(
        e.to_string().starts_with(&format!(
            "{NAME}: at byte {}: checksum mismatch in the record",
            at[4]
        )),
        "{e}"
    );
    // A device frame relabelled as a sensor sample is caught by its length (and, were the
    // sizes equal, by the checksum).
    let e = problem(&|b| b[at[0]] = TopicId::SensorSample.record_code());
    assert!(
        matches!(
            e.problem,
            LogProblem::LengthMismatch { .. } | LogProblem::ChecksumMismatch { .. }
        ),
        "{e}"
    );
    let e = problem(&|b| b.truncate(at[5] + 100));
    assert!(
        matches!(
            e.problem,
            LogProblem::TruncatedRecord {
                kind: TopicId::Attitude,
                available: 100,
                ..
            }
        ),
        "{e}"
    );

    let missing = read_log(temp_path("does_not_exist.log")).error.unwrap();
    assert!(
        matches!(missing.problem, LogProblem::Io { action: "open", .. }),
        "{missing}"
    );
    assert!(
        missing
            .to_string()
            .contains("does_not_exist.log: at byte 0: open failed"),
        "{missing}"
    );
}

#[test]
fn append_cuts_a_damaged_tail_and_continues() {
    let path = temp_path("append.log");
    let records = sample_records();
    let bytes = encode(&records);
    let at = boundaries(&bytes, &records);
    std::fs::write(&path, &bytes[..at[4] + 7]).unwrap();
    let mut appended = LogWriter::append(&path).unwrap();
    assert_eq!(appended.existing_records, 4);
    assert!(matches!(
        appended.discarded.as_ref().unwrap().problem,
        LogProblem::TruncatedRecord { .. }
    ));
    for r in &records[4..] {
        appended.writer.write(r).unwrap();
    }
    drop(appended.writer);
    let contents = read_log(&path);
    assert!(contents.error.is_none(), "{:?}", contents.error);
    assert_eq!(bits(&contents.records), bits(&records));

    std::fs::write(&path, b"not a log at all").unwrap();
    assert!(matches!(
        LogWriter::append(&path).unwrap_err().problem,
        LogProblem::BadMagic { .. }
    ));
    std::fs::remove_file(&path).unwrap();
    let fresh = LogWriter::append(&path).unwrap();
    assert_eq!(
        (fresh.existing_records, fresh.discarded.is_none()),
        (0, true)
    );
}

#[test]
fn end_of_run_survives_the_round_trip() {
    let r: Record = AttitudeMsg {
        flags: flags::END_OF_RUN,
        ..Default::default()
    }
    .into();
    let contents = read_log_from(encode(std::slice::from_ref(&r)).as_slice(), NAME);
    assert!(contents.records[0].is_end_of_run());
}

fn records_strategy() -> impl Strategy<Value = Vec<Record>> {
    let one = (0usize..6, any::<u64>(), any::<u64>())
        .prop_map(|(k, seed, bits)| record(TopicId::ALL[k], seed, f64::from_bits(bits)));
    prop::collection::vec(one, 0..12)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..4096)) {
        let contents = read_log_from(bytes.as_slice(), NAME);
        // Either the bytes happen to be a whole log, or the reader says what is wrong.
        prop_assert!(contents.error.is_some() || contents.header.is_some());
    }

    #[test]
    fn random_bytes_after_a_valid_header_never_panic(tail in prop::collection::vec(any::<u8>(), 0..8192)) {
        let mut bytes = encode(&[]);
        bytes.extend_from_slice(&tail);
        let contents = read_log_from(bytes.as_slice(), NAME);
        prop_assert!(contents.header.is_some());
        prop_assert!(tail.is_empty() || contents.error.is_some() || !contents.records.is_empty());
    }

    #[test]
    fn truncation_keeps_every_record_before_the_cut(records in records_strategy(), cut in any::<prop::sample::Index>()) {
        let bytes = encode(&records);
        let at = boundaries(&bytes, &records);
        let cut = cut.index(bytes.len() + 1);
        let contents = read_log_from(&bytes[..cut], NAME);
        let whole = at.iter().filter(|&&b| b <= cut).count().saturating_sub(1);
        assert_prefix(&contents, &records, whole);
        prop_assert_eq!(contents.records.len(), whole);
        prop_assert_eq!(contents.error.is_none(), at.contains(&cut));
    }

    #[test]
    fn corruption_keeps_every_record_before_the_damage(
        records in records_strategy(),
        damage in prop::collection::vec((any::<prop::sample::Index>(), 1u8..=255), 1..4),
        cut in prop::option::of(any::<prop::sample::Index>()),
    ) {
        let mut bytes = encode(&records);
        let at = boundaries(&bytes, &records);
        // One change per damaged byte (two xors on one byte could cancel out).
        let damage: std::collections::BTreeMap<usize, u8> = damage.iter().map(|(i, xor)| (i.index(bytes.len()), *xor)).collect();
        let first = *damage.keys().next().unwrap();
        for (&i, xor) in &damage {
            bytes[i] ^= xor;
        }
        if let Some(cut) = cut {
            bytes.truncate(cut.index(bytes.len() + 1).max(first + 1));
        }
        let contents = read_log_from(bytes.as_slice(), NAME);
        let intact = at.iter().filter(|&&b| b <= first).count().saturating_sub(1);
        assert_prefix(&contents, &records, intact);
        // CRC-32 catches every burst of up to 32 bits; up to 3 bytes spread over one record go
        // unnoticed with a probability of 2^-32.
        prop_assert_eq!(contents.records.len(), intact);
        prop_assert!(contents.error.is_some());
    }
}
