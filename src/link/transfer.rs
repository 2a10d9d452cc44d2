//! What the mission upload and download state machines share: the ids of
//! both ends, progress, typed results and errors (one per MAV_MISSION_RESULT),
//! conversion between the neutral [`MissionItem`] and MISSION_ITEM_INT, and
//! ArduPilot's "item 0 is home" rule.
//!
//! I/O-free; depends on `mavlink`, [`crate::mission`] and `num-traits`.

// The legacy MISSION_REQUEST / MISSION_ITEM are deprecated in MAVLink but
// still sent by ArduPilot, so they are handled on purpose.
#![allow(deprecated)]

use std::time::Duration;

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA, MavAutopilot, MavCmd, MavFrame, MavMissionResult,
    MavMissionType,
};
use num_traits::FromPrimitive;

use crate::exit::{self, Coded};
use crate::mission::{CMD_NAV_WAYPOINT, FRAME_GLOBAL, GeoPoint, MissionItem};

use super::frame::Msg;

/// A MAVLink system/component pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Ids {
    pub system_id: u8,
    pub component_id: u8,
}

impl Ids {
    pub const fn new(system_id: u8, component_id: u8) -> Self {
        Self {
            system_id,
            component_id,
        }
    }

    /// Whether a frame with this header was sent by these ids.
    pub fn sent(&self, header: &MavHeader) -> bool {
        header.system_id == u32::from(self.system_id) && header.component_id == self.component_id
    }

    /// Whether a message addressed to (`sys`, `comp`) is meant for us
    /// (0 is broadcast).
    pub fn addressed_by(&self, sys: u8, comp: u8) -> bool {
        (sys == self.system_id || sys == 0) && (comp == self.component_id || comp == 0)
    }
}

/// Transfer progress: items handed over so far out of the total.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Progress {
    pub done: usize,
    pub total: usize,
}

/// What a finished transfer took.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TransferStats {
    pub elapsed: Duration,
    /// Requests sent again on our timeout, over every attempt.
    pub resends: u32,
    /// Whole-transfer attempts (a download restarts after an item timeout).
    pub attempts: u32,
    /// The measured round trip, request to answer.
    pub srtt: Option<Duration>,
}

/// A vehicle's refusal, one variant per MAV_MISSION_RESULT other than
/// ACCEPTED.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
pub enum MissionNack {
    #[error("generic error (MAV_MISSION_ERROR)")]
    Error,
    #[error("coordinate frame not supported (MAV_MISSION_UNSUPPORTED_FRAME)")]
    UnsupportedFrame,
    #[error("command not supported (MAV_MISSION_UNSUPPORTED)")]
    Unsupported,
    // ArduCopter answers NO_SPACE for a while after boot, before its
    // mission storage is up (seen on the real SITL binary): say so, since
    // the usual remedy then is to wait, not to shorten the mission.
    #[error(
        "mission does not fit in the vehicle's storage (MAV_MISSION_NO_SPACE; \
         a vehicle that has just booted may answer this until its mission storage is ready: \
         try again in a few seconds)"
    )]
    NoSpace,
    #[error("a parameter is invalid (MAV_MISSION_INVALID)")]
    Invalid,
    #[error("param{0} is invalid (MAV_MISSION_INVALID_PARAM{0})")]
    InvalidParam(u8),
    #[error("item received out of sequence (MAV_MISSION_INVALID_SEQUENCE)")]
    InvalidSequence,
    #[error("not accepting missions now (MAV_MISSION_DENIED)")]
    Denied,
    #[error("the vehicle cancelled the transfer (MAV_MISSION_OPERATION_CANCELLED)")]
    OperationCancelled,
}

impl MissionNack {
    /// `None` for MAV_MISSION_ACCEPTED.
    pub fn from_result(r: MavMissionResult) -> Option<Self> {
        use MavMissionResult::*;
        Some(match r {
            MAV_MISSION_ACCEPTED => return None,
            MAV_MISSION_ERROR => Self::Error,
            MAV_MISSION_UNSUPPORTED_FRAME => Self::UnsupportedFrame,
            MAV_MISSION_UNSUPPORTED => Self::Unsupported,
            MAV_MISSION_NO_SPACE => Self::NoSpace,
            MAV_MISSION_INVALID => Self::Invalid,
            MAV_MISSION_INVALID_PARAM1 => Self::InvalidParam(1),
            MAV_MISSION_INVALID_PARAM2 => Self::InvalidParam(2),
            MAV_MISSION_INVALID_PARAM3 => Self::InvalidParam(3),
            MAV_MISSION_INVALID_PARAM4 => Self::InvalidParam(4),
            MAV_MISSION_INVALID_PARAM5_X => Self::InvalidParam(5),
            MAV_MISSION_INVALID_PARAM6_Y => Self::InvalidParam(6),
            MAV_MISSION_INVALID_PARAM7 => Self::InvalidParam(7),
            MAV_MISSION_INVALID_SEQUENCE => Self::InvalidSequence,
            MAV_MISSION_DENIED => Self::Denied,
            MAV_MISSION_OPERATION_CANCELLED => Self::OperationCancelled,
        })
    }
}

/// A mission transfer that did not succeed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MissionError {
    #[error(
        "vehicle {system_id} refused the mission: {nack}{}",
        partial_note(*.may_hold_partial)
    )]
    Rejected {
        system_id: u8,
        nack: MissionNack,
        may_hold_partial: bool,
    },
    /// `retries` re-sends went unanswered over `silent_s` seconds, the
    /// give-up window (the settings' retries + 1 times `timeout_s`).
    #[error(
        "vehicle {system_id} stopped answering during {phase} (nothing for {silent_s:.2} s, {retries} re-sends){}",
        timeout_note(phase, *.may_hold_partial)
    )]
    Timeout {
        system_id: u8,
        phase: &'static str,
        retries: u32,
        timeout_s: f64,
        may_hold_partial: bool,
        silent_s: f64,
    },
    /// Every item went out, then the vehicle answered `nack` instead of
    /// ACCEPTED: it may hold the whole mission (its ACCEPTED lost, a later
    /// item answered as stray) or not; only a download tells.
    #[error(
        "vehicle {system_id} answered {nack} after receiving every item, without accepting the mission: its MISSION_ACK may have been lost{}",
        partial_note(true)
    )]
    Unconfirmed { system_id: u8, nack: MissionNack },
    #[error("mission transfer with vehicle {system_id} cancelled{}", partial_note(*.may_hold_partial))]
    Cancelled {
        system_id: u8,
        may_hold_partial: bool,
    },
    /// `number` as [`crate::mission::item_label`] numbers items (from 1,
    /// home not counted); [`to_wire`] gives the sequence number and the
    /// hub renumbers.
    #[error("{} has {detail}", crate::mission::item_label(*.number))]
    BadItem { number: usize, detail: String },
    #[error("vehicle {system_id} holds a different mission than uploaded: {detail}")]
    VerifyMismatch { system_id: u8, detail: String },
    /// `signing` says what signing dropped (empty when nothing was).
    #[error("vehicle {system_id} is not known on any endpoint (no HEARTBEAT seen){signing}")]
    UnknownVehicle { system_id: u8, signing: String },
    #[error("the link closed during the transfer with vehicle {system_id}")]
    LinkClosed { system_id: u8 },
    /// The upload was ACCEPTED, but reading the mission back (`verify`)
    /// failed on the link every time: the vehicle holds the new mission,
    /// unverified.
    #[error(
        "vehicle {system_id} accepted the mission (MISSION_ACK ACCEPTED), but reading it back to verify it failed {attempts} times: {detail}; the vehicle holds the uploaded mission, unverified"
    )]
    Readback {
        system_id: u8,
        attempts: u32,
        detail: String,
    },
}

/// Phases of a download start with this (a download changes nothing on the
/// vehicle, so its failures never speak of a previous mission).
pub const DOWNLOAD_PHASE: &str = "the download's";

fn timeout_note(phase: &str, partial: bool) -> &'static str {
    if phase.starts_with(DOWNLOAD_PHASE) {
        "; a download leaves the vehicle's mission as it was"
    } else {
        partial_note(partial)
    }
}

fn partial_note(partial: bool) -> &'static str {
    if partial {
        "; the vehicle may now hold a partial mission"
    } else {
        "; the vehicle's previous mission is unchanged"
    }
}

impl MissionError {
    /// Whether the vehicle may hold an incomplete mission after this error.
    pub fn may_hold_partial(&self) -> bool {
        match self {
            Self::Rejected {
                may_hold_partial, ..
            }
            | Self::Timeout {
                may_hold_partial, ..
            }
            | Self::Cancelled {
                may_hold_partial, ..
            } => *may_hold_partial,
            Self::VerifyMismatch { .. } | Self::Unconfirmed { .. } => true,
            _ => false,
        }
    }
}

impl Coded for MissionError {
    fn exit_code(&self) -> u8 {
        match self {
            // The vehicle's own give-up (its transfer timeout) and
            // ArduPilot's answer to an item once it stopped receiving: the
            // link lost the transfer, the vehicle did not refuse it.
            Self::Rejected {
                nack: MissionNack::OperationCancelled | MissionNack::Error,
                ..
            } => exit::LINK,
            Self::Rejected { .. } | Self::VerifyMismatch { .. } => exit::REJECTED,
            Self::Readback { .. } => exit::LINK,
            Self::Timeout { .. }
            | Self::Unconfirmed { .. }
            | Self::UnknownVehicle { .. }
            | Self::LinkClosed { .. } => exit::LINK,
            Self::BadItem { .. } => exit::BAD_INPUT,
            Self::Cancelled { .. } => exit::FAILURE,
        }
    }
}

/// The shortest re-send timeout: below a few milliseconds a loaded machine's
/// scheduling delay is mistaken for loss and every item goes out twice.
pub const MIN_TIMEOUT: Duration = Duration::from_millis(20);

/// Round-trip estimate of one transfer, for re-send timeouts that follow
/// the link instead of fixed seconds (RFC 6298's smoothed round trip plus
/// four deviations, times 1 + the consecutive timeouts). A sample is taken
/// only from a message sent once (Karn: the answer to a re-sent message
/// cannot tell which copy it answers). Until the first sample, and always
/// when `adaptive` is off, the timeout is the configured one.
#[derive(Debug, Clone)]
pub struct RttEstimator {
    adaptive: bool,
    srtt: Option<Duration>,
    rttvar: Duration,
}

impl RttEstimator {
    pub fn new(adaptive: bool) -> Self {
        Self {
            adaptive,
            srtt: None,
            rttvar: Duration::ZERO,
        }
    }

    pub fn sample(&mut self, rtt: Duration) {
        self.srtt = Some(match self.srtt {
            None => {
                self.rttvar = rtt / 2;
                rtt
            }
            Some(srtt) => {
                let dev = srtt.abs_diff(rtt);
                self.rttvar = (self.rttvar * 3 + dev) / 4;
                (srtt * 7 + rtt) / 8
            }
        });
    }

    /// The smoothed round trip, once measured.
    pub fn srtt(&self) -> Option<Duration> {
        self.srtt
    }

    /// The timeout after `consecutive` timeouts without an answer, at
    /// most `configured` (the fixed timeout of the settings).
    pub fn timeout(&self, configured: Duration, consecutive: u32) -> Duration {
        match self.srtt {
            Some(srtt) if self.adaptive => {
                let base = (srtt + self.rttvar * 4).max(MIN_TIMEOUT);
                // Linear, not RFC 6298's doubling: loss here is random,
                // not congestion, and at 30 % each way a message exchange
                // fails half the time; doubling on each failure would wait
                // longer per exchange, on average, the more it re-sends.
                base.saturating_mul(consecutive.saturating_add(1))
                    .min(configured)
            }
            _ => configured,
        }
    }
}

/// Builds the MISSION_ITEM_INT for item `seq`; an error's `number` is
/// `seq`, the sequence number (see [`MissionError::BadItem`]).
pub fn to_wire(
    item: &MissionItem,
    seq: u16,
    target: Ids,
    mission_type: MavMissionType,
) -> Result<MISSION_ITEM_INT_DATA, MissionError> {
    let number = usize::from(seq);
    let command = MavCmd::from_u16(item.command).ok_or_else(|| MissionError::BadItem {
        number,
        detail: format!("command {} unknown to the MAVLink dialect", item.command),
    })?;
    let frame = MavFrame::from_u8(item.frame).ok_or_else(|| MissionError::BadItem {
        number,
        detail: format!("frame {} unknown to the MAVLink dialect", item.frame),
    })?;
    Ok(MISSION_ITEM_INT_DATA {
        param1: item.params[0],
        param2: item.params[1],
        param3: item.params[2],
        param4: item.params[3],
        x: item.wire_x(),
        y: item.wire_y(),
        z: item.z,
        seq,
        command,
        target_system: target.system_id,
        target_component: target.component_id,
        frame,
        current: 0,
        autocontinue: u8::from(item.autocontinue),
        mission_type,
    })
}

/// The neutral item of a received MISSION_ITEM_INT.
pub fn from_wire(w: &MISSION_ITEM_INT_DATA) -> MissionItem {
    let mut item = MissionItem {
        command: w.command as u16,
        frame: w.frame as u8,
        params: [w.param1, w.param2, w.param3, w.param4],
        x: 0.0,
        y: 0.0,
        z: w.z,
        autocontinue: w.autocontinue != 0,
    };
    item.set_from_wire(w.x, w.y);
    item
}

/// The neutral item of a legacy (float) MISSION_ITEM.
pub fn from_legacy_wire(w: &MISSION_ITEM_DATA) -> MissionItem {
    MissionItem {
        command: w.command as u16,
        frame: w.frame as u8,
        params: [w.param1, w.param2, w.param3, w.param4],
        x: f64::from(w.x),
        y: f64::from(w.y),
        z: w.z,
        autocontinue: w.autocontinue != 0,
    }
}

/// Whether this autopilot treats mission item 0 as home.
pub fn home_is_item_zero(autopilot: MavAutopilot) -> bool {
    autopilot == MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA
}

/// The item list to upload: for ArduPilot a home item is put first (the
/// planned home if known, else the first positioned item's place; ArduPilot
/// keeps its own home anyway), for others the items as they are.
pub fn with_home(
    items: &[MissionItem],
    autopilot: MavAutopilot,
    home: Option<GeoPoint>,
) -> Vec<MissionItem> {
    if !home_is_item_zero(autopilot) {
        return items.to_vec();
    }
    let (x, y, z) = match home {
        Some(h) => (h.lat_deg, h.lon_deg, h.alt_m as f32),
        None => items
            .iter()
            .find(|i| i.is_global() && (i.x != 0.0 || i.y != 0.0))
            .map(|i| (i.x, i.y, 0.0))
            .unwrap_or((0.0, 0.0, 0.0)),
    };
    let mut out = Vec::with_capacity(items.len() + 1);
    out.push(MissionItem {
        command: CMD_NAV_WAYPOINT,
        frame: FRAME_GLOBAL,
        params: [0.0; 4],
        x,
        y,
        z,
        autocontinue: true,
    });
    out.extend_from_slice(items);
    out
}

/// The downloaded list without the home item where the autopilot has one,
/// and that home.
pub fn split_home(
    mut items: Vec<MissionItem>,
    autopilot: MavAutopilot,
) -> (Option<GeoPoint>, Vec<MissionItem>) {
    if !home_is_item_zero(autopilot) || items.is_empty() {
        return (None, items);
    }
    let h = items.remove(0);
    (
        Some(GeoPoint {
            lat_deg: h.x,
            lon_deg: h.y,
            alt_m: f64::from(h.z),
        }),
        items,
    )
}

/// Compares an uploaded list with what was read back, item by item (both
/// without home: item numbers in errors count from 1 after home).
pub fn verify(
    system_id: u8,
    sent: &[MissionItem],
    got: &[MissionItem],
) -> Result<(), MissionError> {
    if sent.len() != got.len() {
        return Err(MissionError::VerifyMismatch {
            system_id,
            detail: format!("{} items sent, {} read back", sent.len(), got.len()),
        });
    }
    for (i, (a, b)) in sent.iter().zip(got).enumerate() {
        if !a.same_on_vehicle(b) {
            return Err(MissionError::VerifyMismatch {
                system_id,
                detail: format!(
                    "{} sent as {a:?}, read back as {b:?}",
                    crate::mission::item_label(i + 1)
                ),
            });
        }
    }
    Ok(())
}

/// MISSION_ACK to the vehicle.
pub fn ack(target: Ids, result: MavMissionResult, mission_type: MavMissionType) -> Msg {
    Msg::MISSION_ACK(mavlink::dialects::ardupilotmega::MISSION_ACK_DATA {
        target_system: target.system_id,
        target_component: target.component_id,
        mavtype: result,
        mission_type,
        opaque_id: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// NO_SPACE from a vehicle that has just booted means "wait", so the
    /// message says so beside the storage reading.
    #[test]
    fn no_space_names_the_booting_vehicle_case() {
        let text = MissionNack::NoSpace.to_string();
        assert!(text.contains("MAV_MISSION_NO_SPACE"), "{text}");
        assert!(
            text.contains("just booted") && text.contains("try again"),
            "{text}"
        );
    }

    /// Loss-caused failures are link failures (5), a refusal is 6; a
    /// download's timeout never speaks of a "previous mission", and a lost
    /// read-back says the vehicle holds the new one.
    #[test]
    fn loss_is_a_link_failure_and_messages_say_what_the_vehicle_holds() {
        let rejected = |nack| MissionError::Rejected {
            system_id: 1,
            nack,
            may_hold_partial: false,
        };
        assert_eq!(
            rejected(MissionNack::OperationCancelled).exit_code(),
            exit::LINK
        );
        assert_eq!(rejected(MissionNack::Error).exit_code(), exit::LINK);
        assert_eq!(rejected(MissionNack::NoSpace).exit_code(), exit::REJECTED);
        let t = MissionError::Timeout {
            system_id: 1,
            phase: "the download's item requests",
            retries: 10,
            timeout_s: 0.25,
            may_hold_partial: false,
            silent_s: 2.75,
        }
        .to_string();
        assert!(!t.contains("previous mission"), "{t}");
        assert!(
            t.contains("a download leaves the vehicle's mission as it was"),
            "{t}"
        );
        let r = MissionError::Readback {
            system_id: 1,
            attempts: 3,
            detail: t,
        };
        assert_eq!(r.exit_code(), exit::LINK);
        assert!(
            r.to_string()
                .contains("holds the uploaded mission, unverified"),
            "{r}"
        );
    }

    #[test]
    fn every_mission_result_maps_to_exactly_one_nack() {
        let mut seen = std::collections::HashSet::new();
        for v in 0..=15u32 {
            let r = MavMissionResult::from_u32(v).unwrap();
            match MissionNack::from_result(r) {
                None => assert_eq!(v, 0),
                Some(n) => assert!(seen.insert(n), "{n:?} twice"),
            }
        }
        assert_eq!(seen.len(), 15);
    }

    #[test]
    fn wire_round_trip_and_unknown_command() {
        let item = MissionItem::waypoint(47.1, 8.2, 30.0);
        let w = to_wire(
            &item,
            3,
            Ids::new(1, 1),
            MavMissionType::MAV_MISSION_TYPE_MISSION,
        )
        .unwrap();
        assert_eq!(w.seq, 3);
        assert_eq!(w.x, 471_000_000);
        assert!(from_wire(&w).same_on_vehicle(&item));
        let mut bad = item;
        bad.command = 65_000;
        let e = to_wire(
            &bad,
            7,
            Ids::new(1, 1),
            MavMissionType::MAV_MISSION_TYPE_MISSION,
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "mission item 7 (counted from 1, home not counted) has command 65000 unknown to the MAVLink dialect"
        );
    }

    #[test]
    fn home_is_added_for_ardupilot_only_and_split_back() {
        let items = vec![MissionItem::waypoint(47.0, 8.0, 20.0)];
        let ap = with_home(&items, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, None);
        assert_eq!(ap.len(), 2);
        assert_eq!((ap[0].x, ap[0].y), (47.0, 8.0));
        let px4 = with_home(&items, MavAutopilot::MAV_AUTOPILOT_PX4, None);
        assert_eq!(px4, items);
        let (home, rest) = split_home(ap, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        assert_eq!(home.unwrap().lat_deg, 47.0);
        assert_eq!(rest, items);
    }

    #[test]
    fn verify_reports_the_first_differing_item() {
        let a = vec![MissionItem::waypoint(1.0, 2.0, 3.0); 3];
        let mut b = a.clone();
        assert!(verify(1, &a, &b).is_ok());
        b[1].command = 21;
        let e = verify(1, &a, &b).unwrap_err().to_string();
        assert!(
            e.contains("mission item 2 (counted from 1, home not counted) sent as"),
            "{e}"
        );
        assert!(
            verify(1, &a, &b[..2])
                .unwrap_err()
                .to_string()
                .contains("3 items sent, 2")
        );
    }
}
