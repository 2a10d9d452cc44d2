//! Fuzzes the config: any text must parse or fail with an error, never
//! panic, and a valid config's fleet must map without panicking.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mavdock::config::Config;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(cfg) = Config::from_toml(&text, "fuzz") {
        let _ = cfg.fleet();
    }
});
