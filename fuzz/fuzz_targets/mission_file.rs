//! Fuzzes the mission files (.plan JSON and QGC WPL 110): parse, validate,
//! write back in both formats and parse again, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mavdock::mission::{FileFormat, Mission};

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(m) = Mission::parse(&text) {
        let _ = m.validate();
        for f in [FileFormat::Plan, FileFormat::Wpl] {
            let _ = Mission::parse(&m.to_text(f));
        }
    }
});
