//! Bad input never panics the vehicle: arbitrary command parameters, mission
//! items and setpoints (NaN, infinities, huge values) followed by flight.
#![allow(deprecated)]

mod common;

use mavdock_sitl::fleet::build_vehicles;
use mavdock_sitl::mission::Peer;
use mavdock_sitl::{FleetConfig, VehicleConfig};
use mavlink::dialects::ardupilotmega::*;
use proptest::prelude::*;

const CMDS: [MavCmd; 14] = [
    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
    MavCmd::MAV_CMD_NAV_TAKEOFF,
    MavCmd::MAV_CMD_DO_SET_MODE,
    MavCmd::MAV_CMD_MISSION_START,
    MavCmd::MAV_CMD_DO_CHANGE_SPEED,
    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
    MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL,
    MavCmd::MAV_CMD_REQUEST_MESSAGE,
    MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
    MavCmd::MAV_CMD_NAV_LAND,
    MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MavCmd::MAV_CMD_NAV_WAYPOINT,
    MavCmd::MAV_CMD_NAV_LOITER_TIME,
    MavCmd::MAV_CMD_NAV_DELAY,
];

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(f32::MAX),
        Just(-1.0f32),
        Just(0.0f32),
        Just(1.0f32),
        Just(4.0f32),
        -1e6f32..1e6f32,
    ]
}

fn msg() -> impl Strategy<Value = MavMessage> {
    let cmd = (0..CMDS.len(), prop::array::uniform7(any_f32()))
        .prop_map(|(c, p)| common::command_long(CMDS[c], p));
    let count = (0u16..5).prop_map(|n| {
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: n,
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        })
    });
    let item = (
        0u16..5,
        0..CMDS.len(),
        prop::array::uniform4(any_f32()),
        any::<i32>(),
        any::<i32>(),
        any_f32(),
    )
        .prop_map(|(seq, c, p, x, y, z)| {
            MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                param1: p[0],
                param2: p[1],
                param3: p[2],
                param4: p[3],
                x,
                y,
                z,
                seq,
                command: CMDS[c],
                target_system: 1,
                target_component: 1,
                frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                current: 0,
                autocontinue: 1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            })
        });
    let fitem = (0u16..5, prop::array::uniform3(any_f32())).prop_map(|(seq, p)| {
        MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
            x: p[0],
            y: p[1],
            z: p[2],
            seq,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            ..Default::default()
        })
    });
    let setpoint = (prop::array::uniform6(any_f32()), any::<u16>()).prop_map(|(p, mask)| {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: p[0],
            y: p[1],
            z: p[2],
            vx: p[3],
            vy: p[4],
            vz: p[5],
            type_mask: PositionTargetTypemask::from_bits_truncate(mask),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        })
    });
    let mode = any::<u32>().prop_map(|m| {
        MavMessage::SET_MODE(SET_MODE_DATA {
            custom_mode: m % 20,
            target_system: 1,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        })
    });
    let set_current = any::<u16>().prop_map(|seq| {
        MavMessage::MISSION_SET_CURRENT(MISSION_SET_CURRENT_DATA {
            seq,
            target_system: 1,
            target_component: 1,
        })
    });
    prop_oneof![cmd, count, item, fitem, setpoint, mode, set_current]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]
    #[test]
    fn arbitrary_messages_then_flight_never_panic(msgs in prop::collection::vec(msg(), 1..40), hover in any::<bool>(), simple in any::<bool>()) {
        // Both guidance models; the ArduCopter one with its boot done at once.
        let mut cfg = if simple {
            FleetConfig::default().simplified()
        } else {
            FleetConfig { fast_boot: true, gps_fix_s: 0.0, ..FleetConfig::default() }
        };
        let mut v = VehicleConfig::at_enu(1, 0.0, 0.0);
        v.start_alt_m = if hover { 10.0 } else { 0.0 };
        cfg.vehicles.push(v);
        let mut veh = build_vehicles(&cfg).pop().unwrap();
        let gcs = Peer { sysid: 255, compid: 190 };
        let mut now = 0u64;
        for m in &msgs {
            for _ in 0..25 {
                now += 20_000;
                veh.step(now, 0.02);
            }
            veh.handle(gcs, m, now);
            veh.drain_outbox().for_each(drop);
        }
        for _ in 0..500 {
            now += 20_000;
            veh.step(now, 0.02);
            veh.drain_outbox().for_each(drop);
        }
        let b = veh.body();
        prop_assert!(b.pos_enu_m.iter().chain(b.vel_enu_mps.iter()).all(|x| x.is_finite()), "{b:?}");
        prop_assert!(b.pos_enu_m[2] >= 0.0);
    }
}
