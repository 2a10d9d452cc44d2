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
mod tests;
