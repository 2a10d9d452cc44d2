//! The running fleet: one UDP socket per vehicle on 127.0.0.1, one shared
//! simulation clock, link faults, ground truth. The only module with tokio,
//! sockets and the wall clock.
//!
//! One simulation task owns the [`World`] (behind a mutex so the [`Fleet`]
//! handle can read truth and inject faults) and steps every vehicle on the
//! same fixed physics step; simulation time follows the wall clock times the
//! speed-up. One receive task per socket forwards datagrams to it.

use std::net::{Ipv4Addr, SocketAddr};
use std::ops::Range;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{MavHeader, MavlinkReader, Message};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;

use crate::config::{ConfigError, FleetConfig};
use crate::faults::{FaultyLink, LinkFaults};
use crate::geo::LocalFrame;
use crate::mission::Peer;
use crate::truth;
use crate::udp_batch::VehicleSocket;
use crate::vehicle::{Vehicle, VehicleParams, VehicleTruth};

/// Errors of the running fleet.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("cannot bind UDP {addr} for sysid {sysid}: {source}")]
    Bind {
        sysid: u8,
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("no vehicle with sysid {0} in the fleet")]
    UnknownSysid(u8),
    #[error("cannot write ground truth to {path}: {source}")]
    Truth {
        path: String,
        source: std::io::Error,
    },
    #[error("simulation task failed: {0}")]
    Task(String),
}

/// Where a vehicle listens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VehicleInfo {
    pub sysid: u8,
    pub addr: SocketAddr,
}

/// Largest number of learned peer addresses kept per vehicle.
const MAX_PEERS: usize = 8;
/// A peer not heard for this long (simulated µs) may give its slot to a new
/// address; until then a full table admits no newcomer, so a flood of new
/// source addresses cannot push a ground station out.
const PEER_STALE_US: u64 = 10_000_000;

/// The slot of `src` in a vehicle's peer table (`heard_us` runs alongside
/// `peers`: when each was last heard), entering it if there is room or a
/// stale peer to replace; `None` when the table is full of live peers.
/// Called only for a datagram that held a valid frame.
fn peer_slot(
    peers: &mut Vec<(SocketAddr, Option<u8>)>,
    heard_us: &mut Vec<u64>,
    src: SocketAddr,
    now_us: u64,
) -> Option<usize> {
    heard_us.resize(peers.len(), now_us);
    if let Some(i) = peers.iter().position(|(a, _)| *a == src) {
        heard_us[i] = now_us;
        return Some(i);
    }
    if peers.len() < MAX_PEERS {
        peers.push((src, None));
        heard_us.push(now_us);
        return Some(peers.len() - 1);
    }
    let (i, t) = heard_us
        .iter()
        .copied()
        .enumerate()
        .min_by_key(|(_, t)| *t)?;
    (now_us.saturating_sub(t) >= PEER_STALE_US).then(|| {
        peers[i] = (src, None);
        heard_us[i] = now_us;
        i
    })
}
/// Most physics steps run between two looks at the inbox (keeps replies prompt
/// when the machine cannot keep up with the speed-up).
const MAX_STEPS_PER_BATCH: u32 = 100;

type Datagram = (SocketAddr, Vec<u8>);

struct SimVehicle {
    v: Vehicle,
    socket: Arc<VehicleSocket>,
    gcs: Option<SocketAddr>,
    /// Addresses that sent to this vehicle, with the system id last seen from each.
    peers: Vec<(SocketAddr, Option<u8>)>,
    /// When each of `peers` last sent a valid frame, simulated µs.
    peer_heard_us: Vec<u64>,
    /// MAVLink 2 signing (`FleetConfig::signing_key`): its own timestamps.
    signing: Option<mavlink::SigningData>,
    uplink: FaultyLink<Datagram>,
    downlink: FaultyLink<(Option<u8>, Vec<u8>)>,
    /// `FleetConfig::pack_datagrams`.
    pack: bool,
    /// Scratch (kept for their allocations): the frames due now, back to
    /// back, and each one's target and range in `wire`.
    wire: Vec<u8>,
    spans: Vec<(Option<u8>, Range<usize>)>,
    /// Scratch of `pack`: the packed datagrams and their ranges.
    packed: Vec<u8>,
    packed_spans: Vec<(SocketAddr, Range<usize>)>,
    silent: bool,
    silent_at_us: Option<u64>,
    seq: u8,
}

/// The whole simulated state: vehicles, clock, truth history.
pub struct World {
    time_us: u64,
    step_us: u64,
    vehicles: Vec<SimVehicle>,
    truth_every: u64,
    steps: u64,
    /// Kept in memory only when `truth_hz` > 0 (the library's history).
    keep_history: bool,
    history: Vec<VehicleTruth>,
    /// Streamed to the truth file, if one was asked for.
    sink: Option<truth::Sink>,
    sink_error: Option<std::io::Error>,
}

/// Derives independent seeds from the fleet seed (SplitMix64 finaliser).
pub fn derive_seed(seed: u64, sysid: u8, stream: u64) -> u64 {
    let mut z = seed ^ (u64::from(sysid) << 32) ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Builds the vehicles of a configuration (shared by the fleet and the benches).
pub fn build_vehicles(cfg: &FleetConfig) -> Vec<Vehicle> {
    let frame = LocalFrame::new(cfg.origin);
    let tele_us = (1e6 / cfg.telemetry_hz).round() as u64;
    cfg.vehicles
        .iter()
        .map(|vc| {
            let p = VehicleParams {
                sysid: vc.sysid,
                limits: vc.limits.unwrap_or(cfg.limits),
                wind: cfg.wind,
                gps_noise: cfg.gps_noise,
                boot: if cfg.fast_boot {
                    crate::boot::BootTimes::fast(cfg.gps_fix_s)
                } else {
                    crate::boot::BootTimes::arducopter(cfg.gps_fix_s)
                },
                streams_on: cfg.streams_on,
                simple_guidance: cfg.simple_guidance,
                param_overrides: std::iter::once(("SIM_SPEEDUP".to_owned(), cfg.speedup as f32))
                    .chain(cfg.params.iter().cloned())
                    .collect(),
                disarm_delay_s: cfg.disarm_delay_s,
                legacy_mission_request: cfg.legacy_mission_request,
                telemetry_interval_us: tele_us,
                seed: derive_seed(cfg.seed, vc.sysid, 1),
            };
            let mut v = Vehicle::new(
                p,
                frame,
                [vc.start_enu_m[0], vc.start_enu_m[1], vc.start_alt_m],
            );
            if !vc.mission.is_empty() {
                v.preload_mission(vc.mission.clone(), vc.start_mission);
            }
            v
        })
        .collect()
}

/// Encodes one message as a MAVLink 2 frame from (`sysid`, component 1).
pub fn encode(sysid: u8, seq: &mut u8, msg: &MavMessage, buf: &mut Vec<u8>) {
    let header = MavHeader {
        system_id: u32::from(sysid),
        component_id: 1,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    // Writing into a Vec cannot fail.
    let _ = mavlink::write_v2_msg(buf, header, msg);
}

/// Signing state for one vehicle: signs what it sends, accepts only frames
/// signed with `key` (no unsigned ones).
fn signing_data(key: Option<[u8; 32]>) -> Option<mavlink::SigningData> {
    key.map(|k| mavlink::SigningData::from_config(mavlink::SigningConfig::new(k, 0, true, false)))
}

/// [`encode`], signed when `signing` is set.
fn encode_signed(
    sysid: u8,
    seq: &mut u8,
    msg: &MavMessage,
    buf: &mut Vec<u8>,
    signing: Option<&mavlink::SigningData>,
) {
    let Some(s) = signing else {
        return encode(sysid, seq, msg, buf);
    };
    let header = MavHeader {
        system_id: u32::from(sysid),
        component_id: 1,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    // Writing into a Vec cannot fail.
    let _ = mavlink::write_v2_msg_signed(buf, header, msg, Some(s));
}

/// A COMMAND_LONG (76) or COMMAND_INT (75) whose command number the dialect
/// does not name (so it cannot be parsed): its command number and target system.
pub fn unknown_command(msg_id: u32, payload: &[u8]) -> Option<(u16, u8)> {
    if msg_id != 75 && msg_id != 76 {
        return None;
    }
    // Both put the u16 command after 28 bytes of params, then the target
    // system; MAVLink 2 trims trailing zero bytes, so pad.
    let mut p = [0u8; 31];
    let n = payload.len().min(31);
    p[..n].copy_from_slice(&payload[..n]);
    Some((u16::from_le_bytes([p[28], p[29]]), p[30]))
}

/// Encodes COMMAND_ACK(command, UNSUPPORTED) by hand: the typed message cannot
/// carry a command number outside the dialect. MAVLink 2, trailing zeros
/// trimmed; signed with `signing` when set (a signing peer drops unsigned
/// frames, so an unsigned reply would look like no reply at all).
pub fn encode_unsupported_ack(
    sysid: u8,
    seq: &mut u8,
    command: u16,
    to: Peer,
    buf: &mut Vec<u8>,
    signing: Option<&mavlink::SigningData>,
) {
    use mavlink::MessageData;
    /// MAVLINK_IFLAG_SIGNED: a 13-byte signature follows the CRC.
    const IFLAG_SIGNED: u8 = 0x01;
    let [c0, c1] = command.to_le_bytes();
    // command, result, progress, result_param2 (i32), target_system, target_component
    let mut payload = vec![c0, c1, 3, 0, 0, 0, 0, 0, to.sysid, to.compid];
    while payload.len() > 1 && payload.last() == Some(&0) {
        payload.pop();
    }
    let id = mavlink::dialects::ardupilotmega::COMMAND_ACK_DATA::ID;
    buf.clear();
    // The incompatibility flags are under the CRC, so set before it.
    let iflags = if signing.is_some() { IFLAG_SIGNED } else { 0 };
    buf.extend_from_slice(&[0xFD, payload.len() as u8, iflags, 0, *seq, sysid, 1]);
    buf.extend_from_slice(&id.to_le_bytes()[..3]);
    buf.extend_from_slice(&payload);
    let crc = mavlink::calculate_crc(
        &buf[1..],
        mavlink::dialects::ardupilotmega::COMMAND_ACK_DATA::EXTRA_CRC,
    );
    buf.extend_from_slice(&crc.to_le_bytes());
    *seq = seq.wrapping_add(1);
    if let Some(s) = signing {
        // Let the crate fill link id, timestamp and signature, as it does
        // for every typed frame (same key, same timestamp sequence).
        let mut frame = [0u8; mavlink::consts::MAX_FRAME_SIZE];
        frame[..buf.len()].copy_from_slice(buf);
        let mut raw = mavlink::MAVLinkV2MessageRaw::from_bytes_unparsed(frame);
        s.sign_message(&mut raw);
        buf.clear();
        buf.extend_from_slice(raw.raw_bytes());
    }
}

/// Largest packed datagram: several frames fit, and it stays under a
/// 1500-byte Ethernet MTU less IPv6 and UDP headers (no fragments).
pub const MAX_PACKED_DATAGRAM_BYTES: usize = 1_400;

/// Packs `(peer, frame)` into datagrams of whole frames, per peer in
/// order, each at most `max_bytes` long unless a single frame is longer:
/// the datagrams' bytes go to `out` (cleared first), their peers and
/// ranges in `out` to `dgrams`. One peer's datagrams come before the
/// next peer's (order across peers is not observable).
pub fn pack(
    frames: &[(SocketAddr, &[u8])],
    max_bytes: usize,
    out: &mut Vec<u8>,
    dgrams: &mut Vec<(SocketAddr, Range<usize>)>,
) {
    out.clear();
    dgrams.clear();
    for (k, (to, _)) in frames.iter().enumerate() {
        // A vehicle has few peers: each is packed on its first appearance.
        if frames[..k].iter().any(|(a, _)| a == to) {
            continue;
        }
        let mut start = out.len();
        for (_, frame) in frames[k..].iter().filter(|(a, _)| a == to) {
            if out.len() > start && out.len() - start + frame.len() > max_bytes {
                dgrams.push((*to, start..out.len()));
                start = out.len();
            }
            out.extend_from_slice(frame);
        }
        dgrams.push((*to, start..out.len()));
    }
}

impl SimVehicle {
    /// Encodes the outbox into the downlink and sends whatever is due.
    fn flush(&mut self, now_us: u64) {
        let sysid = self.v.sysid();
        // A clean link with nothing held back delivers every frame now and
        // in order: frames go straight into the send buffer (no allocation
        // per frame, no queue). Otherwise through the faulty link.
        let direct = self.downlink.faults.is_clean() && self.downlink.next_due_us().is_none();
        let (wire, spans) = (&mut self.wire, &mut self.spans);
        wire.clear();
        spans.clear();
        let silent = self.silent;
        for m in self.v.drain_outbox() {
            if silent {
                continue;
            }
            let start = wire.len();
            encode_signed(sysid, &mut self.seq, &m, wire, self.signing.as_ref());
            // Replies addressed to one ground station go only where that
            // system id was heard from, as ArduPilot answers on the link
            // a request came in on; everything else goes to every peer.
            let target = crate::vehicle::target_of(&m)
                .filter(|t| *t != 0 && self.peers.iter().any(|(_, s)| *s == Some(*t)));
            if direct {
                spans.push((target, start..wire.len()));
            } else {
                self.downlink.send(now_us, (target, wire[start..].to_vec()));
                wire.truncate(start);
            }
        }
        while let Some((target, pkt)) = self.downlink.pop_due(now_us) {
            let start = wire.len();
            wire.extend_from_slice(&pkt);
            spans.push((target, start..wire.len()));
        }
        if spans.is_empty() {
            return;
        }
        // Everything due now leaves in one batch (one sendmmsg on Linux),
        // one datagram per frame unless packing; UDP: a full buffer or an
        // unreachable peer is a lost packet.
        let mut batch: Vec<(SocketAddr, &[u8])> = Vec::with_capacity(spans.len() * 2);
        for (target, r) in spans.iter() {
            let pkt = &wire[r.clone()];
            if target.is_none()
                && let Some(g) = self.gcs
                && !self.peers.iter().any(|(a, _)| *a == g)
            {
                batch.push((g, pkt));
            }
            for (addr, s) in &self.peers {
                if target.is_none() || *target == *s {
                    batch.push((*addr, pkt));
                }
            }
        }
        if self.pack {
            pack(
                &batch,
                MAX_PACKED_DATAGRAM_BYTES,
                &mut self.packed,
                &mut self.packed_spans,
            );
            let packed = &self.packed;
            batch.clear();
            batch.extend(
                self.packed_spans
                    .iter()
                    .map(|(a, r)| (*a, &packed[r.clone()])),
            );
        }
        self.socket.send_batch(&batch);
    }

    /// Delivers the inbound datagrams due by `now_us` to the vehicle.
    fn deliver(&mut self, now_us: u64) {
        while let Some((src, bytes)) = self.uplink.pop_due(now_us) {
            if self.silent {
                continue;
            }
            // Entered on its first valid frame (garbage takes no slot).
            let mut peer = None;
            let mut reader = MavlinkReader::new(&bytes[..]);
            // Bounded: a datagram holds at most a few frames.
            for _ in 0..64 {
                // With a key, unsigned and wrongly signed frames are skipped.
                match reader.read_any_raw_message_signed::<MavMessage>(self.signing.as_ref()) {
                    Ok(raw) => {
                        let from = Peer {
                            sysid: raw.system_id() as u8,
                            compid: raw.component_id(),
                        };
                        if peer.is_none() {
                            peer = peer_slot(&mut self.peers, &mut self.peer_heard_us, src, now_us);
                        }
                        if let Some(p) = peer {
                            self.peers[p].1 = Some(from.sysid);
                        }
                        match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
                            Ok(msg) => self.v.handle(from, &msg, now_us),
                            Err(_) => {
                                if let Some((command, target)) =
                                    unknown_command(raw.message_id(), raw.payload())
                                    && (target == 0 || target == self.v.sysid())
                                    && from.sysid != self.v.sysid()
                                {
                                    let mut buf = Vec::with_capacity(24);
                                    encode_unsupported_ack(
                                        self.v.sysid(),
                                        &mut self.seq,
                                        command,
                                        from,
                                        &mut buf,
                                        self.signing.as_ref(),
                                    );
                                    self.downlink.send(now_us, (Some(from.sysid), buf));
                                }
                            }
                        }
                    }
                    Err(MessageReadError::Parse(_)) => continue,
                    Err(_) => break,
                }
            }
        }
    }
}

impl World {
    pub fn time_us(&self) -> u64 {
        self.time_us
    }

    fn index(&self, sysid: u8) -> Option<usize> {
        self.vehicles.iter().position(|s| s.v.sysid() == sysid)
    }

    fn receive(&mut self, idx: usize, dgram: Datagram) {
        let now = self.time_us;
        let sv = &mut self.vehicles[idx];
        sv.uplink.send(now, dgram);
        sv.deliver(now);
        sv.flush(now);
    }

    fn step(&mut self) {
        self.time_us += self.step_us;
        self.steps += 1;
        let now = self.time_us;
        let dt = self.step_us as f64 * 1e-6;
        let record = self.truth_every > 0 && self.steps.is_multiple_of(self.truth_every);
        for sv in &mut self.vehicles {
            if let Some(t) = sv.silent_at_us
                && now >= t
            {
                sv.silent = true;
                sv.silent_at_us = None;
            }
            sv.deliver(now);
            sv.v.step(now, dt);
            sv.flush(now);
            if record {
                let t = sv.v.truth(now);
                if let Some(sink) = &mut self.sink
                    && let Err(e) = sink.push(&t)
                {
                    // Keep flying; report the first write error at shutdown.
                    self.sink_error.get_or_insert(e);
                    self.sink = None;
                }
                if self.keep_history {
                    self.history.push(t);
                }
            }
        }
    }

    /// When the next delayed packet (either direction) is due, if any.
    fn next_due_us(&self) -> Option<u64> {
        self.vehicles
            .iter()
            .flat_map(|s| [s.uplink.next_due_us(), s.downlink.next_due_us()])
            .flatten()
            .min()
    }

    /// Releases the packets due by `now_us` between physics steps, so a
    /// delayed packet arrives at its due time and not at the next step.
    fn release_due(&mut self, now_us: u64) {
        for sv in &mut self.vehicles {
            sv.deliver(now_us);
            sv.flush(now_us);
        }
    }

    pub fn truth(&self) -> Vec<VehicleTruth> {
        self.vehicles
            .iter()
            .map(|s| s.v.truth(self.time_us))
            .collect()
    }
}

struct Shared {
    world: Mutex<World>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, World> {
        // A panic in the simulation task poisons the lock; the state is still
        // readable for diagnosis, so do not propagate the poison.
        self.world.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// A running fleet.
pub struct Fleet {
    shared: Arc<Shared>,
    info: Vec<VehicleInfo>,
    stop: watch::Sender<bool>,
    clock: watch::Receiver<u64>,
    tasks: Vec<JoinHandle<()>>,
    truth_path: Option<std::path::PathBuf>,
    speedup: f64,
}

impl Fleet {
    /// Binds every vehicle's socket, then starts the clock. All vehicles are
    /// listening when this returns.
    pub async fn start(cfg: FleetConfig) -> Result<Fleet, FleetError> {
        cfg.validate()?;
        let mut sockets = Vec::new();
        for (i, vc) in cfg.vehicles.iter().enumerate() {
            let port = if cfg.base_port == 0 {
                0
            } else {
                cfg.base_port + i as u16
            };
            let addr = SocketAddr::from((Ipv4Addr::LOCALHOST, port));
            let s = VehicleSocket::bind(addr).map_err(|source| FleetError::Bind {
                sysid: vc.sysid,
                addr,
                source,
            })?;
            sockets.push(Arc::new(s));
        }
        let mut info = Vec::new();
        for (s, vc) in sockets.iter().zip(&cfg.vehicles) {
            let addr = s.local_addr().map_err(|source| FleetError::Bind {
                sysid: vc.sysid,
                addr: SocketAddr::from((Ipv4Addr::LOCALHOST, 0)),
                source,
            })?;
            info.push(VehicleInfo {
                sysid: vc.sysid,
                addr,
            });
        }
        let step_us = (1e6 / cfg.physics_hz).round() as u64;
        let truth_every = if cfg.truth_hz > 0.0 {
            (cfg.physics_hz / cfg.truth_hz).round().max(1.0) as u64
        } else if cfg.truth_path.is_some() {
            (cfg.physics_hz / 10.0).round().max(1.0) as u64
        } else {
            0
        };
        // The simulated UTC: the wall clock at start, then simulation time
        // (SYSTEM_TIME and NAV_DELAY's absolute form both read it).
        let epoch_unix_us = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        let vehicles = build_vehicles(&cfg)
            .into_iter()
            .map(|mut v| {
                v.set_utc_epoch_us(epoch_unix_us);
                v
            })
            .zip(cfg.vehicles.iter())
            .zip(sockets.iter())
            .map(|((v, vc), s)| SimVehicle {
                v,
                socket: s.clone(),
                gcs: cfg.gcs,
                peers: Vec::new(),
                peer_heard_us: Vec::new(),
                signing: signing_data(cfg.signing_key),
                uplink: FaultyLink::new(cfg.faults, derive_seed(cfg.seed, vc.sysid, 2)),
                downlink: FaultyLink::new(cfg.faults, derive_seed(cfg.seed, vc.sysid, 3)),
                wire: Vec::new(),
                spans: Vec::new(),
                packed: Vec::new(),
                packed_spans: Vec::new(),
                pack: cfg.pack_datagrams,
                silent: false,
                silent_at_us: vc.silent_at_s.map(|t| (t * 1e6) as u64),
                seq: 0,
            })
            .collect();
        let sink = match &cfg.truth_path {
            Some(p) => Some(truth::Sink::create(p).map_err(|source| FleetError::Truth {
                path: p.display().to_string(),
                source,
            })?),
            None => None,
        };
        let shared = Arc::new(Shared {
            world: Mutex::new(World {
                time_us: 0,
                step_us,
                vehicles,
                truth_every,
                steps: 0,
                keep_history: cfg.truth_hz > 0.0,
                history: Vec::new(),
                sink,
                sink_error: None,
            }),
        });
        let (stop, stop_rx) = watch::channel(false);
        let (clock_tx, clock) = watch::channel(0u64);
        let (tx, rx) = mpsc::unbounded_channel();
        let mut tasks = Vec::new();
        for (i, s) in sockets.into_iter().enumerate() {
            tasks.push(tokio::spawn(recv_task(i, s, tx.clone(), stop_rx.clone())));
        }
        drop(tx);
        tasks.push(tokio::spawn(sim_task(
            shared.clone(),
            cfg.speedup,
            rx,
            stop_rx,
            clock_tx,
        )));
        Ok(Fleet {
            shared,
            info,
            stop,
            clock,
            tasks,
            truth_path: cfg.truth_path.clone(),
            speedup: cfg.speedup,
        })
    }

    /// Every vehicle's system id and UDP address, in configuration order.
    pub fn vehicles(&self) -> &[VehicleInfo] {
        &self.info
    }

    pub fn speedup(&self) -> f64 {
        self.speedup
    }

    /// Current simulation time (seconds since start).
    pub fn sim_time_s(&self) -> f64 {
        self.shared.lock().time_us as f64 * 1e-6
    }

    /// The true state of every vehicle now.
    pub fn truth(&self) -> Vec<VehicleTruth> {
        self.shared.lock().truth()
    }

    /// The recorded truth history so far (empty unless `truth_hz` > 0).
    pub fn truth_history(&self) -> Vec<VehicleTruth> {
        self.shared.lock().history.clone()
    }

    /// Waits until the simulation clock reaches `t_s`.
    pub async fn wait_until(&self, t_s: f64) {
        let target = (t_s * 1e6) as u64;
        let mut c = self.clock.clone();
        let _ = c.wait_for(|t| *t >= target).await;
    }

    /// Replaces the faults of one vehicle's link (both directions).
    pub fn set_faults(&self, sysid: u8, faults: LinkFaults) -> Result<(), FleetError> {
        faults
            .validate("faults")
            .map_err(|e| FleetError::Config(ConfigError::Invalid(e)))?;
        let mut w = self.shared.lock();
        let i = w.index(sysid).ok_or(FleetError::UnknownSysid(sysid))?;
        w.vehicles[i].uplink.faults = faults;
        w.vehicles[i].downlink.faults = faults;
        Ok(())
    }

    /// Silences (or revives) a vehicle: it neither sends nor hears, but flies on.
    pub fn set_silent(&self, sysid: u8, silent: bool) -> Result<(), FleetError> {
        let mut w = self.shared.lock();
        let i = w.index(sysid).ok_or(FleetError::UnknownSysid(sysid))?;
        let sv = &mut w.vehicles[i];
        sv.silent = silent;
        sv.silent_at_us = None;
        if silent {
            sv.uplink.clear();
            sv.downlink.clear();
        }
        Ok(())
    }

    /// Stops every task and writes the truth file if one was configured.
    pub async fn shutdown(mut self) -> Result<(), FleetError> {
        let _ = self.stop.send(true);
        let mut failure = None;
        for t in self.tasks.drain(..) {
            if let Err(e) = t.await {
                failure = Some(FleetError::Task(e.to_string()));
            }
        }
        if let Some(path) = self.truth_path.take() {
            let (sink, err) = {
                let mut w = self.shared.lock();
                (w.sink.take(), w.sink_error.take())
            };
            let result = match (sink, err) {
                (_, Some(e)) => Err(e),
                (Some(s), None) => s.finish(),
                (None, None) => Ok(()),
            };
            result.map_err(|source| FleetError::Truth {
                path: path.display().to_string(),
                source,
            })?;
        }
        failure.map_or(Ok(()), Err)
    }
}

impl Drop for Fleet {
    fn drop(&mut self) {
        // Dropped without shutdown(): still stop the tasks.
        let _ = self.stop.send(true);
    }
}

async fn recv_task(
    idx: usize,
    socket: Arc<VehicleSocket>,
    tx: mpsc::UnboundedSender<(usize, Datagram)>,
    mut stop: watch::Receiver<bool>,
) {
    let mut buf = vec![0u8; 2048];
    loop {
        tokio::select! {
            r = socket.recv_from(&mut buf) => match r {
                Ok((n, src)) => {
                    if tx.send((idx, (src, buf[..n].to_vec()))).is_err() {
                        return;
                    }
                }
                // ICMP port-unreachable from a departed peer surfaces here on
                // Linux; it is not fatal for a UDP listener.
                Err(_) => tokio::task::yield_now().await,
            },
            _ = stop.changed() => return,
        }
    }
}

async fn sim_task(
    shared: Arc<Shared>,
    speedup: f64,
    mut rx: mpsc::UnboundedReceiver<(usize, Datagram)>,
    mut stop: watch::Receiver<bool>,
    clock: watch::Sender<u64>,
) {
    let start = Instant::now();
    let step_us = shared.lock().step_us;
    loop {
        let (now_us, due_us) = {
            let mut w = shared.lock();
            while let Ok((i, d)) = rx.try_recv() {
                w.receive(i, d);
            }
            let target_us = (start.elapsed().as_secs_f64() * speedup * 1e6) as u64;
            let mut n = 0;
            while w.time_us + w.step_us <= target_us && n < MAX_STEPS_PER_BATCH {
                w.step();
                n += 1;
            }
            // Delayed packets due before the next step go out now, at
            // their own time (never past the next step's).
            let between = target_us.clamp(w.time_us, w.time_us + w.step_us - 1);
            if w.next_due_us().is_some_and(|d| d <= between) {
                w.release_due(between);
            }
            (w.time_us, w.next_due_us())
        };
        clock.send_replace(now_us);
        let mut next_sim_us = now_us + step_us;
        if let Some(d) = due_us {
            next_sim_us = next_sim_us.min(d.max(now_us));
        }
        let next_wall = Duration::from_secs_f64(next_sim_us as f64 * 1e-6 / speedup);
        let wake = tokio::time::Instant::from_std(start + next_wall);
        tokio::select! {
            _ = tokio::time::sleep_until(wake) => {}
            m = rx.recv() => match m {
                Some((i, d)) => shared.lock().receive(i, d),
                None => return,
            },
            _ = stop.changed() => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{MavCmd, MavResult};

    /// 2,000 new addresses a second used to push the ground station out of
    /// the 8-peer table (oldest first); now a full table of live peers
    /// admits no newcomer, and a stale peer's slot is reused.
    #[test]
    fn a_flood_of_new_addresses_does_not_evict_the_ground_station() {
        let (mut peers, mut heard) = (Vec::new(), Vec::new());
        let gcs: SocketAddr = "127.0.0.1:14550".parse().unwrap();
        assert_eq!(peer_slot(&mut peers, &mut heard, gcs, 0), Some(0));
        for k in 0..2_000u64 {
            let a = SocketAddr::from(([10, 0, (k >> 8) as u8, k as u8], 5000));
            let now = k * 500; // 2,000 a second
            peer_slot(&mut peers, &mut heard, a, now);
            if k % 1000 == 0 {
                // The ground station keeps talking (1 Hz heartbeats).
                assert_eq!(peer_slot(&mut peers, &mut heard, gcs, now), Some(0));
            }
        }
        assert_eq!(peers.len(), MAX_PEERS);
        assert!(peers.iter().any(|p| p.0 == gcs), "{peers:?}");
        // A peer silent past PEER_STALE_US gives its slot to a newcomer.
        let late = 2_000 * 500 + PEER_STALE_US;
        let n: SocketAddr = "127.0.0.1:9".parse().unwrap();
        assert!(peer_slot(&mut peers, &mut heard, n, late).is_some());
        assert!(peers.iter().any(|p| p.0 == n));
    }

    #[test]
    fn hand_encoded_unsupported_ack_parses_like_a_real_one() {
        // With a known command the result must equal the typed encoder's frame.
        let to = Peer {
            sysid: 255,
            compid: 190,
        };
        let (mut seq_a, mut seq_b) = (7u8, 7u8);
        let mut a = Vec::new();
        encode_unsupported_ack(
            3,
            &mut seq_a,
            MavCmd::MAV_CMD_DO_SET_SERVO as u16,
            to,
            &mut a,
            None,
        );
        let typed = MavMessage::COMMAND_ACK(mavlink::dialects::ardupilotmega::COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_DO_SET_SERVO,
            result: MavResult::MAV_RESULT_UNSUPPORTED,
            progress: 0,
            result_param2: 0,
            target_system: 255,
            target_component: 190,
        });
        let mut b = Vec::new();
        encode(3, &mut seq_b, &typed, &mut b);
        assert_eq!(a, b);
        // An unnamed command number still yields a CRC-valid frame.
        let mut c = Vec::new();
        encode_unsupported_ack(3, &mut seq_a, 31_337, to, &mut c, None);
        let raw = MavlinkReader::new(&c[..])
            .read_any_raw_message::<MavMessage>()
            .unwrap();
        assert_eq!(raw.message_id(), 77);
        assert_eq!(&raw.payload()[..3], &[0x69, 0x7A, 3]);
    }

    #[test]
    fn packing_keeps_whole_frames_per_peer_in_order_under_the_size() {
        let a: SocketAddr = "127.0.0.1:1".parse().unwrap();
        let b: SocketAddr = "127.0.0.1:2".parse().unwrap();
        let f = |n: u8, len: usize| vec![n; len];
        let frames = [f(1, 40), f(2, 40), f(3, 50), f(4, 30), f(5, 200)];
        let list: Vec<(SocketAddr, &[u8])> = vec![
            (a, &frames[0]),
            (b, &frames[1]),
            (a, &frames[2]),
            (a, &frames[3]), // 40 + 50 + 30 > 100: a new datagram for a
            (b, &frames[4]), // longer than the limit alone: sent whole
        ];
        let (mut buf, mut dgrams) = (Vec::new(), Vec::new());
        pack(&list, 100, &mut buf, &mut dgrams);
        let shape: Vec<(u16, Vec<u8>)> = dgrams
            .iter()
            .map(|(to, r)| {
                let mut ids: Vec<u8> = buf[r.clone()].to_vec();
                ids.dedup();
                (to.port(), ids)
            })
            .collect();
        assert_eq!(
            shape,
            vec![(1, vec![1, 3]), (1, vec![4]), (2, vec![2]), (2, vec![5])]
        );
        assert_eq!(dgrams.iter().map(|(_, r)| r.len()).sum::<usize>(), 360);
        assert_eq!(buf.len(), 360);
    }

    #[test]
    fn unknown_command_reads_command_and_target_from_trimmed_payloads() {
        let mut p = vec![0u8; 28];
        p.extend_from_slice(&31_337u16.to_le_bytes());
        assert_eq!(unknown_command(76, &p), Some((31_337, 0)));
        p.push(4);
        assert_eq!(unknown_command(75, &p), Some((31_337, 4)));
        assert_eq!(unknown_command(0, &p), None);
    }
}
