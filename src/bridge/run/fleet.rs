//! The fleet before and around a flight: waiting until every vehicle is
//! ready, reading its own limits, holding vehicles, the terminal cell.

use std::time::Duration;

use crate::config::Config;
use crate::hierarchy::grid::TERMINAL;
use crate::link::command::ModeFamily;
use crate::link::readiness::{self, Needs};
use crate::link::{Hub, Streams};

use super::*;

/// Waits until every configured vehicle is ready for `needs` (its
/// HEARTBEAT, its streams flowing, a 3-D fix and position, and what `needs`
/// adds), saying every few seconds what each still lacks; the time-out
/// names it. With `discover`, waits the whole `wait_s` and takes every
/// vehicle ready then, configured or not: there is no telling when the
/// last unconfigured one has been heard.
pub(super) async fn wait_fleet(
    hub: &Hub,
    streams: &Streams,
    wanted: &[u8],
    opts: &RunOptions,
    wait_s: f64,
    needs: Needs,
) -> Result<Vec<u8>, BridgeError> {
    let deadline = deadline_after(wait_s);
    let mut last_say = tokio::time::Instant::now();
    loop {
        let heard: Vec<u8> = hub.fleet_view().iter().map(|v| v.state.system_id).collect();
        let candidates: Vec<u8> = if opts.discover {
            heard.clone()
        } else {
            wanted.to_vec()
        };
        let lacking: Vec<(u8, Vec<readiness::Missing>)> = candidates
            .iter()
            .map(|&s| {
                let state = hub.vehicle(s);
                // Only the positions are a stream every vehicle must have;
                // the rest count through what they carry (fix, clock,
                // origin, pre-arm), which another message may also give.
                let mut lacking = streams.missing(s);
                lacking.retain(|id| REQUIRED_STREAMS.contains(id));
                (s, readiness::missing(state.as_ref(), &lacking, needs))
            })
            .collect();
        let ready: Vec<u8> = lacking
            .iter()
            .filter(|(_, m)| m.is_empty())
            .map(|(s, _)| *s)
            .collect();
        if !opts.discover && ready.len() == wanted.len() {
            return Ok(wanted.to_vec());
        }
        let now = tokio::time::Instant::now();
        if now >= deadline {
            if opts.discover && !ready.is_empty() {
                return Ok(ready);
            }
            return Err(BridgeError::FleetMissing {
                missing: if lacking.is_empty() {
                    "no vehicle heard".into()
                } else {
                    readiness::describe(&lacking)
                },
                heard,
                waited_s: wait_s,
            });
        }
        if opts.progress && now - last_say >= Duration::from_secs(2) {
            last_say = now;
            eprintln!("waiting for vehicles: {}", readiness::describe(&lacking));
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The vehicles' own horizontal speed and acceleration limits (ArduPilot
/// 4.8 WP_SPD / WP_ACC, earlier WPNAV_SPEED / WPNAV_ACCEL in cm; PX4
/// MPC_XY_VEL_MAX / MPC_ACC_HOR), and `[limits]`: the smallest of all.
pub(super) async fn vehicle_limits(
    hub: &Hub,
    sysids: &[u8],
    cfg: &Config,
    progress: bool,
) -> crate::hierarchy::capability::Limits {
    let mut tasks = tokio::task::JoinSet::new();
    for &s in sysids {
        let hub = hub.clone();
        tasks.spawn(async move {
            let names: &[&str] = match crate::bridge::setpoints::family_of(&hub, s) {
                ModeFamily::Px4 => &["MPC_XY_VEL_MAX", "MPC_ACC_HOR"],
                ModeFamily::ArduCopter => &["WP_SPD", "WP_ACC", "WPNAV_SPEED", "WPNAV_ACCEL"],
            };
            (s, hub.read_params(s, names).await.unwrap_or_default())
        });
    }
    let mut limits = cfg.limits;
    while let Some(Ok((sysid, values))) = tasks.join_next().await {
        let get = |n: &str| {
            values
                .iter()
                .find(|(k, _)| k == n)
                .and_then(|(_, v)| *v)
                .map(f64::from)
                .filter(|v| v.is_finite() && *v > 0.0)
        };
        let speed = get("WP_SPD")
            .or(get("WPNAV_SPEED").map(|cm| cm / 100.0))
            .or(get("MPC_XY_VEL_MAX"));
        let accel = get("WP_ACC")
            .or(get("WPNAV_ACCEL").map(|cm| cm / 100.0))
            .or(get("MPC_ACC_HOR"));
        if progress {
            let show = |v: Option<f64>| v.map_or("unknown".to_string(), |v| format!("{v}"));
            eprintln!(
                "vehicle {sysid}: its own limits {} m/s, {} m/s²",
                show(speed),
                show(accel)
            );
        }
        if let Some(v) = speed {
            limits.max_speed_mps = limits.max_speed_mps.min(v);
        }
        if let Some(a) = accel {
            limits.max_accel_mps2 = limits.max_accel_mps2.min(a);
        }
    }
    limits
}

/// Streams without which no vehicle is ready: GLOBAL_POSITION_INT.
pub(super) const REQUIRED_STREAMS: [u32; 1] = [33];

/// Now plus `s` seconds; far in the future for an enormous `s` (never a
/// panic on overflow).
pub(crate) fn deadline_after(s: f64) -> tokio::time::Instant {
    crate::timing::deadline_after(s)
}

/// Tells every vehicle in `sysids` to hold where it is (ArduPilot BRAKE,
/// PX4 AUTO.LOITER); returns those that did not confirm.
pub(crate) async fn hold_all(hub: &Hub, sysids: &[u8]) -> Vec<u8> {
    let mut holds = tokio::task::JoinSet::new();
    for &sysid in sysids {
        let hub = hub.clone();
        holds.spawn(async move { (sysid, hold_one(&hub, sysid).await) });
    }
    let mut unheld = Vec::new();
    while let Some(r) = holds.join_next().await {
        if let Ok((sysid, false)) = r {
            unheld.push(sysid);
        }
    }
    unheld.sort_unstable();
    unheld
}

/// Holds one vehicle; true when it confirmed.
pub(crate) async fn hold_one(hub: &Hub, sysid: u8) -> bool {
    let mode = match crate::bridge::setpoints::family_of(hub, sysid) {
        ModeFamily::ArduCopter => "BRAKE",
        ModeFamily::Px4 => "AUTO.LOITER",
    };
    hub.set_mode(sysid, mode).await.is_ok()
}

pub(crate) fn in_terminal(pos_cells: [f64; 2]) -> bool {
    crate::hierarchy::flight::z_cells(pos_cells) == Some(TERMINAL)
}
