//! Fuzzes the frame decoder into the fleet state: the bytes as a datagram
//! (split, CRC-checked, decoded), and as the payload of a message the fleet
//! reads (first byte picks it, then system and component id).
#![no_main]

use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use mavdock::link::Msg;
use mavdock::link::fleet::Fleet;
use mavdock::link::frame::{FrameSplitter, Pulled};
use mavlink::{MavHeader, MavlinkVersion, Message};

const IDS: [u32; 12] = [0, 1, 2, 22, 24, 30, 32, 33, 42, 77, 242, 253];

fuzz_target!(|data: &[u8]| {
    let mut fleet = Fleet::new(255, Duration::from_secs(3));
    let mut split = FrameSplitter::new();
    split.push(data);
    while let Pulled::Frame(slot) = split.pull() {
        let header = slot.header();
        if let Ok(m) = slot.decode() {
            fleet.update(&header, &m, Duration::from_secs(1));
        }
    }
    if data.len() >= 3 {
        let id = IDS[usize::from(data[0]) % IDS.len()];
        let header = MavHeader {
            system_id: u32::from(data[1]),
            component_id: data[2],
            sequence: 0,
        };
        if let Ok(m) = Msg::parse(MavlinkVersion::V2, id, &data[3..]) {
            fleet.update(&header, &m, Duration::from_secs(2));
        }
    }
});
