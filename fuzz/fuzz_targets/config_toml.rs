//! Fuzzes the config: any text must parse or fail with an error, never
//! panic, and a valid config's fleet must map (`mavdock::fuzzing::config`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    mavdock::fuzzing::config(data);
});
