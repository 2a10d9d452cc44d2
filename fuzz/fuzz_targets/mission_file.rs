//! Fuzzes the mission files (.plan JSON and QGC WPL 110): parse, validate,
//! write back in both formats and parse again, never a panic
//! (`mavdock::fuzzing::mission`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    mavdock::fuzzing::mission(data);
});
