//! The vehicle's mission store and the mission-protocol server, as ArduPilot
//! does it: upload (MISSION_COUNT -> MISSION_REQUEST_INT / MISSION_REQUEST ->
//! MISSION_ITEM_INT / MISSION_ITEM -> MISSION_ACK), download, clear, set current,
//! for the mission and, stored only (not enforced or flown), the fence and
//! rally point lists.
//!
//! An I/O-free state machine: messages and the simulation time go in, replies
//! come out in a caller-owned buffer. Depends only on the mavlink message types.
// The legacy float MISSION_ITEM / MISSION_REQUEST and the *_INT frames are
// deprecated in the XML but still spoken by ArduPilot and its ground stations.
#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::{
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA,
    MISSION_REQUEST_DATA, MISSION_REQUEST_INT_DATA, MavCmd, MavFrame, MavMessage, MavMissionResult,
    MavMissionType,
};

/// Re-request the expected item after this long without it (ArduPilot: 1 s).
pub const UPLOAD_RETRY_US: u64 = 1_000_000;
/// Abort an upload after this long without progress (ArduPilot: 8 s).
pub const UPLOAD_ABORT_US: u64 = 8_000_000;
/// Largest accepted mission (items including home).
pub const MAX_ITEMS: u16 = 724;

/// One stored mission item, in MISSION_ITEM_INT form (lat/lon degE7 for global frames).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionItem {
    pub command: MavCmd,
    pub frame: MavFrame,
    pub params: [f32; 4],
    pub x: i32,
    pub y: i32,
    pub z: f32,
    pub autocontinue: u8,
}

impl MissionItem {
    /// A NAV_WAYPOINT at a geodetic point, altitude relative to home.
    pub fn waypoint(lat_deg: f64, lon_deg: f64, rel_alt_m: f32) -> Self {
        MissionItem {
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            params: [0.0; 4],
            x: (lat_deg * 1e7).round() as i32,
            y: (lon_deg * 1e7).round() as i32,
            z: rel_alt_m,
            autocontinue: 1,
        }
    }

    /// A DO_CHANGE_SPEED item (ground speed).
    pub fn change_speed(speed_mps: f32) -> Self {
        MissionItem {
            command: MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            frame: MavFrame::MAV_FRAME_MISSION,
            params: [1.0, speed_mps, -1.0, 0.0],
            x: 0,
            y: 0,
            z: 0.0,
            autocontinue: 1,
        }
    }

    /// A NAV_LAND at a geodetic point (0, 0 = land where it is).
    pub fn land(lat_deg: f64, lon_deg: f64) -> Self {
        MissionItem {
            command: MavCmd::MAV_CMD_NAV_LAND,
            ..Self::waypoint(lat_deg, lon_deg, 0.0)
        }
    }

    pub fn is_nav(&self) -> bool {
        !matches!(self.command, MavCmd::MAV_CMD_DO_CHANGE_SPEED)
    }

    fn from_int(d: &MISSION_ITEM_INT_DATA) -> Self {
        MissionItem {
            command: d.command,
            frame: d.frame,
            params: [d.param1, d.param2, d.param3, d.param4],
            x: d.x,
            y: d.y,
            z: d.z,
            autocontinue: d.autocontinue,
        }
    }

    fn from_float(d: &MISSION_ITEM_DATA) -> Self {
        let scale = if is_global(d.frame) { 1e7 } else { 1.0 };
        MissionItem {
            command: d.command,
            frame: d.frame,
            params: [d.param1, d.param2, d.param3, d.param4],
            x: (f64::from(d.x) * scale).round() as i32,
            y: (f64::from(d.y) * scale).round() as i32,
            z: d.z,
            autocontinue: d.autocontinue,
        }
    }

    /// Why this item cannot be stored in a `mission_type` list, if it cannot.
    fn check_for(&self, mission_type: MavMissionType) -> Result<(), MavMissionResult> {
        use MavCmd::*;
        let allowed = match mission_type {
            MavMissionType::MAV_MISSION_TYPE_FENCE => matches!(
                self.command,
                MAV_CMD_NAV_FENCE_RETURN_POINT
                    | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                    | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
                    | MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
                    | MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
            ),
            MavMissionType::MAV_MISSION_TYPE_RALLY => self.command == MAV_CMD_NAV_RALLY_POINT,
            _ => return self.check(),
        };
        if !allowed {
            return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED);
        }
        if !is_global(self.frame) {
            return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME);
        }
        if self.x.unsigned_abs() > 900_000_000 {
            return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X);
        }
        if self.y.unsigned_abs() > 1_800_000_000 {
            return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y);
        }
        Ok(())
    }

    /// Why this item cannot be flown, if it cannot.
    fn check(&self) -> Result<(), MavMissionResult> {
        use MavCmd::*;
        match self.command {
            MAV_CMD_NAV_WAYPOINT
            | MAV_CMD_NAV_LOITER_TIME
            | MAV_CMD_NAV_LAND
            | MAV_CMD_NAV_TAKEOFF => {
                if !is_global(self.frame) {
                    return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME);
                }
                if self.x.unsigned_abs() > 900_000_000 {
                    return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X);
                }
                if self.y.unsigned_abs() > 1_800_000_000 {
                    return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y);
                }
                if !self.z.is_finite() {
                    return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM7);
                }
            }
            MAV_CMD_NAV_DELAY | MAV_CMD_DO_CHANGE_SPEED => {}
            _ => return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED),
        }
        // As ArduPilot's AP_Mission::sanity_check_params: NaN is allowed in
        // param4 (yaw) of a waypoint, landing or take-off, nowhere else.
        let nan_ok_param4 = matches!(
            self.command,
            MAV_CMD_NAV_WAYPOINT | MAV_CMD_NAV_LAND | MAV_CMD_NAV_TAKEOFF
        );
        let invalid = [
            MavMissionResult::MAV_MISSION_INVALID_PARAM1,
            MavMissionResult::MAV_MISSION_INVALID_PARAM2,
            MavMissionResult::MAV_MISSION_INVALID_PARAM3,
            MavMissionResult::MAV_MISSION_INVALID_PARAM4,
        ];
        for (i, (p, err)) in self.params.iter().zip(invalid).enumerate() {
            if p.is_nan() && !(i == 3 && nan_ok_param4) {
                return Err(err);
            }
        }
        if !self.params[0].is_finite() {
            return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM1);
        }
        Ok(())
    }

    /// The frame as ArduPilot reports it on download: the *_INT variants come
    /// back as their plain twins (seen on a real ArduCopter: 6 -> 3).
    fn readback_frame(&self) -> MavFrame {
        match self.frame {
            MavFrame::MAV_FRAME_GLOBAL_INT => MavFrame::MAV_FRAME_GLOBAL,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT => MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT,
            f => f,
        }
    }
}

/// Frames whose x, y are latitude and longitude.
pub fn is_global(frame: MavFrame) -> bool {
    use MavFrame::*;
    matches!(
        frame,
        MAV_FRAME_GLOBAL
            | MAV_FRAME_GLOBAL_INT
            | MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MAV_FRAME_GLOBAL_TERRAIN_ALT
            | MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
    )
}

/// Frames whose altitude is absolute (AMSL) rather than relative to home.
pub fn is_absolute_alt(frame: MavFrame) -> bool {
    matches!(
        frame,
        MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT
    )
}

/// A ground station's MAVLink address.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Peer {
    pub sysid: u8,
    pub compid: u8,
}

#[derive(Debug, Clone)]
struct Upload {
    from: Peer,
    mission_type: MavMissionType,
    count: u16,
    items: Vec<MissionItem>,
    last_progress_us: u64,
    last_request_us: u64,
}

/// What a handled message changed, for the autopilot to act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissionEvent {
    /// A complete upload replaced the mission.
    Replaced,
    /// MISSION_CLEAR_ALL (or a count-0 upload) emptied it.
    Cleared,
    /// MISSION_SET_CURRENT asked for this item.
    SetCurrent(u16),
}

/// The mission (item 0 = home) and the upload in progress.
#[derive(Debug, Clone)]
pub struct MissionServer {
    /// items[0] is the uploaded home placeholder; readback substitutes the real home.
    items: Vec<MissionItem>,
    /// The fence and rally lists (stored and read back only).
    fence: Vec<MissionItem>,
    rally: Vec<MissionItem>,
    upload: Option<Upload>,
    /// Request items with legacy MISSION_REQUEST (older firmware, and ArduCopter 4.8 as recorded).
    pub legacy_requests: bool,
}

fn ack(to: Peer, result: MavMissionResult, mission_type: MavMissionType) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: to.sysid,
        target_component: to.compid,
        mavtype: result,
        mission_type,
        opaque_id: 0,
    })
}

impl MissionServer {
    pub fn new(legacy_requests: bool) -> Self {
        MissionServer {
            items: Vec::new(),
            fence: Vec::new(),
            rally: Vec::new(),
            upload: None,
            legacy_requests,
        }
    }

    /// Number of items including home (0 when nothing was ever uploaded;
    /// downloads still report 1 then, the home item).
    pub fn len(&self) -> u16 {
        self.items.len() as u16
    }

    pub fn is_empty(&self) -> bool {
        self.items.len() <= 1
    }

    pub fn item(&self, seq: u16) -> Option<&MissionItem> {
        self.items.get(usize::from(seq))
    }

    /// Replaces the mission directly (configuration preload); item 0 is home.
    pub fn set_items(&mut self, items: Vec<MissionItem>) {
        self.items = items;
        self.upload = None;
    }

    pub fn uploading(&self) -> bool {
        self.upload.is_some()
    }

    /// The stored fence items.
    pub fn fence(&self) -> &[MissionItem] {
        &self.fence
    }

    /// The stored rally points.
    pub fn rally(&self) -> &[MissionItem] {
        &self.rally
    }

    fn store_mut(&mut self, t: MavMissionType) -> Option<&mut Vec<MissionItem>> {
        match t {
            MavMissionType::MAV_MISSION_TYPE_MISSION => Some(&mut self.items),
            MavMissionType::MAV_MISSION_TYPE_FENCE => Some(&mut self.fence),
            MavMissionType::MAV_MISSION_TYPE_RALLY => Some(&mut self.rally),
            _ => None,
        }
    }

    fn supported(t: MavMissionType) -> bool {
        matches!(
            t,
            MavMissionType::MAV_MISSION_TYPE_MISSION
                | MavMissionType::MAV_MISSION_TYPE_FENCE
                | MavMissionType::MAV_MISSION_TYPE_RALLY
        )
    }

    fn request(&self, to: Peer, seq: u16, mission_type: MavMissionType) -> MavMessage {
        if self.legacy_requests {
            MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
                seq,
                target_system: to.sysid,
                target_component: to.compid,
                mission_type,
            })
        } else {
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: to.sysid,
                target_component: to.compid,
                mission_type,
            })
        }
    }

    /// Handles one mission-protocol message addressed to this vehicle.
    /// `home` is the item reported as item 0. Returns what changed.
    pub fn handle(
        &mut self,
        from: Peer,
        msg: &MavMessage,
        now_us: u64,
        home: MissionItem,
        out: &mut Vec<MavMessage>,
    ) -> Option<MissionEvent> {
        const MISSION: MavMissionType = MavMissionType::MAV_MISSION_TYPE_MISSION;
        match msg {
            MavMessage::MISSION_COUNT(d) => {
                let mt = d.mission_type;
                if !Self::supported(mt) {
                    out.push(ack(from, MavMissionResult::MAV_MISSION_UNSUPPORTED, mt));
                    return None;
                }
                if let Some(up) = &self.upload
                    && up.from != from
                {
                    out.push(ack(from, MavMissionResult::MAV_MISSION_DENIED, mt));
                    return None;
                }
                if d.count == 0 {
                    self.upload = None;
                    if let Some(s) = self.store_mut(mt) {
                        s.clear();
                    }
                    out.push(ack(from, MavMissionResult::MAV_MISSION_ACCEPTED, mt));
                    return (mt == MISSION).then_some(MissionEvent::Cleared);
                }
                if d.count > MAX_ITEMS {
                    self.upload = None;
                    out.push(ack(from, MavMissionResult::MAV_MISSION_NO_SPACE, mt));
                    return None;
                }
                self.upload = Some(Upload {
                    from,
                    mission_type: mt,
                    count: d.count,
                    items: Vec::with_capacity(usize::from(d.count)),
                    last_progress_us: now_us,
                    last_request_us: now_us,
                });
                out.push(self.request(from, 0, mt));
                None
            }
            MavMessage::MISSION_ITEM_INT(d) => self.on_item(
                from,
                d.seq,
                d.mission_type,
                MissionItem::from_int(d),
                now_us,
                out,
            ),
            MavMessage::MISSION_ITEM(d) => self.on_item(
                from,
                d.seq,
                d.mission_type,
                MissionItem::from_float(d),
                now_us,
                out,
            ),
            MavMessage::MISSION_REQUEST_LIST(d) => {
                let mt = d.mission_type;
                let count = match mt {
                    MISSION => self.len().max(1),
                    MavMissionType::MAV_MISSION_TYPE_FENCE => self.fence.len() as u16,
                    MavMissionType::MAV_MISSION_TYPE_RALLY => self.rally.len() as u16,
                    _ => {
                        out.push(ack(from, MavMissionResult::MAV_MISSION_UNSUPPORTED, mt));
                        return None;
                    }
                };
                out.push(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count,
                    target_system: from.sysid,
                    target_component: from.compid,
                    mission_type: mt,
                    opaque_id: 0,
                }));
                None
            }
            MavMessage::MISSION_REQUEST_INT(d) => {
                self.on_download_request(from, d.seq, d.mission_type, true, home, out);
                None
            }
            MavMessage::MISSION_REQUEST(d) => {
                self.on_download_request(from, d.seq, d.mission_type, false, home, out);
                None
            }
            MavMessage::MISSION_CLEAR_ALL(d) => {
                let mt = d.mission_type;
                let all = mt == MavMissionType::MAV_MISSION_TYPE_ALL;
                if !all && !Self::supported(mt) {
                    out.push(ack(from, MavMissionResult::MAV_MISSION_UNSUPPORTED, mt));
                    return None;
                }
                self.upload = None;
                if all {
                    self.items.clear();
                    self.fence.clear();
                    self.rally.clear();
                } else if let Some(s) = self.store_mut(mt) {
                    s.clear();
                }
                out.push(ack(from, MavMissionResult::MAV_MISSION_ACCEPTED, mt));
                (all || mt == MISSION).then_some(MissionEvent::Cleared)
            }
            MavMessage::MISSION_SET_CURRENT(d) => {
                if d.seq < self.len() {
                    Some(MissionEvent::SetCurrent(d.seq))
                } else {
                    None
                }
            }
            _ => None,
        }
    }

    fn on_item(
        &mut self,
        from: Peer,
        seq: u16,
        mission_type: MavMissionType,
        item: MissionItem,
        now_us: u64,
        out: &mut Vec<MavMessage>,
    ) -> Option<MissionEvent> {
        let Some(up) = &mut self.upload else {
            // Not receiving: a stale or stray item (a ground station re-sending
            // the last item after its final ACK was lost). ArduPilot answers
            // MAV_MISSION_ERROR (GCS_MAVLINK::handle_mission_item when the
            // protocol is not receiving) and keeps its mission.
            out.push(ack(from, MavMissionResult::MAV_MISSION_ERROR, mission_type));
            return None;
        };
        if up.from != from {
            out.push(ack(
                from,
                MavMissionResult::MAV_MISSION_DENIED,
                mission_type,
            ));
            return None;
        }
        if mission_type != up.mission_type {
            let result = if Self::supported(mission_type) {
                MavMissionResult::MAV_MISSION_ERROR // not receiving that list
            } else {
                MavMissionResult::MAV_MISSION_UNSUPPORTED
            };
            out.push(ack(from, result, mission_type));
            return None;
        }
        let expected = up.items.len() as u16;
        if seq != expected {
            // Out of order (or a duplicate after a retry): say so, keep the upload.
            out.push(ack(
                from,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
                mission_type,
            ));
            return None;
        }
        if let Err(e) = item.check_for(mission_type) {
            self.upload = None;
            out.push(ack(from, e, mission_type));
            return None;
        }
        up.items.push(item);
        up.last_progress_us = now_us;
        up.last_request_us = now_us;
        if up.items.len() == usize::from(up.count) {
            let up = self.upload.take().expect("upload present");
            if let Some(s) = self.store_mut(mission_type) {
                *s = up.items;
            }
            out.push(ack(
                from,
                MavMissionResult::MAV_MISSION_ACCEPTED,
                mission_type,
            ));
            return (mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION)
                .then_some(MissionEvent::Replaced);
        }
        let next = up.items.len() as u16;
        out.push(self.request(from, next, mission_type));
        None
    }

    fn on_download_request(
        &self,
        from: Peer,
        seq: u16,
        mission_type: MavMissionType,
        int: bool,
        home: MissionItem,
        out: &mut Vec<MavMessage>,
    ) {
        if !Self::supported(mission_type) {
            out.push(ack(
                from,
                MavMissionResult::MAV_MISSION_UNSUPPORTED,
                mission_type,
            ));
            return;
        }
        if self.upload.as_ref().is_some_and(|u| u.from == from) {
            // A MISSION_REQUEST from the uploader is our own kind of message
            // echoed; never treat it as a download while receiving from it.
            return;
        }
        let list = match mission_type {
            MavMissionType::MAV_MISSION_TYPE_FENCE => &self.fence,
            MavMissionType::MAV_MISSION_TYPE_RALLY => &self.rally,
            _ => &self.items,
        };
        let item = if seq == 0 && mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION {
            home
        } else {
            match list.get(usize::from(seq)) {
                Some(i) => *i,
                None => {
                    out.push(ack(
                        from,
                        MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
                        mission_type,
                    ));
                    return;
                }
            }
        };
        let frame = item.readback_frame();
        let current = 0;
        out.push(if int {
            MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                param1: item.params[0],
                param2: item.params[1],
                param3: item.params[2],
                param4: item.params[3],
                x: item.x,
                y: item.y,
                z: item.z,
                seq,
                command: item.command,
                target_system: from.sysid,
                target_component: from.compid,
                frame,
                current,
                autocontinue: item.autocontinue,
                mission_type,
            })
        } else {
            let scale = if is_global(frame) { 1e-7 } else { 1.0 };
            MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
                param1: item.params[0],
                param2: item.params[1],
                param3: item.params[2],
                param4: item.params[3],
                x: (f64::from(item.x) * scale) as f32,
                y: (f64::from(item.y) * scale) as f32,
                z: item.z,
                seq,
                command: item.command,
                target_system: from.sysid,
                target_component: from.compid,
                frame,
                current,
                autocontinue: item.autocontinue,
                mission_type,
            })
        });
    }

    /// Drives the vehicle side of the upload retries: re-request after
    /// [`UPLOAD_RETRY_US`], give up with OPERATION_CANCELLED after [`UPLOAD_ABORT_US`].
    pub fn tick(&mut self, now_us: u64, out: &mut Vec<MavMessage>) {
        let Some(up) = &mut self.upload else { return };
        if now_us.saturating_sub(up.last_progress_us) >= UPLOAD_ABORT_US {
            let (from, mt) = (up.from, up.mission_type);
            self.upload = None;
            out.push(ack(
                from,
                MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
                mt,
            ));
        } else if now_us.saturating_sub(up.last_request_us) >= UPLOAD_RETRY_US {
            up.last_request_us = now_us;
            let (from, next, mt) = (up.from, up.items.len() as u16, up.mission_type);
            out.push(self.request(from, next, mt));
        }
    }
}

#[cfg(test)]
mod tests;
