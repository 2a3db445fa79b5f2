//! Bounded fuzzing of `cb log info` and `cb log recover` (`cb_logger::info`, `recover`) on
//! mangled MCAP files: bit flips, inserted, deleted and repeated bytes, and truncations of a
//! file the logger's own sink wrote (several chunks, zstd, metadata, a summary). Each input is
//! an error or a report, never a panic; what `recover` writes is always a finished file.

use cb_logger::{McapSink, RunInfo, SinkOptions};
use cb_shm_types::describe::as_bytes;
use cb_shm_types::Payload;
use cb_shm_types::{SectionSample, SensorState};
use proptest::prelude::*;
use std::path::PathBuf;
use std::sync::OnceLock;

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("cb-fuzz-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small log of three chunks, as the logger writes it.
fn seed() -> &'static [u8] {
    static SEED: OnceLock<Vec<u8>> = OnceLock::new();
    SEED.get_or_init(|| {
        let path = dir().join("seed.mcap");
        let opts = SinkOptions {
            foxglove: false,
            ..Default::default()
        };
        let run = RunInfo {
            group: "fuzz".into(),
            ..Default::default()
        };
        let mut sink = McapSink::create(&path, opts, &run).unwrap();
        for tick in 1..=60u64 {
            let mut s = SensorState::default();
            s.header.tick = tick;
            s.header.seq = tick;
            s.time_s = tick as f64 * 1e-3;
            sink.write("cb/fuzz/sensor", SensorState::TYPE_NAME, as_bytes(&s), 1)
                .unwrap();
            if tick % 20 == 0 {
                let mut x = SectionSample::default();
                x.header.tick = tick;
                x.header.seq = tick / 20;
                sink.write("cb/fuzz/section", SectionSample::TYPE_NAME, as_bytes(&x), 2)
                    .unwrap();
                sink.flush(tick * 1_000_000).unwrap();
            }
        }
        sink.finish().unwrap();
        std::fs::read(&path).unwrap()
    })
}

/// Top-level message records (opcode 0x05) in the data section of `buf`: records before the
/// first `DataEnd` (0x0F) or footer (0x02), walked by their framing alone.
fn loose_messages(buf: &[u8]) -> u64 {
    let mut at = 8usize;
    let mut n = 0;
    while let Some(h) = buf.get(at..at + 9) {
        let len = u64::from_le_bytes(h[1..9].try_into().unwrap());
        match h[0] {
            0x0F | 0x02 => break,
            0x05 => n += 1,
            _ => {}
        }
        match (at as u64 + 9).checked_add(len) {
            Some(end) if end <= buf.len() as u64 => at = end as usize,
            _ => break,
        }
    }
    n
}

proptest! {
    #![proptest_config(ProptestConfig {
        rng_seed: proptest::test_runner::RngSeed::Fixed(cb_runtime::fuzz::seed()),
        cases: cb_runtime::fuzz::cases(5_000),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn a_mangled_log_is_inspected_and_recovered_or_refused_never_a_panic(
        edits in prop::collection::vec((any::<usize>(), 0u8..6, any::<u8>()), 1..6),
        case in any::<u64>(),
    ) {
        let bytes = cb_runtime::fuzz::mutate(seed(), &edits);
        let d = dir();
        let input = d.join(format!("in-{case}.mcap"));
        let output = d.join(format!("out-{case}.mcap"));
        std::fs::write(&input, &bytes).unwrap();
        let _ = std::fs::remove_file(&output);
        let _ = cb_logger::info(&input);
        if cb_logger::recover(&input, &output).is_ok() {
            let i = cb_logger::info(&output).unwrap();
            prop_assert!(i.finished, "recover wrote an unfinished file");
            // Chunks carry CRCs, so only a record outside them (a mangled opcode in the data
            // section, which no CRC covers in a file cut before its `DataEnd`) can read as an
            // extra message.
            let loose = loose_messages(&bytes);
            prop_assert!(
                i.messages <= 63 + loose,
                "{} messages from 63 and {loose} outside the chunks",
                i.messages
            );
        }
        let _ = std::fs::remove_file(&input);
        let _ = std::fs::remove_file(&output);
    }
}

#[test]
fn the_seed_is_a_finished_log_of_every_message() {
    let path = dir().join("seed-check.mcap");
    std::fs::write(&path, seed()).unwrap();
    let i = cb_logger::info(&path).unwrap();
    assert!(i.finished);
    assert_eq!(i.messages, 63);
}

/// A case the fuzzing found: a channel record of the summary whose opcode lost a bit (0x04 to
/// 0x05) read as a 64th message. The summary holds no data, and its CRC tells of the damage.
#[test]
fn a_summary_record_that_reads_as_a_message_is_not_counted() {
    let mut bytes = seed().to_vec();
    let mut at = 8usize;
    let mut in_summary = false;
    loop {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if in_summary && op == 0x04 {
            bytes[at] = 0x05;
            break;
        }
        in_summary |= op == 0x0F;
        at += 9 + len;
    }
    let d = dir();
    let input = d.join("summary-message.mcap");
    let output = d.join("summary-message-out.mcap");
    std::fs::write(&input, &bytes).unwrap();
    let _ = std::fs::remove_file(&output);
    let i = cb_logger::info(&input).unwrap();
    assert_eq!(i.messages, 63);
    let why = i
        .stopped_at
        .expect("the summary's CRC mismatch is reported");
    assert!(why.to_lowercase().contains("crc"), "{why}");
    assert_eq!(cb_logger::recover(&input, &output).unwrap().messages, 63);
    assert_eq!(cb_logger::info(&output).unwrap().messages, 63);
}
