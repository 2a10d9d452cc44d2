//! `run`: from a live fleet to missions flying. Waits for the configured
//! vehicles (their HEARTBEAT and a GPS position), takes one snapshot, plans
//! Level 2 → Level 1 and checks P2, P1 and the vehicles' `[limits]` (a plan
//! that fails a predicate or asks more than they can fly is never uploaded), maps each spline to a mission, uploads all missions
//! concurrently, takes off where needed, and starts every mission at one
//! pre-agreed UTC second T (each mission waits for it in a NAV_DELAY; see
//! [`super::sync`]), then hands over to [`super::monitor`].
//!
//! One idea per file: `fleet` (waiting for the vehicles, their limits,
//! holding them), `prepare` (one snapshot through the planner to every
//! mission acknowledged), `launch` (upload, take-off, the shared start);
//! the flight's driver and its errors here.

mod fleet;
mod launch;
mod prepare;

pub(crate) use fleet::{deadline_after, hold_all, hold_one, in_terminal};
use fleet::{vehicle_limits, wait_fleet};
pub use launch::Start;
use launch::{start_all, take_off, upload_all, upload_and_take_off, write_plans};
use prepare::sysids_of;
pub use prepare::{Planned, Uploaded, plan_and_upload};

use std::path::PathBuf;

use crate::config::Config;
use crate::config::Level0Mode;
use crate::exit::{self, Coded};
use crate::geo::LocalFrame;
use crate::hierarchy::discrete::{self, DiscretePlan};
use crate::hierarchy::spline::{FleetPlan, Problem};
use crate::link::readiness::Needs;
use crate::link::{Hub, HubError, MissionError};

use super::monitor::{self, FlightResult};
use super::report::RunReport;

/// What the bridge could not do.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("vehicles not ready within {waited_s} s: {missing} (heard: {heard:?})")]
    FleetMissing {
        /// Per vehicle, what it still lacked ([`readiness::describe`]).
        missing: String,
        /// Every vehicle heard, wanted or not.
        heard: Vec<u8>,
        waited_s: f64,
    },
    #[error("vehicle {sysid}: {what}")]
    Vehicle { sysid: u8, what: String },
    #[error("mission upload to vehicle {sysid} failed")]
    Upload {
        sysid: u8,
        #[source]
        source: MissionError,
    },
    #[error("vehicle {sysid}: {step} failed")]
    Command {
        sysid: u8,
        step: &'static str,
        #[source]
        source: crate::link::command::CommandError,
    },
    #[error("vehicles {0:?} did not reach the flight altitude in time")]
    Takeoff(Vec<u8>),
    #[error(
        "vehicles {missing:?} sent no SYSTEM_TIME with a UTC (and a clock rate) within {waited_s} s: no shared start can be agreed"
    )]
    NoUtc { missing: Vec<u8>, waited_s: f64 },
    #[error(
        "the shared start could not be placed far enough ahead after {rounds} uploads (upload and takeoff kept using up the {need_s:.1} s start window)"
    )]
    StartWindow { rounds: u32, need_s: f64 },
    #[error(
        "MISSION_START did not get through to vehicles {missed:?} before the shared start; \
         every vehicle was told to hold (BRAKE) before it{}",
        if unheld.is_empty() { String::new() } else { format!(", but vehicles {unheld:?} did not confirm") }
    )]
    StartMissed { missed: Vec<u8>, unheld: Vec<u8> },
    #[error(transparent)]
    Hub(#[from] HubError),
    #[error(transparent)]
    Plan(#[from] discrete::PlanError),
    #[error(transparent)]
    Level1(#[from] crate::hierarchy::spline::FleetError),
    #[error(transparent)]
    Start(#[from] crate::hierarchy::start::StartError),
    /// The pipeline made no plan at all from the snapshot.
    #[error("{0}; nothing uploaded")]
    Refused(crate::planner::Refusal),
    #[error(transparent)]
    Sample(#[from] crate::hierarchy::sample::SampleError),
    #[error("{what}: {reason}")]
    Write { what: String, reason: String },
    /// The config does not fit a live run (an identity beyond a sysid).
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A plan names an identity no link can address.
    #[error(transparent)]
    WideSysid(#[from] crate::planner::WideSysid),
}

impl Coded for BridgeError {
    fn exit_code(&self) -> u8 {
        match self {
            BridgeError::FleetMissing { .. }
            | BridgeError::Takeoff(_)
            | BridgeError::NoUtc { .. }
            | BridgeError::StartWindow { .. }
            | BridgeError::StartMissed { .. } => exit::LINK,
            BridgeError::Vehicle { .. } => exit::BAD_INPUT,
            BridgeError::Upload { source, .. } => source.exit_code(),
            BridgeError::Command { source, .. } => source.exit_code(),
            BridgeError::Hub(e) => e.exit_code(),
            BridgeError::Plan(e) => exit::of_plan(e),
            BridgeError::Level1(e) => exit::of_fleet(e),
            BridgeError::Start(e) => exit::of_start(e),
            BridgeError::Refused(r) => exit::of_refusal(r),
            BridgeError::Sample(_) => exit::BAD_INPUT,
            BridgeError::Write { .. } => exit::FAILURE,
            BridgeError::Config(e) => e.exit_code(),
            BridgeError::WideSysid(_) => exit::BAD_INPUT,
        }
    }
}

/// Options of one run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Plan whichever vehicles are heard (instead of the configured sysids).
    pub discover: bool,
    /// Write each vehicle's mission as `<dir>/vehicle-<sysid>.plan`.
    pub plan_dir: Option<PathBuf>,
    /// Show progress bars and per-vehicle progress on stderr.
    pub progress: bool,
    /// The live state the operator's view reads ([`super::live`]).
    pub live: Option<super::live::Live>,
}

/// The outcome of a run: the exit code and everything the report holds.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub code: u8,
    pub report: RunReport,
    pub plan: DiscretePlan,
    /// Level 1 (absent when nothing was planned or the run stopped before).
    pub level1: Option<(Vec<Problem>, FleetPlan)>,
    pub flight: Option<FlightResult>,
}

/// One vehicle in the snapshot: position and velocity in cells (per step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    pub sysid: u8,
    pub pos_cells: [f64; 2],
    pub vel_cells: [f64; 2],
    pub alt_rel_m: f64,
}

/// Runs the whole flight against the fleet behind `hub`.
pub async fn run(cfg: &Config, hub: &Hub, opts: &RunOptions) -> Result<RunOutcome, BridgeError> {
    // An identity beyond a sysid is refused before anything is sent, never
    // truncated (even with `--discover`, the config names a fleet the link
    // could not address).
    let wanted: Vec<u8> = cfg.mavlink_sysids("run")?;
    let frame = LocalFrame::new(cfg.terminal.geo()).map_err(|e| BridgeError::Vehicle {
        sysid: 0,
        what: format!("terminal: {e}"),
    })?;
    let clocks = monitor::Clocks::spawn(hub);
    if let Some(l) = &opts.live {
        l.config(cfg);
        l.phase("waiting for the fleet", None);
        l.follow(hub, &frame, cfg.grid.cell_m);
    }
    // Ask every vehicle for its streams from its first HEARTBEAT on
    // (ArduPilot sends nothing else until asked), and keep them flowing.
    let streams = hub.keep_streams();
    let needs = Needs {
        utc_clock: cfg.level0.mode == Level0Mode::Mission,
        origin: cfg.level0.mode == Level0Mode::Setpoints,
        armable: cfg.mission.takeoff,
    };
    let sysids = wait_fleet(
        hub,
        &streams,
        &wanted,
        opts,
        cfg.mission.wait_fleet_s,
        needs,
    )
    .await?;
    // The vehicles' own limits bound the plan as much as `[limits]` does.
    let mut cfg = cfg.clone();
    cfg.limits = vehicle_limits(hub, &sysids, &cfg, opts.progress).await;
    let cfg = &cfg;

    let Uploaded {
        certified,
        jobs,
        start_utc_ms,
        start: start_json,
        ..
    } = match plan_and_upload(cfg, hub, &clocks, &sysids, &frame, opts).await? {
        Planned::Stopped(outcome) => {
            if let Some(l) = &opts.live {
                l.finish(&outcome);
            }
            return Ok(*outcome);
        }
        Planned::Uploaded(up) => *up,
    };
    let flying = sysids_of(&jobs);
    // Subscribed before the start: the monitor sees every sample from plan time 0.
    let inbound = hub.subscribe();
    let splines = certified.mavlink_splines()?;
    let (starts, stream) = match (cfg.level0.mode, start_utc_ms) {
        (Level0Mode::Mission, Some(t)) => {
            let mut starts = start_all(hub, &clocks, &flying, t, cfg).await?;
            // A mission begins at its spline's start: T is plan time
            // start_time (< 0 with a settle phase), so plan time 0 is later.
            for st in &mut starts {
                if let Some((_, sp)) = splines.iter().find(|(s, _)| *s == st.sysid) {
                    st.t0_ms -= sp.start_time().min(0.0) * cfg.grid.step_s * 1000.0;
                }
            }
            (starts, None)
        }
        _ => {
            let stream =
                super::setpoints::start(hub, &clocks, &streams, cfg, &frame, &certified, &jobs)
                    .await?;
            (stream.starts.clone(), Some(stream))
        }
    };
    let flight = monitor::monitor(
        hub,
        inbound,
        cfg,
        &frame,
        certified.plan(),
        &splines,
        &starts,
        &clocks,
        stream.as_ref(),
        opts.progress,
        opts.live.as_ref(),
    )
    .await;
    if let Some(stream) = stream {
        tracing::info!("{} setpoints sent", stream.sent());
        stream.stop().await;
    }
    let code = flight.exit_code();
    let level1 = certified.planning().level1().cloned();
    let mut report = RunReport::new(
        cfg,
        certified.plan(),
        certified.p2(),
        level1.as_ref(),
        certified.demands(),
        Some(&flight),
        None,
    );
    report.plan.start = Some(start_json);
    let outcome = RunOutcome {
        code,
        report,
        plan: certified.plan().clone(),
        level1,
        flight: Some(flight),
    };
    if let Some(l) = &opts.live {
        l.finish(&outcome);
    }
    Ok(outcome)
}
