//! The hub: owns every endpoint, turns received bytes into frames (checking
//! CRCs and, with a key, signatures), keeps the fleet state and the route of
//! each system id (endpoint and source address), records a tlog, sends our
//! HEARTBEAT, and drives the protocol state machines with thin async loops.
//!
//! This is the only part of the link layer with tasks, sockets and a clock.
//! Depends on tokio and the other `link` modules; knows nothing of planning.
//! The transfers (upload, download, command, parameter read) are in
//! `hub/transfers.rs`.

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavMissionType, MavModeFlag, MavState, MavType,
};
use tokio::sync::{broadcast, mpsc, watch};

use super::command::{
    CommandError, CommandExchange, CommandOk, CommandSpec, ModeFamily, mode_number, set_mode,
};
use super::download::Download;
use super::endpoint::{self, Chunk, EndpointError, EndpointSpec, Opened, Peer};
use super::fleet::{Fleet, VehicleState, VehicleView};
use super::frame::{Encoder, FrameSplitter, Msg, Pulled};
use super::settings::{LinkSettings, SettingsError};
use super::signing::{Signer, Verifier};
use super::tlog::{TlogError, TlogWriter, now_us};
use super::transfer::{
    Ids, MissionError, MissionNack, Progress, TransferStats, split_home, verify, with_home,
};
use super::upload::{Upload, UploadReport};
use crate::exit::{self, Coded};
use crate::mission::Mission;

/// How long a requested stream may take to appear (ArduPilot: LOCAL_POSITION_NED
/// only once the EKF has an origin) before it is requested again.
const STREAM_GRACE: Duration = Duration::from_secs(3);

/// Failures of the hub itself.
#[derive(Debug, thiserror::Error)]
pub enum HubError {
    #[error(transparent)]
    Settings(#[from] SettingsError),
    #[error(transparent)]
    Endpoint(#[from] EndpointError),
    #[error("link.endpoints is empty: give at least one connection string")]
    NoEndpoints,
    #[error("no HEARTBEAT from vehicle {system_id} within {waited_s} s")]
    VehicleNotSeen { system_id: u8, waited_s: f64 },
    /// `signing` says what signing dropped (empty when nothing was).
    #[error("no vehicle heard within {waited_s} s (--wait-s) on {endpoints}{signing}")]
    NoVehicle {
        waited_s: f64,
        endpoints: String,
        signing: String,
    },
    #[error(transparent)]
    Tlog(#[from] TlogError),
}

impl Coded for HubError {
    fn exit_code(&self) -> u8 {
        match self {
            Self::Settings(e) => e.exit_code(),
            Self::Endpoint(e) => e.exit_code(),
            Self::NoEndpoints => exit::BAD_INPUT,
            Self::VehicleNotSeen { .. } | Self::NoVehicle { .. } => exit::LINK,
            Self::Tlog(e) => e.exit_code(),
        }
    }
}

/// A frame received from a vehicle (or anyone else).
#[derive(Debug, Clone)]
pub struct Inbound {
    pub endpoint: usize,
    pub header: MavHeader,
    pub msg: Msg,
    /// Hub time of arrival.
    pub at: Duration,
}

/// A received frame as it came in (signature intact), for forwarding
/// ([`super::forward`]).
#[derive(Debug, Clone)]
pub struct RawFrame {
    pub endpoint: usize,
    pub system_id: u32,
    pub bytes: Vec<u8>,
}

/// Traffic counters.
#[derive(Debug, Default)]
pub struct HubStats {
    pub frames_in: AtomicU64,
    pub frames_out: AtomicU64,
    /// Bytes between frames that were not a valid frame.
    pub garbage_bytes: AtomicU64,
    /// CRC-valid frames whose payload this dialect cannot decode.
    pub undecodable: AtomicU64,
}

/// A protocol machine's receive side: called on the receive path with each
/// frame of its vehicle, it returns the replies, which go out at once on
/// the path the frame came in on (no hand-off to another task per item).
type Handler = Arc<dyn Fn(&Inbound) -> Vec<Msg> + Send + Sync>;

/// System id → (subscription id, handler) of its protocol drivers.
type VehicleSubs = HashMap<u8, Vec<(u64, Handler)>>;

struct Inner {
    own: Ids,
    settings: LinkSettings,
    start: Instant,
    encoder: Mutex<Encoder>,
    endpoints: Vec<Opened>,
    /// system id → (endpoint, peer) of its latest frame.
    routes: Mutex<HashMap<u8, (usize, Peer)>>,
    /// Frames dropped by signing, per (system id, where from): [unsigned,
    /// bad signature]; at most [`MAX_REJECT_SOURCES`] sources, the rest
    /// counted under system id 0, "elsewhere".
    rejects: Mutex<BTreeMap<(u32, String), [u64; 2]>>,
    /// UDP source addresses heard on each endpoint (for broadcasts),
    /// bounded against floods ([`super::peers`]).
    udp_peers: Mutex<Vec<super::peers::PeerTable>>,
    fleet: Mutex<Fleet>,
    tlog: Mutex<Option<TlogWriter<std::fs::File>>>,
    verifier: Option<Verifier>,
    events: broadcast::Sender<Inbound>,
    /// Per system id: the protocol drivers waiting for its frames. Frames
    /// go only to their own vehicle's drivers, so many parallel transfers
    /// cost O(vehicles), not O(vehicles²) as with one broadcast.
    by_vehicle: Mutex<VehicleSubs>,
    next_sub: AtomicU64,
    stats: HubStats,
    /// Raw-frame subscribers ([`Hub::subscribe_raw`]).
    raw_subs: Mutex<Vec<mpsc::Sender<RawFrame>>>,
}

/// One protocol driver's registration for its vehicle's frames;
/// unregisters on drop.
struct VehicleSubscription {
    inner: Arc<Inner>,
    system_id: u8,
    id: u64,
}

impl Drop for VehicleSubscription {
    fn drop(&mut self) {
        let mut subs = self.inner.by_vehicle.lock().expect("subs lock");
        if let Some(list) = subs.get_mut(&self.system_id) {
            list.retain(|(id, _)| *id != self.id);
            if list.is_empty() {
                subs.remove(&self.system_id);
            }
        }
    }
}

/// A handle on the running link; cheap to clone.
#[derive(Clone)]
pub struct Hub {
    inner: Arc<Inner>,
}

mod transfers;
pub use transfers::{FleetUpload, UploadOptions};

impl Hub {
    /// Validates the settings, opens every endpoint and starts the receive
    /// and heartbeat tasks. Must run inside a tokio runtime.
    pub async fn open(settings: LinkSettings) -> Result<Self, HubError> {
        settings.validate()?;
        if settings.endpoints.is_empty() {
            return Err(HubError::NoEndpoints);
        }
        let key = settings.signing_key_bytes()?;
        // The readers start before the hub exists; they wait for it.
        let (ready, hub_rx) = watch::channel(None);
        let sink = HubSink {
            hub: hub_rx,
            inner: None,
            splitter: FrameSplitter::new(),
        };
        let mut endpoints = Vec::new();
        for (i, text) in settings.endpoints.iter().enumerate() {
            let spec = EndpointSpec::parse(text)?;
            endpoints.push(endpoint::open(spec, i, sink.clone()).await?);
        }
        drop(sink);
        let own = Ids::new(settings.system_id, settings.component_id);
        let (events, _) = broadcast::channel(8192);
        let inner = Arc::new(Inner {
            own,
            start: Instant::now(),
            encoder: Mutex::new(Encoder::new(
                own.system_id,
                own.component_id,
                key.map(|k| Signer::new(k, settings.signing_link_id)),
            )),
            udp_peers: Mutex::new(vec![Default::default(); endpoints.len()]),
            rejects: Mutex::new(BTreeMap::new()),
            endpoints,
            routes: Mutex::new(HashMap::new()),
            fleet: Mutex::new(Fleet::new(own.system_id, settings.stale_after())),
            tlog: Mutex::new(None),
            verifier: key.map(Verifier::new),
            events,
            by_vehicle: Mutex::new(HashMap::new()),
            next_sub: AtomicU64::new(0),
            stats: HubStats::default(),
            raw_subs: Mutex::new(Vec::new()),
            settings,
        });
        let hub = Self { inner };
        ready.send_replace(Some(Arc::downgrade(&hub.inner)));
        tokio::spawn(heartbeat_loop(Arc::downgrade(&hub.inner)));
        Ok(hub)
    }

    /// Hub time: since the hub was opened.
    pub fn now(&self) -> Duration {
        self.inner.start.elapsed()
    }

    pub fn own_ids(&self) -> Ids {
        self.inner.own
    }

    pub fn settings(&self) -> &LinkSettings {
        &self.inner.settings
    }

    /// The bound local address of endpoint `i` (UDP and tcpin).
    pub fn local_addr(&self, i: usize) -> Option<SocketAddr> {
        self.inner.endpoints.get(i).and_then(|e| e.local_addr)
    }

    pub fn stats(&self) -> &HubStats {
        &self.inner.stats
    }

    /// Frames dropped by signing: (unsigned, wrongly signed).
    pub fn signing_dropped(&self) -> (u64, u64) {
        self.inner
            .verifier
            .as_ref()
            .map(Verifier::dropped)
            .unwrap_or((0, 0))
    }

    /// Every received frame from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<Inbound> {
        self.inner.events.subscribe()
    }

    /// Every valid frame received from now on, raw (a full queue drops
    /// frames, as a lossy link would).
    pub fn subscribe_raw(&self) -> mpsc::Receiver<RawFrame> {
        let (tx, rx) = mpsc::channel(4096);
        self.inner.raw_subs.lock().expect("raw lock").push(tx);
        rx
    }

    /// The endpoint and address a vehicle was last heard on.
    fn route_of(&self, system_id: u8) -> Option<(usize, Peer)> {
        self.inner
            .routes
            .lock()
            .expect("routes lock")
            .get(&system_id)
            .copied()
    }

    /// Sends a frame as it is (someone else's, signature intact) to one
    /// vehicle's route; false if the vehicle has not been heard.
    pub async fn send_raw_to(&self, system_id: u8, bytes: &[u8]) -> bool {
        let route = self.route_of(system_id);
        let Some(route) = route else { return false };
        self.inner.send_bytes(Some(route), bytes).await;
        true
    }

    /// Sends a frame as it is on every endpoint to every peer.
    pub async fn broadcast_raw(&self, bytes: &[u8]) {
        self.inner.send_bytes(None, bytes).await;
    }

    fn subscribe_vehicle(&self, system_id: u8, handler: Handler) -> VehicleSubscription {
        let id = self.inner.next_sub.fetch_add(1, Ordering::Relaxed);
        self.inner
            .by_vehicle
            .lock()
            .expect("subs lock")
            .entry(system_id)
            .or_default()
            .push((id, handler));
        VehicleSubscription {
            inner: self.inner.clone(),
            system_id,
            id,
        }
    }

    pub fn fleet_view(&self) -> Vec<VehicleView> {
        let now = self.now();
        self.inner.fleet.lock().expect("fleet lock").view(now)
    }

    pub fn vehicle(&self, system_id: u8) -> Option<VehicleState> {
        self.inner
            .fleet
            .lock()
            .expect("fleet lock")
            .get(system_id)
            .cloned()
    }

    /// Starts recording every frame received and sent into a tlog.
    pub fn record_tlog(&self, path: &Path) -> Result<(), HubError> {
        let w = TlogWriter::create(path)?;
        *self.inner.tlog.lock().expect("tlog lock") = Some(w);
        Ok(())
    }

    /// Flushes and closes the tlog, if recording.
    pub fn stop_tlog(&self) -> Result<(), HubError> {
        if let Some(mut w) = self.inner.tlog.lock().expect("tlog lock").take() {
            w.flush()?;
        }
        Ok(())
    }

    /// Sends a message to one vehicle, on its own endpoint and address.
    /// False if the vehicle has not been heard yet.
    pub async fn send_to(&self, system_id: u8, msg: &Msg) -> bool {
        let route = self.route_of(system_id);
        let Some((ep, peer)) = route else {
            return false;
        };
        self.inner.send(Some((ep, peer)), msg).await;
        true
    }

    /// Sends a message on every endpoint to every peer.
    pub async fn broadcast(&self, msg: &Msg) {
        self.inner.send(None, msg).await;
    }

    /// Waits until a HEARTBEAT of `system_id` has been seen.
    pub async fn wait_for_vehicle(
        &self,
        system_id: u8,
        timeout: Duration,
    ) -> Result<VehicleState, HubError> {
        let mut rx = self.subscribe();
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            if let Some(v) = self.vehicle(system_id)
                && v.heartbeat.is_some()
            {
                return Ok(v);
            }
            match tokio::time::timeout_at(deadline, rx.recv()).await {
                Err(_) => {
                    return Err(HubError::VehicleNotSeen {
                        system_id,
                        waited_s: timeout.as_secs_f64(),
                    });
                }
                Ok(Err(broadcast::error::RecvError::Closed)) => {
                    return Err(HubError::VehicleNotSeen {
                        system_id,
                        waited_s: timeout.as_secs_f64(),
                    });
                }
                Ok(_) => {}
            }
        }
    }

    /// Starts keeping the configured streams ([`LinkSettings::wanted_streams`])
    /// flowing from every vehicle heard, from its first HEARTBEAT on.
    pub fn keep_streams(&self) -> super::Streams {
        super::Streams::spawn(self, self.inner.settings.wanted_streams(), STREAM_GRACE)
    }

    /// Requests the configured message rates from one vehicle, once.
    pub async fn request_rates(
        &self,
        system_id: u8,
    ) -> Vec<(String, Result<CommandOk, CommandError>)> {
        let mut out = Vec::new();
        for (id, hz) in self.inner.settings.wanted_streams() {
            let r = self
                .command(system_id, super::command::message_interval(id, hz))
                .await;
            out.push((super::streams::message_name(id), r));
        }
        out
    }
}

/// Sources of signing rejects told apart (bounded against floods).
const MAX_REJECT_SOURCES: usize = 16;

impl Hub {
    /// What signing dropped, for an error that a vehicle was never heard:
    /// "" when nothing was; else how many frames, from which system and
    /// address, and why (unsigned, or a signature that does not verify:
    /// another key, or a replayed timestamp).
    pub fn signing_note(&self) -> String {
        let r = self.inner.rejects.lock().expect("rejects lock");
        if r.is_empty() {
            return String::new();
        }
        let total: u64 = r.values().map(|c| c[0] + c[1]).sum();
        let parts: Vec<String> = r
            .iter()
            .map(|((sys, from), [unsigned, bad])| {
                let who = if *sys == 0 && from == "elsewhere" {
                    "other sources".to_string()
                } else {
                    format!("system {sys} at {from}")
                };
                let mut why = Vec::new();
                if *unsigned > 0 {
                    why.push(format!("{unsigned} unsigned"));
                }
                if *bad > 0 {
                    why.push(format!(
                        "{bad} with a signature that does not verify (another key, or replayed)"
                    ));
                }
                format!("{who}: {}", why.join(", "))
            })
            .collect();
        format!(
            "; signing dropped {total} frames: {} (is the same key set on both sides?)",
            parts.join("; ")
        )
    }
}

impl Inner {
    fn note_reject(&self, system_id: u32, peer: Peer, why: super::signing::Rejection) {
        let from = match peer {
            Peer::Udp(a) => a.to_string(),
            Peer::Stream(n) => format!("stream {n}"),
        };
        let mut r = self.rejects.lock().expect("rejects lock");
        let key = if r.len() < MAX_REJECT_SOURCES || r.contains_key(&(system_id, from.clone())) {
            (system_id, from)
        } else {
            (0, "elsewhere".to_string())
        };
        let c = r.entry(key).or_default();
        match why {
            super::signing::Rejection::Unsigned => c[0] += 1,
            super::signing::Rejection::BadSignature => c[1] += 1,
        }
    }

    async fn send(&self, to: Option<(usize, Peer)>, msg: &Msg) {
        let raw = self.encoder.lock().expect("encoder lock").encode(msg);
        self.send_bytes(to, raw.raw_bytes()).await;
    }

    async fn send_bytes(&self, to: Option<(usize, Peer)>, bytes: &[u8]) {
        if let Some(w) = self.tlog.lock().expect("tlog lock").as_mut() {
            let _ = w.write_frame(now_us(), bytes);
        }
        match to {
            Some((ep, peer)) => {
                if let Some(e) = self.endpoints.get(ep) {
                    e.sender.send(Some(peer), &[], bytes).await;
                    self.stats.frames_out.fetch_add(1, Ordering::Relaxed);
                }
            }
            None => {
                for (i, e) in self.endpoints.iter().enumerate() {
                    let now = self.start.elapsed();
                    let peers = self.udp_peers.lock().expect("peers lock")[i].recent(now);
                    e.sender.send(None, &peers, bytes).await;
                    self.stats.frames_out.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }

    fn heartbeat(&self) -> Msg {
        Msg::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }
}

async fn heartbeat_loop(inner: std::sync::Weak<Inner>) {
    let period = match inner.upgrade() {
        Some(i) => i.settings.heartbeat_period(),
        None => return,
    };
    let mut tick = tokio::time::interval(period);
    loop {
        tick.tick().await;
        let Some(i) = inner.upgrade() else { return };
        let hb = i.heartbeat();
        i.send(None, &hb).await;
    }
}

/// One endpoint reader's way into the hub: each reader task (a UDP
/// socket, a TCP client, a serial line) splits and handles its own bytes,
/// so a frame is decoded, routed and answered by the protocol machines on
/// the task that read it.
struct HubSink {
    hub: watch::Receiver<Option<std::sync::Weak<Inner>>>,
    inner: Option<std::sync::Weak<Inner>>,
    splitter: FrameSplitter,
}

impl Clone for HubSink {
    /// A fresh splitter: the bytes of one reader never mix with another's.
    fn clone(&self) -> Self {
        Self {
            hub: self.hub.clone(),
            inner: self.inner.clone(),
            splitter: FrameSplitter::new(),
        }
    }
}

impl endpoint::ChunkSink for HubSink {
    async fn deliver(&mut self, chunk: Chunk) -> bool {
        if self.inner.is_none() {
            match self.hub.wait_for(Option::is_some).await {
                Ok(w) => self.inner = w.clone(),
                Err(_) => return false,
            }
        }
        let Some(inner) = self.inner.as_ref().and_then(std::sync::Weak::upgrade) else {
            return false;
        };
        inner.receive(chunk, &mut self.splitter).await;
        true
    }
}

impl Inner {
    /// Handles one chunk read by an endpoint: frames are checked, recorded,
    /// routed, fed to the fleet state and to the vehicle's protocol
    /// machines, whose replies go straight back.
    async fn receive(&self, chunk: Chunk, splitter: &mut FrameSplitter) {
        let inner = self;
        let before = splitter.skipped_bytes;
        splitter.push(&chunk.bytes);
        let at = inner.start.elapsed();
        while let Pulled::Frame(slot) = splitter.pull() {
            if let Some(v) = &inner.verifier
                && let Err(why) = v.check(slot.v2())
            {
                inner.note_reject(slot.header().system_id, chunk.peer, why);
                continue;
            }
            if let Some(w) = inner.tlog.lock().expect("tlog lock").as_mut() {
                let _ = w.write_frame(now_us(), slot.bytes());
            }
            let header = slot.header();
            {
                let mut subs = inner.raw_subs.lock().expect("raw lock");
                if !subs.is_empty() {
                    let raw = RawFrame {
                        endpoint: chunk.endpoint,
                        system_id: header.system_id,
                        bytes: slot.bytes().to_vec(),
                    };
                    subs.retain(|tx| {
                        !matches!(
                            tx.try_send(raw.clone()),
                            Err(mpsc::error::TrySendError::Closed(_))
                        )
                    });
                }
            }
            let Ok(msg) = slot.decode() else {
                inner.stats.undecodable.fetch_add(1, Ordering::Relaxed);
                continue;
            };
            inner.stats.frames_in.fetch_add(1, Ordering::Relaxed);
            if let Ok(sys) = u8::try_from(header.system_id)
                && sys != inner.own.system_id
            {
                inner
                    .routes
                    .lock()
                    .expect("routes lock")
                    .insert(sys, (chunk.endpoint, chunk.peer));
            }
            if let Peer::Udp(addr) = chunk.peer {
                let routes = inner.routes.lock().expect("routes lock");
                let is_route = |a: &SocketAddr| {
                    routes
                        .values()
                        .any(|r| *r == (chunk.endpoint, Peer::Udp(*a)))
                };
                inner.udp_peers.lock().expect("peers lock")[chunk.endpoint]
                    .heard(addr, at, is_route);
            }
            inner
                .fleet
                .lock()
                .expect("fleet lock")
                .update(&header, &msg, at);
            let ib = Inbound {
                endpoint: chunk.endpoint,
                header,
                msg,
                at,
            };
            // The vehicle's protocol machines answer here, on the receive
            // path, and their replies go back the way the frame came.
            let replies: Vec<Msg> = match u8::try_from(header.system_id) {
                Ok(sys) => inner
                    .by_vehicle
                    .lock()
                    .expect("subs lock")
                    .get(&sys)
                    .map(|list| list.iter().flat_map(|(_, h)| h(&ib)).collect())
                    .unwrap_or_default(),
                Err(_) => Vec::new(),
            };
            for m in &replies {
                inner.send(Some((chunk.endpoint, chunk.peer)), m).await;
            }
            if inner.events.receiver_count() > 0 {
                let _ = inner.events.send(ib);
            }
        }
        if chunk.datagram {
            splitter.discard_partial();
        }
        inner
            .stats
            .garbage_bytes
            .fetch_add(splitter.skipped_bytes - before, Ordering::Relaxed);
    }
}
