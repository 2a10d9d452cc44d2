//! Mission download as an I/O-free state machine: MISSION_REQUEST_LIST →
//! MISSION_COUNT → MISSION_REQUEST_INT for each item in turn → MISSION_ACK.
//!
//! The ground station drives a download: it re-sends the list request while
//! no count comes, re-requests an item on timeout, ignores duplicates,
//! foreign and other-mission-type messages, and acknowledges at the end.
//!
//! By default one item is requested at a time, as the protocol describes.
//! [`Download::with_window`] keeps up to N requests in flight instead
//! (selective repeat): each answer requests the next unrequested item, and
//! a timeout re-requests every item still missing, so at 30 % loss each
//! way a lost exchange costs one timeout per window rather than one per
//! item. Only for vehicles that answer any item request on its own
//! (ArduPilot: `MissionItemProtocol::handle_mission_request_int` keeps no
//! download state).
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
use super::transfer::{
    Ids, MissionError, MissionNack, Progress, RttEstimator, ack, from_legacy_wire, from_wire,
};
use crate::mission::MissionItem;

/// The fewest re-requests of one item before a download gives up.
pub const MIN_ITEM_RETRIES: u32 = 10;

/// Item requests kept in flight for a vehicle that answers any request
/// (see [`Download::with_window`]): a burst a telemetry radio carries
/// (8 items are about 400 bytes).
pub const ARDUPILOT_WINDOW: usize = 8;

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
    /// One slot per item of the count, filled as items arrive.
    slots: Vec<Option<MissionItem>>,
    /// Items received.
    done: usize,
    /// The next item never requested.
    next_seq: usize,
    /// Item requests kept in flight (1: one at a time).
    window: usize,
    count: usize,
    deadline: Option<Duration>,
    /// Timeouts since the last answer (for the back-off and the report).
    retries: u32,
    /// Re-requests over the whole download.
    resends: u32,
    /// When the vehicle last answered (or the download started).
    last_progress: Duration,
    rtt: RttEstimator,
    /// When the request whose answer gives a round-trip sample went out
    /// (only one sent once: Karn's rule).
    awaiting_since: Option<Duration>,
    /// The item whose answer gives that sample (the last one requested;
    /// none for the list): with a window, an earlier item's answer would
    /// take the time since a later request for the round trip.
    sample_seq: Option<usize>,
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
            phase: DownloadPhase::List,
            slots: Vec::new(),
            done: 0,
            next_seq: 0,
            window: 1,
            count: 0,
            deadline: None,
            retries: 0,
            resends: 0,
            last_progress: Duration::ZERO,
            rtt: RttEstimator::new(settings.adaptive_timeouts),
            awaiting_since: None,
            sample_seq: None,
            outcome: None,
            settings,
        }
    }

    fn list_request(&self) -> Msg {
        Msg::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: self.target.system_id,
            target_component: self.target.component_id,
            mission_type: self.mission_type,
        })
    }

    /// Keeps up to `window` item requests in flight (at least 1).
    pub fn with_window(mut self, window: usize) -> Self {
        self.window = window.max(1);
        self
    }

    fn item_request(&self, seq: usize) -> Msg {
        Msg::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq: seq as u16,
            target_system: self.target.system_id,
            target_component: self.target.component_id,
            mission_type: self.mission_type,
        })
    }

    /// Sends MISSION_REQUEST_LIST.
    pub fn start(&mut self, now: Duration) -> Vec<Msg> {
        self.last_progress = now;
        self.arm(now, false);
        vec![self.list_request()]
    }

    /// The fixed timeout of the current phase (the most a measured one
    /// may be) and the re-requests it allows without an answer.
    fn phase_timeout(&self) -> (Duration, u32) {
        match self.phase {
            DownloadPhase::List => (self.settings.ack_timeout(), self.settings.retries),
            // Items get more re-requests than an upload's: at 30 % loss
            // each way an item exchange fails half the time, and 6 tries
            // lost one download in three.
            _ => (
                self.settings.item_timeout(),
                self.settings.retries.max(MIN_ITEM_RETRIES),
            ),
        }
    }

    /// No answer for this long ends the download: the fixed budget of the
    /// settings, whatever the re-request timeouts.
    fn give_up_after(&self) -> Duration {
        let (timeout, retries) = self.phase_timeout();
        timeout.saturating_mul(retries.saturating_add(1))
    }

    /// Sets the timer for the request just sent.
    fn arm(&mut self, now: Duration, resend: bool) {
        let (fixed, _) = self.phase_timeout();
        let timeout = self.rtt.timeout(fixed, self.retries);
        self.awaiting_since = (!resend).then_some(now);
        self.deadline = Some((now + timeout).min(self.last_progress + self.give_up_after()));
    }

    /// An answer came: take the round trip, reset the retry budget.
    fn answered(&mut self, now: Duration, seq: Option<usize>) {
        if seq == self.sample_seq
            && let Some(at) = self.awaiting_since.take()
        {
            self.rtt.sample(now.saturating_sub(at));
        }
        self.retries = 0;
        self.last_progress = now;
    }

    fn finish(&mut self, outcome: Result<Vec<MissionItem>, MissionError>) {
        self.phase = DownloadPhase::Finished;
        self.deadline = None;
        self.outcome = Some(outcome);
    }

    fn next_or_done(&mut self, now: Duration, answered: Option<usize>) -> Vec<Msg> {
        self.answered(now, answered);
        if self.done == self.count {
            let items = std::mem::take(&mut self.slots)
                .into_iter()
                .flatten()
                .collect();
            self.finish(Ok(items));
            return vec![ack(
                self.target,
                MavMissionResult::MAV_MISSION_ACCEPTED,
                self.mission_type,
            )];
        }
        // Fill the window: requests in flight are those sent and not yet
        // answered (`next_seq - done`).
        let mut out = Vec::new();
        while self.next_seq < self.count && self.next_seq - self.done < self.window {
            out.push(self.item_request(self.next_seq));
            self.sample_seq = Some(self.next_seq);
            self.next_seq += 1;
        }
        if !out.is_empty() {
            self.arm(now, false);
        }
        out
    }

    /// Stores item `seq` if it was requested and is still missing.
    fn store(&mut self, seq: u16, item: MissionItem, now: Duration) -> Vec<Msg> {
        let seq = usize::from(seq);
        match self.slots.get_mut(seq) {
            Some(slot @ None) if seq < self.next_seq => {
                *slot = Some(item);
                self.done += 1;
                self.next_or_done(now, Some(seq))
            }
            _ => Vec::new(), // duplicate, stale or never asked for
        }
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
                    self.slots = vec![None; self.count];
                    return self.next_or_done(now, None);
                }
                // A second COUNT answers a re-sent list request: ignore.
                Vec::new()
            }
            Msg::MISSION_ITEM_INT(i)
                if self.phase == DownloadPhase::Items
                    && self.own.addressed_by(i.target_system, i.target_component)
                    && i.mission_type == self.mission_type =>
            {
                self.store(i.seq, from_wire(i), now)
            }
            Msg::MISSION_ITEM(i)
                if self.phase == DownloadPhase::Items
                    && self.own.addressed_by(i.target_system, i.target_component)
                    && i.mission_type == self.mission_type =>
            {
                self.store(i.seq, from_legacy_wire(i), now)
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

    /// Advances time: re-requests on timeout, fails after too long without
    /// an answer.
    pub fn on_tick(&mut self, now: Duration) -> Vec<Msg> {
        match self.deadline {
            Some(d) if now >= d => {}
            _ => return Vec::new(),
        }
        let silent = now.saturating_sub(self.last_progress);
        if silent >= self.give_up_after() {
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
                silent_s: silent.as_secs_f64(),
            }));
            return Vec::new();
        }
        self.retries += 1;
        let out: Vec<Msg> = match self.phase {
            DownloadPhase::List => vec![self.list_request()],
            // Every item requested and still missing (one, one at a time).
            DownloadPhase::Items => (0..self.next_seq)
                .filter(|&s| self.slots[s].is_none())
                .map(|s| self.item_request(s))
                .collect(),
            DownloadPhase::Finished => return Vec::new(),
        };
        self.resends += out.len() as u32;
        self.arm(now, true);
        out
    }

    /// Re-requests sent so far (list and items).
    pub fn resends(&self) -> u32 {
        self.resends
    }

    /// The measured round trip, request to answer.
    pub fn srtt(&self) -> Option<Duration> {
        self.rtt.srtt()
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
            done: self.done,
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
    use crate::link::test_support::{GCS, MT, Step, VEH, header, ms, play};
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
        run_windowed(1, script)
    }

    fn run_windowed(window: usize, script: &[Step]) -> (Vec<String>, Download) {
        let settings = MissionTransferSettings {
            ack_timeout_s: 1.5,
            item_timeout_s: 0.25,
            retries: 3,
            upload_attempts: 1,
            adaptive_timeouts: false,
        };
        let mut d = Download::new(GCS, VEH, MT, settings).with_window(window);
        let sent = play(&mut d, script);
        (sent, d)
    }

    #[test]
    fn table_of_windowed_download_situations() {
        use Step::*;
        let cases: Vec<(&str, Vec<Step>, Vec<&str>)> = vec![
            (
                "three requests in flight, refilled as answers come",
                vec![
                    Rx(10, count(5)),
                    Rx(20, item(0)),
                    Rx(21, item(1)),
                    Rx(22, item(2)),
                    Rx(23, item(3)),
                    Rx(24, item(4)),
                ],
                vec!["LIST", "REQ0", "REQ1", "REQ2", "REQ3", "REQ4", "ACK0"],
            ),
            (
                "one timeout re-requests every missing item; late ones fill their slots",
                vec![
                    Rx(10, count(4)),
                    Rx(20, item(1)),
                    Rx(30, item(2)),
                    Tick(269),
                    Tick(270),
                    Rx(280, item(3)),
                    Rx(290, item(0)),
                ],
                vec![
                    "LIST", "REQ0", "REQ1", "REQ2", "REQ3", "REQ0", "REQ3", "ACK0",
                ],
            ),
            (
                "an item never requested, and duplicates, are ignored",
                vec![
                    Rx(10, count(4)),
                    Rx(20, item(3)),
                    Rx(21, item(0)),
                    Rx(22, item(0)),
                    Rx(23, item(1)),
                    Rx(24, item(2)),
                    Rx(25, item(3)),
                ],
                vec!["LIST", "REQ0", "REQ1", "REQ2", "REQ3", "ACK0"],
            ),
        ];
        for (name, script, want_sent) in cases {
            let (sent, mut d) = run_windowed(3, &script);
            assert_eq!(sent, want_sent, "{name}");
            let items = d.take_outcome().expect(name).expect(name);
            assert_eq!(items.len(), d.progress().total, "{name}");
            for (i, it) in items.iter().enumerate() {
                assert!(it.same_on_vehicle(&wp(i as u16)), "{name}: item {i}");
            }
        }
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

    fn adaptive() -> MissionTransferSettings {
        MissionTransferSettings {
            ack_timeout_s: 1.5,
            item_timeout_s: 0.25,
            retries: 3,
            upload_attempts: 1,
            adaptive_timeouts: true,
        }
    }

    /// With measured timeouts an item is re-requested after the smoothed
    /// round trip plus four deviations, not the fixed 0.25 s; each
    /// unanswered re-request adds that much again, up to the fixed timeout.
    #[test]
    fn measured_timeouts_re_request_after_a_few_round_trips() {
        let mut d = Download::new(GCS, VEH, MT, adaptive());
        d.start(ms(0));
        d.on_message(&header(VEH), &count(3), ms(10));
        d.on_message(&header(VEH), &item(0), ms(20));
        // Samples 10 ms, 10 ms: srtt 10 ms, deviation 3.75 ms -> 25 ms.
        assert_eq!(d.deadline(), Some(ms(45)));
        assert!(d.on_tick(ms(44)).is_empty());
        assert_eq!(d.on_tick(ms(45)).len(), 1);
        assert_eq!(d.deadline(), Some(ms(95)));
        assert_eq!(d.on_tick(ms(95)).len(), 1);
        assert_eq!(d.deadline(), Some(ms(170)));
        // The answer to a re-sent request gives no sample (Karn).
        d.on_message(&header(VEH), &item(1), ms(200));
        assert_eq!(d.srtt(), Some(ms(10)));
        assert_eq!(d.resends(), 2);
        // Back to the measured timeout once answered.
        assert_eq!(d.deadline(), Some(ms(225)));
    }

    /// A vehicle over a link losing `loss` of the messages each way
    /// (seeded), in 10 ms steps: the outcome and the simulated ms it took.
    fn simulate(n: u16, loss: f64, seed: u64, s: MissionTransferSettings) -> (Download, u64) {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut d = Download::new(GCS, VEH, MT, s);
        let mut to_vehicle = d.start(ms(0));
        for t in (10..600_000u64).step_by(10) {
            let mut to_gcs = Vec::new();
            for m in to_vehicle.drain(..) {
                if rng.random_bool(loss) {
                    continue;
                }
                match m {
                    Msg::MISSION_REQUEST_LIST(_) => to_gcs.push(count(n)),
                    Msg::MISSION_REQUEST_INT(r) if r.seq < n => to_gcs.push(item(r.seq)),
                    _ => {}
                }
            }
            for m in to_gcs {
                if !rng.random_bool(loss) {
                    to_vehicle.extend(d.on_message(&header(VEH), &m, ms(t)));
                }
            }
            to_vehicle.extend(d.on_tick(ms(t)));
            if d.outcome().is_some() {
                return (d, t);
            }
        }
        (d, 600_000)
    }

    /// 100 items at 30 % loss each way: every seed completes with the
    /// items in order, and the measured timeouts need a fraction of the
    /// fixed ones' simulated time.
    #[test]
    fn lossy_download_completes_and_measured_timeouts_are_prompt() {
        let fixed = MissionTransferSettings {
            adaptive_timeouts: false,
            ..adaptive()
        };
        for seed in 0..8 {
            let (mut a, a_ms) = simulate(100, 0.3, seed, adaptive());
            let (_, f_ms) = simulate(100, 0.3, seed, fixed.clone());
            let items = a
                .take_outcome()
                .expect("finished")
                .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
            assert_eq!(items.len(), 100);
            for (i, it) in items.iter().enumerate() {
                assert!(it.same_on_vehicle(&wp(i as u16)), "seed {seed} item {i}");
            }
            assert!(a.resends() > 0);
            assert!(a_ms * 3 < f_ms, "seed {seed}: {a_ms} ms vs {f_ms} ms");
        }
    }
}
