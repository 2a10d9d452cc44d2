//! Mission upload as an I/O-free state machine.
//!
//! Inputs: a received message, or a timer tick, each with the current time
//! (a `Duration` on any monotonic clock). Outputs: messages to send, progress,
//! and finally a result. The vehicle drives the transfer (it requests each
//! item); we answer every request (duplicates and legacy MISSION_REQUEST
//! included) with MISSION_ITEM_INT, ignore stale, foreign and
//! other-mission-type messages, and give up after a bounded time without
//! progress.
//!
//! Re-sends come from our side, after a timeout measured from the link's
//! round trip ([`RttEstimator`]), not after the vehicle's own re-request
//! (ArduPilot: 1 s), which on a lossy link would cost a second per lost
//! message:
//! - no request since our last message: that message is sent again
//!   (COUNT, or the last item: it may have been lost);
//! - the vehicle answers our re-sent item k with INVALID_SEQUENCE: it holds
//!   item k and its request for k + 1 was lost, so item k + 1 is sent
//!   unasked (ArduPilot stores an item whose seq is the one it waits for,
//!   requested or not);
//! - after the last item, the last item again: a vehicle that missed it
//!   stores it and ACKs; one that stored the mission (its ACCEPTED lost)
//!   is no longer receiving and answers MAV_MISSION_ERROR. That ERROR once
//!   every item has gone out — or no ACK at all — leaves it open whether
//!   the vehicle holds the mission: the outcome says so
//!   ([`MissionError::Unconfirmed`], or a timeout with
//!   [`Upload::all_items_sent`]) and the hub downloads the mission to
//!   decide.
//!
//! Depends on [`super::transfer`] and `mavlink` only.

// The legacy MISSION_REQUEST / MISSION_ITEM are deprecated in MAVLink but
// still sent by ArduPilot, so they are handled on purpose.
#![allow(deprecated)]

use std::time::Duration;

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MavMissionResult, MavMissionType,
};

use super::frame::Msg;
use super::settings::MissionTransferSettings;
use super::transfer::{
    Ids, MissionError, MissionNack, Progress, RttEstimator, TransferStats, ack, to_wire,
};
use crate::mission::MissionItem;

/// Where an upload stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UploadPhase {
    /// COUNT sent, no request yet.
    Count,
    /// Items being requested.
    Items,
    /// Last item sent, waiting for MISSION_ACK.
    Ack,
    Finished,
}

/// The successful outcome.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UploadReport {
    pub system_id: u8,
    pub items: usize,
    /// Item messages sent, re-sends included.
    pub item_sends: usize,
    /// Messages sent again on our timeout (COUNT or an item), plus items
    /// sent unasked after an INVALID_SEQUENCE, over every attempt.
    pub resends: u32,
    /// The final ACK never came but a download showed the vehicle holds
    /// exactly this mission (set by the hub, never by the state machine).
    pub confirmed_by_download: bool,
    /// Whole-upload attempts used (set by the hub; 1 here).
    pub attempts: u32,
    /// The measured round trip, item to next request (none when every
    /// answer followed a re-send).
    pub srtt: Option<Duration>,
    /// From the first COUNT to the outcome, over every attempt (set by
    /// the hub; zero here).
    pub transfer: Duration,
    /// The verifying (or confirming) download, if one ran (set by the hub).
    pub readback: Option<TransferStats>,
}

/// One mission upload to one vehicle.
pub struct Upload {
    own: Ids,
    target: Ids,
    mission_type: MavMissionType,
    items: Vec<MISSION_ITEM_INT_DATA>,
    settings: MissionTransferSettings,
    phase: UploadPhase,
    requested: Vec<bool>,
    requested_count: usize,
    /// Items sent at least once (asked for, or unasked after an
    /// INVALID_SEQUENCE).
    sent: Vec<bool>,
    sent_count: usize,
    last_sent: Option<Msg>,
    /// Whether `last_sent` went out on our timeout (so an INVALID_SEQUENCE
    /// answers a duplicate).
    last_was_resend: bool,
    deadline: Option<Duration>,
    /// Timeouts since the vehicle last requested something.
    retries: u32,
    /// When the vehicle last requested something (or the upload started).
    last_progress: Duration,
    rtt: RttEstimator,
    /// When the message whose answer gives a round-trip sample went out
    /// (only a message sent once: Karn's rule).
    awaiting_since: Option<Duration>,
    item_sends: usize,
    resends: u32,
    /// An INVALID_SEQUENCE refusal seen since the last request: ArduPilot
    /// sends it for a duplicate item and keeps the upload going, so it is
    /// final only if the vehicle then stops asking.
    pending_nack: Option<MissionNack>,
    outcome: Option<Result<UploadReport, MissionError>>,
}

impl Upload {
    /// Prepares an upload of `items` (exactly as they should be stored: for
    /// ArduPilot, home first — see [`super::transfer::with_home`]).
    pub fn new(
        own: Ids,
        target: Ids,
        items: &[MissionItem],
        mission_type: MavMissionType,
        settings: MissionTransferSettings,
    ) -> Result<Self, MissionError> {
        if items.len() >= usize::from(u16::MAX) {
            return Err(MissionError::BadItem {
                number: items.len(),
                detail: "a sequence number beyond MISSION_COUNT's 65534-item limit".into(),
            });
        }
        let wire = items
            .iter()
            .enumerate()
            .map(|(i, it)| to_wire(it, i as u16, target, mission_type))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            own,
            target,
            mission_type,
            requested: vec![false; wire.len()],
            sent: vec![false; wire.len()],
            items: wire,
            rtt: RttEstimator::new(settings.adaptive_timeouts),
            settings,
            phase: UploadPhase::Count,
            requested_count: 0,
            sent_count: 0,
            last_sent: None,
            last_was_resend: false,
            deadline: None,
            retries: 0,
            last_progress: Duration::ZERO,
            awaiting_since: None,
            item_sends: 0,
            resends: 0,
            pending_nack: None,
            outcome: None,
        })
    }

    /// Sends MISSION_COUNT.
    pub fn start(&mut self, now: Duration) -> Vec<Msg> {
        let count = Msg::MISSION_COUNT(MISSION_COUNT_DATA {
            count: self.items.len() as u16,
            target_system: self.target.system_id,
            target_component: self.target.component_id,
            mission_type: self.mission_type,
            opaque_id: 0,
        });
        self.phase = UploadPhase::Count;
        self.last_progress = now;
        self.send(count, now, false)
    }

    /// No request for this long ends the upload: the fixed budget of the
    /// settings, whatever the re-send timeouts.
    fn give_up_after(&self) -> Duration {
        self.settings
            .ack_timeout()
            .saturating_mul(self.settings.retries.saturating_add(1))
    }

    fn send(&mut self, msg: Msg, now: Duration, resend: bool) -> Vec<Msg> {
        if let Msg::MISSION_ITEM_INT(i) = &msg {
            self.item_sends += 1;
            let idx = usize::from(i.seq);
            if !self.sent[idx] {
                self.sent[idx] = true;
                self.sent_count += 1;
            }
        }
        if resend {
            self.resends += 1;
        }
        self.last_sent = Some(msg.clone());
        self.last_was_resend = resend;
        self.awaiting_since = (!resend).then_some(now);
        let timeout = self.rtt.timeout(self.settings.ack_timeout(), self.retries);
        // Never sleep past the moment to give up.
        self.deadline = Some((now + timeout).min(self.last_progress + self.give_up_after()));
        vec![msg]
    }

    fn partial(&self) -> bool {
        // Once the vehicle has asked for an item it has dropped its old
        // mission and stores the new one as it arrives.
        self.requested_count > 0
    }

    fn finish(&mut self, outcome: Result<UploadReport, MissionError>) {
        self.phase = UploadPhase::Finished;
        self.deadline = None;
        self.outcome = Some(outcome);
    }

    /// Feeds one received message.
    pub fn on_message(&mut self, header: &MavHeader, msg: &Msg, now: Duration) -> Vec<Msg> {
        if self.phase == UploadPhase::Finished || !self.target.sent(header) {
            return Vec::new();
        }
        let seq = match msg {
            // A legacy request is answered with MISSION_ITEM_INT all the
            // same: ArduPilot accepts it (seen in the reference recording).
            Msg::MISSION_REQUEST_INT(r)
                if self.own.addressed_by(r.target_system, r.target_component)
                    && r.mission_type == self.mission_type =>
            {
                r.seq
            }
            Msg::MISSION_REQUEST(r)
                if self.own.addressed_by(r.target_system, r.target_component)
                    && r.mission_type == self.mission_type =>
            {
                r.seq
            }
            Msg::MISSION_ACK(a)
                if self.own.addressed_by(a.target_system, a.target_component)
                    && a.mission_type == self.mission_type =>
            {
                return self.on_ack(a.mavtype, now);
            }
            _ => return Vec::new(),
        };
        let Some(item) = self.items.get(usize::from(seq)).cloned() else {
            // A request beyond our count belongs to some other transfer.
            return Vec::new();
        };
        if let Some(at) = self.awaiting_since.take() {
            // Only a request for the next item answers what we just sent:
            // a repeated one is the vehicle's own re-request (ArduPilot:
            // after 1 s), which would pass its timer off as round trip.
            let answers = match &self.last_sent {
                Some(Msg::MISSION_ITEM_INT(i)) => u32::from(seq) == u32::from(i.seq) + 1,
                Some(Msg::MISSION_COUNT(_)) => seq == 0,
                _ => false,
            };
            if answers {
                self.rtt.sample(now.saturating_sub(at));
            }
        }
        let idx = usize::from(seq);
        if !self.requested[idx] {
            self.requested[idx] = true;
            self.requested_count += 1;
        }
        self.retries = 0;
        self.last_progress = now;
        self.pending_nack = None;
        self.phase = if idx + 1 == self.items.len() {
            UploadPhase::Ack
        } else {
            UploadPhase::Items
        };
        self.send(Msg::MISSION_ITEM_INT(item), now, false)
    }

    fn report(&self) -> UploadReport {
        UploadReport {
            system_id: self.target.system_id,
            items: self.items.len(),
            item_sends: self.item_sends,
            resends: self.resends,
            confirmed_by_download: false,
            attempts: 1,
            srtt: self.rtt.srtt(),
            transfer: Duration::ZERO,
            readback: None,
        }
    }

    fn on_ack(&mut self, result: MavMissionResult, now: Duration) -> Vec<Msg> {
        let all_sent = self.sent_count == self.items.len();
        match MissionNack::from_result(result) {
            None => {
                // An ACCEPTED before every item went out is left over from an
                // earlier transfer.
                if all_sent {
                    let report = self.report();
                    self.finish(Ok(report));
                }
            }
            Some(nack @ MissionNack::Error) if all_sent => {
                // Every item went out: ArduPilot's answer to an item that
                // came after it stored the mission (a re-send of ours
                // crossing its ACCEPTED, which was lost).
                self.finish(Err(MissionError::Unconfirmed {
                    system_id: self.target.system_id,
                    nack,
                }));
            }
            Some(nack @ MissionNack::Error) if self.requested_count == 0 => {
                // Before any request an ERROR may be left over from an
                // earlier attempt (ArduPilot's answer to our re-sent item
                // once it stopped receiving): final only if no request
                // follows.
                self.pending_nack = Some(nack);
            }
            Some(MissionNack::InvalidSequence) if self.requested_count > 0 => {
                // Not final while the vehicle keeps requesting.
                self.pending_nack = Some(MissionNack::InvalidSequence);
                if self.last_was_resend
                    && let Some(Msg::MISSION_ITEM_INT(last)) = &self.last_sent
                    && let Some(next) = self.items.get(usize::from(last.seq) + 1).cloned()
                {
                    // The duplicate of our re-sent item was refused: the
                    // vehicle holds it and waits for the next one, whose
                    // request was lost. Send that one unasked.
                    if usize::from(next.seq) + 1 == self.items.len() {
                        self.phase = UploadPhase::Ack;
                    }
                    return self.send(Msg::MISSION_ITEM_INT(next), now, true);
                }
            }
            Some(nack) => {
                let partial = self.partial();
                self.finish(Err(MissionError::Rejected {
                    system_id: self.target.system_id,
                    nack,
                    may_hold_partial: partial,
                }));
            }
        }
        Vec::new()
    }

    /// Advances time: re-sends on timeout, fails after too long without
    /// a request.
    pub fn on_tick(&mut self, now: Duration) -> Vec<Msg> {
        let Some(deadline) = self.deadline else {
            return Vec::new();
        };
        if now < deadline || self.phase == UploadPhase::Finished {
            return Vec::new();
        }
        let silent = now.saturating_sub(self.last_progress);
        if silent >= self.give_up_after() {
            let partial = self.partial();
            if let Some(nack) = self.pending_nack.take() {
                self.finish(Err(MissionError::Rejected {
                    system_id: self.target.system_id,
                    nack,
                    may_hold_partial: partial,
                }));
                return Vec::new();
            }
            let phase = match self.phase {
                UploadPhase::Count => "the mission count (no item requested)",
                UploadPhase::Items => "the item requests",
                _ => "the final acknowledgement",
            };
            self.finish(Err(MissionError::Timeout {
                system_id: self.target.system_id,
                phase,
                retries: self.retries,
                timeout_s: self.settings.ack_timeout_s,
                may_hold_partial: partial,
                silent_s: silent.as_secs_f64(),
            }));
            return Vec::new();
        }
        self.retries += 1;
        match self.last_sent.clone() {
            Some(m) => self.send(m, now, true),
            None => Vec::new(),
        }
    }

    /// Abandons the transfer and tells the vehicle so.
    pub fn cancel(&mut self) -> Vec<Msg> {
        if self.phase == UploadPhase::Finished {
            return Vec::new();
        }
        let partial = self.partial();
        self.finish(Err(MissionError::Cancelled {
            system_id: self.target.system_id,
            may_hold_partial: partial,
        }));
        vec![ack(
            self.target,
            MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
            self.mission_type,
        )]
    }

    /// Whether every item has been sent at least once (so a missing final
    /// ACK may just have been lost).
    pub fn all_items_sent(&self) -> bool {
        self.sent_count == self.items.len()
    }

    /// When [`Self::on_tick`] next needs calling.
    pub fn deadline(&self) -> Option<Duration> {
        self.deadline
    }

    /// Messages sent again so far (see [`UploadReport::resends`]).
    pub fn resends(&self) -> u32 {
        self.resends
    }

    /// Item messages sent so far, re-sends included.
    pub fn item_sends(&self) -> usize {
        self.item_sends
    }

    /// The measured round trip, once measured.
    pub fn srtt(&self) -> Option<Duration> {
        self.rtt.srtt()
    }

    pub fn phase(&self) -> UploadPhase {
        self.phase
    }

    /// Distinct items handed over so far (what a progress bar shows).
    pub fn progress(&self) -> Progress {
        Progress {
            done: self.sent_count,
            total: self.items.len(),
        }
    }

    /// The result, once finished.
    pub fn outcome(&self) -> Option<&Result<UploadReport, MissionError>> {
        self.outcome.as_ref()
    }

    /// Takes the result, once finished.
    pub fn take_outcome(&mut self) -> Option<Result<UploadReport, MissionError>> {
        self.outcome.take()
    }
}

#[cfg(test)]
mod tests {
    //! Table-driven tests against a scripted vehicle with fake time, after
    //! MAVSDK's mavlink_mission_transfer_client tests.
    use super::*;
    use crate::link::test_support::{GCS, MT, Step, VEH, header, ms, play};
    use mavlink::dialects::ardupilotmega::*;

    fn items(n: usize) -> Vec<MissionItem> {
        (0..n)
            .map(|i| MissionItem::waypoint(47.0 + i as f64 * 1e-4, 8.0, 20.0))
            .collect()
    }

    fn settings() -> MissionTransferSettings {
        MissionTransferSettings {
            ack_timeout_s: 1.5,
            item_timeout_s: 0.25,
            retries: 5,
            upload_attempts: 1,
            // The table runs on QGroundControl's fixed timeouts; the
            // measured ones are tested against simulated vehicles below.
            adaptive_timeouts: false,
        }
    }

    fn req_int(seq: u16) -> Msg {
        Msg::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: 255,
            target_component: 190,
            mission_type: MT,
        })
    }

    fn req_legacy(seq: u16) -> Msg {
        Msg::MISSION_REQUEST(MISSION_REQUEST_DATA {
            seq,
            target_system: 255,
            target_component: 190,
            mission_type: MT,
        })
    }

    fn ack_msg(r: MavMissionResult) -> Msg {
        ack(GCS, r, MT)
    }

    /// Runs a script, returning everything sent (as short names) and the
    /// upload.
    fn run(n: usize, script: &[Step]) -> (Vec<String>, Upload) {
        let mut up = Upload::new(GCS, VEH, &items(n), MT, settings()).unwrap();
        let sent = play(&mut up, script);
        (sent, up)
    }

    fn happy(n: u16) -> Vec<Step> {
        let mut s: Vec<Step> = (0..n)
            .map(|i| Step::Rx(10 * u64::from(i) + 10, req_int(i)))
            .collect();
        s.push(Step::Rx(
            1000,
            ack_msg(MavMissionResult::MAV_MISSION_ACCEPTED),
        ));
        s
    }

    #[test]
    fn happy_path_sends_each_item_once() {
        let (sent, up) = run(3, &happy(3));
        assert_eq!(sent, ["COUNT3", "ITEM0", "ITEM1", "ITEM2"]);
        let r = up.outcome().unwrap().as_ref().unwrap();
        assert_eq!((r.items, r.item_sends, r.resends), (3, 3, 0));
    }

    /// Each case: name, item count, script, expected sends, expected outcome
    /// (Ok or the error's Debug prefix).
    #[test]
    fn table_of_protocol_situations() {
        use MavMissionResult::*;
        use Step::*;
        let accepted = || Rx(5000, ack_msg(MAV_MISSION_ACCEPTED));
        type Case = (
            &'static str,
            usize,
            Vec<Step>,
            Vec<&'static str>,
            &'static str,
        );
        let cases: Vec<Case> = vec![
            (
                "lost COUNT is re-sent after the ack timeout",
                2,
                vec![
                    Tick(1499),
                    Tick(1500),
                    Rx(1600, req_int(0)),
                    Rx(1700, req_int(1)),
                    accepted(),
                ],
                vec!["COUNT2", "COUNT2", "ITEM0", "ITEM1"],
                "Ok",
            ),
            (
                "lost request: vehicle re-requests, we answer again",
                2,
                vec![
                    Rx(10, req_int(0)),
                    Rx(1010, req_int(0)),
                    Rx(1020, req_int(1)),
                    accepted(),
                ],
                vec!["COUNT2", "ITEM0", "ITEM0", "ITEM1"],
                "Ok",
            ),
            (
                "duplicate requests are answered each time",
                2,
                vec![
                    Rx(10, req_int(0)),
                    Rx(11, req_int(0)),
                    Rx(12, req_int(1)),
                    Rx(13, req_int(1)),
                    accepted(),
                ],
                vec!["COUNT2", "ITEM0", "ITEM0", "ITEM1", "ITEM1"],
                "Ok",
            ),
            (
                "out-of-order requests are answered as asked",
                3,
                vec![
                    Rx(10, req_int(1)),
                    Rx(20, req_int(0)),
                    Rx(30, req_int(2)),
                    accepted(),
                ],
                vec!["COUNT3", "ITEM1", "ITEM0", "ITEM2"],
                "Ok",
            ),
            (
                "legacy MISSION_REQUEST is answered with MISSION_ITEM_INT",
                2,
                vec![Rx(10, req_legacy(0)), Rx(20, req_legacy(1)), accepted()],
                vec!["COUNT2", "ITEM0", "ITEM1"],
                "Ok",
            ),
            (
                "request beyond count is ignored",
                1,
                vec![Rx(10, req_int(5)), Rx(20, req_int(0)), accepted()],
                vec!["COUNT1", "ITEM0"],
                "Ok",
            ),
            (
                "stale ACCEPTED before the last item is ignored",
                2,
                vec![
                    Rx(5, ack_msg(MAV_MISSION_ACCEPTED)),
                    Rx(10, req_int(0)),
                    Rx(11, ack_msg(MAV_MISSION_ACCEPTED)),
                    Rx(20, req_int(1)),
                    accepted(),
                ],
                vec!["COUNT2", "ITEM0", "ITEM1"],
                "Ok",
            ),
            (
                "foreign sysid and compid are ignored",
                1,
                vec![
                    RxFrom(10, Ids::new(2, 1), req_int(0)),
                    RxFrom(11, Ids::new(1, 190), req_int(0)),
                    RxFrom(12, Ids::new(2, 1), ack_msg(MAV_MISSION_DENIED)),
                    Rx(20, req_int(0)),
                    accepted(),
                ],
                vec!["COUNT1", "ITEM0"],
                "Ok",
            ),
            (
                "request addressed to another GCS is ignored",
                1,
                vec![
                    Rx(
                        10,
                        Msg::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                            seq: 0,
                            target_system: 254,
                            target_component: 190,
                            mission_type: MT,
                        }),
                    ),
                    Rx(20, req_int(0)),
                    accepted(),
                ],
                vec!["COUNT1", "ITEM0"],
                "Ok",
            ),
            (
                "other mission type is ignored",
                1,
                vec![
                    Rx(
                        10,
                        Msg::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                            seq: 0,
                            target_system: 255,
                            target_component: 190,
                            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
                        }),
                    ),
                    Rx(
                        11,
                        ack(
                            GCS,
                            MAV_MISSION_DENIED,
                            MavMissionType::MAV_MISSION_TYPE_FENCE,
                        ),
                    ),
                    Rx(20, req_int(0)),
                    accepted(),
                ],
                vec!["COUNT1", "ITEM0"],
                "Ok",
            ),
            (
                "lost last item: re-sent on our timeout, stored and ACKed",
                1,
                vec![
                    Rx(10, req_int(0)),
                    Tick(1510),
                    Rx(1520, ack_msg(MAV_MISSION_ACCEPTED)),
                ],
                vec!["COUNT1", "ITEM0", "ITEM0"],
                "Ok",
            ),
            (
                "lost last item: the vehicle's own re-request is answered too",
                1,
                vec![
                    Rx(10, req_int(0)),
                    Rx(1010, req_int(0)),
                    Rx(1020, ack_msg(MAV_MISSION_ACCEPTED)),
                ],
                vec!["COUNT1", "ITEM0", "ITEM0"],
                "Ok",
            ),
            (
                "lost final ACK: the last item re-sent; ERROR for it is unconfirmed (the hub downloads)",
                2,
                vec![
                    Rx(10, req_int(0)),
                    Rx(20, req_int(1)),
                    Tick(1520),
                    Rx(1530, ack_msg(MAV_MISSION_ERROR)),
                ],
                vec!["COUNT2", "ITEM0", "ITEM1", "ITEM1"],
                "Unconfirmed { system_id: 1, nack: Error",
            ),
            (
                "no final ACK at all: the last item re-sent, then a final-ACK timeout",
                2,
                vec![
                    Rx(10, req_int(0)),
                    Rx(20, req_int(1)),
                    Tick(1520),
                    Tick(3020),
                    Tick(4520),
                    Tick(6020),
                    Tick(7520),
                    Tick(9020),
                ],
                vec![
                    "COUNT2", "ITEM0", "ITEM1", "ITEM1", "ITEM1", "ITEM1", "ITEM1", "ITEM1",
                ],
                "Timeout { system_id: 1, phase: \"the final acknowledgement\", retries: 5, timeout_s: 1.5, may_hold_partial: true",
            ),
            (
                "ERROR once every item went out (ArduPilot, after storing it): unconfirmed",
                1,
                vec![
                    Rx(10, req_int(0)),
                    Rx(11, req_int(0)),
                    Rx(20, ack_msg(MAV_MISSION_ERROR)),
                ],
                vec!["COUNT1", "ITEM0", "ITEM0"],
                "Unconfirmed { system_id: 1, nack: Error",
            ),
            (
                "ERROR before every item went out is a refusal",
                2,
                vec![Rx(10, req_int(0)), Rx(20, ack_msg(MAV_MISSION_ERROR))],
                vec!["COUNT2", "ITEM0"],
                "Rejected { system_id: 1, nack: Error, may_hold_partial: true",
            ),
            (
                "empty mission completes on ACCEPTED",
                0,
                vec![Rx(10, ack_msg(MAV_MISSION_ACCEPTED))],
                vec!["COUNT0"],
                "Ok",
            ),
            (
                "no answer at all: timeout after 5 re-sends, old mission kept",
                1,
                (1..=6).map(|k| Tick(1500 * k)).collect(),
                vec!["COUNT1"; 6],
                "Timeout { system_id: 1, phase: \"the mission count (no item requested)\", retries: 5, timeout_s: 1.5, may_hold_partial: false",
            ),
            (
                "vehicle stops mid-upload: timeout, may hold partial",
                3,
                vec![
                    Rx(10, req_int(0)),
                    Tick(1510),
                    Tick(3010),
                    Tick(4510),
                    Tick(6010),
                    Tick(7510),
                    Tick(9010),
                ],
                vec![
                    "COUNT3", "ITEM0", "ITEM0", "ITEM0", "ITEM0", "ITEM0", "ITEM0",
                ],
                "Timeout { system_id: 1, phase: \"the item requests\", retries: 5, timeout_s: 1.5, may_hold_partial: true",
            ),
            (
                "progress resets the retry budget",
                3,
                vec![
                    Tick(1500),
                    Tick(3000),
                    Tick(4500),
                    Tick(6000),
                    Tick(7500),
                    Rx(7600, req_int(0)),
                    Tick(9100),
                    Tick(10600),
                    Tick(12100),
                    Tick(13600),
                    Rx(13700, req_int(1)),
                    Rx(13710, req_int(2)),
                    Rx(13720, ack_msg(MAV_MISSION_ACCEPTED)),
                ],
                vec![
                    "COUNT3", "COUNT3", "COUNT3", "COUNT3", "COUNT3", "COUNT3", "ITEM0", "ITEM0",
                    "ITEM0", "ITEM0", "ITEM0", "ITEM1", "ITEM2",
                ],
                "Ok",
            ),
            (
                "cancellation tells the vehicle and fails",
                2,
                vec![Rx(10, req_int(0)), Cancel, Rx(20, req_int(1))],
                vec!["COUNT2", "ITEM0", "ACK15"],
                "Cancelled { system_id: 1, may_hold_partial: true",
            ),
            (
                "INVALID_SEQUENCE for our re-sent item: the next item goes out unasked",
                3,
                vec![
                    Rx(10, req_int(0)),
                    Tick(1510),
                    Rx(1520, ack_msg(MAV_MISSION_INVALID_SEQUENCE)),
                    Rx(1530, req_int(2)),
                    accepted(),
                ],
                vec!["COUNT3", "ITEM0", "ITEM0", "ITEM1", "ITEM2"],
                "Ok",
            ),
            (
                "unasked last item ACCEPTED: every item went out, success",
                2,
                vec![
                    Rx(10, req_int(0)),
                    Tick(1510),
                    Rx(1520, ack_msg(MAV_MISSION_INVALID_SEQUENCE)),
                    Rx(1530, ack_msg(MAV_MISSION_ACCEPTED)),
                ],
                vec!["COUNT2", "ITEM0", "ITEM0", "ITEM1"],
                "Ok",
            ),
            (
                "INVALID_SEQUENCE for a first send is not final, and sends nothing",
                2,
                vec![
                    Rx(10, req_int(0)),
                    Rx(15, ack_msg(MAV_MISSION_INVALID_SEQUENCE)),
                    Rx(20, req_int(1)),
                    accepted(),
                ],
                vec!["COUNT2", "ITEM0", "ITEM1"],
                "Ok",
            ),
            (
                "INVALID_SEQUENCE followed by silence is a typed refusal",
                2,
                vec![
                    Rx(10, req_int(0)),
                    Rx(20, ack_msg(MAV_MISSION_INVALID_SEQUENCE)),
                    Tick(1520),
                    Tick(3020),
                    Tick(4520),
                    Tick(6020),
                    Tick(7520),
                    Tick(9020),
                ],
                vec![
                    "COUNT2", "ITEM0", "ITEM0", "ITEM0", "ITEM0", "ITEM0", "ITEM0",
                ],
                "Rejected { system_id: 1, nack: InvalidSequence, may_hold_partial: true",
            ),
            (
                "ERROR before any request is stale while requests follow",
                1,
                vec![
                    Rx(5, ack_msg(MAV_MISSION_ERROR)),
                    Rx(10, req_int(0)),
                    accepted(),
                ],
                vec!["COUNT1", "ITEM0"],
                "Ok",
            ),
            (
                "ERROR before any request, then silence: a refusal, old mission kept",
                1,
                std::iter::once(Rx(5, ack_msg(MAV_MISSION_ERROR)))
                    .chain((1..=6).map(|k| Tick(1500 * k)))
                    .collect(),
                vec!["COUNT1"; 6],
                "Rejected { system_id: 1, nack: Error, may_hold_partial: false",
            ),
            (
                "NACK before any item: old mission kept",
                2,
                vec![Rx(10, ack_msg(MAV_MISSION_NO_SPACE))],
                vec!["COUNT2"],
                "Rejected { system_id: 1, nack: NoSpace, may_hold_partial: false",
            ),
        ];
        for (name, n, script, want_sent, want) in cases {
            let (sent, up) = run(n, &script);
            assert_eq!(sent, want_sent, "{name}: sends");
            let got = match up.outcome() {
                Some(Ok(_)) => "Ok".to_string(),
                Some(Err(e)) => format!("{e:?}"),
                None => "unfinished".to_string(),
            };
            assert!(got.starts_with(want), "{name}: got {got}, want {want}");
        }
    }

    #[test]
    fn every_nack_in_the_final_ack_maps_to_a_typed_error() {
        for v in 1..=15u32 {
            let r: MavMissionResult = num_traits::FromPrimitive::from_u32(v).unwrap();
            let mut script = vec![
                Step::Rx(10, req_int(0)),
                Step::Rx(20, req_int(1)),
                Step::Rx(30, ack_msg(r)),
            ];
            // INVALID_SEQUENCE becomes final once the vehicle stops asking.
            script.extend((1..=6).map(|k| Step::Tick(30 + 1500 * k)));
            let (_, up) = run(2, &script);
            match up.outcome() {
                Some(Err(MissionError::Rejected {
                    nack,
                    may_hold_partial: true,
                    system_id: 1,
                })) if r != MavMissionResult::MAV_MISSION_ERROR => {
                    assert_eq!(Some(*nack), MissionNack::from_result(r))
                }
                // After every item: maybe the answer to a stray item.
                Some(Err(MissionError::Unconfirmed {
                    nack: MissionNack::Error,
                    system_id: 1,
                })) if r == MavMissionResult::MAV_MISSION_ERROR => {}
                other => panic!("result {v}: {other:?}"),
            }
        }
    }

    #[test]
    fn nothing_happens_after_finishing_and_ticks_before_deadline_are_quiet() {
        let (_, mut up) = run(1, &happy(1));
        assert!(
            up.on_message(&header(VEH), &req_int(0), ms(2000))
                .is_empty()
        );
        assert!(up.on_tick(ms(100_000)).is_empty());
        assert!(up.cancel().is_empty());
        assert!(up.outcome().unwrap().is_ok());
        let mut fresh = Upload::new(GCS, VEH, &items(1), MT, settings()).unwrap();
        fresh.start(ms(0));
        assert!(fresh.on_tick(ms(1499)).is_empty());
        assert_eq!(fresh.deadline(), Some(ms(1500)));
    }

    #[test]
    fn progress_counts_distinct_items() {
        let mut up = Upload::new(GCS, VEH, &items(4), MT, settings()).unwrap();
        up.start(ms(0));
        for seq in [0, 0, 1] {
            up.on_message(&header(VEH), &req_int(seq), ms(1));
        }
        assert_eq!(up.progress(), Progress { done: 2, total: 4 });
    }

    /// Runs an upload of `n` items against a scripted ArduPilot-like
    /// vehicle (re-requests after 1 s, aborts after 8 s without progress,
    /// INVALID_SEQUENCE for duplicates, MAV_MISSION_ERROR for an item once
    /// complete) over a
    /// link that drops and duplicates messages both ways. Returns the
    /// outcome and whether the vehicle stored every item in order.
    fn simulate(
        n: usize,
        loss: f64,
        dup: f64,
        seed: u64,
        adaptive: bool,
    ) -> (Result<UploadReport, MissionError>, bool, u64) {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let s = MissionTransferSettings {
            adaptive_timeouts: adaptive,
            ..settings()
        };
        let mut up = Upload::new(GCS, VEH, &items(n), MT, s).unwrap();
        let mut end_ms = 0;
        let mut to_vehicle = up.start(ms(0));
        let mut receiving: Option<usize> = None; // next expected seq
        let (mut last_req, mut last_progress) = (0u64, 0u64);
        let mut stored = 0usize;
        for t in (0..600_000u64).step_by(10) {
            let mut to_gcs = Vec::new();
            let mut inbox = Vec::new();
            for m in to_vehicle.drain(..) {
                if rng.random_bool(loss) {
                    continue;
                }
                if rng.random_bool(dup) {
                    inbox.push(m.clone());
                }
                inbox.push(m);
            }
            for m in inbox {
                match m {
                    Msg::MISSION_COUNT(c) => {
                        receiving = Some(0);
                        stored = 0;
                        (last_req, last_progress) = (t, t);
                        if c.count == 0 {
                            receiving = None;
                            to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_ACCEPTED));
                        } else {
                            to_gcs.push(req_int(0));
                        }
                    }
                    Msg::MISSION_ITEM_INT(i) => {
                        assert!(usize::from(i.seq) < n, "item beyond the count");
                        let Some(next) = receiving else {
                            to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_ERROR));
                            continue;
                        };
                        if usize::from(i.seq) != next {
                            to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE));
                            continue;
                        }
                        stored = next + 1;
                        (last_req, last_progress) = (t, t);
                        if stored == n {
                            receiving = None;
                            to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_ACCEPTED));
                        } else {
                            receiving = Some(stored);
                            to_gcs.push(req_int(stored as u16));
                        }
                    }
                    _ => {}
                }
            }
            if let Some(next) = receiving {
                if t - last_progress >= 8000 {
                    receiving = None;
                    to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_OPERATION_CANCELLED));
                } else if t - last_req >= 1000 {
                    last_req = t;
                    to_gcs.push(req_int(next as u16));
                }
            }
            for m in to_gcs {
                if rng.random_bool(loss) {
                    continue;
                }
                to_vehicle.extend(up.on_message(&header(VEH), &m, ms(t)));
            }
            to_vehicle.extend(up.on_tick(ms(t)));
            end_ms = t;
            if up.outcome().is_some() {
                break;
            }
        }
        let all_sent = up.all_items_sent();
        let outcome = up.take_outcome().expect("an upload always finishes");
        if matches!(outcome, Err(MissionError::Unconfirmed { .. })) {
            assert!(all_sent, "unconfirmed before every item went out");
        }
        (outcome, stored == n && receiving.is_none(), end_ms)
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 64, ..Default::default() })]
        /// Whatever the loss and duplication, an upload ends; success means
        /// the vehicle really stored every item; failure is a typed error.
        #[test]
        fn any_lossy_duplicating_link_ends_truthfully(
            n in 0usize..40, loss in 0.0f64..0.6, dup in 0.0f64..0.3, seed in 0u64..1_000_000,
            adaptive: bool
        ) {
            let (outcome, complete, _) = simulate(n, loss, dup, seed, adaptive);
            match outcome {
                Ok(r) => {
                    proptest::prop_assert!(complete, "success claimed but the vehicle holds {:?}", r);
                    proptest::prop_assert_eq!(r.items, n);
                }
                Err(e) => proptest::prop_assert!(matches!(
                    e,
                    MissionError::Timeout { .. }
                        | MissionError::Rejected { .. }
                        | MissionError::Unconfirmed { .. }
                ), "{:?}", e),
            }
        }
    }

    /// A lossy-link system test: a scripted ArduPilot-like vehicle, both
    /// directions dropping 30 % of messages (seeded), must still complete.
    #[test]
    fn lossy_link_completes_with_a_retrying_vehicle() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = 50usize;
        let mut up = Upload::new(GCS, VEH, &items(n), MT, settings()).unwrap();
        let mut to_vehicle = up.start(ms(0));
        // The vehicle: next expected seq, time of last request, done.
        let mut expect: Option<u16> = None;
        let mut last_req = 0u64;
        let mut got = vec![false; n];
        for t in (0..600_000u64).step_by(10) {
            let mut to_gcs = Vec::new();
            for m in to_vehicle.drain(..) {
                if rng.random_bool(0.3) {
                    continue;
                }
                match m {
                    Msg::MISSION_COUNT(_) => {
                        expect = Some(0);
                        last_req = t;
                        to_gcs.push(req_int(0));
                    }
                    Msg::MISSION_ITEM_INT(i) => {
                        if Some(i.seq) == expect {
                            got[usize::from(i.seq)] = true;
                            let next = i.seq + 1;
                            last_req = t;
                            if usize::from(next) == n {
                                expect = None;
                                to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_ACCEPTED));
                            } else {
                                expect = Some(next);
                                to_gcs.push(req_int(next));
                            }
                        } else if expect.is_none() {
                            // Already complete: ArduPilot answers a stray item
                            // with MAV_MISSION_ERROR.
                            to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_ERROR));
                        }
                    }
                    _ => {}
                }
            }
            // ArduPilot re-requests after 1 s of silence.
            if let Some(e) = expect
                && t - last_req >= 1000
            {
                last_req = t;
                to_gcs.push(req_int(e));
            }
            for m in to_gcs {
                if rng.random_bool(0.3) {
                    continue;
                }
                to_vehicle.extend(up.on_message(&header(VEH), &m, ms(t)));
            }
            to_vehicle.extend(up.on_tick(ms(t)));
            if up.outcome().is_some() {
                break;
            }
        }
        let r = up.outcome().expect("finished").as_ref().expect("success");
        assert_eq!(r.items, n);
        assert!(r.item_sends > n, "loss forced re-sends");
        assert!(got.iter().all(|g| *g));
    }

    /// At 30 % loss each way, re-sending on the measured round trip (10 ms
    /// steps here) instead of waiting for the vehicle's 1 s re-request
    /// finishes 100 items in a fraction of the simulated time: stored and
    /// acknowledged, or stored with the ACK lost (unconfirmed).
    #[test]
    fn measured_timeouts_recover_from_loss_without_the_vehicles_second() {
        for seed in 0..8 {
            let (fixed, ok_fixed, fixed_ms) = simulate(100, 0.3, 0.0, seed, false);
            let (adaptive, ok_adaptive, adaptive_ms) = simulate(100, 0.3, 0.0, seed, true);
            match adaptive {
                Ok(r) => assert!(r.resends > 0 && r.srtt.is_some(), "seed {seed}: {r:?}"),
                // The final ACK lost: the hub then downloads to confirm.
                Err(MissionError::Unconfirmed { .. }) => {}
                Err(e) => panic!("seed {seed}: {e}"),
            }
            assert!(ok_adaptive, "seed {seed}: vehicle incomplete");
            if fixed.is_ok() {
                assert!(ok_fixed);
            }
            // The fixed timeouts wait ~1 s per lost message (about 100 of
            // them); the measured ones some tens of milliseconds.
            assert!(
                adaptive_ms * 5 < fixed_ms,
                "seed {seed}: adaptive {adaptive_ms} ms, fixed {fixed_ms} ms"
            );
        }
    }
}
