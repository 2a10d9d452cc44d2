//! From one snapshot of the fleet to every mission acknowledged: the
//! planner's certified plan (or its refusal, nothing uploaded), the Level 0
//! missions, the upload and the take-off.

use crate::config::Config;
use crate::config::Level0Mode;
use crate::exit::{self, Coded};
use crate::geo::LocalFrame;
use crate::hierarchy::start::Measured;
use crate::link::Hub;
use crate::mission::Mission;
use crate::planner::{self, CertifiedPlan, Outcome, PlannerError, Planning, Refusal};

use crate::bridge::mission::{FlightSamples, MissionPolicy};
use crate::bridge::monitor::{self};
use crate::bridge::report::RunReport;

use super::*;

/// What [`plan_and_upload`] ends with.
pub enum Planned {
    /// Nothing uploaded: the fleet is blocked, a predicate failed or every
    /// vehicle is docked already; the run's outcome says why.
    Stopped(Box<RunOutcome>),
    /// Every vehicle acknowledged its mission (MISSION_ACK accepted).
    Uploaded(Box<Uploaded>),
}

/// The snapshot, the plan and the missions every vehicle accepted.
#[derive(Debug, Clone)]
pub struct Uploaded {
    pub snap: Vec<Snapshot>,
    /// The plan flown: certified by the pipeline.
    pub certified: CertifiedPlan,
    /// Per vehicle, the mission it accepted.
    pub jobs: Vec<(u8, Mission)>,
    /// The shared start T the missions wait for (UTC, ms), in mission mode.
    pub start_utc_ms: Option<u64>,
    /// The start state as planned (settle phase, hazards), for the report.
    pub start: crate::report::level1::StartJson,
}

/// From one snapshot of `sysids` to every mission acknowledged: Level 2 and
/// P2, Level 1 and P1, the Level 0 missions for a shared start T (written to
/// `opts.plan_dir` if set), the concurrent upload and, with
/// `mission.takeoff`, the take-off. [`run`] starts and flies what it
/// returns; the bridge benchmark times it (without take-off).
pub async fn plan_and_upload(
    cfg: &Config,
    hub: &Hub,
    clocks: &monitor::Clocks,
    sysids: &[u8],
    frame: &LocalFrame,
    opts: &RunOptions,
) -> Result<Planned, BridgeError> {
    let snap = snapshot(hub, sysids, frame, cfg)?;
    // From where the vehicles really are (offsets, velocities, crowded
    // cells): the one pipeline, as `plan` runs it.
    let measured: Vec<Measured> = snap
        .iter()
        .map(|s| Measured {
            sysid: u32::from(s.sysid),
            pos_cells: s.pos_cells,
            vel_cells_per_step: s.vel_cells,
        })
        .collect();
    let outcome = match planner::plan(cfg, cfg.plan.policy, &measured) {
        Ok(o) => o,
        Err(PlannerError::Start(e)) => return Err(e.into()),
        Err(PlannerError::Refused(r)) => return Err(BridgeError::Refused(r)),
    };
    let planning = outcome.planning();
    let plan = &planning.start.plan;
    let p2 = &planning.p2;
    let start_json = crate::report::level1::start_json(cfg, &planning.start);
    if let Some(l) = &opts.live {
        l.plan(cfg, plan, planning.start.level1.as_ref().map(|x| &x.1));
        l.phase("uploading", Some("uploading"));
    }
    if opts.progress {
        eprint!("{}", crate::report::plan::render(plan, p2));
    }
    let stop = |code: u8, planning: &Planning, level1: bool, why: String| {
        let level1 = planning.start.level1.clone().filter(|_| level1);
        let plan = &planning.start.plan;
        let demands = &planning.start.demands;
        let mut report = RunReport::new(
            cfg,
            plan,
            &planning.p2,
            level1.as_ref(),
            demands,
            None,
            Some(why),
        );
        report.plan.start = Some(start_json.clone());
        Planned::Stopped(Box::new(RunOutcome {
            code,
            report,
            plan: plan.clone(),
            level1,
            flight: None,
        }))
    };
    let certified = match outcome {
        Outcome::Certified(c) => c,
        Outcome::Docked(planning) => {
            let why = "every vehicle is docked already".to_string();
            return Ok(stop(exit::OK, &planning, false, why));
        }
        Outcome::Refused { planning, refusal } => {
            // The report keeps Level 1 when it was certified but the
            // vehicles cannot fly it; P2's verdict is its own line.
            let (level1, why) = match &refusal {
                Refusal::Unsafe { why, .. } if !planning.p2.violations.is_empty() => {
                    (false, why.clone())
                }
                Refusal::Blocked { .. } => (false, format!("{refusal}; nothing uploaded")),
                _ => (true, format!("{refusal}; nothing uploaded")),
            };
            return Ok(stop(exit::of_refusal(&refusal), &planning, level1, why));
        }
    };

    // Level 0: missions, sampled now; they get the shared start below.
    let policy = MissionPolicy {
        alt_rel_m: cfg.mission.alt_m,
        accept_radius_m: cfg.mission.accept_radius_m,
    };
    let sampled = match FlightSamples::of(&certified, cfg, frame, policy)? {
        Ok(s) => s,
        Err(e) => {
            let why = format!("{e}; nothing uploaded");
            return Ok(stop(e.exit_code(), certified.planning(), true, why));
        }
    };
    let build = |start_utc_ms: Option<u64>| sampled.missions(frame, policy, start_utc_ms);
    let flying: Vec<u8> = sampled.sysids();
    let start_utc_ms = match cfg.level0.mode {
        Level0Mode::Mission => {
            Some(upload_and_take_off(hub, clocks, &flying, &build, &snap, cfg, opts).await?)
        }
        // The bridge is the clock: upload (the on-board record and fallback,
        // no NAV_DELAY), then take off; the stream starts them together.
        Level0Mode::Setpoints => {
            let jobs = build(None);
            if let Some(dir) = &opts.plan_dir {
                write_plans(dir, &jobs)?;
            }
            upload_all(hub, &jobs, cfg, opts.progress).await?;
            if cfg.mission.takeoff {
                take_off(hub, &flying, &snap, cfg).await?;
            }
            None
        }
    };
    let jobs = build(start_utc_ms);
    if let Some(l) = &opts.live {
        l.phase("starting", Some("starting"));
    }
    Ok(Planned::Uploaded(Box::new(Uploaded {
        snap,
        certified,
        jobs,
        start_utc_ms,
        start: start_json,
    })))
}

pub(super) fn sysids_of(jobs: &[(u8, Mission)]) -> Vec<u8> {
    jobs.iter().map(|j| j.0).collect()
}

/// One snapshot of every vehicle's position and velocity, in cells.
pub(super) fn snapshot(
    hub: &Hub,
    sysids: &[u8],
    frame: &LocalFrame,
    cfg: &Config,
) -> Result<Vec<Snapshot>, BridgeError> {
    let cell_m = cfg.grid.cell_m;
    let per_step = cfg.grid.step_s / cell_m;
    sysids
        .iter()
        .map(|&sysid| {
            let g = hub
                .vehicle(sysid)
                .and_then(|v| v.global)
                .ok_or(BridgeError::Vehicle {
                    sysid,
                    what: "no position".into(),
                })?;
            let refuse = |what: String| BridgeError::Vehicle { sysid, what };
            crate::geo::Geo {
                lat_deg: g.lat_deg,
                lon_deg: g.lon_deg,
                alt_m: 0.0,
            }
            .validate("its reported position")
            .map_err(|e| refuse(e.to_string()))?;
            let [e, n] = frame.horizontal_enu_m(g.lat_deg, g.lon_deg);
            cfg.safety
                .check_range("its reported position", [e, n])
                .map_err(|e| refuse(e.to_string()))?;
            let [vn, ve, _] = g.vel_ned_mps;
            Ok(Snapshot {
                sysid,
                pos_cells: [e / cell_m, n / cell_m],
                vel_cells: [ve * per_step, vn * per_step],
                alt_rel_m: g.alt_rel_m,
            })
        })
        .collect()
}
