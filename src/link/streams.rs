//! Stream bring-up: what a ground station must do before an autopilot
//! tells it anything. ArduPilot sends only HEARTBEAT (and the odd event)
//! until asked, so on the first HEARTBEAT of each vehicle every wanted
//! message is requested with MAV_CMD_SET_MESSAGE_INTERVAL; a stream that
//! does not appear (or stops) is requested again; where the command is
//! refused, or never acknowledged, the request falls back to
//! REQUEST_DATA_STREAM for the stream group that carries the message (or
//! MAV_CMD_REQUEST_MESSAGE for messages in no group); a reboot
//! (time_boot_ms going back) starts it all over.
//!
//! An I/O-free state machine on the caller's monotonic clock; the hub's
//! keeper task ([`super::Hub::keep_streams`]) drives it. Depends on
//! `mavlink` and [`super::fleet`].

// REQUEST_DATA_STREAM is deprecated in the XML but is what ArduPilot falls back on.
#![allow(deprecated)]

use std::collections::BTreeMap;
use std::time::Duration;

use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavDataStream;

use super::fleet::time_boot_ms;
use super::frame::Msg;

/// One request to send to a vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// MAV_CMD_SET_MESSAGE_INTERVAL.
    Interval { msg_id: u32, rate_hz: f64 },
    /// REQUEST_DATA_STREAM (no acknowledgement exists for it).
    DataStream { stream: MavDataStream, rate_hz: f64 },
    /// MAV_CMD_REQUEST_MESSAGE: one copy now.
    Once { msg_id: u32 },
}

/// How a sent [`Request::Interval`] or [`Request::Once`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    Accepted,
    /// Refused, unsupported or failed: the vehicle will not do it this way.
    Refused,
    /// No acknowledgement after the command's re-sends.
    Silent,
}

/// The ArduPilot stream group (REQUEST_DATA_STREAM) that carries a message.
pub fn data_stream_of(msg_id: u32) -> Option<MavDataStream> {
    use MavDataStream::*;
    Some(match msg_id {
        // SYS_STATUS, GPS_RAW_INT, MISSION_CURRENT
        1 | 24 | 42 => MAV_DATA_STREAM_EXTENDED_STATUS,
        // GLOBAL_POSITION_INT, LOCAL_POSITION_NED
        33 | 32 => MAV_DATA_STREAM_POSITION,
        // ATTITUDE
        30 => MAV_DATA_STREAM_EXTRA1,
        // VFR_HUD
        74 => MAV_DATA_STREAM_EXTRA2,
        // SYSTEM_TIME, EXTENDED_SYS_STATE
        2 | 245 => MAV_DATA_STREAM_EXTRA3,
        _ => return None,
    })
}

#[derive(Debug, Clone, Copy)]
struct Stream {
    msg_id: u32,
    rate_hz: f64,
    /// When it was last requested (None: not yet).
    requested_at: Option<Duration>,
    /// A request is out and unanswered.
    in_flight: bool,
    /// When the message last arrived.
    seen_at: Option<Duration>,
    /// Ask with REQUEST_DATA_STREAM / REQUEST_MESSAGE from now on.
    fallback: bool,
    /// SET_MESSAGE_INTERVAL requests left unanswered.
    silent: u32,
    /// Refused both ways: the vehicle does not have it; not asked again
    /// (until a reboot).
    unsupported: bool,
}

impl Stream {
    fn new(msg_id: u32, rate_hz: f64) -> Self {
        Stream {
            msg_id,
            rate_hz,
            requested_at: None,
            in_flight: false,
            seen_at: None,
            fallback: false,
            silent: 0,
            unsupported: false,
        }
    }

    /// Whether it arrived recently enough for its rate.
    fn flowing(&self, now: Duration, grace: Duration) -> bool {
        let period = crate::timing::secs((5.0 / self.rate_hz).clamp(0.0, 60.0));
        self.seen_at
            .is_some_and(|at| now.saturating_sub(at) <= grace.max(period))
    }
}

#[derive(Debug, Clone)]
struct VehicleStreams {
    streams: Vec<Stream>,
    last_boot_ms: Option<u32>,
    requests: u64,
}

/// The wanted streams of every vehicle heard.
#[derive(Debug, Clone)]
pub struct StreamKeeper {
    wanted: Vec<(u32, f64)>,
    /// How long a requested stream may take to appear, and how long a
    /// flowing one may pause, before it is requested again.
    grace: Duration,
    vehicles: BTreeMap<u8, VehicleStreams>,
}

/// After this many unanswered SET_MESSAGE_INTERVALs, fall back.
const SILENT_LIMIT: u32 = 2;

impl StreamKeeper {
    /// `wanted`: (message id, Hz); a rate of 0 is never requested.
    pub fn new(wanted: impl IntoIterator<Item = (u32, f64)>, grace: Duration) -> Self {
        StreamKeeper {
            wanted: wanted
                .into_iter()
                .filter(|(_, hz)| hz.is_finite() && *hz > 0.0)
                .collect(),
            grace,
            vehicles: BTreeMap::new(),
        }
    }

    /// Feeds a message from vehicle `sysid` (the caller passes only frames
    /// of vehicles: those the fleet state accepted). Its first HEARTBEAT
    /// makes the vehicle known.
    pub fn on_message(&mut self, sysid: u8, msg: &Msg, now: Duration) {
        if !self.vehicles.contains_key(&sysid) {
            if !matches!(msg, Msg::HEARTBEAT(_)) {
                return;
            }
            self.vehicles.insert(
                sysid,
                VehicleStreams {
                    streams: self
                        .wanted
                        .iter()
                        .map(|&(id, hz)| Stream::new(id, hz))
                        .collect(),
                    last_boot_ms: None,
                    requests: 0,
                },
            );
        }
        let v = self.vehicles.get_mut(&sysid).expect("inserted above");
        if let Some(tb) = time_boot_ms(msg) {
            if v.last_boot_ms
                .is_some_and(|last| tb.saturating_add(5_000) < last)
            {
                // Rebooted: it forgot every request.
                for s in &mut v.streams {
                    *s = Stream::new(s.msg_id, s.rate_hz);
                }
            }
            v.last_boot_ms = Some(tb);
        }
        let id = msg.message_id();
        for s in v.streams.iter_mut().filter(|s| s.msg_id == id) {
            s.seen_at = Some(now);
        }
    }

    /// The answer to a request [`Self::due`] returned.
    pub fn on_answer(&mut self, sysid: u8, request: Request, answer: Answer) {
        let Some(v) = self.vehicles.get_mut(&sysid) else {
            return;
        };
        let ids: Vec<u32> = match request {
            Request::Interval { msg_id, .. } | Request::Once { msg_id } => vec![msg_id],
            Request::DataStream { .. } => return,
        };
        for s in v.streams.iter_mut().filter(|s| ids.contains(&s.msg_id)) {
            s.in_flight = false;
            match answer {
                Answer::Accepted => s.silent = 0,
                Answer::Refused if matches!(request, Request::Once { .. }) => s.unsupported = true,
                Answer::Refused => s.fallback = true,
                Answer::Silent => {
                    s.silent += 1;
                    if s.silent >= SILENT_LIMIT {
                        s.fallback = true;
                    }
                }
            }
        }
    }

    /// The requests to send now: streams never asked for, and streams
    /// asked for `grace` ago (or flowing once) that are not flowing.
    pub fn due(&mut self, now: Duration) -> Vec<(u8, Request)> {
        let grace = self.grace;
        let mut out = Vec::new();
        for (&sysid, v) in &mut self.vehicles {
            let mut groups: Vec<MavDataStream> = Vec::new();
            for s in &mut v.streams {
                if s.in_flight || s.unsupported || s.flowing(now, grace) {
                    continue;
                }
                if s.requested_at
                    .is_some_and(|at| now.saturating_sub(at) < grace)
                {
                    continue;
                }
                s.requested_at = Some(now);
                let request = if !s.fallback {
                    s.in_flight = true;
                    Request::Interval {
                        msg_id: s.msg_id,
                        rate_hz: s.rate_hz,
                    }
                } else if let Some(stream) = data_stream_of(s.msg_id) {
                    if groups.contains(&stream) {
                        continue;
                    }
                    groups.push(stream);
                    // A group runs at one rate: the fastest wanted in it.
                    let rate_hz = self
                        .wanted
                        .iter()
                        .filter(|(id, _)| data_stream_of(*id) == Some(stream))
                        .map(|w| w.1)
                        .fold(0.0, f64::max);
                    Request::DataStream { stream, rate_hz }
                } else {
                    s.in_flight = true;
                    Request::Once { msg_id: s.msg_id }
                };
                v.requests += 1;
                out.push((sysid, request));
            }
        }
        out
    }

    /// The wanted messages of `sysid` that are not flowing now (every one
    /// of them for a vehicle never heard).
    pub fn missing(&self, sysid: u8, now: Duration) -> Vec<u32> {
        match self.vehicles.get(&sysid) {
            None => self.wanted.iter().map(|w| w.0).collect(),
            Some(v) => v
                .streams
                .iter()
                .filter(|s| !s.flowing(now, self.grace))
                .map(|s| s.msg_id)
                .collect(),
        }
    }

    /// Requests sent to `sysid` so far.
    pub fn requests_sent(&self, sysid: u8) -> u64 {
        self.vehicles.get(&sysid).map_or(0, |v| v.requests)
    }
}

/// A message id's MAVLink name (for "still missing: ..." lines).
pub fn message_name(msg_id: u32) -> String {
    Msg::default_message_from_id(msg_id)
        .map(|m| m.message_name().to_string())
        .unwrap_or_else(|| format!("message {msg_id}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        GLOBAL_POSITION_INT_DATA, HEARTBEAT_DATA, SYSTEM_TIME_DATA,
    };

    fn s(ms: u64) -> Duration {
        Duration::from_millis(ms)
    }
    fn hb() -> Msg {
        Msg::HEARTBEAT(HEARTBEAT_DATA::default())
    }
    fn gpi(tb: u32) -> Msg {
        Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: tb,
            ..Default::default()
        })
    }
    fn keeper() -> StreamKeeper {
        StreamKeeper::new([(33, 10.0), (2, 2.0), (242, 0.5), (30, 0.0)], s(3000))
    }

    #[test]
    fn asks_for_every_wanted_stream_on_the_first_heartbeat_only() {
        let mut k = keeper();
        k.on_message(1, &gpi(10), s(0));
        assert!(k.due(s(0)).is_empty(), "a position before any HEARTBEAT");
        k.on_message(1, &hb(), s(10));
        let due = k.due(s(10));
        assert_eq!(
            due,
            vec![
                (
                    1,
                    Request::Interval {
                        msg_id: 33,
                        rate_hz: 10.0
                    }
                ),
                (
                    1,
                    Request::Interval {
                        msg_id: 2,
                        rate_hz: 2.0
                    }
                ),
                (
                    1,
                    Request::Interval {
                        msg_id: 242,
                        rate_hz: 0.5
                    }
                ),
            ],
            "rate 0 is never requested"
        );
        assert!(k.due(s(20)).is_empty(), "in flight");
        assert_eq!(k.missing(1, s(20)), vec![33, 2, 242]);
    }

    #[test]
    fn a_stream_that_does_not_appear_is_asked_again_and_one_that_flows_is_not() {
        let mut k = keeper();
        k.on_message(1, &hb(), s(0));
        for (_, r) in k.due(s(0)) {
            k.on_answer(1, r, Answer::Accepted);
        }
        k.on_message(1, &gpi(100), s(500));
        k.on_message(1, &Msg::SYSTEM_TIME(SYSTEM_TIME_DATA::default()), s(500));
        assert!(k.due(s(2000)).is_empty(), "within the grace");
        k.on_message(1, &gpi(3400), s(3400));
        let again: Vec<u32> = k
            .due(s(3600))
            .into_iter()
            .map(|(_, r)| match r {
                Request::Interval { msg_id, .. } => msg_id,
                other => panic!("{other:?}"),
            })
            .collect();
        // SYSTEM_TIME (2 Hz) stopped at 0.5 s; HOME_POSITION never came.
        assert_eq!(again, vec![2, 242]);
        assert_eq!(k.missing(1, s(3600)), vec![2, 242]);
    }

    #[test]
    fn a_refused_or_unanswered_interval_falls_back_to_the_data_stream() {
        let mut k = keeper();
        k.on_message(7, &hb(), s(0));
        for (_, r) in k.due(s(0)) {
            let a = match r {
                Request::Interval { msg_id: 33, .. } => Answer::Refused,
                _ => Answer::Silent,
            };
            k.on_answer(7, r, a);
        }
        let due = k.due(s(3000));
        assert!(due.contains(&(
            7,
            Request::DataStream {
                stream: MavDataStream::MAV_DATA_STREAM_POSITION,
                rate_hz: 10.0
            }
        )));
        // One silence is not enough to give up on the command.
        assert!(due.contains(&(
            7,
            Request::Interval {
                msg_id: 2,
                rate_hz: 2.0
            }
        )));
        for (_, r) in due {
            k.on_answer(7, r, Answer::Silent);
        }
        let due = k.due(s(6000));
        assert!(due.contains(&(
            7,
            Request::DataStream {
                stream: MavDataStream::MAV_DATA_STREAM_EXTRA3,
                rate_hz: 2.0
            }
        )));
        // HOME_POSITION is in no group: asked for once instead.
        assert!(due.contains(&(7, Request::Once { msg_id: 242 })));
        // Refused that way too: the vehicle has no such message; not asked again.
        k.on_answer(7, Request::Once { msg_id: 242 }, Answer::Refused);
        assert!(
            !k.due(s(9000))
                .iter()
                .any(|r| matches!(r.1, Request::Once { msg_id: 242 }))
        );
        assert!(
            k.missing(7, s(9000)).contains(&242),
            "still reported missing"
        );
    }

    #[test]
    fn a_reboot_starts_over() {
        let mut k = keeper();
        k.on_message(1, &hb(), s(0));
        for (_, r) in k.due(s(0)) {
            k.on_answer(1, r, Answer::Accepted);
        }
        k.on_message(1, &gpi(60_000), s(100));
        k.on_message(1, &gpi(200), s(200));
        // Everything not flowing is asked again at once, no grace wait.
        assert_eq!(k.due(s(300)).len(), 2);
        assert_eq!(k.requests_sent(1), 5);
    }

    #[test]
    fn names_messages() {
        assert_eq!(message_name(33), "GLOBAL_POSITION_INT");
        assert_eq!(message_name(2), "SYSTEM_TIME");
    }
}
