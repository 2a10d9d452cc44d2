//! The flight monitor: follows every vehicle on its own clock (plan time =
//! its time_boot_ms minus its start), measures the tracking error against
//! its spline at the same time, checks P0 live (the planned cell at each
//! step, separation > ρ between the latest positions), sends speed
//! corrections once the error passes 0.45ε (re-sent as each mission leg
//! begins, whose own speed item would end them), and holds (BRAKE) a vehicle
//! whose error exceeds ε or whose link is lost, together with the vehicles
//! whose remaining plan passes near it. A plan with a settle phase (plan
//! time < 0, [`crate::hierarchy::start`]) is judged from its splines' start
//! on: the ε rule and the live separation apply there too (separation
//! against min(ρ, d₀ − 2ε) for a pair that starts d₀ apart, as P0 and the
//! settle predicate say), and the tracks P0 judges include it. At the end the full P0 checker
//! ([`crate::hierarchy::flight::p0`]) gives the verdict on the recorded tracks.
//!
//! The [`Clocks`] task and the monitor loop are the only tasks here.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::broadcast;

use crate::config::Config;
use crate::exit;
use crate::geo::LocalFrame;
use crate::hierarchy::discrete::{DiscretePlan, VehiclePath};
use crate::hierarchy::flight::{P0Params, P0Report, Track, TrackPoint, p0_abandoned, z_cells};
use crate::hierarchy::spline::Spline;
use crate::link::command::change_speed;
use crate::link::{Hub, Inbound, Msg};

use super::run::{Start, in_terminal};
use super::sync::UtcFix;

/// Fraction of the hold error at which speed corrections start. Above the
/// default fleet's calm-air error (about 0.3ε, the velocity loop's lag), so
/// they answer disturbances, and low enough that wind and GPS noise leave
/// room to act before ε (at 0.6ε, 3 m/s wind reached 0.086–0.103 cells).
const CORRECT_FROM: f64 = 0.45;

/// Sends a DO_CHANGE_SPEED to `sysid` without waiting for its answer: a
/// lost one is re-sent with the next correction.
fn send_speed(hub: &Hub, sysid: u8, mps: f64) {
    let hub = hub.clone();
    tokio::spawn(async move {
        let _ = hub.command(sysid, change_speed(mps as f32)).await;
    });
}

/// Per vehicle, its telemetry clock against the hub's: the first and the
/// latest (hub time s, time_boot_ms) pair; and its latest SYSTEM_TIME with
/// a UTC, which maps UTC to its time_boot_ms.
#[derive(Clone, Default)]
pub struct Clocks {
    inner: Arc<Mutex<HashMap<u8, [ClockPair; 2]>>>,
    utc: Arc<Mutex<HashMap<u8, UtcFix>>>,
}

/// (hub time s, vehicle time_boot_ms).
type ClockPair = (f64, f64);

impl Clocks {
    /// Starts following every vehicle's time_boot_ms (a task that ends with
    /// the hub).
    pub fn spawn(hub: &Hub) -> Clocks {
        let clocks = Clocks::default();
        let mut rx = hub.subscribe();
        let c = clocks.clone();
        tokio::spawn(async move {
            loop {
                match rx.recv().await {
                    Ok(ib) => c.observe(&ib),
                    Err(broadcast::error::RecvError::Lagged(_)) => {}
                    Err(broadcast::error::RecvError::Closed) => return,
                }
            }
        });
        clocks
    }

    fn observe(&self, ib: &Inbound) {
        let tb = match &ib.msg {
            Msg::GLOBAL_POSITION_INT(d) => d.time_boot_ms,
            Msg::SYSTEM_TIME(d) => d.time_boot_ms,
            _ => return,
        };
        let Ok(sysid) = u8::try_from(ib.header.system_id) else {
            return;
        };
        if let Msg::SYSTEM_TIME(d) = &ib.msg
            && d.time_unix_usec != 0
        {
            self.utc.lock().expect("clocks lock").insert(
                sysid,
                UtcFix {
                    unix_us: d.time_unix_usec,
                    boot_ms: d.time_boot_ms,
                },
            );
        }
        let at = ib.at.as_secs_f64();
        let mut m = self.inner.lock().expect("clocks lock");
        let e = m.entry(sysid).or_insert([(at, f64::from(tb)); 2]);
        if f64::from(tb) < e[1].1 {
            // A reboot (or reordering): start over.
            if e[1].1 - f64::from(tb) > 5_000.0 {
                *e = [(at, f64::from(tb)); 2];
            }
            return;
        }
        e[1] = (at, f64::from(tb));
    }

    /// The vehicle's latest UTC fix (SYSTEM_TIME with a UTC), if any.
    pub fn utc_fix(&self, sysid: u8) -> Option<UtcFix> {
        self.utc.lock().expect("clocks lock").get(&sysid).copied()
    }

    /// The vehicle's clock rate (its milliseconds per hub second), once it
    /// has been followed for at least `min_span_s` of hub time.
    pub fn rate_ms_per_s(&self, sysid: u8, min_span_s: f64) -> Option<f64> {
        let m = self.inner.lock().expect("clocks lock");
        let [(a0, t0), (a1, t1)] = *m.get(&sysid)?;
        (a1 - a0 >= min_span_s && a1 > a0).then(|| (t1 - t0) / (a1 - a0))
    }

    /// The vehicle's time_boot_ms at hub time `at`, from its clock rate.
    pub fn vehicle_time_ms(&self, sysid: u8, at: Duration) -> Option<f64> {
        let m = self.inner.lock().expect("clocks lock");
        let [(a0, t0), (a1, t1)] = *m.get(&sysid)?;
        let rate = if a1 - a0 > 0.5 {
            (t1 - t0) / (a1 - a0)
        } else {
            1000.0
        };
        Some(t1 + rate * (at.as_secs_f64() - a1))
    }
}

/// How one vehicle's flight ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Docked,
    Held,
    Lost,
    /// The run ended (time budget) before it docked.
    Flying,
}

/// One vehicle's flight as the monitor saw it.
#[derive(Debug, Clone)]
pub struct VehicleFlight {
    pub sysid: u8,
    pub t0_ms: f64,
    pub status: Status,
    pub track: Track,
    pub max_tracking_error_cells: f64,
    /// Hold events (BRAKE) sent to this vehicle.
    pub holds: u32,
    pub speed_corrections: u32,
    /// Live findings, in order.
    pub events: Vec<String>,
}

/// The whole flight.
#[derive(Debug, Clone)]
pub struct FlightResult {
    pub vehicles: Vec<VehicleFlight>,
    pub p0: P0Report,
}

impl FlightResult {
    /// 0 when everyone docked and P0 holds; 4 for a P0 violation; 5 when a
    /// vehicle was lost; 3 when vehicles were held.
    pub fn exit_code(&self) -> u8 {
        if !self.p0.ok() && self.vehicles.iter().all(|v| v.status == Status::Docked) {
            return exit::UNSAFE;
        }
        if self.vehicles.iter().any(|v| v.status == Status::Lost) {
            exit::LINK
        } else if self.vehicles.iter().any(|v| v.status != Status::Docked) {
            exit::BLOCKED
        } else if !self.p0.ok() {
            exit::UNSAFE
        } else {
            exit::OK
        }
    }
}

struct Watch<'a> {
    sysid: u8,
    path: &'a VehiclePath,
    spline: &'a Spline,
    t0_ms: f64,
    points: Vec<TrackPoint>,
    max_err: f64,
    status: Option<Status>,
    holds: u32,
    corrections: u32,
    last_correction_t: f64,
    /// The corrected speed last sent, m/s, while one is in force (the
    /// mission's own speeds resume at its next DO_CHANGE_SPEED).
    correcting_mps: Option<f64>,
    /// The mission item the vehicle last reported as current.
    mission_seq: Option<u16>,
    next_step: u32,
    events: Vec<String>,
    /// Plan time (steps) at which it was held.
    held_at: Option<f64>,
}

impl Watch<'_> {
    fn active(&self) -> bool {
        self.status.is_none()
    }
    fn now_t(&self) -> f64 {
        self.points.last().map_or(0.0, |p| p.t_steps)
    }
    fn last_pos(&self) -> Option<[f64; 2]> {
        self.points.last().map(|p| p.pos_cells)
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Whether `spline`, from `t` on, passes within `r` of point `p` while
/// outside the terminal cell (sampled every 1/50 step).
fn passes_near(spline: &Spline, t: f64, p: [f64; 2], r: f64) -> bool {
    let end = spline.end_time();
    let mut s = t.max(spline.start_time());
    while s <= end {
        let q = spline.position(s);
        if !in_terminal(q) && dist(q, p) < r {
            return true;
        }
        s += 0.02;
    }
    false
}

/// Follows the flight until every vehicle is docked, held or lost, or the
/// vehicle-time budget after the last dock step runs out. `splines` are
/// the plan's vehicles by MAVLink sysid, in the plan's order
/// ([`crate::planner::CertifiedPlan::mavlink_splines`]).
#[allow(clippy::too_many_arguments)]
pub async fn monitor<'a>(
    hub: &Hub,
    mut inbound: broadcast::Receiver<Inbound>,
    cfg: &Config,
    frame: &LocalFrame,
    plan: &'a DiscretePlan,
    splines: &[(u8, &'a Spline)],
    starts: &[Start],
    clocks: &Clocks,
    stream: Option<&super::setpoints::SetpointFlight>,
    progress: bool,
    live: Option<&super::live::Live>,
) -> FlightResult {
    if let Some(l) = live {
        l.phase("flying", Some("starting"));
    }
    let cell_m = cfg.grid.cell_m;
    let step_s = cfg.grid.step_s;
    let eps = cfg.safety.epsilon_cells;
    let rho = cfg.safety.rho_cells;
    let hold_err = cfg.mission.hold_error_cells.unwrap_or(eps);
    // One mission leg (a sample interval), capped at a quarter step.
    let reaim_steps = (1.0 / f64::from(cfg.spline.samples_per_step.max(1))).min(0.25);
    debug_assert!(
        plan.paths.len() == splines.len()
            && plan
                .paths
                .iter()
                .zip(splines)
                .all(|(path, (id, _))| u32::from(*id) == path.sysid),
        "the splines are the plan's, in its order"
    );
    let mut w: Vec<Watch> = plan
        .paths
        .iter()
        .zip(splines)
        .map(|(path, &(sysid, spline))| Watch {
            sysid,
            path,
            spline,
            t0_ms: starts
                .iter()
                .find(|s| u32::from(s.sysid) == path.sysid)
                .map_or(0.0, |s| s.t0_ms),
            points: Vec::new(),
            max_err: 0.0,
            status: None,
            holds: 0,
            corrections: 0,
            last_correction_t: f64::NEG_INFINITY,
            correcting_mps: None,
            mission_seq: None,
            next_step: 1,
            events: Vec::new(),
            held_at: None,
        })
        .collect();
    // Seed each track with its last position before the start (the
    // broadcast may have dropped the oldest frames while the starts went out).
    for v in &mut w {
        if let Some((tb, lat, lon)) = starts
            .iter()
            .find(|s| s.sysid == v.sysid)
            .and_then(|s| s.before)
        {
            let t = (f64::from(tb) - v.t0_ms) / 1000.0 / step_s;
            let [e, n] = frame.horizontal_enu_m(lat, lon);
            if t < 0.0 {
                v.points.push(TrackPoint {
                    t_steps: t,
                    pos_cells: [e / cell_m, n / cell_m],
                });
            }
        }
    }
    let index: HashMap<u8, usize> = w.iter().enumerate().map(|(i, v)| (v.sysid, i)).collect();
    let horizon = f64::from(plan.horizon());
    let budget_steps = horizon + cfg.mission.landing_budget_s / step_s;
    let stale = crate::timing::secs(cfg.link.stale_after_s);
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let mut last_print = 0.0;
    loop {
        let mut to_hold: Vec<(usize, String)> = Vec::new();
        tokio::select! {
            r = inbound.recv() => match r {
                Ok(ib) => {
                    let watched = u8::try_from(ib.header.system_id).ok().and_then(|s| index.get(&s)).copied();
                    if let Msg::MISSION_CURRENT(d) = &ib.msg
                        && let Some(i) = watched
                    {
                        // A new leg has begun, and with it the mission's own
                        // speed item for it, which ends any correction: one
                        // in force is re-sent at once, so that it holds for
                        // the whole leg rather than until the next re-aim.
                        let v = &mut w[i];
                        if v.mission_seq.replace(d.seq) != Some(d.seq)
                            && v.active()
                            && let Some(mps) = v.correcting_mps
                        {
                            send_speed(hub, v.sysid, mps);
                        }
                    } else if let Msg::GLOBAL_POSITION_INT(d) = &ib.msg
                        && let Some(i) = watched
                        && (d.lat != 0 || d.lon != 0)
                    {
                        let v = &mut w[i];
                        let t = (f64::from(d.time_boot_ms) - v.t0_ms) / 1000.0 / step_s;
                        let [e, n] = frame.horizontal_enu_m(f64::from(d.lat) * 1e-7, f64::from(d.lon) * 1e-7);
                        let pos = [e / cell_m, n / cell_m];
                        if v.points.last().is_some_and(|p| p.t_steps >= t) {
                            continue;
                        }
                        // Keep one sample before the spline's start (plan
                        // time 0, or the settle phase's start) so P0 sees it.
                        let begin = v.spline.start_time().min(0.0);
                        if t < begin && v.points.last().is_some_and(|p| p.t_steps < begin) {
                            v.points.pop();
                        }
                        v.points.push(TrackPoint { t_steps: t, pos_cells: pos });
                        if t < begin || !v.active() {
                            continue;
                        }
                        let planned = v.spline.position(t.min(v.spline.end_time()));
                        let err = dist(pos, planned);
                        v.max_err = v.max_err.max(err);
                        // Live P0: the planned cell at each step boundary passed.
                        let track = Track { sysid: u32::from(v.sysid), points: v.points.clone() };
                        while f64::from(v.next_step) <= t && v.next_step <= v.path.dock_step() {
                            let k = v.next_step;
                            if let Some(cell) = track.position_at(f64::from(k)).and_then(z_cells)
                                && cell != v.path.cell_at(k)
                            {
                                v.events.push(format!("step {k}: in cell {cell}, planned {}", v.path.cell_at(k)));
                            }
                            v.next_step += 1;
                        }
                        if err > hold_err && !in_terminal(pos) {
                            to_hold.push((i, format!("tracking error {err:.3} cells > {hold_err} at t = {t:.2} steps")));
                        } else if stream.is_none()
                            && (err > CORRECT_FROM * hold_err || v.correcting_mps.is_some())
                            && t - v.last_correction_t > reaim_steps
                            && t < v.spline.end_time()
                        {
                            // Speed correction toward the schedule: planned
                            // speed plus the along-track error over one second.
                            // A correction stays in force until the mission's
                            // next speed item: that may be long after the plan
                            // changes pace (leaving a hold it accelerates from
                            // rest), or the very next leg, which cancels it.
                            // So once correcting, it is re-aimed every leg
                            // (at most every quarter step), re-sent even when
                            // unchanged, and ends with the planned speed when
                            // back on schedule.
                            let vel = v.spline.velocity(t);
                            let speed = vel[0].hypot(vel[1]);
                            let planned_mps = speed * cell_m / step_s;
                            let mps = if err < 0.3 * hold_err {
                                planned_mps
                            } else if speed > 1e-6 {
                                let along = ((planned[0] - pos[0]) * vel[0] + (planned[1] - pos[1]) * vel[1]) / speed;
                                planned_mps + along * cell_m
                            } else {
                                planned_mps
                            }
                            .clamp(0.2, 2.0 * planned_mps + 0.5);
                            let back = err < 0.3 * hold_err;
                            v.last_correction_t = t;
                            v.corrections += 1;
                            v.correcting_mps = (!back).then_some(mps);
                            send_speed(hub, v.sysid, mps);
                        }
                        // Live separation against the others' latest positions.
                        let (me, my_t) = (pos, t);
                        for (j, o) in w.iter().enumerate() {
                            if j == i { continue; }
                            // In the settle phase a pair that starts closer
                            // than rho + 2 eps is certified only not to come
                            // closer than it started.
                            let bound = if my_t < 0.0 {
                                let (a, b) = (w[i].spline, o.spline);
                                rho.min(dist(a.position(a.start_time()), b.position(b.start_time())) - 2.0 * eps)
                            } else {
                                rho
                            };
                            if let Some(q) = o.last_pos()
                                && (o.now_t() - my_t).abs() < 0.1
                                && !in_terminal(me) && !in_terminal(q)
                                && dist(me, q) <= bound
                            {
                                let text = format!("vehicles {} and {}: {:.3} cells apart at t = {my_t:.2} steps", w[i].sysid, o.sysid, dist(me, q));
                                to_hold.push((i, text));
                                break;
                            }
                        }
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    tracing::warn!("monitor lagged: {n} frames skipped");
                }
                Err(broadcast::error::RecvError::Closed) => break,
            },
            _ = tick.tick() => {
                let now = hub.now();
                for (i, v) in w.iter_mut().enumerate() {
                    if !v.active() { continue; }
                    let Some(state) = hub.vehicle(v.sysid) else { continue };
                    if now.saturating_sub(state.last_seen) > stale {
                        v.status = Some(Status::Lost);
                        v.events.push(format!("link lost at t = {:.2} steps", v.now_t()));
                        if let Some(s) = stream {
                            s.on_lost(hub, v.sysid, v.now_t());
                        }
                        to_hold.push((i, String::new()));
                        continue;
                    }
                    let armed = state.heartbeat.is_some_and(|h| h.armed);
                    if !armed && v.now_t() > 0.0 && v.last_pos().is_some_and(in_terminal) {
                        v.status = Some(Status::Docked);
                    }
                }
                if let Some(l) = live {
                    publish(l, &w);
                }
                if progress {
                    let t = w.iter().map(Watch::now_t).fold(0.0, f64::max);
                    if t - last_print >= 1.0 {
                        last_print = t;
                        let line: Vec<String> = w.iter().map(|v| {
                            let togo = v.last_pos().and_then(z_cells).map_or(0, |c| c.level());
                            match v.status {
                                Some(Status::Docked) => format!("{}:docked", v.sysid),
                                Some(s) => format!("{}:{s:?}", v.sysid),
                                None => format!("{}:{togo}", v.sysid),
                            }
                        }).collect();
                        eprintln!("t = {t:5.1} steps, cells to go: {}", line.join(" "));
                    }
                }
            }
        }
        if !to_hold.is_empty() {
            hold(hub, &mut w, to_hold, rho + 2.0 * eps, stream).await;
        }
        let t = w.iter().map(Watch::now_t).fold(0.0, f64::max);
        if w.iter().all(|v| !v.active()) || t > budget_steps {
            break;
        }
        let _ = clocks;
    }
    let tracks: Vec<Track> = w
        .iter()
        .map(|v| Track {
            sysid: u32::from(v.sysid),
            points: v.points.clone(),
        })
        .collect();
    // A held vehicle's plan is abandoned from the moment it was held, not
    // violated; everything it flew is still judged.
    let abandoned: Vec<(u32, f64)> = w
        .iter()
        .filter_map(|v| v.held_at.map(|t| (u32::from(v.sysid), t)))
        .collect();
    let params = P0Params {
        rho_cells: rho,
        epsilon_cells: eps,
    };
    let report = p0_abandoned(&tracks, Some(plan), params, &abandoned);
    FlightResult {
        vehicles: w
            .into_iter()
            .zip(tracks)
            .map(|(v, track)| VehicleFlight {
                sysid: v.sysid,
                t0_ms: v.t0_ms,
                status: v.status.unwrap_or(Status::Flying),
                track,
                max_tracking_error_cells: v.max_err,
                holds: v.holds,
                speed_corrections: v.corrections,
                events: v.events,
            })
            .collect(),
        p0: report,
    }
}

/// What the monitor knows, for the operator's view.
fn publish(live: &super::live::Live, w: &[Watch<'_>]) {
    let samples: Vec<super::live::FlightSample> = w
        .iter()
        .filter(|v| !v.points.is_empty())
        .map(|v| {
            let t = v.now_t();
            super::live::FlightSample {
                sysid: v.sysid,
                t_steps: t,
                status: v.status,
                err_cells: v
                    .last_pos()
                    .filter(|_| t >= v.spline.start_time().min(0.0))
                    .map(|p| dist(p, v.spline.position(t.min(v.spline.end_time())))),
                max_err_cells: v.max_err,
                events: &v.events,
            }
        })
        .collect();
    live.flight(&samples);
}

/// Holds the given vehicles (BRAKE) and, transitively, every active vehicle
/// whose remaining plan passes within `r` cells of a held vehicle's position
/// (or, for a lost vehicle, of its remaining plan, which it is presumed to
/// keep flying) — unless holding it would leave it in a lost vehicle's way,
/// in which case it flies on and that is reported.
async fn hold(
    hub: &Hub,
    w: &mut [Watch<'_>],
    first: Vec<(usize, String)>,
    r: f64,
    stream: Option<&super::setpoints::SetpointFlight>,
) {
    let mut queue = first;
    while let Some((i, why)) = queue.pop() {
        let lost = w[i].status == Some(Status::Lost);
        if !lost {
            if !w[i].active() {
                continue;
            }
            w[i].status = Some(Status::Held);
            w[i].holds += 1;
            let t = w[i].now_t();
            w[i].held_at = Some(t);
            w[i].events.push(format!("held at t = {t:.2} steps: {why}"));
            let hub = hub.clone();
            let sysid = w[i].sysid;
            if let Some(s) = stream {
                s.release(sysid);
            }
            tokio::spawn(async move {
                super::run::hold_one(&hub, sysid).await;
            });
        }
        // A lost vehicle is presumed to fly on along its plan: what is left
        // of it starts at the fleet's plan time now (less a quarter step of
        // slack for lag), not at its last report, which may be steps old —
        // the part it has flown since would keep vehicles from holding
        // where it no longer is.
        let fleet_t = w.iter().map(Watch::now_t).fold(f64::MIN, f64::max);
        let t = if lost {
            (fleet_t - 0.25).max(w[i].now_t())
        } else {
            w[i].now_t()
        };
        let Some(at) = w[i].last_pos() else { continue };
        let spline = w[i].spline;
        for j in 0..w.len() {
            if j == i || !w[j].active() {
                continue;
            }
            let tj = w[j].now_t();
            let depends = if lost {
                // Its future path against the lost vehicle's future path.
                let mut s = t;
                let mut near = false;
                while s <= spline.end_time() && !near {
                    let q = spline.position(s);
                    near = !in_terminal(q) && passes_near(w[j].spline, tj, q, r);
                    s += 0.1;
                }
                near
            } else {
                passes_near(w[j].spline, tj, at, r)
            };
            if !depends {
                continue;
            }
            let here = w[j].last_pos().unwrap_or(at);
            if lost && passes_near(spline, t, here, r) {
                w[j].events.push(format!(
                    "depends on lost vehicle {} but stopping here would block its path: flies on",
                    w[i].sysid
                ));
                continue;
            }
            queue.push((j, format!("its plan passes near vehicle {}", w[i].sysid)));
        }
    }
}
