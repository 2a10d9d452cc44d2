//! The tlog reader on corrupt, truncated and random input: it never panics,
//! always terminates, accounts for every byte (records + skipped = input),
//! and loses only the records that the damage touched.

use mavdock::link::Msg;
use mavdock::link::tlog::{TlogEvent, TlogReader, TlogWriter};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, MavlinkVersion};
use proptest::prelude::*;

fn clean_log(n: u32) -> (Vec<u8>, Vec<(u64, u64)>) {
    let mut w = TlogWriter::new(Vec::new());
    let mut spans = Vec::new();
    let mut offset = 0u64;
    for i in 0..n {
        let msg = if i % 2 == 0 {
            Msg::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: i,
                roll: 0.1,
                pitch: -0.2,
                yaw: i as f32,
                rollspeed: 0.0,
                pitchspeed: 0.0,
                yawspeed: 0.01,
            })
        } else {
            Msg::VFR_HUD(VFR_HUD_DATA {
                airspeed: 5.0,
                groundspeed: 5.5,
                alt: 20.0,
                climb: 0.0,
                heading: 90,
                throttle: 40,
            })
        };
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: i as u8,
        };
        let version = if i % 3 == 0 {
            MavlinkVersion::V1
        } else {
            MavlinkVersion::V2
        };
        w.write_message(1_700_000_000_000_000 + u64::from(i), header, version, &msg)
            .unwrap();
        let len = mavdock::link::frame::encode_with_header(header, version, &msg).len() as u64 + 8;
        spans.push((offset, offset + len));
        offset += len;
    }
    (w.into_inner().unwrap(), spans)
}

/// Reads everything; returns record offsets and total bytes accounted for.
fn read_all(bytes: &[u8]) -> (Vec<u64>, u64) {
    let mut r = TlogReader::new(bytes);
    let mut offsets = Vec::new();
    let mut accounted = 0u64;
    let mut last_end = 0u64;
    while let Some(ev) = r.next_event().expect("reading from memory cannot fail") {
        match ev {
            TlogEvent::Record(rec) => {
                assert!(rec.offset >= last_end, "events in file order");
                let len = mavdock::link::frame::encode_with_header(
                    rec.header,
                    rec.version,
                    rec.message.as_ref().expect("valid records decode here"),
                )
                .len() as u64
                    + 8;
                accounted += len;
                last_end = rec.offset + len;
                offsets.push(rec.offset);
            }
            TlogEvent::Skipped { offset, len, .. } => {
                assert_eq!(offset, last_end, "skips start where the last event ended");
                accounted += len;
                last_end = offset + len;
            }
        }
    }
    (offsets, accounted)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..4096)) {
        let mut r = TlogReader::new(&bytes[..]);
        let mut events = 0usize;
        while let Some(_ev) = r.next_event().unwrap() {
            events += 1;
            prop_assert!(events <= bytes.len() + 1);
        }
        let s = r.stats();
        prop_assert!(s.skipped_bytes <= bytes.len() as u64);
    }

    #[test]
    fn random_bytes_with_markers_never_panic(
        bytes in proptest::collection::vec(prop_oneof![Just(0xFDu8), Just(0xFEu8), any::<u8>()], 0..2048)
    ) {
        let mut r = TlogReader::new(&bytes[..]);
        while r.next_event().unwrap().is_some() {}
    }

    #[test]
    fn corrupted_bytes_lose_only_touched_records(
        flips in proptest::collection::vec((any::<prop::sample::Index>(), 1u8..=255), 1..6)
    ) {
        let (clean, spans) = clean_log(60);
        let mut bad = clean.clone();
        let mut touched = std::collections::HashSet::new();
        for (idx, x) in &flips {
            let pos = idx.index(bad.len());
            bad[pos] ^= x;
            touched.insert(spans.iter().position(|(a, b)| (*a..*b).contains(&(pos as u64))).unwrap());
        }
        let (offsets, accounted) = read_all(&bad);
        prop_assert_eq!(accounted, bad.len() as u64, "every byte is a record or skipped");
        for (i, (start, _)) in spans.iter().enumerate() {
            // A flipped timestamp byte leaves the frame valid; only a
            // damaged frame can lose the record.
            if !touched.contains(&i) {
                prop_assert!(offsets.contains(start), "untouched record {} lost", i);
            }
        }
    }

    #[test]
    fn truncation_keeps_every_whole_record(cut in 0usize..3000) {
        let (clean, spans) = clean_log(60);
        let cut = cut.min(clean.len());
        let (offsets, accounted) = read_all(&clean[..cut]);
        prop_assert_eq!(accounted, cut as u64);
        let whole = spans.iter().filter(|(_, b)| *b as usize <= cut).count();
        prop_assert_eq!(offsets.len(), whole);
    }
}
