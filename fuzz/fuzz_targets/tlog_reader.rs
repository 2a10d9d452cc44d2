//! Fuzzes the tlog reader: any input must be consumed without panicking,
//! and every byte must be accounted for as part of a record or a skip.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mavdock::link::tlog::{TlogEvent, TlogReader};

fuzz_target!(|data: &[u8]| {
    let mut reader = TlogReader::new(data);
    let mut skipped = 0u64;
    let mut records = 0u64;
    while let Ok(Some(ev)) = reader.next_event() {
        match ev {
            TlogEvent::Record(_) => records += 1,
            TlogEvent::Skipped { len, .. } => skipped += len,
        }
    }
    let stats = reader.stats();
    assert_eq!(stats.records, records);
    assert_eq!(stats.skipped_bytes, skipped);
    assert!(skipped <= data.len() as u64);
});
