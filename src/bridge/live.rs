//! The live state of a run, for the operator's view ([`crate::web`]): the
//! grid and the plan (each vehicle's cells per step and its spline), and per
//! vehicle its latest position and trail, status (waiting, uploading,
//! starting, flying, landing, held with the reason, docked, lost), tracking error
//! against ε, plus the fleet's current minimum separation against ρ and the
//! clock in plan steps.
//!
//! [`Live`] is a cheap, cloneable handle: [`super::run`] sets the phase and
//! the plan, [`super::monitor`] publishes what it measures on every tick,
//! and a task started by [`Live::follow`] keeps positions and trails from
//! the hub's telemetry. Readers take a [`Live::snapshot`].

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use serde::Serialize;
use tokio::sync::broadcast;

use crate::config::Config;
use crate::geo::LocalFrame;
use crate::hierarchy::discrete::DiscretePlan;
use crate::hierarchy::grid::Cell;
use crate::hierarchy::spline::{FleetPlan, Piece};
use crate::link::{Hub, Msg};

use super::monitor::Status;

/// Trail points kept per vehicle (the oldest go first).
const TRAIL_MAX: usize = 4000;
/// A trail point is added once the vehicle moved this far (cells).
const TRAIL_STEP_CELLS: f64 = 0.02;

/// The grid and the plan: what does not change during the flight.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct PlanView {
    pub cell_m: f64,
    pub step_s: f64,
    pub epsilon_cells: f64,
    pub rho_cells: f64,
    /// Planned vehicles (empty before the plan exists).
    pub vehicles: Vec<PlanVehicle>,
    /// Sysids docked before the plan (nothing to fly).
    pub docked: Vec<u32>,
    /// Sysids left unplanned (a blocked level under `refuse`).
    pub unplanned: Vec<u32>,
}

/// One planned vehicle: its cell at every step 0..=dock and its spline.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PlanVehicle {
    pub sysid: u32,
    pub cells: Vec<Cell>,
    pub dock_step: u32,
    pub holds: u32,
    /// Cubic Hermite pieces, cells and steps (as in the report's `pieces`).
    pub pieces: Vec<Piece>,
}

impl PlanView {
    /// The plan of a run (with its Level 1 splines when there are any).
    pub fn new(cfg: &Config, plan: &DiscretePlan, level1: Option<&FleetPlan>) -> Self {
        let vehicles = plan
            .paths
            .iter()
            .enumerate()
            .map(|(i, p)| PlanVehicle {
                sysid: p.sysid,
                cells: (0..=p.dock_step()).map(|k| p.cell_at(k)).collect(),
                dock_step: p.dock_step(),
                holds: p.hold_steps().len() as u32,
                pieces: level1
                    .and_then(|l| l.solutions.get(i))
                    .map(|s| s.spline.pieces.clone())
                    .unwrap_or_default(),
            })
            .collect();
        PlanView {
            cell_m: cfg.grid.cell_m,
            step_s: cfg.grid.step_s,
            epsilon_cells: cfg.safety.epsilon_cells,
            rho_cells: cfg.safety.rho_cells,
            vehicles,
            docked: plan.docked.iter().map(|d| d.sysid).collect(),
            unplanned: plan.unplanned.iter().map(|d| d.sysid).collect(),
        }
    }
}

/// One vehicle as the operator sees it now.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct LiveVehicle {
    pub sysid: u32,
    /// waiting, uploading, starting, flying, landing, held, docked, lost,
    /// blocked.
    pub status: String,
    /// Why it is held or lost (the monitor's event).
    pub reason: Option<String>,
    /// Latest position, cells (x east, y north).
    pub pos: Option<[f64; 2]>,
    pub alt_rel_m: Option<f64>,
    /// Flight mode from its HEARTBEAT.
    pub mode: Option<String>,
    pub armed: bool,
    /// Plan time of its latest sample on its own clock, steps.
    pub t_steps: Option<f64>,
    /// Distance to its spline at the same plan time, cells.
    pub err_cells: Option<f64>,
    pub max_err_cells: f64,
    pub trail: Vec<[f64; 2]>,
    pub events: Vec<String>,
}

/// The closest pair of vehicles outside the terminal cell, now.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Separation {
    pub cells: f64,
    pub pair: [u32; 2],
}

/// What changes during the flight.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct LiveFrame {
    /// waiting for the fleet, planning, uploading, starting, flying, done,
    /// not flown.
    pub phase: String,
    /// The fleet's plan time (the latest vehicle's), steps; absent before
    /// the flight.
    pub t_steps: Option<f64>,
    /// Bumped on every change.
    pub seq: u64,
    pub min_separation: Option<Separation>,
    /// The run's verdict once it is over.
    pub verdict: Option<String>,
    pub vehicles: Vec<LiveVehicle>,
}

/// One vehicle as the monitor measures it (see [`Live::flight`]).
#[derive(Debug, Clone, Copy)]
pub struct FlightSample<'a> {
    pub sysid: u8,
    pub t_steps: f64,
    /// `None` while it flies.
    pub status: Option<Status>,
    pub err_cells: Option<f64>,
    pub max_err_cells: f64,
    pub events: &'a [String],
}

#[derive(Debug, Default)]
struct State {
    plan: PlanView,
    plan_version: u64,
    frame: LiveFrame,
    vehicles: BTreeMap<u32, LiveVehicle>,
}

/// The handle; cheap to clone.
#[derive(Debug, Clone, Default)]
pub struct Live {
    inner: Arc<Mutex<State>>,
}

/// A consistent copy of the live state.
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    pub plan_version: u64,
    pub plan: PlanView,
    pub state: LiveFrame,
}

fn status_name(s: Option<Status>, t: f64) -> &'static str {
    match s {
        Some(Status::Docked) => "docked",
        Some(Status::Held) => "held",
        Some(Status::Lost) => "lost",
        Some(Status::Flying) => "flying",
        None if t < 0.0 => "starting",
        None => "flying",
    }
}

impl Live {
    pub fn new() -> Self {
        Self::default()
    }

    fn with<R>(&self, f: impl FnOnce(&mut State) -> R) -> R {
        let mut s = self.inner.lock().expect("live lock");
        s.frame.seq += 1;
        f(&mut s)
    }

    /// The grid and safety parameters (before any plan).
    pub fn config(&self, cfg: &Config) {
        self.with(|s| {
            s.plan.cell_m = cfg.grid.cell_m;
            s.plan.step_s = cfg.grid.step_s;
            s.plan.epsilon_cells = cfg.safety.epsilon_cells;
            s.plan.rho_cells = cfg.safety.rho_cells;
            s.plan_version += 1;
        });
    }

    /// The run's phase; with `status`, every planned vehicle's status too.
    pub fn phase(&self, phase: &str, status: Option<&str>) {
        self.with(|s| {
            s.frame.phase = phase.to_string();
            if let Some(st) = status {
                let planned: Vec<u32> = s.plan.vehicles.iter().map(|v| v.sysid).collect();
                for id in planned {
                    s.vehicles.entry(id).or_default().status = st.to_string();
                }
            }
        });
    }

    /// The plan, once it exists.
    pub fn plan(&self, cfg: &Config, plan: &DiscretePlan, level1: Option<&FleetPlan>) {
        let view = PlanView::new(cfg, plan, level1);
        self.with(|s| {
            for id in &view.docked {
                s.vehicles.entry(*id).or_default().status = "docked".into();
            }
            for id in &view.unplanned {
                s.vehicles.entry(*id).or_default().status = "blocked".into();
            }
            s.plan = view;
            s.plan_version += 1;
        });
    }

    /// What the monitor measured, at its tick.
    pub fn flight(&self, samples: &[FlightSample<'_>]) {
        self.with(|s| {
            let mut t_max: Option<f64> = None;
            for m in samples {
                let v = s.vehicles.entry(u32::from(m.sysid)).or_default();
                v.t_steps = Some(m.t_steps);
                t_max = Some(t_max.map_or(m.t_steps, |t| t.max(m.t_steps)));
                v.status = status_name(m.status, m.t_steps).to_string();
                // Past its dock step inside the terminal cell, still armed:
                // it is landing (docked once it disarms there).
                let dock = s
                    .plan
                    .vehicles
                    .iter()
                    .find(|p| p.sysid == u32::from(m.sysid));
                if m.status.is_none()
                    && dock.is_some_and(|p| m.t_steps >= f64::from(p.dock_step))
                    && v.pos.is_some_and(super::run::in_terminal)
                {
                    v.status = "landing".into();
                }
                v.reason = match m.status {
                    Some(Status::Held) => m
                        .events
                        .iter()
                        .rev()
                        .find(|e| e.starts_with("held at"))
                        .cloned(),
                    Some(Status::Lost) => m
                        .events
                        .iter()
                        .rev()
                        .find(|e| e.starts_with("link lost"))
                        .cloned(),
                    _ => None,
                };
                v.err_cells = m.err_cells;
                v.max_err_cells = m.max_err_cells;
                if v.events.len() != m.events.len() {
                    v.events = m.events.to_vec();
                }
            }
            if t_max.is_some() {
                s.frame.t_steps = t_max;
            }
        });
    }

    /// The run is over: its verdict (and the phase "done").
    pub fn finish(&self, outcome: &super::RunOutcome) {
        self.with(|s| {
            if let Some(why) = &outcome.report.stopped {
                s.frame.phase = "not flown".into();
                s.frame.verdict = Some(format!("not flown: {why} (exit {})", outcome.code));
                return;
            }
            s.frame.phase = "done".into();
            if let Some(f) = &outcome.flight {
                for fv in &f.vehicles {
                    let v = s.vehicles.entry(u32::from(fv.sysid)).or_default();
                    v.status = status_name(Some(fv.status), 0.0).to_string();
                    v.max_err_cells = fv.max_tracking_error_cells;
                    v.events = fv.events.clone();
                }
            }
            let docked = s.vehicles.values().filter(|v| v.status == "docked").count();
            s.frame.verdict = Some(format!(
                "{docked} of {} docked, {} violation(s), exit {}",
                s.vehicles.len(),
                outcome.report.violations.len(),
                outcome.code
            ));
        });
    }

    /// One position sample of `sysid` (cells), from telemetry.
    pub fn position(&self, sysid: u32, pos: [f64; 2], alt_rel_m: f64) {
        self.with(|s| {
            let v = s.vehicles.entry(sysid).or_default();
            if v.status.is_empty() {
                v.status = "waiting".into();
            }
            v.pos = Some(pos);
            v.alt_rel_m = Some(alt_rel_m);
            let moved = v
                .trail
                .last()
                .is_none_or(|q| (q[0] - pos[0]).hypot(q[1] - pos[1]) >= TRAIL_STEP_CELLS);
            if moved {
                if v.trail.len() >= TRAIL_MAX {
                    v.trail.drain(..TRAIL_MAX / 4);
                }
                v.trail.push(pos);
            }
        });
    }

    fn heartbeat(&self, sysid: u32, mode: String, armed: bool) {
        self.with(|s| {
            let v = s.vehicles.entry(sysid).or_default();
            if v.status.is_empty() {
                v.status = "waiting".into();
            }
            v.mode = Some(mode);
            v.armed = armed;
        });
    }

    /// Follows every vehicle's position and HEARTBEAT on `hub` (a task that
    /// ends with the hub).
    pub fn follow(&self, hub: &Hub, frame: &LocalFrame, cell_m: f64) {
        let mut rx = hub.subscribe();
        let live = self.clone();
        let frame = *frame;
        let own = hub.own_ids().system_id;
        tokio::spawn(async move {
            loop {
                let ib = match rx.recv().await {
                    Ok(ib) => ib,
                    Err(broadcast::error::RecvError::Lagged(_)) => continue,
                    Err(broadcast::error::RecvError::Closed) => return,
                };
                let Ok(sysid) = u8::try_from(ib.header.system_id) else {
                    continue;
                };
                if sysid == own {
                    continue;
                }
                match &ib.msg {
                    Msg::GLOBAL_POSITION_INT(d) if d.lat != 0 || d.lon != 0 => {
                        let [e, n] = frame
                            .horizontal_enu_m(f64::from(d.lat) * 1e-7, f64::from(d.lon) * 1e-7);
                        live.position(
                            u32::from(sysid),
                            [e / cell_m, n / cell_m],
                            f64::from(d.relative_alt) / 1000.0,
                        );
                    }
                    Msg::HEARTBEAT(_) => {
                        if let Some(h) = hub_heartbeat(&ib) {
                            live.heartbeat(u32::from(sysid), h.0, h.1);
                        }
                    }
                    _ => {}
                }
            }
        });
    }

    pub fn snapshot(&self) -> Snapshot {
        let s = self.inner.lock().expect("live lock");
        let mut state = s.frame.clone();
        // Per reader (10 Hz), not per position sample.
        state.min_separation = min_separation(&s.vehicles);
        state.vehicles = s
            .vehicles
            .iter()
            .map(|(id, v)| LiveVehicle {
                sysid: *id,
                ..v.clone()
            })
            .collect();
        Snapshot {
            plan_version: s.plan_version,
            plan: s.plan.clone(),
            state,
        }
    }
}

/// (mode name, armed) of a vehicle HEARTBEAT.
fn hub_heartbeat(ib: &crate::link::Inbound) -> Option<(String, bool)> {
    let Msg::HEARTBEAT(d) = &ib.msg else {
        return None;
    };
    use mavlink::dialects::ardupilotmega::{MavAutopilot, MavModeFlag};
    if !crate::link::fleet::is_vehicle_type(d.mavtype)
        || d.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID
    {
        return None;
    }
    let h = crate::link::fleet::Heartbeat {
        mavtype: d.mavtype,
        autopilot: d.autopilot,
        custom_mode: d.custom_mode,
        armed: d
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
        system_status: d.system_status,
    };
    Some((h.mode(), h.armed))
}

/// The closest pair among the vehicles outside the terminal cell.
fn min_separation(vs: &BTreeMap<u32, LiveVehicle>) -> Option<Separation> {
    let outside: Vec<(u32, [f64; 2])> = vs
        .iter()
        .filter_map(|(id, v)| v.pos.map(|p| (*id, p)))
        .filter(|(_, p)| !super::run::in_terminal(*p))
        .collect();
    let mut best: Option<Separation> = None;
    for (i, a) in outside.iter().enumerate() {
        for b in &outside[i + 1..] {
            let d = (a.1[0] - b.1[0]).hypot(a.1[1] - b.1[1]);
            if best.is_none_or(|s| d < s.cells) {
                best = Some(Separation {
                    cells: d,
                    pair: [a.0, b.0],
                });
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separation_is_the_closest_pair_outside_the_terminal() {
        let live = Live::new();
        live.position(1, [3.0, 0.0], 10.0);
        live.position(2, [3.0, 0.7], 10.0);
        live.position(3, [0.1, 0.1], 10.0);
        live.position(4, [0.2, -0.1], 10.0);
        live.position(5, [-4.0, 0.0], 10.0);
        let s = live.snapshot().state.min_separation.expect("a pair");
        assert_eq!(s.pair, [1, 2]);
        assert!((s.cells - 0.7).abs() < 1e-12);
    }

    #[test]
    fn trails_keep_moves_not_repeats() {
        let live = Live::new();
        // Repeats and jitter below TRAIL_STEP_CELLS add nothing.
        for x in [1.0, 1.0, 1.0, 1.01, 1.05, 1.06, 1.2, 1.2] {
            live.position(7, [x, 0.0], 5.0);
        }
        let snap = live.snapshot();
        let v = &snap.state.vehicles[0];
        assert_eq!(v.trail, [[1.0, 0.0], [1.05, 0.0], [1.2, 0.0]]);
        assert_eq!(v.pos, Some([1.2, 0.0]));
        assert_eq!(v.status, "waiting");
    }

    #[test]
    fn past_its_dock_step_in_the_terminal_it_is_landing() {
        let live = Live::new();
        live.inner.lock().unwrap().plan.vehicles.push(PlanVehicle {
            sysid: 3,
            cells: vec![Cell { x: 1, y: 0 }, Cell { x: 0, y: 0 }],
            dock_step: 1,
            holds: 0,
            pieces: Vec::new(),
        });
        live.position(3, [0.6, 0.0], 20.0);
        let at = |t: f64| {
            live.flight(&[FlightSample {
                sysid: 3,
                t_steps: t,
                status: None,
                err_cells: None,
                max_err_cells: 0.0,
                events: &[],
            }]);
            live.snapshot().state.vehicles[0].status.clone()
        };
        assert_eq!(at(0.9), "flying");
        assert_eq!(at(1.2), "flying", "not in the terminal cell yet");
        live.position(3, [0.1, 0.0], 5.0);
        assert_eq!(at(1.3), "landing");
        assert_eq!(at(-0.5), "starting");
    }

    #[test]
    fn held_vehicles_carry_the_reason() {
        let live = Live::new();
        let events = vec![
            "step 2: in cell (1, 0), planned (2, 0)".to_string(),
            "held at t = 2.10 steps: tracking error 0.2 cells > 0.15".to_string(),
        ];
        live.flight(&[
            FlightSample {
                sysid: 3,
                t_steps: 2.1,
                status: Some(Status::Held),
                err_cells: Some(0.2),
                max_err_cells: 0.2,
                events: &events,
            },
            FlightSample {
                sysid: 4,
                t_steps: 2.05,
                status: None,
                err_cells: Some(0.01),
                max_err_cells: 0.03,
                events: &[],
            },
        ]);
        let snap = live.snapshot();
        let st = &snap.state;
        assert_eq!(st.t_steps, Some(2.1));
        assert_eq!(st.vehicles[0].status, "held");
        assert!(
            st.vehicles[0]
                .reason
                .as_deref()
                .unwrap()
                .contains("tracking error")
        );
        assert_eq!(st.vehicles[1].status, "flying");
        assert_eq!(st.vehicles[1].reason, None);
    }
}
