//! `demo`: the SITL in-process with the config's fleet (landed at its
//! configured positions), a hub on a loopback `udpin:` socket that every
//! simulated vehicle sends to, and [`super::run`] against it.

use std::path::PathBuf;

use crate::config::{Config, ConfigError};
use crate::link::{Hub, LinkSettings};

use super::run::{BridgeError, RunOptions, RunOutcome, run};

/// Disturbances and speed of the simulated fleet.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Simulation time per wall-clock time.
    pub speedup: f64,
    /// Mean wind, m/s (from the west).
    pub wind_mps: f64,
    /// GPS error standard deviation per axis, m.
    pub gps_sigma_m: f64,
    /// Packet loss on every link, both directions (0..1).
    pub loss: f64,
    pub seed: u64,
    /// Stop vehicle `sysid` from talking this long (simulated s) after it
    /// began its flight (left the start NAV_DELAY, or moves along its
    /// setpoints): mid-flight, whenever the start falls. It keeps listening.
    pub silent: Option<(u8, f64)>,
    /// Write the SITL's ground truth here (CSV or JSON) at the end.
    pub truth_path: Option<PathBuf>,
    /// Rate of the ground-truth history kept in memory, Hz.
    pub truth_hz: f64,
    /// Per-vehicle autopilot limits in place of the demo's agile ones
    /// (`sitl_config`): an autopilot the plan does not model.
    pub vehicle_limits: Vec<(u8, mavdock_sitl::Limits)>,
    /// Start every SITL vehicle off its configured position by a uniform
    /// offset of up to this many cells per axis (seeded by `seed`): where
    /// drones sit after landing anywhere in their cells.
    pub scatter_cells: f64,
    /// Fly the SITL's simple model instead of its ArduCopter one (streams
    /// unasked, instant boot, a first-order velocity lag, `Limits` as the
    /// autopilot's): for tests of the bridge's own mechanisms (speed
    /// corrections) that need a vehicle without ArduCopter's controller.
    pub simple_sitl: bool,
    /// Ground stations to forward the fleet's traffic to (`--forward`,
    /// [`crate::link::forward`]).
    pub forward: Vec<String>,
}

/// A demo option outside what the simulation can do.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("--{option} must be {range}, got {}", crate::num::show(*value))]
pub struct DemoOptionError {
    pub option: &'static str,
    pub value: f64,
    pub range: &'static str,
}

impl crate::exit::Coded for DemoOptionError {
    fn exit_code(&self) -> u8 {
        crate::exit::BAD_INPUT
    }
}

impl DemoOptions {
    /// Checks every number before anything is started.
    pub fn validate(&self) -> Result<(), DemoOptionError> {
        let checks: [(&'static str, f64, f64, f64, &'static str); 5] = [
            ("speedup", self.speedup, 0.1, 1000.0, "in [0.1, 1000]"),
            ("wind", self.wind_mps, 0.0, 50.0, "in [0, 50] m/s"),
            ("gps-noise", self.gps_sigma_m, 0.0, 100.0, "in [0, 100] m"),
            ("loss", self.loss, 0.0, 0.95, "in [0, 0.95]"),
            (
                "scatter",
                self.scatter_cells,
                0.0,
                100.0,
                "in [0, 100] cells",
            ),
        ];
        for (option, value, lo, hi, range) in checks {
            if !(value.is_finite() && (lo..=hi).contains(&value)) {
                return Err(DemoOptionError {
                    option,
                    value,
                    range,
                });
            }
        }
        Ok(())
    }
}

impl Default for DemoOptions {
    fn default() -> Self {
        DemoOptions {
            speedup: 10.0,
            wind_mps: 0.0,
            gps_sigma_m: 0.0,
            loss: 0.0,
            seed: 1,
            silent: None,
            truth_path: None,
            truth_hz: 10.0,
            vehicle_limits: Vec::new(),
            scatter_cells: 0.0,
            simple_sitl: false,
            forward: Vec::new(),
        }
    }
}

/// The SITL fleet for `cfg`: every configured vehicle landed at its start.
/// The SITL speaks MAVLink, so an identity beyond a sysid is refused.
pub fn sitl_config(
    cfg: &Config,
    opts: &DemoOptions,
) -> Result<mavdock_sitl::FleetConfig, ConfigError> {
    let sysids = cfg.mavlink_sysids("demo")?;
    let starts = crate::planner::start_positions(cfg);
    let cell_m = cfg.grid.cell_m;
    let scatter = opts.scatter_cells.abs();
    let mut rng = {
        use rand::SeedableRng;
        rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed ^ 0x5ca7_7e25)
    };
    let vehicles = cfg
        .vehicles
        .iter()
        .zip(sysids)
        .map(|(v, sysid)| {
            let mut p = starts.get(&v.sysid).copied().unwrap_or([0.0, 0.0]);
            if scatter > 0.0 {
                use rand::RngExt;
                for x in &mut p {
                    *x += rng.random_range(-scatter..=scatter);
                }
            }
            mavdock_sitl::VehicleConfig::at_enu(sysid, p[0] * cell_m, p[1] * cell_m)
        })
        .collect();
    let mut fc = mavdock_sitl::FleetConfig {
        origin: mavdock_sitl::Geo {
            lat_deg: cfg.terminal.lat_deg,
            lon_deg: cfg.terminal.lon_deg,
            alt_m: cfg.terminal.alt_m,
        },
        vehicles,
        speedup: opts.speedup,
        seed: opts.seed,
        truth_hz: opts.truth_hz,
        truth_path: opts.truth_path.clone(),
        // The ArduCopter model: streams only when asked, ArduPilot's boot
        // (scaled by the speed-up), its position controller and S-curves.
        ..mavdock_sitl::FleetConfig::default()
    };
    if opts.simple_sitl {
        fc = fc.simplified();
    }
    // Its own limits (which the bridge reads) are the ones `[limits]` says.
    fc.params
        .push(("WP_SPD".into(), cfg.limits.max_speed_mps as f32));
    fc.params
        .push(("WP_ACC".into(), cfg.limits.max_accel_mps2 as f32));
    // The simulated vehicles are the ones `[limits]` describes, so the plan
    // is checked against what they fly; their lag is the SITL's default.
    fc.limits.max_speed_mps = cfg.limits.max_speed_mps;
    fc.limits.max_accel_mps2 = cfg.limits.max_accel_mps2;
    fc.wind.speed_mps = opts.wind_mps;
    fc.wind.from_deg = 270.0;
    fc.gps_noise.sigma_m = opts.gps_sigma_m;
    fc.gps_noise.tau_s = 5.0;
    fc.wind.gust_tau_s = 2.0;
    fc.faults.loss = opts.loss;
    for v in &mut fc.vehicles {
        v.limits = opts
            .vehicle_limits
            .iter()
            .find(|(s, _)| *s == v.sysid)
            .map(|(_, l)| *l);
    }
    Ok(fc)
}

/// Everything a demo produced.
pub struct DemoRun {
    pub outcome: RunOutcome,
    /// The SITL's ground truth history.
    pub truth: Vec<mavdock_sitl::VehicleTruth>,
}

/// Starts the SITL, runs the bridge against it over loopback, stops both.
pub async fn demo(
    cfg: &Config,
    opts: &DemoOptions,
    run_opts: &RunOptions,
    tlog: Option<&std::path::Path>,
) -> Result<DemoRun, BridgeError> {
    // Before any socket is opened: the SITL and the link speak MAVLink.
    cfg.mavlink_sysids("demo")?;
    let mut cfg = cfg.clone();
    cfg.link = LinkSettings {
        endpoints: vec!["udpin:127.0.0.1:0".into()],
        // Stale after a few seconds of *simulated* silence.
        stale_after_s: (3.0 / opts.speedup).max(0.5),
        ..cfg.link.clone()
    };
    // The ground station's timeouts are wall clock, sized for vehicles in
    // real time; the SITL's vehicles answer `speedup` times faster (and time
    // out their own side of a transfer as fast: 8 s of simulated time), so a
    // lost frame is noticed after as much *vehicle* time as in real life.
    // Floors keep a loaded machine from causing spurious re-sends.
    let scaled = |s: f64, floor_s: f64| (s / opts.speedup).max(floor_s).min(s);
    cfg.link.command.ack_timeout_s = scaled(cfg.link.command.ack_timeout_s, 0.15);
    cfg.link.mission.ack_timeout_s = scaled(cfg.link.mission.ack_timeout_s, 0.2);
    cfg.link.mission.item_timeout_s = scaled(cfg.link.mission.item_timeout_s, 0.1);
    // Lossy simulated links: more command re-sends before giving up (at 20 %
    // loss each way an exchange fails ~36 % of the time).
    if opts.loss > 0.0 {
        cfg.link.command.retries = cfg.link.command.retries.max(10);
        cfg.link.mission.retries = cfg.link.mission.retries.max(10);
    }
    let hub = Hub::open(cfg.link.clone()).await?;
    if let Some(p) = tlog {
        hub.record_tlog(p)?;
    }
    let _forward = crate::link::forward::start(&hub, &opts.forward).await?;
    let mut fc = sitl_config(&cfg, opts)?;
    fc.gcs = hub.local_addr(0);
    let fleet = mavdock_sitl::Fleet::start(fc)
        .await
        .map_err(|e| BridgeError::Write {
            what: "SITL".into(),
            reason: e.to_string(),
        })?;
    let run_fut = run(&cfg, &hub, run_opts);
    tokio::pin!(run_fut);
    let mut silence = opts.silent;
    let mut began_s: Option<f64> = None;
    let outcome = loop {
        tokio::select! {
            r = &mut run_fut => break r,
            _ = tokio::time::sleep(std::time::Duration::from_millis(5)), if silence.is_some() => {
                let Some((sysid, after_s)) = silence else { continue };
                let now_s = fleet.sim_time_s();
                // Mission mode: item 1 is the start NAV_DELAY, past it the
                // mission flies. Setpoint mode: it moves along in GUIDED.
                if began_s.is_none()
                    && fleet.truth().iter().any(|t| {
                        t.sysid == sysid
                            && ((t.mode == mavdock_sitl::Mode::Auto && t.mission_seq >= 2)
                                || (t.mode == mavdock_sitl::Mode::Guided
                                    && t.vel_enu_mps[0].hypot(t.vel_enu_mps[1]) > 0.3))
                    })
                {
                    began_s = Some(now_s);
                }
                if began_s.is_some_and(|b| now_s >= b + after_s) {
                    let _ = fleet.set_silent(sysid, true);
                    silence = None;
                }
            }
        }
    };
    let truth = fleet.truth_history();
    hub.stop_tlog()?;
    let _ = fleet.shutdown().await;
    Ok(DemoRun {
        outcome: outcome?,
        truth,
    })
}
