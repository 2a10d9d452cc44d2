//! The vehicle's telemetry: which streams go out when (see
//! [`crate::streams`]) and the messages themselves, filled as ArduCopter
//! fills them (LOCAL_POSITION_NED relative to the EKF origin and only once
//! it exists, GLOBAL_POSITION_INT with lat = lon = 0 before the fix,
//! SYS_STATUS bits from the boot state, EXTENDED_SYS_STATE landed state).

use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA, GPS_GLOBAL_ORIGIN_DATA,
    GPS_RAW_INT_DATA, GpsFixType, HEARTBEAT_DATA, HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA,
    MISSION_CURRENT_DATA, MavAutopilot, MavLandedState, MavMessage, MavModeFlag, MavState,
    MavSysStatusSensor, MavSysStatusSensorExtended, MavType, MavVtolState, MissionState,
    SYS_STATUS_DATA, SYSTEM_TIME_DATA, VFR_HUD_DATA,
};

use super::{Mode, Nav, Vehicle, norm2};

impl Vehicle {
    pub(super) fn streams_due(&mut self, now_us: u64) {
        for id in self.streams.due(now_us) {
            if let Some(m) = self.message_if_available(id, now_us) {
                self.out.push(m);
            }
        }
    }

    /// Sends `id` now if it can be sent.
    pub(super) fn emit(&mut self, id: u32, now_us: u64) {
        if let Some(m) = self.message_if_available(id, now_us) {
            self.out.push(m);
        }
    }

    /// The message `id`, or None while it cannot exist (no EKF origin for
    /// LOCAL_POSITION_NED and GPS_GLOBAL_ORIGIN, no home for HOME_POSITION).
    pub(super) fn message_if_available(&self, id: u32, now_us: u64) -> Option<MavMessage> {
        let ok = match id {
            32 | 49 => self.boot.origin,
            242 => self.home_set,
            _ => true,
        };
        ok.then(|| self.message(id, now_us))
    }

    pub(super) fn mission_state(&self) -> MissionState {
        if self.mission.is_empty() {
            MissionState::MISSION_STATE_NO_MISSION
        } else if self.mission_complete {
            MissionState::MISSION_STATE_COMPLETE
        } else if !self.mission_started {
            MissionState::MISSION_STATE_NOT_STARTED
        } else if self.mode == Mode::Auto {
            MissionState::MISSION_STATE_ACTIVE
        } else {
            MissionState::MISSION_STATE_PAUSED
        }
    }

    /// The heading the vehicle reports (radians clockwise from north): its
    /// course while moving, else north.
    pub(super) fn heading_rad(&self) -> f64 {
        let v = self.body.vel_enu_mps;
        if norm2([v[0], v[1]]) > 0.2 {
            v[0].atan2(v[1])
        } else {
            0.0
        }
    }

    fn landed_state(&self) -> MavLandedState {
        if self.landed {
            MavLandedState::MAV_LANDED_STATE_ON_GROUND
        } else {
            match self.nav {
                Nav::Takeoff { .. } => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
                Nav::Land { .. } => MavLandedState::MAV_LANDED_STATE_LANDING,
                _ => MavLandedState::MAV_LANDED_STATE_IN_AIR,
            }
        }
    }

    /// Builds the telemetry message with MAVLink id `id` (one of
    /// [`crate::streams::STREAM_IDS`]).
    pub fn message(&self, id: u32, now_us: u64) -> MavMessage {
        let time_boot_ms = (now_us / 1000) as u32;
        let est = self.est_pos();
        let v = self.body.vel_enu_mps;
        let g = self.frame.to_geo(est);
        let fix = self.boot.gps_fix;
        let (lat, lon) = if fix {
            (
                (g.lat_deg * 1e7).round() as i32,
                (g.lon_deg * 1e7).round() as i32,
            )
        } else {
            (0, 0) // as ArduPilot before the fix: never plan from such a sample
        };
        let course = v[0].atan2(v[1]); // radians clockwise from north
        let speed = norm2([v[0], v[1]]);
        let heading = self.heading_rad();
        let hdg_cdeg = ((heading.to_degrees().rem_euclid(360.0)) * 100.0).round() as u16 % 36000;
        match id {
            0 => {
                let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED;
                // ArduCopter sets the GUIDED flag while its horizontal
                // position controller runs.
                let position_mode = matches!(
                    self.mode,
                    Mode::Guided
                        | Mode::Auto
                        | Mode::Rtl
                        | Mode::Land
                        | Mode::Loiter
                        | Mode::Brake
                        | Mode::PosHold
                );
                if (position_mode && (self.armed || !self.landed)) || self.p.simple_guidance {
                    base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
                }
                if self.armed {
                    base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
                }
                let system_status = if self.armed {
                    MavState::MAV_STATE_ACTIVE
                } else if now_us < 2_000_000 && !self.boot.gps_fix {
                    MavState::MAV_STATE_BOOT
                } else {
                    MavState::MAV_STATE_STANDBY
                };
                MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: self.mode.custom(),
                    mavtype: MavType::MAV_TYPE_QUADROTOR,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                    base_mode: base,
                    system_status,
                    mavlink_version: 3,
                })
            }
            1 => {
                let (present, enabled, health) = self.boot.sys_status_bits(self.armed);
                let bits = MavSysStatusSensor::from_bits_truncate;
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: bits(present),
                    onboard_control_sensors_enabled: bits(enabled),
                    onboard_control_sensors_health: bits(health),
                    load: 200,
                    voltage_battery: 12_600,
                    current_battery: if self.armed { 1500 } else { 0 },
                    battery_remaining: 100,
                    onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
                    onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
                    onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
                    ..Default::default()
                })
            }
            2 => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: self.utc_us(now_us),
                time_boot_ms,
            }),
            24 => MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                time_usec: now_us,
                lat,
                lon,
                alt: if fix {
                    (g.alt_m * 1000.0).round() as i32
                } else {
                    0
                },
                eph: if fix { 80 } else { u16::MAX },
                epv: if fix { 120 } else { u16::MAX },
                vel: (speed * 100.0).round() as u16,
                cog: ((course.to_degrees().rem_euclid(360.0)) * 100.0).round() as u16 % 36000,
                fix_type: if fix {
                    GpsFixType::GPS_FIX_TYPE_3D_FIX
                } else {
                    GpsFixType::GPS_FIX_TYPE_NO_FIX
                },
                satellites_visible: if fix { 12 } else { 0 },
                ..Default::default()
            }),
            30 => MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms,
                roll: 0.0,
                pitch: 0.0,
                yaw: heading as f32,
                ..Default::default()
            }),
            32 => {
                let o = self.origin_enu_m;
                MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms,
                    x: (est[1] - o[1]) as f32,
                    y: (est[0] - o[0]) as f32,
                    z: -(est[2] - o[2]) as f32,
                    vx: v[1] as f32,
                    vy: v[0] as f32,
                    vz: -v[2] as f32,
                })
            }
            33 => MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms,
                lat,
                lon,
                alt: if fix {
                    (g.alt_m * 1000.0).round() as i32
                } else {
                    0
                },
                relative_alt: ((est[2] - self.home_enu_m[2]) * 1000.0).round() as i32,
                vx: (v[1] * 100.0).round() as i16,
                vy: (v[0] * 100.0).round() as i16,
                vz: (-v[2] * 100.0).round() as i16,
                hdg: hdg_cdeg,
            }),
            42 => MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
                seq: self.current,
                total: self.mission.len().saturating_sub(1),
                mission_state: self.mission_state(),
                mission_mode: u8::from(self.mode == Mode::Auto),
                ..Default::default()
            }),
            49 => {
                let o = self.frame.to_geo(self.origin_enu_m);
                MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude: (o.lat_deg * 1e7).round() as i32,
                    longitude: (o.lon_deg * 1e7).round() as i32,
                    altitude: (o.alt_m * 1000.0).round() as i32,
                    time_usec: now_us,
                })
            }
            74 => MavMessage::VFR_HUD(VFR_HUD_DATA {
                airspeed: speed as f32,
                groundspeed: speed as f32,
                alt: g.alt_m as f32,
                climb: v[2] as f32,
                heading: (hdg_cdeg / 100) as i16,
                throttle: if self.armed && !self.landed { 39 } else { 0 },
            }),
            245 => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: self.landed_state(),
            }),
            _ => {
                let h = self.frame.to_geo(self.home_enu_m);
                let o = self.origin_enu_m;
                let hm = self.home_enu_m;
                MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                    latitude: (h.lat_deg * 1e7).round() as i32,
                    longitude: (h.lon_deg * 1e7).round() as i32,
                    altitude: (h.alt_m * 1000.0).round() as i32,
                    x: (hm[1] - o[1]) as f32,
                    y: (hm[0] - o[0]) as f32,
                    z: -(hm[2] - o[2]) as f32,
                    q: [1.0, 0.0, 0.0, 0.0],
                    time_usec: now_us,
                    ..Default::default()
                })
            }
        }
    }
}
