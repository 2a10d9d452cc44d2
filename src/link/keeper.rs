//! The thin async driver of [`super::streams::StreamKeeper`]: follows every
//! vehicle frame the hub receives, sends the requests the keeper says are
//! due (each command in its own task, its answer fed back), and measures
//! each vehicle's command round trip (an estimate of the link latency).
//!
//! Depends on tokio, [`super::hub`] and [`super::streams`].

// REQUEST_DATA_STREAM is deprecated in the XML but is what ArduPilot falls back on.
#![allow(deprecated)]

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use mavlink::dialects::ardupilotmega::{MavCmd, REQUEST_DATA_STREAM_DATA};
use tokio::sync::{broadcast, mpsc};

use super::command::{CommandError, CommandSpec, message_interval};
use super::frame::Msg;
use super::hub::Hub;
use super::streams::{Answer, Request, StreamKeeper};

/// How often due requests are looked for.
const TICK: Duration = Duration::from_millis(100);

#[derive(Default)]
struct Shared {
    keeper: Option<StreamKeeper>,
    /// Per vehicle, the shortest command round trip seen.
    rtt: BTreeMap<u8, Duration>,
}

/// A running stream keeper; the task stops when the last handle is dropped.
#[derive(Clone)]
pub struct Streams {
    shared: Arc<Mutex<Shared>>,
    hub: Hub,
}

impl Streams {
    /// Starts keeping `wanted` (message id, Hz) flowing from every vehicle
    /// `hub` hears; a stream not flowing within `grace` is asked again.
    pub fn spawn(hub: &Hub, wanted: Vec<(u32, f64)>, grace: Duration) -> Streams {
        let shared = Arc::new(Mutex::new(Shared {
            keeper: Some(StreamKeeper::new(wanted, grace)),
            rtt: BTreeMap::new(),
        }));
        let rx = hub.subscribe();
        tokio::spawn(drive(hub.clone(), Arc::downgrade(&shared), rx));
        Streams {
            shared,
            hub: hub.clone(),
        }
    }

    /// The wanted message ids of `sysid` not flowing now.
    pub fn missing(&self, sysid: u8) -> Vec<u32> {
        let now = self.hub.now();
        let s = self.shared.lock().expect("streams lock");
        s.keeper
            .as_ref()
            .map_or_else(Vec::new, |k| k.missing(sysid, now))
    }

    /// The shortest command round trip to `sysid` seen so far.
    pub fn round_trip(&self, sysid: u8) -> Option<Duration> {
        self.shared
            .lock()
            .expect("streams lock")
            .rtt
            .get(&sysid)
            .copied()
    }

    /// Requests sent to `sysid` so far.
    pub fn requests_sent(&self, sysid: u8) -> u64 {
        let s = self.shared.lock().expect("streams lock");
        s.keeper.as_ref().map_or(0, |k| k.requests_sent(sysid))
    }
}

async fn drive(hub: Hub, shared: Weak<Mutex<Shared>>, mut rx: broadcast::Receiver<super::Inbound>) {
    let (answers_tx, mut answers) =
        mpsc::unbounded_channel::<(u8, Request, Answer, Option<Duration>)>();
    let mut tick = tokio::time::interval(TICK);
    loop {
        tokio::select! {
            r = rx.recv() => match r {
                Ok(ib) => {
                    let Ok(sysid) = u8::try_from(ib.header.system_id) else { continue };
                    // Only frames the fleet state took as a vehicle's.
                    if hub.vehicle(sysid).is_none() {
                        continue;
                    }
                    let Some(s) = shared.upgrade() else { return };
                    let mut s = s.lock().expect("streams lock");
                    if let Some(k) = s.keeper.as_mut() {
                        k.on_message(sysid, &ib.msg, ib.at);
                    }
                }
                Err(broadcast::error::RecvError::Lagged(_)) => {}
                Err(broadcast::error::RecvError::Closed) => return,
            },
            Some((sysid, request, answer, rtt)) = answers.recv() => {
                let Some(s) = shared.upgrade() else { return };
                let mut s = s.lock().expect("streams lock");
                if let Some(k) = s.keeper.as_mut() {
                    k.on_answer(sysid, request, answer);
                }
                if let Some(rtt) = rtt {
                    let e = s.rtt.entry(sysid).or_insert(rtt);
                    *e = (*e).min(rtt);
                }
            }
            _ = tick.tick() => {
                let Some(s) = shared.upgrade() else { return };
                let due = {
                    let mut s = s.lock().expect("streams lock");
                    let now = hub.now();
                    s.keeper.as_mut().map_or_else(Vec::new, |k| k.due(now))
                };
                for (sysid, request) in due {
                    send(&hub, sysid, request, answers_tx.clone()).await;
                }
            }
        }
    }
}

type AnswerTx = mpsc::UnboundedSender<(u8, Request, Answer, Option<Duration>)>;

async fn send(hub: &Hub, sysid: u8, request: Request, answers: AnswerTx) {
    let spec = match request {
        Request::DataStream { stream, rate_hz } => {
            let component = hub.vehicle(sysid).map_or(1, |v| v.component_id);
            let msg = Msg::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
                req_message_rate: rate_hz.round().clamp(1.0, f64::from(u16::MAX)) as u16,
                target_system: sysid,
                target_component: component,
                req_stream_id: stream,
                start_stop: 1,
            });
            hub.send_to(sysid, &msg).await;
            return;
        }
        Request::Interval { msg_id, rate_hz } => message_interval(msg_id, rate_hz),
        Request::Once { msg_id } => CommandSpec::Long {
            command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
            params: [msg_id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        },
    };
    let hub = hub.clone();
    tokio::spawn(async move {
        let began = hub.now();
        let r = hub.command(sysid, spec).await;
        let rtt = match &r {
            Ok(ok) if ok.attempts == 1 => Some(hub.now().saturating_sub(began)),
            _ => None,
        };
        let answer = match r {
            Ok(_) => Answer::Accepted,
            Err(CommandError::Refused { .. }) => Answer::Refused,
            Err(_) => Answer::Silent,
        };
        let _ = answers.send((sysid, request, answer, rtt));
    });
}
