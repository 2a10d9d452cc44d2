//! The hub: owns every endpoint, turns received bytes into frames (checking
//! CRCs and, with a key, signatures), keeps the fleet state and the route of
//! each system id (endpoint and source address), records a tlog, sends our
//! HEARTBEAT, and drives the protocol state machines with thin async loops.
//!
//! This is the only part of the link layer with tasks, sockets and a clock.
//! Depends on tokio and the other `link` modules; knows nothing of planning.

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

/// Upload options.
#[derive(Debug, Clone, Copy)]
pub struct UploadOptions {
    /// Read the mission back and compare item by item.
    pub verify: bool,
    pub mission_type: MavMissionType,
    /// Seconds to wait for the vehicle's first HEARTBEAT (needed to know
    /// its autopilot and address).
    pub wait_vehicle_s: f64,
}

impl Default for UploadOptions {
    fn default() -> Self {
        Self {
            verify: false,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            wait_vehicle_s: 10.0,
        }
    }
}

/// Uploads running concurrently to many vehicles, each with its own
/// progress channel (for one progress bar per vehicle).
pub struct FleetUpload {
    /// Per system id: items handed over so far.
    pub progress: std::collections::BTreeMap<u8, watch::Receiver<Progress>>,
    tasks: tokio::task::JoinSet<(u8, Result<UploadReport, MissionError>)>,
}

impl FleetUpload {
    /// Waits for every upload; results sorted by system id.
    pub async fn finish(mut self) -> Vec<(u8, Result<UploadReport, MissionError>)> {
        let mut out = Vec::new();
        while let Some(r) = self.tasks.join_next().await {
            match r {
                Ok(v) => out.push(v),
                // A panicked upload task is a bug; surface it as such.
                Err(e) => std::panic::resume_unwind(e.into_panic()),
            }
        }
        out.sort_by_key(|(id, _)| *id);
        out
    }
}

/// The common shape of the protocol state machines, for one driver loop.
trait Machine {
    fn on_message(&mut self, header: &MavHeader, msg: &Msg, now: Duration) -> Vec<Msg>;
    fn on_tick(&mut self, now: Duration) -> Vec<Msg>;
    fn deadline(&self) -> Option<Duration>;
    fn finished(&self) -> bool;
    fn progress(&self) -> Progress;
}

/// The machines share these inherent methods; this forwards them to the trait.
macro_rules! impl_machine {
    ($t:ty, $progress:expr) => {
        impl Machine for $t {
            fn on_message(&mut self, h: &MavHeader, m: &Msg, now: Duration) -> Vec<Msg> {
                <$t>::on_message(self, h, m, now)
            }
            fn on_tick(&mut self, now: Duration) -> Vec<Msg> {
                <$t>::on_tick(self, now)
            }
            fn deadline(&self) -> Option<Duration> {
                <$t>::deadline(self)
            }
            fn finished(&self) -> bool {
                self.outcome().is_some()
            }
            fn progress(&self) -> Progress {
                $progress(self)
            }
        }
    };
}

impl_machine!(Upload, Upload::progress);
impl_machine!(Download, Download::progress);
// A command has no item progress to report.
impl_machine!(CommandExchange, |_: &CommandExchange| Progress::default());
impl_machine!(super::param::ParamRead, |_: &super::param::ParamRead| {
    Progress::default()
});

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

    /// Runs one state machine to completion against `system_id` and hands
    /// it back.
    ///
    /// The machine's messages are fed on the receive path itself (see
    /// [`Handler`]): a MISSION_REQUEST is answered by the task that
    /// received it, with no per-item wake-up of this task (on a
    /// multi-threaded runtime that hand-off crossed threads, and cost more
    /// than the protocol). Progress is published from there too. This task
    /// only runs the timers and wakes once the machine is finished.
    async fn drive<M: Machine + Send + 'static>(
        &self,
        system_id: u8,
        mut machine: M,
        start: impl FnOnce(&mut M, Duration) -> Vec<Msg>,
        progress: Option<&watch::Sender<Progress>>,
    ) -> Result<M, MissionError> {
        let first = start(&mut machine, self.now());
        let shared = Arc::new(Mutex::new(machine));
        let done = Arc::new(tokio::sync::Notify::new());
        let handler: Handler = {
            let (shared, done) = (shared.clone(), done.clone());
            let progress = progress.cloned();
            Arc::new(move |ib: &Inbound| {
                let mut m = shared.lock().expect("machine lock");
                if m.finished() {
                    return Vec::new();
                }
                let out = m.on_message(&ib.header, &ib.msg, ib.at);
                if let Some(p) = &progress {
                    // Wakes a watcher only when an item was handed over.
                    let now = m.progress();
                    p.send_if_modified(|old| std::mem::replace(old, now) != now);
                }
                if m.finished() {
                    done.notify_one();
                }
                out
            })
        };
        // Registered before the first send so no reply can slip past.
        let sub = self.subscribe_vehicle(system_id, handler);
        for m in &first {
            if !self.send_to(system_id, m).await {
                return Err(MissionError::UnknownVehicle {
                    system_id,
                    signing: self.signing_note(),
                });
            }
        }
        loop {
            let deadline = {
                let m = shared.lock().expect("machine lock");
                if m.finished() {
                    break;
                }
                m.deadline()
            };
            let Some(deadline) = deadline else { break };
            let wake = self.inner.start + deadline;
            tokio::select! {
                _ = done.notified() => {}
                _ = tokio::time::sleep_until(tokio::time::Instant::from_std(wake)) => {}
            }
            // The machine ignores a tick before its deadline (which each
            // answered request pushes back).
            let out = shared.lock().expect("machine lock").on_tick(self.now());
            for m in &out {
                self.send_to(system_id, m).await;
            }
            if let Some(p) = progress {
                p.send_replace(shared.lock().expect("machine lock").progress());
            }
        }
        if let Some(p) = progress {
            p.send_replace(shared.lock().expect("machine lock").progress());
        }
        // Unregistering drops the handler, the only other owner.
        drop(sub);
        let machine = Arc::try_unwrap(shared)
            .ok()
            .expect("the handler is gone once unregistered")
            .into_inner()
            .expect("machine lock");
        Ok(machine)
    }

    /// Uploads a mission (items without home; for ArduPilot the home item is
    /// added). Progress counts items of the mission as stored.
    pub async fn upload(
        &self,
        system_id: u8,
        mission: &Mission,
        options: UploadOptions,
        progress: Option<&watch::Sender<Progress>>,
    ) -> Result<UploadReport, MissionError> {
        let vehicle = self
            .wait_for_vehicle(system_id, crate::timing::secs(options.wait_vehicle_s))
            .await
            .map_err(|_| MissionError::UnknownVehicle {
                system_id,
                signing: self.signing_note(),
            })?;
        let autopilot = vehicle
            .heartbeat
            .map(|h| h.autopilot)
            .unwrap_or(MavAutopilot::MAV_AUTOPILOT_GENERIC);
        let target = Ids::new(system_id, vehicle.component_id);
        let stored = with_home(&mission.items, autopilot, mission.home);
        // ArduPilot stores its own home as item 0: compare the rest.
        let skip = usize::from(super::transfer::home_is_item_zero(autopilot)).min(stored.len());
        let attempts = self.inner.settings.mission.upload_attempts.max(1);
        let mut attempt = 0;
        // Re-sends of every attempt (a report counts them all).
        let mut resends = 0;
        let started = Instant::now();
        loop {
            attempt += 1;
            let up = Upload::new(
                self.inner.own,
                target,
                &stored,
                options.mission_type,
                self.inner.settings.mission.clone(),
            )
            .map_err(|e| match e {
                // `to_wire` numbers by sequence; messages count from 1
                // after home (`item_label`).
                MissionError::BadItem { number, detail } => MissionError::BadItem {
                    number: (number + 1).saturating_sub(skip),
                    detail,
                },
                e => e,
            })?;
            let mut up = self
                .drive(system_id, up, |m, now| m.start(now), progress)
                .await?;
            resends += up.resends();
            let outcome = up
                .take_outcome()
                .unwrap_or(Err(MissionError::LinkClosed { system_id }));
            let last = attempt >= attempts;
            let mut report = match outcome {
                Ok(r) => r,
                Err(e @ (MissionError::Timeout { .. } | MissionError::Unconfirmed { .. }))
                    if up.all_items_sent() =>
                {
                    // Every item went out but no ACCEPTED came: it may just
                    // have been lost (ArduPilot does not repeat it, and
                    // answers a later item with MAV_MISSION_ERROR). The
                    // vehicle's own copy decides, with or without
                    // `verify`: a download is the only way to know.
                    let t = Instant::now();
                    let got = self
                        .download_raw(system_id, target, options.mission_type, None)
                        .await;
                    match got {
                        Ok((got, mut stats))
                            if verify(
                                system_id,
                                &stored[skip..],
                                got.get(skip..).unwrap_or(&[]),
                            )
                            .is_ok() =>
                        {
                            stats.elapsed = t.elapsed();
                            UploadReport {
                                system_id,
                                items: stored.len(),
                                item_sends: up.item_sends(),
                                resends: 0,
                                confirmed_by_download: true,
                                attempts: attempt,
                                srtt: up.srtt(),
                                transfer: Duration::ZERO,
                                readback: Some(stats),
                            }
                        }
                        _ if !last => continue,
                        _ => return Err(e),
                    }
                }
                // The vehicle gave up on the transfer (its own timeout):
                // OPERATION_CANCELLED, or — that ACK lost — MAV_MISSION_ERROR,
                // ArduPilot's answer to an item once it is no longer
                // receiving. A fresh attempt starts over; a vehicle that
                // really fails with ERROR fails every attempt.
                Err(MissionError::Rejected {
                    nack:
                        MissionNack::OperationCancelled
                        | MissionNack::InvalidSequence
                        | MissionNack::Error,
                    ..
                }) if !last => continue,
                // Silent on the mission but still sending telemetry: the
                // vehicle most likely abandoned the upload and its
                // cancelling ACK was lost. A vehicle that is silent
                // altogether is reported at once.
                Err(MissionError::Timeout { .. }) if !last && self.heard_recently(system_id) => {
                    continue;
                }
                Err(e) => return Err(e),
            };
            report.attempts = attempt;
            report.resends = resends;
            // The transfer itself: from the first COUNT to the outcome,
            // a confirming download included, a verifying one not.
            report.transfer = started.elapsed();
            if options.verify && !report.confirmed_by_download {
                // The mission is stored: a read-back lost on the link is
                // retried, and never said to have left the old mission.
                let t = Instant::now();
                let (got, mut stats) = self
                    .download_raw(system_id, target, options.mission_type, None)
                    .await
                    .map_err(|e| match e {
                        MissionError::Timeout { .. } | MissionError::LinkClosed { .. } => {
                            MissionError::Readback {
                                system_id,
                                attempts: self.inner.settings.mission.upload_attempts.max(1),
                                detail: e.to_string(),
                            }
                        }
                        e => e,
                    })?;
                verify(system_id, &stored[skip..], got.get(skip..).unwrap_or(&[]))?;
                stats.elapsed = t.elapsed();
                report.readback = Some(stats);
            }
            return Ok(report);
        }
    }

    /// Whether any frame of `system_id` arrived within the last
    /// `ack_timeout_s` of the mission settings.
    fn heard_recently(&self, system_id: u8) -> bool {
        let window = self.inner.settings.mission.ack_timeout();
        self.vehicle(system_id)
            .is_some_and(|v| self.now().saturating_sub(v.last_seen) <= window)
    }

    /// Starts uploads of one mission per vehicle, all at once.
    pub fn upload_fleet(&self, jobs: Vec<(u8, Mission)>, options: UploadOptions) -> FleetUpload {
        let mut progress = std::collections::BTreeMap::new();
        let mut tasks = tokio::task::JoinSet::new();
        for (system_id, mission) in jobs {
            let (tx, rx) = watch::channel(Progress {
                done: 0,
                total: mission.items.len(),
            });
            progress.insert(system_id, rx);
            let hub = self.clone();
            tasks.spawn(async move {
                let r = hub.upload(system_id, &mission, options, Some(&tx)).await;
                (system_id, r)
            });
        }
        FleetUpload { progress, tasks }
    }

    /// Downloads the raw item list (home included), with what it took
    /// (`elapsed` left for the caller to set).
    async fn download_raw(
        &self,
        system_id: u8,
        target: Ids,
        mission_type: MavMissionType,
        progress: Option<&watch::Sender<Progress>>,
    ) -> Result<(Vec<crate::mission::MissionItem>, TransferStats), MissionError> {
        // A download changes nothing on the vehicle: one that timed out in
        // its items (more re-requests per item than an upload already,
        // see `download`) starts again while the link still carries
        // telemetry. A vehicle that never answers the list is reported.
        let settings = self.inner.settings.mission.clone();
        let attempts = self.inner.settings.mission.upload_attempts.max(1);
        let mut stats = TransferStats::default();
        // ArduPilot answers any item request on its own: several in
        // flight make a lost exchange cost one timeout per window.
        let ardupilot = self
            .vehicle(system_id)
            .and_then(|v| v.heartbeat)
            .is_some_and(|h| h.autopilot == MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        let window = if ardupilot {
            super::download::ARDUPILOT_WINDOW
        } else {
            1
        };
        loop {
            stats.attempts += 1;
            let d = Download::new(self.inner.own, target, mission_type, settings.clone())
                .with_window(window);
            let mut d = self
                .drive(system_id, d, |m, now| m.start(now), progress)
                .await?;
            stats.resends += d.resends();
            stats.srtt = d.srtt().or(stats.srtt);
            match d
                .take_outcome()
                .unwrap_or(Err(MissionError::LinkClosed { system_id }))
            {
                Err(MissionError::Timeout { phase, .. })
                    if phase.contains("item")
                        && stats.attempts < attempts
                        && self.heard_recently(system_id) =>
                {
                    continue;
                }
                r => return r.map(|items| (items, stats)),
            }
        }
    }

    /// Downloads a vehicle's mission; for ArduPilot item 0 becomes the home.
    pub async fn download(
        &self,
        system_id: u8,
        wait_vehicle: Duration,
        progress: Option<&watch::Sender<Progress>>,
    ) -> Result<Mission, MissionError> {
        Ok(self
            .download_reported(system_id, wait_vehicle, progress)
            .await?
            .0)
    }

    /// [`Self::download`], with the time it took (from the list request,
    /// the wait for the vehicle not included) and its re-requests.
    pub async fn download_reported(
        &self,
        system_id: u8,
        wait_vehicle: Duration,
        progress: Option<&watch::Sender<Progress>>,
    ) -> Result<(Mission, TransferStats), MissionError> {
        let vehicle = self
            .wait_for_vehicle(system_id, wait_vehicle)
            .await
            .map_err(|_| MissionError::UnknownVehicle {
                system_id,
                signing: self.signing_note(),
            })?;
        let autopilot = vehicle
            .heartbeat
            .map(|h| h.autopilot)
            .unwrap_or(MavAutopilot::MAV_AUTOPILOT_GENERIC);
        let target = Ids::new(system_id, vehicle.component_id);
        let t = Instant::now();
        let (items, mut stats) = self
            .download_raw(
                system_id,
                target,
                MavMissionType::MAV_MISSION_TYPE_MISSION,
                progress,
            )
            .await?;
        stats.elapsed = t.elapsed();
        let (home, items) = split_home(items, autopilot);
        Ok((Mission { home, items }, stats))
    }

    /// Sends a command and waits for its acknowledgement.
    pub async fn command(
        &self,
        system_id: u8,
        spec: CommandSpec,
    ) -> Result<CommandOk, CommandError> {
        let command = spec.command();
        let component = self.vehicle(system_id).map(|v| v.component_id).unwrap_or(1);
        let c = CommandExchange::new(
            self.inner.own,
            Ids::new(system_id, component),
            spec,
            self.inner.settings.command.clone(),
        );
        let mut c = match self.drive(system_id, c, |m, now| m.start(now), None).await {
            Ok(c) => c,
            Err(_) => return Err(CommandError::NotConnected { system_id, command }),
        };
        c.take_outcome()
            .unwrap_or(Err(CommandError::Cancelled { system_id, command }))
    }

    /// Sets a flight mode by name ("GUIDED", "AUTO", "AUTO.MISSION"...),
    /// with the mode numbers of the vehicle's autopilot (PX4 if its
    /// HEARTBEAT says so, else ArduCopter).
    pub async fn set_mode(&self, system_id: u8, name: &str) -> Result<CommandOk, CommandError> {
        let family = match self.vehicle(system_id).and_then(|v| v.heartbeat) {
            Some(h) if h.autopilot == MavAutopilot::MAV_AUTOPILOT_PX4 => ModeFamily::Px4,
            _ => ModeFamily::ArduCopter,
        };
        let number = mode_number(family, name)?;
        self.command(system_id, set_mode(number)).await
    }

    /// Reads named parameters; a name the vehicle never answers for (it
    /// has no such parameter) comes back as `None`.
    pub async fn read_params(
        &self,
        system_id: u8,
        names: &[&str],
    ) -> Result<Vec<(String, Option<f32>)>, MissionError> {
        let component = self.vehicle(system_id).map_or(1, |v| v.component_id);
        let cmd = &self.inner.settings.command;
        let r = super::param::ParamRead::new(
            Ids::new(system_id, component),
            names,
            crate::timing::secs(cmd.ack_timeout_s.max(0.5)),
            cmd.retries,
        );
        let r = self
            .drive(system_id, r, |m, now| m.start(now), None)
            .await?;
        Ok(r.values())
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
