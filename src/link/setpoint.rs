//! Level 0's wire format: a position target with velocity and acceleration
//! feed-forward, SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED
//! (relative to the vehicle's EKF origin), as ArduPilot GUIDED and PX4
//! OFFBOARD take it. Numbers in, a frame out; the bridge decides what to
//! send.
//!
//! Pure. Depends on `mavlink` and [`super::transfer::Ids`].

use mavlink::dialects::ardupilotmega::{
    MavFrame, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};

use super::frame::Msg;
use super::transfer::Ids;

/// One target in the vehicle's local NED frame: metres, m/s, m/s².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointNed {
    pub pos_m: [f64; 3],
    pub vel_mps: [f64; 3],
    pub acc_mps2: [f64; 3],
}

/// Position, velocity and acceleration used; yaw and yaw rate ignored
/// (type_mask 3072, as measured on ArduCopter).
pub const TYPE_MASK_PVA: u16 = 0b1100_0000_0000;
/// Position only: velocity, acceleration, yaw and yaw rate ignored (3576).
pub const TYPE_MASK_POSITION: u16 = 0b1101_1111_1000;

/// The frame for `target` at the sender's `time_boot_ms`.
pub fn local_ned(target: Ids, time_boot_ms: u32, sp: &SetpointNed, type_mask: u16) -> Msg {
    let f = |v: f64| v as f32;
    Msg::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: f(sp.pos_m[0]),
        y: f(sp.pos_m[1]),
        z: f(sp.pos_m[2]),
        vx: f(sp.vel_mps[0]),
        vy: f(sp.vel_mps[1]),
        vz: f(sp.vel_mps[2]),
        afx: f(sp.acc_mps2[0]),
        afy: f(sp.acc_mps2[1]),
        afz: f(sp.acc_mps2[2]),
        yaw: 0.0,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_retain(type_mask),
        target_system: target.system_id,
        target_component: target.component_id,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::frame::Encoder;

    #[test]
    fn encodes_the_measured_arducopter_form() {
        let sp = SetpointNed {
            pos_m: [10.0, -40.0, -20.0],
            vel_mps: [0.5, -3.75, 0.0],
            acc_mps2: [0.0, 0.2, 0.0],
        };
        let m = local_ned(Ids::new(3, 1), 1234, &sp, TYPE_MASK_PVA);
        let Msg::SET_POSITION_TARGET_LOCAL_NED(d) = &m else {
            panic!("{m:?}")
        };
        assert_eq!(d.type_mask.bits(), 3072);
        assert_eq!(TYPE_MASK_POSITION, 3576);
        assert_eq!(d.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
        assert_eq!((d.target_system, d.target_component), (3, 1));
        assert_eq!(
            (d.x, d.y, d.z, d.vy, d.afy),
            (10.0, -40.0, -20.0, -3.75, 0.2)
        );
        // It survives the wire (MAVLink 2 trims trailing zeros).
        let mut enc = Encoder::new(255, 190, None);
        assert!(!enc.encode(&m).raw_bytes().is_empty());
    }
}
