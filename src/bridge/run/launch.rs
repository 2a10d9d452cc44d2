//! Upload, take-off and the shared start: every mission sent concurrently,
//! vehicles armed and climbed, MISSION_START timed to one UTC second.

use std::time::Duration;

use crate::config::Config;
use crate::link::command::{ModeFamily, arm, mission_start, takeoff};
use crate::link::{Hub, UploadOptions};
use crate::mission::Mission;

use crate::bridge::monitor::{self};
use crate::bridge::sync::{self, UtcFix};

use super::*;

pub(super) fn write_plans(
    dir: &std::path::Path,
    jobs: &[(u8, Mission)],
) -> Result<(), BridgeError> {
    let err = |what: String, e: std::io::Error| BridgeError::Write {
        what,
        reason: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(|e| err(dir.display().to_string(), e))?;
    for (sysid, m) in jobs {
        let path = dir.join(format!("vehicle-{sysid}.plan"));
        std::fs::write(&path, crate::mission::plan::write(m))
            .map_err(|e| err(path.display().to_string(), e))?;
    }
    Ok(())
}

pub(super) async fn upload_all(
    hub: &Hub,
    jobs: &[(u8, Mission)],
    cfg: &Config,
    progress: bool,
) -> Result<(), BridgeError> {
    let options = UploadOptions {
        verify: cfg.mission.verify_upload,
        wait_vehicle_s: cfg.mission.wait_fleet_s,
        ..UploadOptions::default()
    };
    let up = hub.upload_fleet(jobs.to_vec(), options);
    let bars = progress.then(|| {
        let multi = indicatif::MultiProgress::new();
        let style =
            indicatif::ProgressStyle::with_template("vehicle {prefix:>3} {bar:30} {pos}/{len}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
        let mut tasks = Vec::new();
        for (sysid, rx) in &up.progress {
            let bar = multi.add(indicatif::ProgressBar::new(rx.borrow().total as u64));
            bar.set_style(style.clone());
            bar.set_prefix(sysid.to_string());
            let mut rx = rx.clone();
            tasks.push(tokio::spawn(async move {
                while rx.changed().await.is_ok() {
                    let p = *rx.borrow();
                    bar.set_length(p.total as u64);
                    bar.set_position(p.done as u64);
                }
                bar.finish();
            }));
        }
        (multi, tasks)
    });
    let results = up.finish().await;
    if let Some((_multi, tasks)) = bars {
        for t in tasks {
            let _ = t.await;
        }
    }
    for (sysid, r) in results {
        r.map_err(|source| BridgeError::Upload { sysid, source })?;
    }
    Ok(())
}

/// Seconds between arm / take-off attempts while a vehicle refuses them.
pub(super) const ARM_RETRY_S: f64 = 1.0;

/// GUIDED (ArduPilot), arm and NAV_TAKEOFF for every vehicle below the
/// flight altitude, concurrently; then waits until all are up. A refusal is
/// retried until `mission.wait_fleet_s` has passed: ArduPilot refuses to
/// arm ("Need Position Estimate") and refuses a take-off right after arming
/// (then disarms itself) until its EKF uses GPS, well after its pre-arm
/// checks pass; a lossy link loses ACKs, and a re-sent command is then
/// refused (already armed, already climbing) — whether it climbs decides.
pub(super) async fn take_off(
    hub: &Hub,
    sysids: &[u8],
    snap: &[Snapshot],
    cfg: &Config,
) -> Result<(), BridgeError> {
    let alt = cfg.mission.alt_m;
    let low: Vec<u8> = sysids
        .iter()
        .copied()
        .filter(|s| {
            snap.iter()
                .any(|v| v.sysid == *s && v.alt_rel_m < alt - 1.0)
        })
        .collect();
    let give_up = deadline_after(cfg.mission.wait_fleet_s);
    let mut tasks = tokio::task::JoinSet::new();
    for &sysid in &low {
        let hub = hub.clone();
        tasks.spawn(async move {
            let cmd = |step, r: Result<_, _>| {
                r.map(|_| ()).map_err(|source| BridgeError::Command {
                    sysid,
                    step,
                    source,
                })
            };
            let climbing = |hub: &Hub| {
                hub.vehicle(sysid)
                    .and_then(|v| v.global)
                    .is_some_and(|g| g.alt_rel_m > 0.3 || g.vel_ned_mps[2] < -0.2)
            };
            let armed = |hub: &Hub| {
                hub.vehicle(sysid)
                    .and_then(|v| v.heartbeat)
                    .is_some_and(|h| h.armed)
            };
            let px4 = crate::bridge::setpoints::family_of(&hub, sysid) == ModeFamily::Px4;
            loop {
                let r = async {
                    if !px4 {
                        cmd("GUIDED", hub.set_mode(sysid, "GUIDED").await)?;
                    }
                    if !armed(&hub) {
                        cmd("arm", hub.command(sysid, arm(true)).await)?;
                    }
                    cmd("takeoff", hub.command(sysid, takeoff(alt as f32)).await)
                }
                .await;
                if r.is_ok() {
                    return r;
                }
                tokio::time::sleep(crate::timing::secs(ARM_RETRY_S)).await;
                if climbing(&hub) {
                    return Ok(());
                }
                if tokio::time::Instant::now() >= give_up {
                    return r;
                }
                if let Err(e) = &r {
                    tracing::info!("vehicle {sysid}: {e}; retrying");
                }
            }
        });
    }
    while let Some(r) = tasks.join_next().await {
        r.map_err(|e| BridgeError::Write {
            what: "takeoff task".into(),
            reason: e.to_string(),
        })??;
    }
    // Climb at >= 0.3 m/s of vehicle time (the slowest SITL climb); the wall
    // clock budget is generous because vehicle time may run faster or slower.
    let deadline = deadline_after(alt / 0.3 + 30.0);
    loop {
        let still: Vec<u8> = low
            .iter()
            .copied()
            .filter(|&s| {
                hub.vehicle(s)
                    .and_then(|v| v.global)
                    .is_none_or(|g| g.alt_rel_m < alt - 0.6)
            })
            .collect();
        if still.is_empty() {
            return Ok(());
        }
        if tokio::time::Instant::now() >= deadline {
            return Err(BridgeError::Takeoff(still));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Wall-clock slack in the start window for task scheduling on a loaded
/// machine (the hub, the SITL and the monitor share its cores).
pub(super) const START_SLACK_S: f64 = 0.5;
/// Vehicle seconds from MISSION_START to waiting in the NAV_DELAY: the leg
/// to the plan's start point (take-off drift, a metre or two) and the
/// mission's hold there ([`crate::bridge::mission::START_HOLD_S`]).
pub(super) const POSITIONING_VEHICLE_S: f64 = 4.0;
/// How long the vehicles' clocks are followed before their rate is trusted.
pub(super) const RATE_SPAN_S: f64 = 0.5;
/// ArduCopter's default climb speed (WPNAV_SPEED_UP), m/s of vehicle time:
/// only a first guess of how long the takeoff takes.
pub(super) const CLIMB_GUESS_MPS: f64 = 2.5;
/// How many times T is re-chosen (and the missions re-uploaded) when
/// upload and takeoff used up the start window.
pub(super) const START_ROUNDS: u32 = 3;

/// Every vehicle's UTC fix and clock rate (waiting for them up to the
/// fleet wait), and the latest vehicle UTC now, ms since the Unix epoch.
pub(super) async fn vehicle_clocks(
    hub: &Hub,
    clocks: &monitor::Clocks,
    sysids: &[u8],
    wait_s: f64,
) -> Result<(Vec<(u8, UtcFix, f64)>, f64), BridgeError> {
    let deadline = deadline_after(wait_s);
    loop {
        let now = hub.now();
        let mut got = Vec::new();
        let mut missing = Vec::new();
        let mut now_utc_ms = f64::MIN;
        for &s in sysids {
            match (
                clocks.utc_fix(s),
                clocks.rate_ms_per_s(s, RATE_SPAN_S),
                clocks.vehicle_time_ms(s, now),
            ) {
                (Some(fix), Some(rate), Some(boot_now)) if rate > 0.0 => {
                    now_utc_ms = now_utc_ms.max(fix.utc_ms_at(boot_now));
                    got.push((s, fix, rate));
                }
                _ => missing.push(s),
            }
        }
        if missing.is_empty() {
            return Ok((got, now_utc_ms));
        }
        if tokio::time::Instant::now() >= deadline {
            return Err(BridgeError::NoUtc {
                missing,
                waited_s: wait_s,
            });
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// The least wall-clock time left until UTC `t_utc_ms` over the vehicles.
pub(super) fn wall_s_left(
    hub: &Hub,
    clocks: &monitor::Clocks,
    vc: &[(u8, UtcFix, f64)],
    t_utc_ms: u64,
) -> f64 {
    let now = hub.now();
    vc.iter()
        .map(|(s, fix, rate)| {
            let boot_now = clocks.vehicle_time_ms(*s, now).unwrap_or(f64::INFINITY);
            sync::wall_s_until(fix, t_utc_ms, boot_now, *rate)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Chooses the shared start T, uploads the missions that wait for it, takes
/// off where needed, and checks that the start window (MISSION_START with
/// re-sends, then a possible abort) still fits before T; when upload and
/// takeoff used it up, T is chosen again and the missions re-uploaded.
/// Upload comes before takeoff so that a failed upload leaves the fleet on
/// the ground. Returns T (UTC ms since the Unix epoch).
pub(super) async fn upload_and_take_off(
    hub: &Hub,
    clocks: &monitor::Clocks,
    sysids: &[u8],
    build: &dyn Fn(Option<u64>) -> Vec<(u8, Mission)>,
    snap: &[Snapshot],
    cfg: &Config,
    opts: &RunOptions,
) -> Result<u64, BridgeError> {
    let start_s = sync::start_window_s(&cfg.link.command, START_SLACK_S);
    let mut need_s = start_s;
    let climbing = cfg.mission.takeoff
        && snap
            .iter()
            .any(|v| sysids.contains(&v.sysid) && v.alt_rel_m < cfg.mission.alt_m - 1.0);
    // First guess of what comes before the start: the upload (one round of
    // mission re-sends) and the climb (in vehicle time, converted below).
    let m = &cfg.link.mission;
    let mut before_s = f64::from(m.retries + 1) * m.ack_timeout_s;
    let mut climb_vehicle_s = if climbing {
        1.5 * cfg.mission.alt_m / CLIMB_GUESS_MPS + 2.0
    } else {
        0.0
    };
    for round in 1..=START_ROUNDS {
        let (vc, now_utc_ms) =
            vehicle_clocks(hub, clocks, sysids, cfg.mission.wait_fleet_s).await?;
        let rate = vc.iter().map(|v| v.2).fold(0.0, f64::max);
        // After MISSION_START each vehicle still goes to its start point and
        // holds there before the NAV_DELAY: vehicle time, so scale it.
        need_s = start_s + POSITIONING_VEHICLE_S * 1000.0 / rate.max(1.0);
        let ahead_s = need_s + before_s + climb_vehicle_s * 1000.0 / rate;
        let t_utc_ms = sync::choose_start_utc_ms(now_utc_ms, rate, ahead_s);
        let jobs = build(Some(t_utc_ms));
        if let Some(dir) = &opts.plan_dir {
            write_plans(dir, &jobs)?;
        }
        let began = hub.now();
        upload_all(hub, &jobs, cfg, opts.progress).await?;
        let upload_s = (hub.now() - began).as_secs_f64();
        if round == 1 && cfg.mission.takeoff {
            take_off(hub, sysids, snap, cfg).await?;
        }
        let left_s = wall_s_left(hub, clocks, &vc, t_utc_ms);
        if left_s >= need_s {
            tracing::info!("shared start at UTC {t_utc_ms} ms, {left_s:.2} s ahead");
            return Ok(t_utc_ms);
        }
        tracing::warn!(
            "start window missed ({left_s:.2} s left, {need_s:.2} s needed): choosing T again"
        );
        before_s = 1.2 * upload_s + START_SLACK_S;
        climb_vehicle_s = 0.0;
    }
    Err(BridgeError::StartWindow {
        rounds: START_ROUNDS,
        need_s,
    })
}

/// The moment each vehicle starts its mission, on its own clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Start {
    pub sysid: u8,
    /// The vehicle's time_boot_ms at the shared start T (plan time 0), from
    /// its SYSTEM_TIME's UTC ↔ boot time mapping.
    pub t0_ms: f64,
    /// The vehicle's last position report before the start command went out
    /// (time_boot_ms, lat, lon in degrees): the track's sample before time 0.
    pub before: Option<(u32, f64, f64)>,
}

/// Sends MISSION_START to every vehicle at once; each then waits in its
/// NAV_DELAY for the shared start `t_utc_ms`, so re-sends after a lost ACK
/// are harmless. A vehicle whose start never got through (no ACK after
/// every re-send, and its HEARTBEAT not in AUTO), or got through too late,
/// would miss T: then, still before T, every vehicle is told to hold
/// (BRAKE), and the run stops with [`BridgeError::StartMissed`] — the others
/// are not started blindly, since the plan's safety assumes all of them fly.
pub(super) async fn start_all(
    hub: &Hub,
    clocks: &monitor::Clocks,
    sysids: &[u8],
    t_utc_ms: u64,
    cfg: &Config,
) -> Result<Vec<Start>, BridgeError> {
    let (vc, _) = vehicle_clocks(hub, clocks, sysids, cfg.mission.wait_fleet_s).await?;
    let abort_s = sync::command_budget_s(&cfg.link.command) + START_SLACK_S / 2.0;
    let mut tasks = tokio::task::JoinSet::new();
    for &sysid in sysids {
        let hub = hub.clone();
        tasks.spawn(async move {
            let before = hub
                .vehicle(sysid)
                .and_then(|v| v.global)
                .map(|g| (g.time_boot_ms, g.lat_deg, g.lon_deg));
            let r = hub.command(sysid, mission_start()).await;
            // A lost ACK on every re-send: its HEARTBEAT says whether it
            // took the command (MISSION_START switches to AUTO).
            let in_auto = hub
                .vehicle(sysid)
                .and_then(|v| v.heartbeat)
                .is_some_and(|h| h.mode() == "AUTO");
            (sysid, r.is_ok() || in_auto, before)
        });
    }
    let mut out = Vec::new();
    let mut missed = Vec::new();
    while let Some(r) = tasks.join_next().await {
        let (sysid, ok, before) = r.map_err(|e| BridgeError::Write {
            what: "start task".into(),
            reason: e.to_string(),
        })?;
        let Some(&(_, fix, _)) = vc.iter().find(|v| v.0 == sysid) else {
            continue;
        };
        // Started, but so late that holding everyone might not make it.
        let late = wall_s_left(hub, clocks, &vc, t_utc_ms) < abort_s;
        if !ok || late {
            missed.push(sysid);
        }
        out.push(Start {
            sysid,
            t0_ms: fix.boot_ms_at(t_utc_ms as f64),
            before,
        });
    }
    if !missed.is_empty() {
        missed.sort_unstable();
        let unheld = hold_all(hub, sysids).await;
        return Err(BridgeError::StartMissed { missed, unheld });
    }
    out.sort_by_key(|s| s.sysid);
    Ok(out)
}
