//! Fuzzes the replay pipeline on a tlog: recording, states, the start
//! fleet (operating radius), the unusable-data findings and the audit.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mavdock::bridge::replay::{self, AuditGrid, Recording};
use mavdock::geo::{Geo, LocalFrame};

fuzz_target!(|data: &[u8]| {
    let Ok(frame) = LocalFrame::new(Geo {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_m: 488.0,
    }) else {
        return;
    };
    let g = AuditGrid {
        cell_m: 10.0,
        step_s: 4.0,
        rho_cells: 0.2,
    };
    let safety = mavdock::config::Safety {
        epsilon_cells: 0.1,
        rho_cells: 0.2,
        max_range_m: 2000.0,
    };
    let Ok(rec) = Recording::read(data, &frame, 255) else {
        return;
    };
    for t in [0.0, rec.all_positioned_s(), rec.end_s] {
        let _ = replay::start_fleet(&rec.state_at(t), 10.0, 4.0, &safety);
    }
    let _ = replay::unusable(&rec, None, g);
    let _ = replay::audit(&rec, None, g);
});
