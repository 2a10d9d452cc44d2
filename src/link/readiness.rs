//! Readiness: what a vehicle has not yet told us that a flight needs — its
//! HEARTBEAT, the requested streams, a 3-D GPS fix and a position, its UTC
//! clock, its EKF origin, and that it may be armed — so that a wait can say
//! per vehicle what is still missing, and a time-out can name it.
//!
//! Pure: reads a [`VehicleState`] and the streams not flowing
//! ([`super::streams::StreamKeeper::missing`]). Depends on [`super::fleet`].

use mavlink::dialects::ardupilotmega::GpsFixType;

use super::fleet::VehicleState;
use super::streams::message_name;

/// What the caller's flight needs beyond a HEARTBEAT, flowing streams and a
/// 3-D fixed position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Needs {
    /// A SYSTEM_TIME with a UTC (a start agreed on the vehicles' clocks).
    pub utc_clock: bool,
    /// The EKF origin (setpoints relative to it).
    pub origin: bool,
    /// The pre-arm checks passed (for a vehicle still on the ground).
    pub armable: bool,
}

/// One thing still missing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Missing {
    Heartbeat,
    Streams(Vec<String>),
    Fix3d,
    Position,
    UtcClock,
    Origin,
    Armable,
}

impl std::fmt::Display for Missing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Missing::Heartbeat => f.write_str("no HEARTBEAT"),
            Missing::Streams(names) => write!(f, "streams not flowing: {}", names.join(", ")),
            Missing::Fix3d => f.write_str("no 3-D GPS fix"),
            Missing::Position => f.write_str("no GPS position"),
            Missing::UtcClock => f.write_str("no UTC clock (SYSTEM_TIME)"),
            Missing::Origin => f.write_str("no EKF origin (GPS_GLOBAL_ORIGIN or HOME_POSITION)"),
            Missing::Armable => f.write_str("not armable yet (pre-arm checks)"),
        }
    }
}

/// Everything `state` still lacks for `needs`; empty when ready.
/// `streams_missing`: the wanted message ids not flowing.
pub fn missing(
    state: Option<&VehicleState>,
    streams_missing: &[u32],
    needs: Needs,
) -> Vec<Missing> {
    let Some(v) = state.filter(|v| v.heartbeat.is_some()) else {
        return vec![Missing::Heartbeat];
    };
    let mut out = Vec::new();
    if !streams_missing.is_empty() {
        out.push(Missing::Streams(
            streams_missing.iter().map(|&id| message_name(id)).collect(),
        ));
    }
    if v.gps
        .is_some_and(|g| (g.fix as u32) < GpsFixType::GPS_FIX_TYPE_3D_FIX as u32)
    {
        out.push(Missing::Fix3d);
    }
    if v.global.is_none() {
        out.push(Missing::Position);
    }
    if needs.utc_clock && v.utc.is_none() {
        out.push(Missing::UtcClock);
    }
    if needs.origin && v.origin.or(v.home).is_none() {
        out.push(Missing::Origin);
    }
    let armed = v.heartbeat.is_some_and(|h| h.armed);
    if needs.armable && !armed && !v.sensors.is_some_and(|s| s.armable()) {
        out.push(Missing::Armable);
    }
    out
}

/// "1: no HEARTBEAT; 3: streams not flowing: SYSTEM_TIME, no UTC clock".
pub fn describe(per_vehicle: &[(u8, Vec<Missing>)]) -> String {
    per_vehicle
        .iter()
        .filter(|(_, m)| !m.is_empty())
        .map(|(s, m)| {
            let what: Vec<String> = m.iter().map(ToString::to_string).collect();
            format!("{s}: {}", what.join(", "))
        })
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::fleet::{Fleet, SENSOR_PREARM_CHECK};
    use crate::link::frame::Msg;
    use mavlink::MavHeader;
    use mavlink::dialects::ardupilotmega::*;
    use std::time::Duration;

    fn feed(f: &mut Fleet, m: Msg) {
        let h = MavHeader {
            system_id: 3,
            component_id: 1,
            sequence: 0,
        };
        f.update(&h, &m, Duration::ZERO);
    }

    fn heartbeat(armed: bool) -> Msg {
        Msg::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: if armed {
                MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
            } else {
                MavModeFlag::empty()
            },
            ..Default::default()
        })
    }

    fn sys_status(prearm_ok: bool) -> Msg {
        let bits = |b: u32| MavSysStatusSensor::from_bits_retain(b);
        Msg::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: bits(0x0010_0000 | SENSOR_PREARM_CHECK),
            onboard_control_sensors_enabled: bits(0x0010_0000),
            onboard_control_sensors_health: bits(if prearm_ok { SENSOR_PREARM_CHECK } else { 0 }),
            ..Default::default()
        })
    }

    #[test]
    fn names_each_missing_piece_until_ready() {
        let needs = Needs {
            utc_clock: true,
            origin: true,
            armable: true,
        };
        let mut f = Fleet::new(255, Duration::from_secs(3));
        assert_eq!(missing(f.get(3), &[], needs), vec![Missing::Heartbeat]);
        feed(&mut f, heartbeat(false));
        let m = missing(f.get(3), &[33, 2], needs);
        assert_eq!(
            m,
            vec![
                Missing::Streams(vec!["GLOBAL_POSITION_INT".into(), "SYSTEM_TIME".into()]),
                Missing::Position,
                Missing::UtcClock,
                Missing::Origin,
                Missing::Armable,
            ]
        );
        assert_eq!(
            describe(&[(3, m)]),
            "3: streams not flowing: GLOBAL_POSITION_INT, SYSTEM_TIME, no GPS position, \
             no UTC clock (SYSTEM_TIME), no EKF origin (GPS_GLOBAL_ORIGIN or HOME_POSITION), \
             not armable yet (pre-arm checks)"
        );
        feed(
            &mut f,
            Msg::GPS_RAW_INT(GPS_RAW_INT_DATA {
                fix_type: GpsFixType::GPS_FIX_TYPE_2D_FIX,
                ..Default::default()
            }),
        );
        assert!(missing(f.get(3), &[], needs).contains(&Missing::Fix3d));
        feed(
            &mut f,
            Msg::GPS_RAW_INT(GPS_RAW_INT_DATA {
                fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
                ..Default::default()
            }),
        );
        // Before the fix ArduPilot reports lat = lon = 0: not a position.
        feed(
            &mut f,
            Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA::default()),
        );
        assert!(missing(f.get(3), &[], needs).contains(&Missing::Position));
        feed(
            &mut f,
            Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                lat: 473_977_420,
                lon: 85_455_940,
                time_boot_ms: 1000,
                ..Default::default()
            }),
        );
        feed(
            &mut f,
            Msg::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: 1_700_000_000_000_000,
                time_boot_ms: 1000,
            }),
        );
        feed(
            &mut f,
            Msg::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                latitude: 473_977_420,
                longitude: 85_455_940,
                altitude: 488_000,
                ..Default::default()
            }),
        );
        feed(&mut f, sys_status(false));
        assert_eq!(missing(f.get(3), &[], needs), vec![Missing::Armable]);
        feed(&mut f, sys_status(true));
        assert_eq!(missing(f.get(3), &[], needs), vec![]);
        // An armed vehicle (already flying) need not be armable.
        feed(&mut f, sys_status(false));
        feed(&mut f, heartbeat(true));
        assert_eq!(missing(f.get(3), &[], needs), vec![]);
        // Without the needs, none of those are asked for.
        feed(&mut f, heartbeat(false));
        assert_eq!(missing(f.get(3), &[], Needs::default()), vec![]);
    }

    #[test]
    fn a_reboot_forgets_what_the_vehicle_said() {
        let mut f = Fleet::new(255, Duration::from_secs(3));
        feed(&mut f, heartbeat(false));
        for tb in [60_000, 200] {
            feed(
                &mut f,
                Msg::SYSTEM_TIME(SYSTEM_TIME_DATA {
                    time_unix_usec: 1_700_000_000_000_000,
                    time_boot_ms: tb,
                }),
            );
            if tb == 60_000 {
                feed(
                    &mut f,
                    Msg::HOME_POSITION(HOME_POSITION_DATA {
                        latitude: 1,
                        ..Default::default()
                    }),
                );
            }
        }
        let v = f.get(3).unwrap();
        assert_eq!(v.reboots, 1);
        assert!(v.home.is_none(), "home from before the reboot");
        assert!(v.utc.is_some(), "the SYSTEM_TIME after it counts");
    }
}
