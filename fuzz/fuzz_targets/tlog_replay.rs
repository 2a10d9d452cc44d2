//! Fuzzes the replay pipeline on a tlog: reader, recording, states, the
//! start fleet (operating radius), the unusable-data findings and the
//! audit (`mavdock::fuzzing::Tlog`).
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use mavdock::fuzzing::Tlog;

static TARGET: OnceLock<Tlog> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    TARGET.get_or_init(Tlog::default).run(data);
});
