//! Level 0 in setpoint mode, the default: the bridge is the plan's clock
//! and streams every vehicle its spline's position, velocity and
//! acceleration (SET_POSITION_TARGET_LOCAL_NED relative to the vehicle's
//! EKF origin) at `[level0] rate_hz` of vehicle time, so the vehicle's own
//! position controller tracks the spline in time: the tracking law φ_i of
//! the design. Measured on ArduCopter, such a stream tracks to 0.25–0.30 m
//! at 3.75 m/s where a waypoint mission lags metres behind.
//!
//! Before the shared start every vehicle is held at its spline's start
//! point (ArduPilot GUIDED; PX4 OFFBOARD after a second of setpoints, as
//! PX4 requires); from plan time 0 each gets the setpoint of its plan time
//! now plus the measured one-way link latency (so it is current when it
//! arrives); past its spline's end it is held at the terminal, then told
//! to LAND. The monitor releases a vehicle it holds (BRAKE): no setpoint
//! goes to it after that.
//!
//! One task; everything it sends is computed by the pure [`setpoint_at`].

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use mavlink::dialects::ardupilotmega::MavAutopilot;

use crate::config::{Config, OnLinkLoss};
use crate::geo::{Enu, Geo, LocalFrame};
use crate::hierarchy::spline::Spline;
use crate::link::command::CommandSpec;
use crate::link::command::ModeFamily;
use crate::link::setpoint::{SetpointNed, TYPE_MASK_PVA, local_ned};
use crate::link::transfer::home_is_item_zero;
use crate::link::{Hub, Ids, Streams};
use crate::mission::{CMD_NAV_LAND, CMD_NAV_WAYPOINT, Mission};
use crate::planner::CertifiedPlan;

use super::monitor::Clocks;
use super::run::{BridgeError, Start};

/// Vehicle seconds every vehicle holds its start point on the stream before
/// plan time 0 (PX4 needs setpoints for a while before OFFBOARD).
const PRESTART_VEHICLE_S: f64 = 2.0;
/// Steps past its spline's end, held at the terminal, before LAND.
const LAND_AFTER_STEPS: f64 = 0.25;

/// The geometry of one vehicle's stream: from plan cells to its local NED.
#[derive(Debug, Clone)]
pub struct StreamFrame {
    /// The plan's frame (ENU metres around the terminal).
    pub plan: LocalFrame,
    /// The vehicle's EKF origin.
    pub origin: LocalFrame,
    /// Flight altitude, metres AMSL.
    pub alt_amsl_m: f64,
    pub cell_m: f64,
    pub step_s: f64,
}

impl StreamFrame {
    /// Plan ENU metres → the vehicle's local NED metres.
    fn ned(&self, enu_m: [f64; 2]) -> [f64; 3] {
        let g = self.plan.to_geo(Enu {
            east_m: enu_m[0],
            north_m: enu_m[1],
            up_m: 0.0,
        });
        let e = self.origin.to_enu(Geo {
            lat_deg: g.lat_deg,
            lon_deg: g.lon_deg,
            alt_m: self.alt_amsl_m,
        });
        [e.north_m, e.east_m, -e.up_m]
    }
}

/// The setpoint of `spline` at plan time `t_steps`: before the spline
/// starts, its start point at rest; after it ends, its end point at rest.
pub fn setpoint_at(spline: &Spline, t_steps: f64, f: &StreamFrame) -> SetpointNed {
    let (t0, t1) = (spline.start_time(), spline.end_time());
    let t = t_steps.clamp(t0, t1);
    let moving = t_steps > t0 && t_steps < t1;
    let m = |v: [f64; 2], s: f64| [v[0] * s, v[1] * s];
    let p = spline.position(t);
    let pos_m = f.ned(m(p, f.cell_m));
    let (vel, acc) = if moving {
        let v = m(spline.velocity(t), f.cell_m / f.step_s);
        let a = m(spline.acceleration(t), f.cell_m / (f.step_s * f.step_s));
        ([v[1], v[0], 0.0], [a[1], a[0], 0.0])
    } else {
        ([0.0; 3], [0.0; 3])
    };
    SetpointNed {
        pos_m,
        vel_mps: vel,
        acc_mps2: acc,
    }
}

struct Target {
    sysid: u8,
    ids: Ids,
    family: ModeFamily,
    spline: Spline,
    frame: StreamFrame,
    /// Vehicle seconds added to its plan time (the one-way link latency).
    lead_s: f64,
    landing: bool,
}

/// The mission item to resume from when the stream is lost at plan time
/// `t_steps`: the first positioned item not behind where the plan is then.
/// A plan is monotone toward the terminal on both axes, so "not behind" is
/// "no farther from the terminal in |east| + |north|". An index into
/// `mission.items` (without home).
pub fn resume_item(
    mission: &Mission,
    spline: &Spline,
    t_steps: f64,
    plan: &LocalFrame,
    cell_m: f64,
) -> Option<usize> {
    let p = spline.position(t_steps.clamp(spline.start_time(), spline.end_time()));
    let here_l1_m = (p[0].abs() + p[1].abs()) * cell_m;
    mission.items.iter().position(|it| {
        (it.command == CMD_NAV_WAYPOINT || it.command == CMD_NAV_LAND) && {
            let e = plan.to_enu(Geo {
                lat_deg: it.x,
                lon_deg: it.y,
                alt_m: 0.0,
            });
            e.east_m.abs() + e.north_m.abs() <= here_l1_m + 1e-3
        }
    })
}

/// What a lost vehicle is sent.
struct Fallback {
    on_link_loss: OnLinkLoss,
    /// Per vehicle, its uploaded mission and spline.
    missions: Vec<(u8, Mission, Spline)>,
    plan: LocalFrame,
    cell_m: f64,
}

#[derive(Default)]
struct Shared {
    /// Plan time 0 as each vehicle's time_boot_ms, once fixed.
    t0_ms: Option<Vec<(u8, f64)>>,
    /// Vehicles no setpoint goes to any more (held, landing).
    released: BTreeSet<u8>,
    sent: u64,
    stop: bool,
}

/// The running stream; stops when dropped or [`SetpointFlight::stop`]ped.
pub struct SetpointFlight {
    shared: Arc<Mutex<Shared>>,
    fallback: Arc<Fallback>,
    task: Option<tokio::task::JoinHandle<()>>,
    /// Plan time 0 on every vehicle's clock.
    pub starts: Vec<Start>,
}

impl SetpointFlight {
    /// Stops streaming to `sysid` (the monitor holds it).
    pub fn release(&self, sysid: u8) {
        self.shared
            .lock()
            .expect("setpoints lock")
            .released
            .insert(sysid);
    }

    /// The vehicle's telemetry stopped at plan time `t_steps`: no more
    /// setpoints, and it is held, or sent on along its uploaded mission
    /// (`[level0] on_link_loss`), in a task of its own (the link may be dead).
    pub fn on_lost(&self, hub: &Hub, sysid: u8, t_steps: f64) {
        self.release(sysid);
        let (hub, fb) = (hub.clone(), self.fallback.clone());
        tokio::spawn(async move {
            let job = fb.missions.iter().find(|m| m.0 == sysid);
            let item = job.and_then(|(_, m, s)| resume_item(m, s, t_steps, &fb.plan, fb.cell_m));
            match (fb.on_link_loss, item) {
                (OnLinkLoss::Mission, Some(i)) => {
                    let autopilot = hub
                        .vehicle(sysid)
                        .and_then(|v| v.heartbeat)
                        .map_or(MavAutopilot::MAV_AUTOPILOT_GENERIC, |h| h.autopilot);
                    let seq = i + usize::from(home_is_item_zero(autopilot));
                    let set = CommandSpec::Long {
                        command:
                            mavlink::dialects::ardupilotmega::MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
                        params: [seq as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    };
                    let auto = match family_of(&hub, sysid) {
                        ModeFamily::ArduCopter => "AUTO",
                        ModeFamily::Px4 => "AUTO.MISSION",
                    };
                    let r = hub.command(sysid, set).await;
                    let m = hub.set_mode(sysid, auto).await;
                    tracing::warn!(
                        "vehicle {sysid} lost: resuming its mission at item {seq} ({r:?}, {m:?})"
                    );
                }
                _ => {
                    super::run::hold_one(&hub, sysid).await;
                }
            }
        });
    }

    /// Setpoints sent so far.
    pub fn sent(&self) -> u64 {
        self.shared.lock().expect("setpoints lock").sent
    }

    pub async fn stop(mut self) {
        self.shared.lock().expect("setpoints lock").stop = true;
        if let Some(t) = self.task.take() {
            let _ = t.await;
        }
    }
}

impl Drop for SetpointFlight {
    fn drop(&mut self) {
        if let Ok(mut s) = self.shared.lock() {
            s.stop = true;
        }
    }
}

/// The autopilot family of `sysid` by its HEARTBEAT (ArduPilot-like if unknown).
pub(crate) fn family_of(hub: &Hub, sysid: u8) -> ModeFamily {
    match hub.vehicle(sysid).and_then(|v| v.heartbeat) {
        Some(h) if h.autopilot == MavAutopilot::MAV_AUTOPILOT_PX4 => ModeFamily::Px4,
        _ => ModeFamily::ArduCopter,
    }
}

/// The mode that follows setpoints, and the one that lands.
fn modes(f: ModeFamily) -> (&'static str, &'static str) {
    match f {
        ModeFamily::ArduCopter => ("GUIDED", "LAND"),
        ModeFamily::Px4 => ("OFFBOARD", "AUTO.LAND"),
    }
}

/// Starts the stream for the certified plan's vehicles (with their uploaded
/// missions; only a [`CertifiedPlan`] is streamed): holds them at their
/// start points, switches them to the setpoint mode, fixes plan time 0 a
/// moment later on every vehicle's clock and returns. A vehicle that
/// refuses the mode stops the start: every vehicle is then told to hold.
pub async fn start(
    hub: &Hub,
    clocks: &Clocks,
    streams: &Streams,
    cfg: &Config,
    plan_frame: &LocalFrame,
    plan: &CertifiedPlan,
    missions: &[(u8, Mission)],
) -> Result<SetpointFlight, BridgeError> {
    let vehicles: Vec<(u8, &Spline)> = plan.mavlink_splines()?;
    let vehicles = vehicles.as_slice();
    let mut targets = Vec::new();
    for &(sysid, spline) in vehicles {
        let v = hub.vehicle(sysid).ok_or(BridgeError::Vehicle {
            sysid,
            what: "not heard".into(),
        })?;
        let origin_pt = v.origin.or(v.home).ok_or(BridgeError::Vehicle {
            sysid,
            what: "no EKF origin (GPS_GLOBAL_ORIGIN or HOME_POSITION)".into(),
        })?;
        let home_alt = v.home.unwrap_or(origin_pt).alt_amsl_m;
        let origin = LocalFrame::new(Geo {
            lat_deg: origin_pt.lat_deg,
            lon_deg: origin_pt.lon_deg,
            alt_m: origin_pt.alt_amsl_m,
        })
        .map_err(|e| BridgeError::Vehicle {
            sysid,
            what: format!("EKF origin: {e}"),
        })?;
        let rate = clocks.rate_ms_per_s(sysid, 0.5).unwrap_or(1000.0);
        let lead_s = cfg.level0.lead_s
            + if cfg.level0.latency_compensation {
                streams
                    .round_trip(sysid)
                    .map_or(0.0, |rtt| rtt.as_secs_f64() / 2.0 * rate / 1000.0)
            } else {
                0.0
            };
        targets.push(Target {
            sysid,
            ids: Ids::new(sysid, v.component_id),
            family: family_of(hub, sysid),
            spline: spline.clone(),
            frame: StreamFrame {
                plan: *plan_frame,
                origin,
                alt_amsl_m: home_alt + cfg.mission.alt_m,
                cell_m: cfg.grid.cell_m,
                step_s: cfg.grid.step_s,
            },
            lead_s,
            landing: false,
        });
    }
    let rate_ms_per_s = vehicles
        .iter()
        .filter_map(|(s, _)| clocks.rate_ms_per_s(*s, 0.5))
        .fold(1000.0_f64, f64::max);
    let period = crate::timing::secs(1.0 / cfg.level0.rate_hz * 1000.0 / rate_ms_per_s);
    let shared = Arc::new(Mutex::new(Shared::default()));
    let task = tokio::spawn(stream(
        hub.clone(),
        clocks.clone(),
        shared.clone(),
        targets,
        period,
        cfg.grid.step_s,
    ));
    let fallback = Arc::new(Fallback {
        on_link_loss: cfg.level0.on_link_loss,
        missions: vehicles
            .iter()
            .filter_map(|(s, spline)| {
                missions
                    .iter()
                    .find(|m| m.0 == *s)
                    .map(|m| (*s, m.1.clone(), (*spline).clone()))
            })
            .collect(),
        plan: *plan_frame,
        cell_m: cfg.grid.cell_m,
    });
    let mut flight = SetpointFlight {
        shared,
        fallback,
        task: Some(task),
        starts: Vec::new(),
    };
    let wall = |vehicle_s: f64| crate::timing::secs(vehicle_s * 1000.0 / rate_ms_per_s);

    // Into the setpoint mode, held on the start points meanwhile; PX4 only
    // after it has had setpoints for a while.
    tokio::time::sleep(wall(PRESTART_VEHICLE_S / 2.0)).await;
    let mut tasks = tokio::task::JoinSet::new();
    for (sysid, _) in vehicles {
        let (hub, sysid) = (hub.clone(), *sysid);
        tasks.spawn(async move {
            let (mode, _) = modes(family_of(&hub, sysid));
            (sysid, hub.set_mode(sysid, mode).await)
        });
    }
    let mut refused = Vec::new();
    while let Some(r) = tasks.join_next().await {
        if let Ok((sysid, Err(e))) = r {
            tracing::warn!("vehicle {sysid}: setpoint mode: {e}");
            refused.push(sysid);
        }
    }
    if !refused.is_empty() {
        refused.sort_unstable();
        let all: Vec<u8> = vehicles.iter().map(|v| v.0).collect();
        for &s in &all {
            flight.release(s);
        }
        let unheld = super::run::hold_all(hub, &all).await;
        return Err(BridgeError::StartMissed {
            missed: refused,
            unheld,
        });
    }
    tokio::time::sleep(wall(PRESTART_VEHICLE_S / 2.0)).await;

    // Plan time 0: now (plus the splines' settle time before 0, if any),
    // on every vehicle's own clock.
    let earliest = vehicles
        .iter()
        .map(|v| v.1.start_time())
        .fold(0.0_f64, f64::min);
    let at = hub.now() + wall(-earliest * cfg.grid.step_s);
    let mut t0 = Vec::new();
    for (sysid, _) in vehicles {
        let t0_ms = clocks
            .vehicle_time_ms(*sysid, at)
            .ok_or(BridgeError::Vehicle {
                sysid: *sysid,
                what: "no time_boot_ms seen: its clock is unknown".into(),
            })?;
        let before = hub
            .vehicle(*sysid)
            .and_then(|v| v.global)
            .map(|g| (g.time_boot_ms, g.lat_deg, g.lon_deg));
        t0.push((*sysid, t0_ms));
        flight.starts.push(Start {
            sysid: *sysid,
            t0_ms,
            before,
        });
    }
    flight.shared.lock().expect("setpoints lock").t0_ms = Some(t0);
    Ok(flight)
}

async fn stream(
    hub: Hub,
    clocks: Clocks,
    shared: Arc<Mutex<Shared>>,
    mut targets: Vec<Target>,
    period: Duration,
    step_s: f64,
) {
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tick.tick().await;
        let now = hub.now();
        let (t0, released) = {
            let s = shared.lock().expect("setpoints lock");
            if s.stop {
                return;
            }
            (s.t0_ms.clone(), s.released.clone())
        };
        let mut sent = 0;
        for t in targets.iter_mut() {
            if t.landing || released.contains(&t.sysid) {
                continue;
            }
            let t_steps = match t0
                .as_ref()
                .and_then(|v| v.iter().find(|(s, _)| *s == t.sysid))
                .zip(clocks.vehicle_time_ms(t.sysid, now))
            {
                Some(((_, t0_ms), vt_ms)) => ((vt_ms - t0_ms) / 1000.0 + t.lead_s) / step_s,
                None => f64::NEG_INFINITY,
            };
            if t_steps > t.spline.end_time() + LAND_AFTER_STEPS {
                t.landing = true;
                let (hub, sysid, (_, land)) = (hub.clone(), t.sysid, modes(t.family));
                tokio::spawn(async move {
                    if let Err(e) = hub.set_mode(sysid, land).await {
                        tracing::warn!("vehicle {sysid}: LAND: {e}");
                    }
                });
                continue;
            }
            let sp = setpoint_at(&t.spline, t_steps, &t.frame);
            let ms = now.as_millis().min(u128::from(u32::MAX)) as u32;
            hub.send_to(t.sysid, &local_ned(t.ids, ms, &sp, TYPE_MASK_PVA))
                .await;
            sent += 1;
        }
        shared.lock().expect("setpoints lock").sent += sent;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hierarchy::spline::{Params, Problem, solve};

    fn frame(origin_east_m: f64) -> StreamFrame {
        let plan = LocalFrame::new(Geo {
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_m: 488.0,
        })
        .unwrap();
        let o = plan.to_geo(Enu {
            east_m: origin_east_m,
            north_m: 0.0,
            up_m: 0.0,
        });
        StreamFrame {
            origin: LocalFrame::new(Geo { alt_m: 488.0, ..o }).unwrap(),
            plan,
            alt_amsl_m: 508.0,
            cell_m: 20.0,
            step_s: 8.0,
        }
    }

    #[test]
    fn a_lost_vehicle_resumes_its_mission_ahead_of_where_its_plan_is() {
        use crate::bridge::mission::{MissionPolicy, mission_from_samples};
        let p = Problem::at_rest(vec![[3.0, 0.0], [2.0, 0.0], [1.0, 0.0], [0.0, 0.0]]);
        let spline = solve(0, &p, &Params::default()).unwrap().spline;
        let f = frame(0.0);
        let samples = crate::hierarchy::sample::sample(&spline, 4, 20.0, 8.0).unwrap();
        let policy = MissionPolicy {
            alt_rel_m: 20.0,
            accept_radius_m: 0.5,
        };
        let m = mission_from_samples(&samples, &f.plan, policy, None);
        let east = |i: usize| {
            f.plan
                .to_enu(Geo {
                    lat_deg: m.items[i].x,
                    lon_deg: m.items[i].y,
                    alt_m: 0.0,
                })
                .east_m
        };
        for t in [0.5, 1.0, 2.2] {
            let i = resume_item(&m, &spline, t, &f.plan, 20.0).unwrap();
            let here = spline.position(t)[0] * 20.0;
            assert!(
                east(i) <= here + 1e-3,
                "t = {t}: item {i} at {} behind {here}",
                east(i)
            );
            // The positioned item before it is behind: none is skipped.
            let before = m.items[..i]
                .iter()
                .rposition(|it| it.command == CMD_NAV_WAYPOINT)
                .unwrap();
            assert!(east(before) > here, "t = {t}: item {before} skipped");
        }
        // Past the end: an item at the terminal, the landing still ahead.
        let last = resume_item(&m, &spline, 99.0, &f.plan, 20.0).unwrap();
        assert!(east(last).abs() < 1e-3);
        assert!(m.items[last..].iter().any(|it| it.command == CMD_NAV_LAND));
    }

    #[test]
    fn the_setpoint_is_the_spline_in_the_vehicle_s_ned_with_feed_forward() {
        let p = Problem::at_rest(vec![[2.0, 0.0], [1.0, 0.0], [0.0, 0.0]]);
        let spline = solve(0, &p, &Params::default()).unwrap().spline;
        let f = frame(40.0);
        let mid = setpoint_at(&spline, 1.0, &f);
        let pos = spline.position(1.0);
        // North 0, east (x·20 − 40) relative to an origin 40 m east, 20 m up.
        assert!((mid.pos_m[0] - pos[1] * 20.0).abs() < 1e-3, "{mid:?}");
        assert!(
            (mid.pos_m[1] - (pos[0] * 20.0 - 40.0)).abs() < 1e-3,
            "{mid:?}"
        );
        assert!((mid.pos_m[2] + 20.0).abs() < 1e-2, "{mid:?}");
        let v = spline.velocity(1.0);
        assert!((mid.vel_mps[1] - v[0] * 20.0 / 8.0).abs() < 1e-12);
        assert!(mid.vel_mps[1] < 0.0, "moving west toward the terminal");
        let a = spline.acceleration(1.0);
        assert!((mid.acc_mps2[1] - a[0] * 20.0 / 64.0).abs() < 1e-12);
        // Before the start and after the end: at rest on the end points.
        let before = setpoint_at(&spline, -3.0, &f);
        assert_eq!(before.vel_mps, [0.0; 3]);
        assert!(
            (before.pos_m[1] - 0.0).abs() < 1e-3,
            "start is 40 m east = origin"
        );
        let after = setpoint_at(&spline, 9.0, &f);
        assert_eq!(after.acc_mps2, [0.0; 3]);
        assert!((after.pos_m[1] + 40.0).abs() < 1e-3, "{after:?}");
    }
}
