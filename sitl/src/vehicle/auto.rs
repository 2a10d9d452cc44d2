//! Mission execution in AUTO: the mission server's events, the current
//! item, starting, reaching and advancing items, finishing the mission.

use super::*;

impl Vehicle {
    pub(super) fn on_mission_event(&mut self, ev: MissionEvent, now_us: u64) {
        match ev {
            MissionEvent::Replaced => {
                self.text(MavSeverity::MAV_SEVERITY_INFO, "Flight plan received");
                self.mission_started = false;
                self.mission_complete = false;
                self.last_item = 0;
                if self.mode == Mode::Auto && !self.mission.is_empty() {
                    self.current = self.current.clamp(1, self.mission.len() - 1);
                    self.mission_started = true;
                    self.start_item(now_us);
                } else {
                    self.current = if self.mission.is_empty() { 0 } else { 1 };
                }
            }
            MissionEvent::Cleared => {
                self.current = 0;
                self.mission_started = false;
                self.mission_complete = false;
                if self.mode == Mode::Auto {
                    self.hold_here();
                }
            }
            MissionEvent::SetCurrent(seq) => {
                self.set_current(seq, now_us);
            }
        }
    }

    pub(super) fn set_current(&mut self, seq: u16, now_us: u64) {
        self.current = seq.max(1).min(self.mission.len().saturating_sub(1));
        self.mission_complete = false;
        if self.mode == Mode::Auto {
            self.start_item(now_us);
        }
        self.emit(42, now_us);
    }

    pub(super) fn enter_auto(&mut self, now_us: u64) {
        if self.mission.is_empty() {
            return;
        }
        if self.current == 0 || self.current >= self.mission.len() {
            self.current = 1;
        }
        if self.mission_complete {
            self.current = 1;
            self.mission_complete = false;
        }
        if !self.armed {
            // Waits on the ground until armed (then starts from arm_disarm).
            self.nav = Nav::Idle;
            return;
        }
        self.mission_started = true;
        self.start_item(now_us);
    }

    pub(super) fn item_enu(&self, it: &MissionItem) -> [f64; 3] {
        let here = self.est_pos();
        let (e, n) = if it.x == 0 && it.y == 0 {
            (here[0], here[1])
        } else {
            let g = self.frame.to_enu(crate::geo::Geo {
                lat_deg: f64::from(it.x) * 1e-7,
                lon_deg: f64::from(it.y) * 1e-7,
                alt_m: 0.0,
            });
            (g[0], g[1])
        };
        let up = if is_absolute_alt(it.frame) {
            f64::from(it.z) - self.frame.origin().alt_m
        } else {
            f64::from(it.z) + self.home_enu_m[2]
        };
        [e, n, up]
    }

    /// Whether the vehicle should stop at item `seq` rather than fly through it.
    pub(super) fn stops_at(&self, seq: u16, it: &MissionItem) -> bool {
        if it.params[0] > 0.0 {
            return true;
        }
        let end = if self.last_item > 0 {
            self.last_item
        } else {
            self.mission.len() - 1
        };
        let next_nav = (seq + 1..=end).find_map(|s| self.mission.item(s).filter(|i| i.is_nav()));
        match next_nav {
            None => true,
            Some(n) => !matches!(n.command, MavCmd::MAV_CMD_NAV_WAYPOINT),
        }
    }

    pub(super) fn start_item(&mut self, now_us: u64) {
        // Do-commands run at once; loop so a run of them completes in one step.
        loop {
            let Some(it) = self.mission.item(self.current).copied() else {
                self.finish_mission();
                return;
            };
            self.phase = ItemPhase::Going;
            let here = self.est_pos();
            match it.command {
                MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                    if it.params[1] > 0.0 {
                        self.change_speed(f64::from(it.params[1]));
                    }
                    if !self.advance(now_us) {
                        return;
                    }
                }
                MavCmd::MAV_CMD_NAV_TAKEOFF => {
                    let alt = f64::from(it.z).max(here[2]);
                    self.nav = Nav::Takeoff {
                        xy: [here[0], here[1]],
                        alt_m: alt,
                    };
                    return;
                }
                MavCmd::MAV_CMD_NAV_DELAY => {
                    // ArduCopter's do_nav_delay leaves the waypoint controller
                    // on its last destination: a vehicle that came to (or
                    // held at) a point keeps holding that point, not wherever
                    // wind or lag had it when the delay began.
                    self.nav = match self.nav {
                        _ if self.landed => Nav::Idle,
                        Nav::Hold(t) => Nav::Hold(t),
                        Nav::Leg { to, .. } => Nav::Hold(to),
                        _ => Nav::Hold(here),
                    };
                    // As ArduPilot's do_nav_delay: param1 > 0 is a delay in
                    // seconds; otherwise param2..4 are the UTC hour, minute
                    // and second to wait for (-1 = any), computed once, here.
                    let delay_us = if it.params[0] > 0.0 {
                        (f64::from(it.params[0]) * 1e6) as u64
                    } else {
                        let [_, h, m, s] =
                            it.params.map(|p| if p.is_finite() { p as i32 } else { -1 });
                        ms_until_utc(self.utc_us(now_us) / 1000, h, m, s) * 1000
                    };
                    self.phase = ItemPhase::Holding {
                        until_us: now_us.saturating_add(delay_us),
                    };
                    return;
                }
                MavCmd::MAV_CMD_NAV_LAND => {
                    let mut to = self.item_enu(&it);
                    to[2] = here[2];
                    self.nav = Nav::Leg {
                        from: [here[0], here[1]],
                        to,
                        speed_mps: self.speed_mps,
                        stop: true,
                    };
                    return;
                }
                _ => {
                    // NAV_WAYPOINT and NAV_LOITER_TIME
                    let to = self.item_enu(&it);
                    let stop = it.command == MavCmd::MAV_CMD_NAV_LOITER_TIME
                        || self.stops_at(self.current, &it);
                    // Legs start from the previous target when flying through,
                    // so cross-track is measured against the planned line.
                    let from = match self.nav {
                        Nav::Leg {
                            to: prev,
                            stop: false,
                            ..
                        } => [prev[0], prev[1]],
                        _ => [here[0], here[1]],
                    };
                    self.nav = Nav::Leg {
                        from,
                        to,
                        speed_mps: self.speed_mps,
                        stop,
                    };
                    return;
                }
            }
        }
    }

    /// Reports the current item reached and moves on. False when the mission ended.
    pub(super) fn advance(&mut self, now_us: u64) -> bool {
        self.out.push(MavMessage::MISSION_ITEM_REACHED(
            MISSION_ITEM_REACHED_DATA { seq: self.current },
        ));
        let end = if self.last_item > 0 {
            self.last_item
        } else {
            self.mission.len() - 1
        };
        if self.current >= end {
            self.finish_mission();
            return false;
        }
        self.current += 1;
        self.emit(42, now_us);
        true
    }

    pub(super) fn finish_mission(&mut self) {
        self.mission_complete = true;
        match self.nav {
            // Stop at the last item itself, not where it was declared reached.
            Nav::Leg { to, .. } => self.nav = Nav::Hold(to),
            Nav::Land { .. } | Nav::Idle | Nav::Hold(_) => {}
            _ => self.hold_here(),
        }
    }

    /// Checks progress of the current item in AUTO.
    pub(super) fn update_auto(&mut self, now_us: u64) {
        if self.mode != Mode::Auto || !self.mission_started || self.mission_complete || !self.armed
        {
            return;
        }
        let Some(it) = self.mission.item(self.current).copied() else {
            return;
        };
        let pos = self.est_pos();
        match self.phase {
            ItemPhase::Holding { until_us } => {
                if now_us >= until_us && it.command != MavCmd::MAV_CMD_NAV_LAND {
                    if it.command == MavCmd::MAV_CMD_NAV_DELAY {
                        // NAV_DELAY reports reached when the delay ends.
                        if self.advance(now_us) {
                            self.start_item(now_us);
                        }
                    } else {
                        self.next_after_reached(now_us);
                    }
                }
            }
            ItemPhase::Going => match self.nav {
                Nav::Takeoff { alt_m, .. } if pos[2] >= alt_m - ALT_TOLERANCE_M => {
                    let more = self.advance(now_us);
                    if more {
                        self.start_item(now_us);
                    }
                }
                Nav::Leg { to, stop, .. } => {
                    let radius = if it.params[1] > 0.0 && it.command == MavCmd::MAV_CMD_NAV_WAYPOINT
                    {
                        f64::from(it.params[1])
                    } else {
                        self.tuning.radius
                    };
                    let d = norm2([to[0] - pos[0], to[1] - pos[1]]);
                    let dz = (to[2] - pos[2]).abs();
                    // A stopping item counts as reached once nearly stopped near it.
                    let speed = norm2([self.body.vel_enu_mps[0], self.body.vel_enu_mps[1]]);
                    let arrived = if self.p.simple_guidance {
                        d <= radius
                            && dz <= ALT_TOLERANCE_M.max(radius / 2.0)
                            && (!stop || speed < 1.0 || d < 0.3)
                    } else {
                        self.copter_leg_reached(now_us as f64 * 1e-6, stop, d, radius)
                    };
                    if arrived {
                        if it.command == MavCmd::MAV_CMD_NAV_LAND {
                            self.nav = Nav::Land { xy: [to[0], to[1]] };
                            return;
                        }
                        self.out.push(MavMessage::MISSION_ITEM_REACHED(
                            MISSION_ITEM_REACHED_DATA { seq: self.current },
                        ));
                        let hold_s = f64::from(it.params[0]).max(0.0);
                        if hold_s > 0.0 {
                            self.nav = Nav::Hold(to);
                            self.phase = ItemPhase::Holding {
                                until_us: now_us.saturating_add((hold_s * 1e6) as u64),
                            };
                        } else {
                            self.next_after_reached(now_us);
                        }
                    }
                }
                _ => {}
            },
        }
    }

    /// The current item was reported reached already; move to the next one.
    pub(super) fn next_after_reached(&mut self, now_us: u64) {
        let end = if self.last_item > 0 {
            self.last_item
        } else {
            self.mission.len() - 1
        };
        if self.current >= end {
            self.finish_mission();
            return;
        }
        self.current += 1;
        self.emit(42, now_us);
        self.start_item(now_us);
    }
}
