//! Fuzzes the tlog reader: any input must be consumed without panicking,
//! and every byte must be accounted for as part of a record or a skip
//! (`mavdock::fuzzing::tlog_reader`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    mavdock::fuzzing::tlog_reader(data);
});
