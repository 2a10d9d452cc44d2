//! Forwarding to other ground stations, as MAVProxy's `--out` and
//! mavlink-router do: each `--forward URL` (the link syntax: `udpout:` to a
//! ground station listening, `udpin:`/`tcpin:` for one that connects) is a
//! peer that gets every frame the hub receives, unchanged (raw bytes,
//! signature intact), and whatever it sends goes to the vehicle it targets
//! (`target_system`, on that vehicle's own route) or, untargeted, to every
//! vehicle link. So QGroundControl or MAVProxy can watch the fleet, and
//! command it, while mavdock flies it.
//!
//! The hub's part is a raw-frame subscription and raw sends
//! ([`Hub::subscribe_raw`], [`Hub::send_raw_to`], [`Hub::broadcast_raw`]);
//! the forward endpoints are opened and read here, not by the hub, so a
//! ground station never becomes part of the fleet.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

use mavlink::Message;
use tokio::sync::mpsc;

use super::endpoint::{self, Chunk, EndpointSpec, Opened, Peer};
use super::frame::{FrameSplitter, Pulled};
use super::{Hub, HubError};

/// Frames forwarded each way.
#[derive(Debug, Default)]
pub struct ForwardStats {
    pub to_stations: std::sync::atomic::AtomicU64,
    pub to_vehicles: std::sync::atomic::AtomicU64,
}

/// The running forwarders; dropping it stops them.
pub struct Forward {
    /// Bound address of each forward endpoint (UDP and tcpin).
    pub local_addrs: Vec<Option<SocketAddr>>,
    pub stats: Arc<ForwardStats>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Drop for Forward {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

/// Where a frame from a ground station goes: the vehicle it targets, or
/// every vehicle link (`None`: untargeted or broadcast, target 0).
pub fn target_of(bytes: &[u8]) -> Option<u8> {
    let mut sp = FrameSplitter::new();
    sp.push(bytes);
    match sp.pull() {
        Pulled::Frame(slot) => slot
            .decode()
            .ok()
            .and_then(|m| m.target_system_id())
            .filter(|t| *t != 0),
        _ => None,
    }
}

/// Opens every forward endpoint and starts forwarding both ways.
pub async fn start(hub: &Hub, urls: &[String]) -> Result<Forward, HubError> {
    let (tx, rx) = mpsc::channel::<Chunk>(1024);
    let mut opened: Vec<Opened> = Vec::new();
    for (i, url) in urls.iter().enumerate() {
        let spec = EndpointSpec::parse(url)?;
        opened.push(endpoint::open(spec, i, tx.clone()).await?);
    }
    drop(tx);
    let local_addrs = opened.iter().map(|o| o.local_addr).collect();
    let endpoints = Arc::new(opened);
    // UDP ground stations heard on each endpoint (udpin): they get frames.
    let heard: Arc<Mutex<Vec<Vec<SocketAddr>>>> =
        Arc::new(Mutex::new(vec![Vec::new(); urls.len()]));
    let stats = Arc::new(ForwardStats::default());
    let mut tasks = Vec::new();
    if !urls.is_empty() {
        let mut raw = hub.subscribe_raw();
        let (eps, heard_out, st) = (endpoints.clone(), heard.clone(), stats.clone());
        tasks.push(tokio::spawn(async move {
            while let Some(f) = raw.recv().await {
                for (i, e) in eps.iter().enumerate() {
                    let peers = heard_out.lock().expect("heard lock")[i].clone();
                    e.sender.send(None, &peers, &f.bytes).await;
                }
                st.to_stations
                    .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
        }));
        let hub = hub.clone();
        tasks.push(tokio::spawn(from_stations(hub, rx, heard, stats.clone())));
    }
    Ok(Forward {
        local_addrs,
        stats,
        tasks,
    })
}

/// Frames from the ground stations, to the vehicles.
async fn from_stations(
    hub: Hub,
    mut rx: mpsc::Receiver<Chunk>,
    heard: Arc<Mutex<Vec<Vec<SocketAddr>>>>,
    stats: Arc<ForwardStats>,
) {
    let mut streams: std::collections::HashMap<(usize, Peer), FrameSplitter> =
        std::collections::HashMap::new();
    let mut dgram = FrameSplitter::new();
    while let Some(chunk) = rx.recv().await {
        if let Peer::Udp(addr) = chunk.peer {
            let mut h = heard.lock().expect("heard lock");
            if let Some(list) = h.get_mut(chunk.endpoint)
                && !list.contains(&addr)
            {
                list.push(addr);
            }
        }
        let sp = if chunk.datagram {
            &mut dgram
        } else {
            streams.entry((chunk.endpoint, chunk.peer)).or_default()
        };
        sp.push(&chunk.bytes);
        let mut frames: Vec<(Vec<u8>, Option<u8>)> = Vec::new();
        while let Pulled::Frame(slot) = sp.pull() {
            let bytes = slot.bytes().to_vec();
            let target = target_of(&bytes);
            frames.push((bytes, target));
        }
        if chunk.datagram {
            sp.discard_partial();
        }
        for (bytes, target) in frames {
            match target {
                Some(t) => {
                    // A vehicle not heard yet has no route: nothing to do.
                    let _ = hub.send_raw_to(t, &bytes).await;
                }
                None => hub.broadcast_raw(&bytes).await,
            }
            stats
                .to_vehicles
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::frame::encode_with_header;
    use mavlink::dialects::ardupilotmega as apm;
    use mavlink::{MavHeader, MavlinkVersion};

    fn frame(msg: &crate::link::Msg) -> Vec<u8> {
        encode_with_header(
            MavHeader {
                system_id: 250,
                component_id: 190,
                sequence: 0,
            },
            MavlinkVersion::V2,
            msg,
        )
    }

    #[test]
    fn targets_are_read_from_the_frame() {
        let cmd = crate::link::Msg::COMMAND_LONG(apm::COMMAND_LONG_DATA {
            target_system: 7,
            target_component: 1,
            command: apm::MavCmd::MAV_CMD_DO_SET_MODE,
            ..apm::COMMAND_LONG_DATA::default()
        });
        assert_eq!(target_of(&frame(&cmd)), Some(7));
        let hb = crate::link::Msg::HEARTBEAT(apm::HEARTBEAT_DATA::default());
        assert_eq!(target_of(&frame(&hb)), None);
        let all = crate::link::Msg::COMMAND_LONG(apm::COMMAND_LONG_DATA {
            target_system: 0,
            ..apm::COMMAND_LONG_DATA::default()
        });
        assert_eq!(target_of(&frame(&all)), None);
    }
}
