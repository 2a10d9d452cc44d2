//! Fuzzes the frame decoder into the fleet state: the bytes as a datagram
//! (split, CRC-checked, decoded), and as the payload of a message the fleet
//! reads (`mavdock::fuzzing::Frames`). A fresh fleet per input, so a
//! crash reproduces from its input alone.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    mavdock::fuzzing::Frames::default().run(data);
});
