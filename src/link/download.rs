//! Mission download as an I/O-free state machine: MISSION_REQUEST_LIST →
//! MISSION_COUNT → MISSION_REQUEST_INT for each item in turn → MISSION_ACK.
//!
//! The ground station drives a download: it re-sends the list request while
//! no count comes, re-requests an item on timeout, ignores duplicates,
//! foreign and other-mission-type messages, and acknowledges at the end.
//! Same interface as [`super::upload`]. Depends on [`super::transfer`] and
//! `mavlink` only.

// The legacy MISSION_REQUEST / MISSION_ITEM are deprecated in MAVLink but
// still sent by ArduPilot, so they are handled on purpose.
#![allow(deprecated)]

use std::time::Duration;

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    MISSION_REQUEST_INT_DATA, MISSION_REQUEST_LIST_DATA, MavMissionResult, MavMissionType,
};

use super::frame::Msg;
use super::settings::MissionTransferSettings;
use super::transfer::{Ids, MissionError, MissionNack, Progress, ack, from_legacy_wire, from_wire};
use crate::mission::MissionItem;

/// The fewest re-requests of one item before a download gives up.
pub const MIN_ITEM_RETRIES: u32 = 10;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DownloadPhase {
    List,
    Items,
    Finished,
}

/// One mission download from one vehicle.
pub struct Download {
    own: Ids,
    target: Ids,
    mission_type: MavMissionType,
    settings: MissionTransferSettings,
    phase: DownloadPhase,
    items: Vec<MissionItem>,
    count: usize,
    deadline: Option<Duration>,
    retries: u32,
    outcome: Option<Result<Vec<MissionItem>, MissionError>>,
}

impl Download {
    pub fn new(
        own: Ids,
        target: Ids,
        mission_type: MavMissionType,
        settings: MissionTransferSettings,
    ) -> Self {
        Self {
            own,
            target,
            mission_type,
            settings,
            phase: DownloadPhase::List,
            items: Vec::new(),
            count: 0,
            deadline: None,
            retries: 0,
            outcome: None,
        }
    }

    fn list_request(&self) -> Msg {
        Msg::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: self.target.system_id,
            target_component: self.target.component_id,
            mission_type: self.mission_type,
        })
    }

    fn item_request(&self) -> Msg {
        Msg::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq: self.items.len() as u16,
            target_system: self.target.system_id,
            target_component: self.target.component_id,
            mission_type: self.mission_type,
        })
    }

    /// Sends MISSION_REQUEST_LIST.
    pub fn start(&mut self, now: Duration) -> Vec<Msg> {
        self.deadline = Some(now + self.settings.ack_timeout());
        vec![self.list_request()]
    }

    fn finish(&mut self, outcome: Result<Vec<MissionItem>, MissionError>) {
        self.phase = DownloadPhase::Finished;
        self.deadline = None;
        self.outcome = Some(outcome);
    }

    fn next_or_done(&mut self, now: Duration) -> Vec<Msg> {
        self.retries = 0;
        if self.items.len() == self.count {
            let items = std::mem::take(&mut self.items);
            self.finish(Ok(items));
            return vec![ack(
                self.target,
                MavMissionResult::MAV_MISSION_ACCEPTED,
                self.mission_type,
            )];
        }
        self.deadline = Some(now + self.settings.item_timeout());
        vec![self.item_request()]
    }

    /// Feeds one received message.
    pub fn on_message(&mut self, header: &MavHeader, msg: &Msg, now: Duration) -> Vec<Msg> {
        if self.phase == DownloadPhase::Finished || !self.target.sent(header) {
            return Vec::new();
        }
        match msg {
            Msg::MISSION_COUNT(c)
                if self.own.addressed_by(c.target_system, c.target_component)
                    && c.mission_type == self.mission_type =>
            {
                if self.phase == DownloadPhase::List {
                    self.phase = DownloadPhase::Items;
                    self.count = usize::from(c.count);
                    return self.next_or_done(now);
                }
                // A second COUNT answers a re-sent list request: ignore.
                Vec::new()
            }
            Msg::MISSION_ITEM_INT(i)
                if self.phase == DownloadPhase::Items
                    && self.own.addressed_by(i.target_system, i.target_component)
                    && i.mission_type == self.mission_type =>
            {
                if usize::from(i.seq) != self.items.len() {
                    return Vec::new(); // duplicate or stale
                }
                self.items.push(from_wire(i));
                self.next_or_done(now)
            }
            Msg::MISSION_ITEM(i)
                if self.phase == DownloadPhase::Items
                    && self.own.addressed_by(i.target_system, i.target_component)
                    && i.mission_type == self.mission_type =>
            {
                if usize::from(i.seq) != self.items.len() {
                    return Vec::new();
                }
                self.items.push(from_legacy_wire(i));
                self.next_or_done(now)
            }
            Msg::MISSION_ACK(a)
                if self.own.addressed_by(a.target_system, a.target_component)
                    && a.mission_type == self.mission_type =>
            {
                if let Some(nack) = MissionNack::from_result(a.mavtype) {
                    self.finish(Err(MissionError::Rejected {
                        system_id: self.target.system_id,
                        nack,
                        may_hold_partial: false,
                    }));
                }
                Vec::new()
            }
            _ => Vec::new(),
        }
    }

    /// Advances time: re-requests on timeout, fails after too many.
    pub fn on_tick(&mut self, now: Duration) -> Vec<Msg> {
        match self.deadline {
            Some(d) if now >= d => {}
            _ => return Vec::new(),
        }
        // Items get more re-requests than an upload's: at 30 % loss each
        // way an item exchange fails half the time, and 6 tries lost one
        // download in three.
        let limit = match self.phase {
            DownloadPhase::List => self.settings.retries,
            _ => self.settings.retries.max(MIN_ITEM_RETRIES),
        };
        if self.retries >= limit {
            let (phase, timeout_s) = match self.phase {
                DownloadPhase::List => (
                    "the download's mission list request",
                    self.settings.ack_timeout_s,
                ),
                _ => ("the download's item requests", self.settings.item_timeout_s),
            };
            self.finish(Err(MissionError::Timeout {
                system_id: self.target.system_id,
                phase,
                retries: self.retries,
                timeout_s,
                may_hold_partial: false,
            }));
            return Vec::new();
        }
        self.retries += 1;
        match self.phase {
            DownloadPhase::List => {
                self.deadline = Some(now + self.settings.ack_timeout());
                vec![self.list_request()]
            }
            DownloadPhase::Items => {
                self.deadline = Some(now + self.settings.item_timeout());
                vec![self.item_request()]
            }
            DownloadPhase::Finished => Vec::new(),
        }
    }

    /// Abandons the download and tells the vehicle so.
    pub fn cancel(&mut self) -> Vec<Msg> {
        if self.phase == DownloadPhase::Finished {
            return Vec::new();
        }
        self.finish(Err(MissionError::Cancelled {
            system_id: self.target.system_id,
            may_hold_partial: false,
        }));
        vec![ack(
            self.target,
            MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
            self.mission_type,
        )]
    }

    pub fn deadline(&self) -> Option<Duration> {
        self.deadline
    }

    pub fn phase(&self) -> DownloadPhase {
        self.phase
    }

    pub fn progress(&self) -> Progress {
        Progress {
            done: self.items.len(),
            total: self.count,
        }
    }

    pub fn outcome(&self) -> Option<&Result<Vec<MissionItem>, MissionError>> {
        self.outcome.as_ref()
    }

    pub fn take_outcome(&mut self) -> Option<Result<Vec<MissionItem>, MissionError>> {
        self.outcome.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::test_support::{GCS, MT, Step, VEH, play};
    use crate::link::transfer::to_wire;
    use mavlink::dialects::ardupilotmega::*;

    fn wp(i: u16) -> MissionItem {
        MissionItem::waypoint(47.0 + f64::from(i) * 1e-4, 8.0, 20.0)
    }

    fn count(n: u16) -> Msg {
        Msg::MISSION_COUNT(MISSION_COUNT_DATA {
            count: n,
            target_system: 255,
            target_component: 190,
            mission_type: MT,
            opaque_id: 0,
        })
    }

    fn item(seq: u16) -> Msg {
        Msg::MISSION_ITEM_INT(to_wire(&wp(seq), seq, GCS, MT).unwrap())
    }

    fn run(script: &[Step]) -> (Vec<String>, Download) {
        let settings = MissionTransferSettings {
            ack_timeout_s: 1.5,
            item_timeout_s: 0.25,
            retries: 3,
            upload_attempts: 1,
        };
        let mut d = Download::new(GCS, VEH, MT, settings);
        let sent = play(&mut d, script);
        (sent, d)
    }

    #[test]
    fn table_of_download_situations() {
        use Step::*;
        let cases: Vec<(&str, Vec<Step>, Vec<&str>, &str)> = vec![
            (
                "happy path",
                vec![Rx(10, count(2)), Rx(20, item(0)), Rx(30, item(1))],
                vec!["LIST", "REQ0", "REQ1", "ACK0"],
                "Ok(2)",
            ),
            (
                "empty mission is acknowledged at once",
                vec![Rx(10, count(0))],
                vec!["LIST", "ACK0"],
                "Ok(0)",
            ),
            (
                "lost list request is re-sent",
                vec![Tick(1500), Rx(1600, count(1)), Rx(1610, item(0))],
                vec!["LIST", "LIST", "REQ0", "ACK0"],
                "Ok(1)",
            ),
            (
                "lost item is re-requested after the item timeout",
                vec![
                    Rx(10, count(2)),
                    Tick(259),
                    Tick(260),
                    Rx(270, item(0)),
                    Rx(280, item(1)),
                ],
                vec!["LIST", "REQ0", "REQ0", "REQ1", "ACK0"],
                "Ok(2)",
            ),
            (
                "duplicates and a second COUNT are ignored",
                vec![
                    Rx(10, count(2)),
                    Rx(11, count(2)),
                    Rx(20, item(0)),
                    Rx(21, item(0)),
                    Rx(30, item(1)),
                ],
                vec!["LIST", "REQ0", "REQ1", "ACK0"],
                "Ok(2)",
            ),
            (
                "out-of-order item is ignored until the expected one comes",
                vec![
                    Rx(10, count(2)),
                    Rx(20, item(1)),
                    Rx(30, item(0)),
                    Rx(40, item(1)),
                ],
                vec!["LIST", "REQ0", "REQ1", "ACK0"],
                "Ok(2)",
            ),
            (
                "foreign sender is ignored",
                vec![
                    RxFrom(10, Ids::new(9, 1), count(5)),
                    Rx(20, count(1)),
                    RxFrom(25, Ids::new(9, 1), item(0)),
                    Rx(30, item(0)),
                ],
                vec!["LIST", "REQ0", "ACK0"],
                "Ok(1)",
            ),
            (
                "vehicle NACK fails the download",
                vec![
                    Rx(10, count(3)),
                    Rx(20, ack(GCS, MavMissionResult::MAV_MISSION_DENIED, MT)),
                ],
                vec!["LIST", "REQ0"],
                "Rejected { system_id: 1, nack: Denied",
            ),
            (
                "silent vehicle times out after the retries",
                vec![
                    Rx(10, count(3)),
                    Tick(260),
                    Tick(510),
                    Tick(760),
                    Tick(1010),
                    Tick(1260),
                    Tick(1510),
                    Tick(1760),
                    Tick(2010),
                    Tick(2260),
                    Tick(2510),
                    Tick(2760),
                ],
                std::iter::once("LIST")
                    .chain(std::iter::repeat_n("REQ0", 11))
                    .collect(),
                "Timeout { system_id: 1, phase: \"the download's item requests\", retries: 10, timeout_s: 0.25",
            ),
            (
                "cancel sends a cancelling ACK",
                vec![Rx(10, count(3)), Cancel],
                vec!["LIST", "REQ0", "ACK15"],
                "Cancelled",
            ),
        ];
        for (name, script, want_sent, want) in cases {
            let (sent, d) = run(&script);
            assert_eq!(sent, want_sent, "{name}");
            let got = match d.outcome() {
                Some(Ok(items)) => format!("Ok({})", items.len()),
                Some(Err(e)) => format!("{e:?}"),
                None => "unfinished".into(),
            };
            assert!(got.starts_with(want), "{name}: got {got}");
        }
    }

    #[test]
    fn items_come_back_in_order_and_equal() {
        let (_, mut d) = run(&[
            Step::Rx(1, count(3)),
            Step::Rx(2, item(0)),
            Step::Rx(3, item(1)),
            Step::Rx(4, item(2)),
        ]);
        let items = d.take_outcome().unwrap().unwrap();
        for (i, it) in items.iter().enumerate() {
            assert!(it.same_on_vehicle(&wp(i as u16)));
        }
    }
}
