//! `run`: from a live fleet to missions flying. Waits for the configured
//! vehicles (their HEARTBEAT and a GPS position), takes one snapshot, plans
//! Level 2 → Level 1 and checks P2, P1 and the vehicles' `[limits]` (a plan
//! that fails a predicate or asks more than they can fly is never uploaded), maps each spline to a mission, uploads all missions
//! concurrently, takes off where needed, and starts every mission at one
//! pre-agreed UTC second T (each mission waits for it in a NAV_DELAY; see
//! [`super::sync`]), then hands over to [`super::monitor`].

use std::path::PathBuf;
use std::time::Duration;

use crate::config::Config;
use crate::config::Level0Mode;
use crate::exit::{self, Coded};
use crate::geo::LocalFrame;
use crate::hierarchy::discrete::{self, DiscretePlan};
use crate::hierarchy::grid::TERMINAL;
use crate::hierarchy::spline::{FleetPlan, Problem};
use crate::hierarchy::start::Measured;
use crate::link::command::{ModeFamily, arm, mission_start, takeoff};
use crate::link::readiness::{self, Needs};
use crate::link::{Hub, HubError, MissionError, Streams, UploadOptions};
use crate::mission::Mission;
use crate::planner::{self, CertifiedPlan, Outcome, PlannerError, Planning, Refusal};

use super::mission::{FlightSamples, MissionPolicy};
use super::monitor::{self, FlightResult};
use super::report::RunReport;
use super::sync::{self, UtcFix};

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
    let wanted: Vec<u8> = cfg.vehicles.iter().map(|v| v.sysid).collect();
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
    let splines: Vec<(u8, &crate::hierarchy::spline::Spline)> = certified
        .splines()
        .map(|(sysid, s)| (sysid as u8, s))
        .collect();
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
        certified.fleet_plan(),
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
        eprint!("{}", crate::cli::plan::render(plan, p2));
    }
    let stop = |code: u8, planning: &Planning, level1: bool, why: String| {
        let level1 = planning.start.level1.clone().filter(|_| level1);
        let plan = &planning.start.plan;
        let mut report = RunReport::new(cfg, plan, &planning.p2, level1.as_ref(), None, Some(why));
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

fn sysids_of(jobs: &[(u8, Mission)]) -> Vec<u8> {
    jobs.iter().map(|j| j.0).collect()
}

/// Waits until every configured vehicle is ready for `needs` (its
/// HEARTBEAT, its streams flowing, a 3-D fix and position, and what `needs`
/// adds), saying every few seconds what each still lacks; the time-out
/// names it. With `discover`, waits the whole `wait_s` and takes every
/// vehicle ready then, configured or not: there is no telling when the
/// last unconfigured one has been heard.
async fn wait_fleet(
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
async fn vehicle_limits(
    hub: &Hub,
    sysids: &[u8],
    cfg: &Config,
    progress: bool,
) -> crate::hierarchy::capability::Limits {
    let mut tasks = tokio::task::JoinSet::new();
    for &s in sysids {
        let hub = hub.clone();
        tasks.spawn(async move {
            let names: &[&str] = match super::setpoints::family_of(&hub, s) {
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
const REQUIRED_STREAMS: [u32; 1] = [33];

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
    let mode = match super::setpoints::family_of(hub, sysid) {
        ModeFamily::ArduCopter => "BRAKE",
        ModeFamily::Px4 => "AUTO.LOITER",
    };
    hub.set_mode(sysid, mode).await.is_ok()
}

/// One snapshot of every vehicle's position and velocity, in cells.
fn snapshot(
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

fn write_plans(dir: &std::path::Path, jobs: &[(u8, Mission)]) -> Result<(), BridgeError> {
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

async fn upload_all(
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
const ARM_RETRY_S: f64 = 1.0;

/// GUIDED (ArduPilot), arm and NAV_TAKEOFF for every vehicle below the
/// flight altitude, concurrently; then waits until all are up. A refusal is
/// retried until `mission.wait_fleet_s` has passed: ArduPilot refuses to
/// arm ("Need Position Estimate") and refuses a take-off right after arming
/// (then disarms itself) until its EKF uses GPS, well after its pre-arm
/// checks pass; a lossy link loses ACKs, and a re-sent command is then
/// refused (already armed, already climbing) — whether it climbs decides.
async fn take_off(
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
            let px4 = super::setpoints::family_of(&hub, sysid) == ModeFamily::Px4;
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
const START_SLACK_S: f64 = 0.5;
/// Vehicle seconds from MISSION_START to waiting in the NAV_DELAY: the leg
/// to the plan's start point (take-off drift, a metre or two) and the
/// mission's hold there ([`super::mission::START_HOLD_S`]).
const POSITIONING_VEHICLE_S: f64 = 4.0;
/// How long the vehicles' clocks are followed before their rate is trusted.
const RATE_SPAN_S: f64 = 0.5;
/// ArduCopter's default climb speed (WPNAV_SPEED_UP), m/s of vehicle time:
/// only a first guess of how long the takeoff takes.
const CLIMB_GUESS_MPS: f64 = 2.5;
/// How many times T is re-chosen (and the missions re-uploaded) when
/// upload and takeoff used up the start window.
const START_ROUNDS: u32 = 3;

/// Every vehicle's UTC fix and clock rate (waiting for them up to the
/// fleet wait), and the latest vehicle UTC now, ms since the Unix epoch.
async fn vehicle_clocks(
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
fn wall_s_left(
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
async fn upload_and_take_off(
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
async fn start_all(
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

pub(crate) fn in_terminal(pos_cells: [f64; 2]) -> bool {
    crate::hierarchy::flight::z_cells(pos_cells) == Some(TERMINAL)
}
