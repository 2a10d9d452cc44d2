//! Replaying recorded ground-station traffic into the SITL's vehicle state
//! machine (no sockets, no wall clock): a .tlog reader and a driver that
//! feeds each recorded ground-station frame at the vehicle time it arrived.
#![allow(dead_code, deprecated)]

use std::path::{Path, PathBuf};

use mavdock_sitl::mission::Peer;
use mavdock_sitl::vehicle::Vehicle;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkReader};

/// One tlog record: receive time (µs since the Unix epoch), header, message.
#[derive(Debug, Clone)]
pub struct Record {
    pub t_us: u64,
    pub header: MavHeader,
    pub msg: MavMessage,
}

pub fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/ardupilot")
}

/// Reads a tlog: 8-byte big-endian µs, then one raw MAVLink v1/v2 frame.
/// Frames the dialect cannot parse are skipped.
pub fn read_tlog(path: &Path) -> Vec<Record> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out = Vec::new();
    let mut i = 0;
    while i + 8 < bytes.len() {
        let t_us = u64::from_be_bytes(bytes[i..i + 8].try_into().unwrap());
        let f = &bytes[i + 8..];
        let total = match f.first() {
            Some(0xFE) if f.len() > 1 => 6 + usize::from(f[1]) + 2,
            Some(0xFD) if f.len() > 2 => {
                let signed = f[2] & 1 == 1;
                10 + usize::from(f[1]) + 2 + if signed { 13 } else { 0 }
            }
            _ => panic!("{}: no frame at byte {}", path.display(), i + 8),
        };
        let frame = &f[..total.min(f.len())];
        let mut rd = MavlinkReader::new(frame);
        if let Ok((header, msg)) = rd.read_any_message::<MavMessage>() {
            out.push(Record { t_us, header, msg });
        }
        i += 8 + total;
    }
    out
}

/// The vehicle time (ms since its boot) of each record, from the linear
/// relation between receive time and the time_boot_ms of `sysid`'s
/// messages (speed-up 1: slope 1; the offset is the smallest delay seen).
pub fn boot_offset_ms(recs: &[Record], sysid: u8) -> f64 {
    recs.iter()
        .filter(|r| r.header.system_id == u32::from(sysid))
        .filter_map(|r| time_boot_ms(&r.msg).map(|tb| r.t_us as f64 / 1000.0 - f64::from(tb)))
        .fold(f64::INFINITY, f64::min)
}

pub fn time_boot_ms(m: &MavMessage) -> Option<u32> {
    Some(match m {
        MavMessage::LOCAL_POSITION_NED(p) => p.time_boot_ms,
        MavMessage::GLOBAL_POSITION_INT(p) => p.time_boot_ms,
        MavMessage::SYSTEM_TIME(p) => p.time_boot_ms,
        _ => return None,
    })
}

/// The ground station's frames to `sysid` (or to everyone), with the
/// vehicle time they arrived at, ms since its boot.
pub fn uplink(recs: &[Record], sysid: u8, offset_ms: f64) -> Vec<(f64, Peer, MavMessage)> {
    recs.iter()
        .filter(|r| r.header.system_id == 255)
        .filter(|r| {
            target(&r.msg).is_none_or(|t| t == 0 || t == sysid)
                && !matches!(r.msg, MavMessage::HEARTBEAT(_))
        })
        .map(|r| {
            (
                r.t_us as f64 / 1000.0 - offset_ms,
                Peer {
                    sysid: r.header.system_id as u8,
                    compid: r.header.component_id,
                },
                r.msg.clone(),
            )
        })
        .collect()
}

fn target(m: &MavMessage) -> Option<u8> {
    Some(match m {
        MavMessage::COMMAND_LONG(c) => c.target_system,
        MavMessage::SET_MODE(c) => c.target_system,
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(c) => c.target_system,
        MavMessage::MISSION_COUNT(c) => c.target_system,
        MavMessage::MISSION_ITEM_INT(c) => c.target_system,
        MavMessage::PARAM_REQUEST_READ(c) => c.target_system,
        _ => return None,
    })
}

/// `sysid`'s recorded LOCAL_POSITION_NED: (vehicle ms, north, east, down).
pub fn local_positions(recs: &[Record], sysid: u8) -> Vec<(f64, [f64; 3])> {
    recs.iter()
        .filter(|r| r.header.system_id == u32::from(sysid))
        .filter_map(|r| match &r.msg {
            MavMessage::LOCAL_POSITION_NED(p) => Some((
                f64::from(p.time_boot_ms),
                [f64::from(p.x), f64::from(p.y), f64::from(p.z)],
            )),
            _ => None,
        })
        .collect()
}

/// Runs `v` from vehicle time `t0_ms` (its sim time 0) to `t1_ms` at
/// `dt_s` steps, delivering `up` at their times, calling `probe` after
/// every step with the vehicle time (ms).
pub fn drive(
    v: &mut Vehicle,
    up: &[(f64, Peer, MavMessage)],
    t0_ms: f64,
    t1_ms: f64,
    dt_s: f64,
    mut probe: impl FnMut(f64, &Vehicle),
) {
    let dt_us = (dt_s * 1e6).round() as u64;
    let mut now_us = 0u64;
    let mut k = up.partition_point(|(t, _, _)| *t < t0_ms);
    loop {
        let now_ms = t0_ms + now_us as f64 / 1000.0;
        while k < up.len() && up[k].0 <= now_ms {
            v.handle(up[k].1, &up[k].2, now_us);
            k += 1;
        }
        now_us += dt_us;
        v.step(now_us, dt_s);
        let _ = v.drain_outbox().count();
        let t = t0_ms + now_us as f64 / 1000.0;
        probe(t, v);
        if t >= t1_ms {
            break;
        }
    }
}

/// Linear interpolation of the samples at `t`.
pub fn interp(samples: &[(f64, [f64; 3])], t: f64) -> Option<[f64; 3]> {
    let i = samples.partition_point(|(ts, _)| *ts < t);
    if i == 0 || i >= samples.len() {
        return None;
    }
    let (ta, a) = samples[i - 1];
    let (tb, b) = samples[i];
    let u = if tb > ta { (t - ta) / (tb - ta) } else { 0.0 };
    Some([0, 1, 2].map(|j| a[j] + u * (b[j] - a[j])))
}
