//! Commands in: COMMAND_LONG/INT, arming, mode changes, parameters and
//! guided setpoints, answered as ArduCopter answers them.

use super::*;

impl Vehicle {
    pub(super) fn send_param(&mut self, i: usize) {
        let Some(d) = Params::def(i) else { return };
        self.out.push(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.params.value(i),
            param_count: self.params.len() as u16,
            param_index: i as u16,
            param_id: d.name.into(),
            param_type: d.ty,
        }));
    }

    /// PARAM_SET: stores the value for this run, applies it to the model
    /// where it means something, and answers with PARAM_VALUE (an unknown
    /// name is not answered, as ArduPilot does).
    pub(super) fn set_param(&mut self, name: &str, v: f32) {
        let Some(changed) = self.params.set(name, v) else {
            return;
        };
        self.tuning = Tuning::from_params(&self.params);
        let g = |n: &str| self.params.get_f64(n);
        match Params::def(changed[0]).map(|d| d.name).unwrap_or("") {
            "WP_SPD" | "WPNAV_SPEED" => {
                let w = g("WP_SPD");
                if w > 0.0 {
                    self.change_speed(w);
                }
            }
            "LAND_SPD_MS" | "LAND_SPEED" => {
                let w = g("LAND_SPD_MS");
                if w > 0.0 {
                    self.p.limits.land_speed_mps = w;
                }
            }
            "DISARM_DELAY" => self.p.disarm_delay_s = g("DISARM_DELAY").max(0.0),
            "SIM_WIND_SPD" => self.p.wind.speed_mps = g("SIM_WIND_SPD").max(0.0),
            "SIM_WIND_DIR" => self.p.wind.from_deg = g("SIM_WIND_DIR"),
            "SIM_WIND_TURB" => {
                self.p.wind.gust_mps = g("SIM_WIND_TURB").max(0.0);
                if self.p.wind.gust_tau_s <= 0.0 {
                    self.p.wind.gust_tau_s = 2.0;
                }
            }
            "SIM_GPS1_NOISE" => {
                self.p.gps_noise.sigma_m = g("SIM_GPS1_NOISE").max(0.0);
                if self.p.gps_noise.tau_s <= 0.0 {
                    self.p.gps_noise.tau_s = 5.0;
                }
            }
            _ => {} // stored; read by the model through `tuning` or not at all
        }
        for i in changed {
            self.send_param(i);
        }
    }

    pub(super) fn ack(&mut self, to: Peer, command: MavCmd, result: MavResult) {
        self.out.push(Self::ack_msg(to, command, result));
    }

    pub(super) fn ack_msg(to: Peer, command: MavCmd, result: MavResult) -> MavMessage {
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            progress: 0,
            result_param2: 0,
            target_system: to.sysid,
            target_component: to.compid,
        })
    }

    pub(super) fn command(&mut self, from: Peer, cmd: MavCmd, p: [f32; 7], now_us: u64) {
        use MavCmd::*;
        // The ack goes out before anything the command causes (mode reports,
        // MISSION_ITEM_REACHED of do-items, ...), as a client waits for it first.
        let mark = self.out.len();
        let mut after = Vec::new();
        let result = match cmd {
            MAV_CMD_COMPONENT_ARM_DISARM => {
                self.arm_disarm(p[0] > 0.5, (p[1] - 21196.0).abs() < 0.5, now_us)
            }
            MAV_CMD_NAV_TAKEOFF => {
                if self.mode != Mode::Guided || !self.armed || !self.landed {
                    MavResult::MAV_RESULT_FAILED
                } else if !self.boot.ekf_gps {
                    // As ArduCopter: refused, and the idle vehicle disarms.
                    self.disarm();
                    MavResult::MAV_RESULT_FAILED
                } else if !(p[6].is_finite() && p[6] > 0.0) {
                    MavResult::MAV_RESULT_DENIED
                } else {
                    let pos = self.est_pos();
                    self.nav = Nav::Takeoff {
                        xy: [pos[0], pos[1]],
                        alt_m: f64::from(p[6]),
                    };
                    MavResult::MAV_RESULT_ACCEPTED
                }
            }
            MAV_CMD_DO_SET_MODE => {
                if (p[0] as u32) & 1 == 1 {
                    self.try_set_mode(p[1] as u32, now_us)
                } else {
                    MavResult::MAV_RESULT_UNSUPPORTED
                }
            }
            MAV_CMD_MISSION_START => {
                if self.mission.is_empty() || !self.boot.origin {
                    MavResult::MAV_RESULT_FAILED
                } else if self.mission_state() == MissionState::MISSION_STATE_ACTIVE {
                    // As ArduCopter: a repeated MISSION_START (a ground station
                    // re-sending after a lost ACK) switches to AUTO, which it
                    // already is, and starts the mission only if it is not
                    // already running: the running mission goes on untouched.
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    let n = self.mission.len();
                    let first = (p[0] as u16).clamp(1, n - 1);
                    let last = if p[1] as u16 >= first {
                        (p[1] as u16).min(n - 1)
                    } else {
                        0
                    };
                    self.current = first;
                    self.last_item = last;
                    self.mission_complete = false;
                    self.mission_started = false;
                    self.mode = Mode::Auto;
                    self.enter_auto(now_us);
                    MavResult::MAV_RESULT_ACCEPTED
                }
            }
            MAV_CMD_DO_CHANGE_SPEED => {
                if p[1] > 0.0 && p[1].is_finite() {
                    self.change_speed(f64::from(p[1]));
                    MavResult::MAV_RESULT_ACCEPTED
                } else if p[1] == -1.0 {
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_DENIED
                }
            }
            MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                if !Streams::known(id) {
                    MavResult::MAV_RESULT_DENIED
                } else {
                    let us = if p[1] < 0.0 {
                        0
                    } else if p[1] == 0.0 {
                        self.streams.default_us(id).unwrap_or(0)
                    } else {
                        p[1] as u64
                    };
                    self.streams.set(id, us, now_us);
                    MavResult::MAV_RESULT_ACCEPTED
                }
            }
            MAV_CMD_GET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                let interval_us = match self.streams.interval_us(id) {
                    Some(0) => -1,
                    Some(us) => us as i32,
                    None => 0,
                };
                after.push(MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                    interval_us,
                    message_id: id as u16,
                }));
                MavResult::MAV_RESULT_ACCEPTED
            }
            MAV_CMD_REQUEST_MESSAGE => {
                let id = p[0] as u32;
                if id == 148 {
                    after.push(self.autopilot_version());
                    MavResult::MAV_RESULT_ACCEPTED
                } else if Streams::known(id) {
                    match self.message_if_available(id, now_us) {
                        Some(m) => {
                            after.push(m);
                            MavResult::MAV_RESULT_ACCEPTED
                        }
                        None => MavResult::MAV_RESULT_FAILED,
                    }
                } else {
                    MavResult::MAV_RESULT_DENIED
                }
            }
            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                after.push(self.autopilot_version());
                MavResult::MAV_RESULT_ACCEPTED
            }
            MAV_CMD_GET_HOME_POSITION => {
                if self.home_set {
                    after.push(self.message(242, now_us));
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_FAILED
                }
            }
            MAV_CMD_DO_SET_MISSION_CURRENT => {
                let seq = p[0] as u16;
                if p[0] >= 0.0 && seq < self.mission.len() {
                    self.set_current(seq, now_us);
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_DENIED
                }
            }
            MAV_CMD_NAV_LAND => self.try_set_mode(Mode::Land.custom(), now_us),
            MAV_CMD_NAV_RETURN_TO_LAUNCH => self.try_set_mode(Mode::Rtl.custom(), now_us),
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        let ack = Self::ack_msg(from, cmd, result);
        self.out.insert(mark, ack);
        self.out.append(&mut after);
    }

    pub(super) fn autopilot_version(&self) -> MavMessage {
        MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
            capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION,
            uid: u64::from(self.p.sysid),
            // 4.8.0-dev, encoded as ArduPilot does (major, minor, patch, type 0 = dev).
            flight_sw_version: (4 << 24) | (8 << 16),
            ..Default::default()
        })
    }

    pub(super) fn arm_disarm(&mut self, arm: bool, force: bool, now_us: u64) -> MavResult {
        if arm {
            if self.armed {
                return MavResult::MAV_RESULT_ACCEPTED;
            }
            if !force && let Some(why) = self.boot.arm_refusal(self.mode.needs_position()) {
                self.text(MavSeverity::MAV_SEVERITY_CRITICAL, why);
                return MavResult::MAV_RESULT_FAILED;
            }
            if matches!(self.mode, Mode::Land | Mode::Rtl) && !force {
                self.text(MavSeverity::MAV_SEVERITY_CRITICAL, "Arm: Mode not armable");
                return MavResult::MAV_RESULT_FAILED;
            }
            self.armed = true;
            self.landed_armed_since_us = Some(now_us);
            // ArduPilot resets home to where it arms.
            let pos = self.est_pos();
            self.home_enu_m = [pos[0], pos[1], 0.0];
            self.home_set = true;
            self.text(MavSeverity::MAV_SEVERITY_INFO, "Arming motors");
            self.emit(242, now_us);
            if self.mode == Mode::Auto {
                self.enter_auto(now_us);
            }
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            if !self.armed {
                return MavResult::MAV_RESULT_ACCEPTED;
            }
            if !self.landed && !force {
                return MavResult::MAV_RESULT_FAILED;
            }
            self.disarm();
            MavResult::MAV_RESULT_ACCEPTED
        }
    }

    pub(super) fn disarm(&mut self) {
        self.armed = false;
        self.landed_armed_since_us = None;
        self.nav = Nav::Idle;
        self.text(MavSeverity::MAV_SEVERITY_INFO, "Disarming motors");
    }

    pub(super) fn try_set_mode(&mut self, custom: u32, now_us: u64) -> MavResult {
        let Some(mode) = Mode::from_custom(custom) else {
            return MavResult::MAV_RESULT_FAILED;
        };
        // ArduCopter's position_ok(): disarmed, the EKF's predicted position
        // (there from the origin on) will do; armed, it needs an absolute
        // one (the EKF using GPS). So on the reference binary an arm in
        // STABILIZE followed by GUIDED is refused until "EKF3 IMU0 is using
        // GPS", and the vehicle stays armed in STABILIZE (as MAVSDK's
        // arm-then-takeoff shows).
        let position_ok = self.boot.origin && (!self.armed || self.boot.ekf_gps);
        if mode.needs_position() && !position_ok {
            let text = format!(
                "Mode change to {} failed: requires position",
                mode.display_name()
            );
            self.text(MavSeverity::MAV_SEVERITY_WARNING, &text);
            return MavResult::MAV_RESULT_FAILED;
        }
        if mode == Mode::Auto && self.mission.is_empty() {
            self.text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mode change failed: no mission",
            );
            return MavResult::MAV_RESULT_FAILED;
        }
        self.set_mode(mode, now_us);
        MavResult::MAV_RESULT_ACCEPTED
    }

    pub(super) fn set_mode(&mut self, mode: Mode, now_us: u64) {
        let was = self.mode;
        self.mode = mode;
        if mode == was && mode == Mode::Auto {
            return;
        }
        match mode {
            Mode::Auto => self.enter_auto(now_us),
            Mode::Land => {
                if !self.landed {
                    let p = self.est_pos();
                    self.nav = Nav::Land { xy: [p[0], p[1]] };
                }
            }
            Mode::Rtl => {
                if !self.landed {
                    self.nav = Nav::RtlClimb {
                        alt_m: self.body.pos_enu_m[2].max(self.tuning.rtl_alt),
                    };
                }
            }
            Mode::Brake | Mode::Loiter | Mode::PosHold
                if !self.p.simple_guidance && !self.landed =>
            {
                // BRAKE brakes at once; LOITER / POSHOLD after
                // LOIT_BRK_DELAY without pilot input, as ArduCopter.
                let (decel_mps2, delay_s) = if mode == Mode::Brake {
                    (copter::BRAKE_DECEL_MPS2, 0.0)
                } else {
                    (self.tuning.loit_brk_acc, self.tuning.loit_brk_delay)
                };
                self.nav = Nav::Stop {
                    decel_mps2,
                    coast_until_us: now_us.saturating_add((delay_s * 1e6) as u64),
                };
            }
            _ => self.hold_here(),
        }
    }

    pub(super) fn hold_here(&mut self) {
        self.nav = if self.landed {
            Nav::Idle
        } else {
            Nav::Hold(self.est_pos())
        };
    }

    pub(super) fn change_speed(&mut self, speed_mps: f64) {
        self.speed_mps = speed_mps.min(self.p.limits.max_speed_mps);
        if let Nav::Leg { speed_mps, .. } = &mut self.nav {
            *speed_mps = self.speed_mps;
        }
    }

    pub(super) fn guided_target(
        &mut self,
        mask: PositionTargetTypemask,
        pos: [f64; 3],
        vel: [f64; 3],
        acc: [f64; 3],
        now_us: u64,
    ) {
        if self.mode != Mode::Guided || self.landed || !self.armed {
            return; // ArduPilot ignores setpoints outside GUIDED or on the ground
        }
        let bits = mask.bits();
        let pos_used = bits & 0b111 != 0b111;
        let vel_used = bits & 0b111000 != 0b111000;
        let acc_used = bits & 0b111000000 != 0b111000000;
        let finite = |v: &[f64; 3]| v.iter().all(|x| x.is_finite());
        if self.p.simple_guidance {
            if pos_used && finite(&pos) {
                let here = self.est_pos();
                self.nav = Nav::Leg {
                    from: [here[0], here[1]],
                    to: pos,
                    speed_mps: self.speed_mps,
                    stop: true,
                };
            } else if vel_used && finite(&vel) {
                self.nav = Nav::Velocity {
                    vel,
                    acc: [0.0; 2],
                    until_us: now_us.saturating_add(VELOCITY_TIMEOUT_US),
                };
            }
            return;
        }
        // As ArduCopter's GUIDED: position with velocity (and acceleration)
        // is a moving target; position alone a point to fly to; velocity
        // (and acceleration) alone a velocity to hold for GUID_TIMEOUT.
        let vel = if vel_used && finite(&vel) {
            vel
        } else {
            [0.0; 3]
        };
        let acc = if acc_used && finite(&acc) {
            acc
        } else {
            [0.0; 3]
        };
        if pos_used && finite(&pos) {
            if vel_used || acc_used {
                self.nav = Nav::GuidedPva {
                    cmd: Kin2 {
                        pos: [pos[0], pos[1]],
                        vel: [vel[0], vel[1]],
                        acc: [acc[0], acc[1]],
                    },
                    z: pos[2],
                    vz: vel[2],
                    updated_us: now_us,
                };
            } else {
                self.nav = Nav::GuidedPos { pos };
            }
        } else if vel_used || acc_used {
            self.nav = Nav::Velocity {
                vel,
                acc: [acc[0], acc[1]],
                until_us: now_us.saturating_add(self.tuning.guid_timeout_us),
            };
        }
    }
}
