//! `mavdock-sitl`: run a simulated fleet until Ctrl-C or SIGTERM.
//!
//!     mavdock-sitl --config FILE
//!     mavdock-sitl --vehicles N [--home LAT,LON,ALT_M] [--spacing-m M] [--base-port PORT]
//!                  [--gcs HOST:PORT] [--speedup X] [--seed S] [--truth OUT]
//!                  [--streams-on] [--fast-boot] [--simple-guidance] [--pack-datagrams]
//!
//! Prints `sysid N udp 127.0.0.1:PORT` per vehicle once all are listening.

use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use mavdock_sitl::{Fleet, FleetConfig, Geo};

#[derive(Parser, Debug)]
#[command(
    name = "mavdock-sitl",
    version,
    about = "Multi-vehicle ArduPilot-like MAVLink SITL over UDP"
)]
struct Args {
    /// Fleet file: config/sitl.toml style, or a mavdock config ([terminal], [grid], [[vehicle]]).
    #[arg(long, conflicts_with_all = ["vehicles", "home", "spacing_m"])]
    config: Option<PathBuf>,
    /// Quick fleet of N vehicles (sysid 1..=N) on a square grid, 1..=255.
    #[arg(long, value_parser = parse_vehicles)]
    vehicles: Option<usize>,
    /// Fleet origin: LAT,LON,ALT_M (degrees, degrees, metres AMSL).
    #[arg(long, value_parser = parse_home)]
    home: Option<Geo>,
    /// Grid spacing of the quick fleet, metres (0, 10000].
    #[arg(long, default_value_t = 10.0, value_parser = parse_spacing_m)]
    spacing_m: f64,
    /// UDP port of the first vehicle (vehicle k gets PORT + k); 0 = ephemeral.
    #[arg(long)]
    base_port: Option<u16>,
    /// Ground-station address every vehicle sends to.
    #[arg(long, value_parser = parse_addr)]
    gcs: Option<SocketAddr>,
    /// Simulation speed-up factor, [0.01, 10000].
    #[arg(long, value_parser = parse_speedup)]
    speedup: Option<f64>,
    /// Seed of wind, GPS noise and faults.
    #[arg(long)]
    seed: Option<u64>,
    /// Write ground truth here while it runs, completed at exit (.csv,
    /// else JSON).
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Stream all telemetry from boot without being asked (ArduPilot sends
    /// only HEARTBEAT until a ground station requests streams).
    #[arg(long)]
    streams_on: bool,
    /// Finish booting at the GPS fix instead of ArduCopter's ~35 s boot.
    #[arg(long)]
    fast_boot: bool,
    /// Pack the frames sent to one peer at one instant into one datagram
    /// (ArduPilot sends one frame per datagram; fewer syscalls for big fleets).
    #[arg(long)]
    pack_datagrams: bool,
    /// Fly the simple guidance model instead of the ArduCopter one.
    #[arg(long)]
    simple_guidance: bool,
    /// MAVLink 2 signing key, 64 hex digits: sign every frame, accept only
    /// frames signed with it.
    #[arg(long, value_name = "HEX", value_parser = mavdock_sitl::config::parse_signing_key)]
    signing_key: Option<[u8; 32]>,
}

fn parse_home(s: &str) -> Result<Geo, String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!("expected LAT,LON,ALT_M, got {s:?}"));
    }
    let num = |i: usize, what: &str| {
        parts[i]
            .trim()
            .parse::<f64>()
            .map_err(|e| format!("{what} {:?}: {e}", parts[i]))
    };
    let g = Geo {
        lat_deg: num(0, "latitude")?,
        lon_deg: num(1, "longitude")?,
        alt_m: num(2, "altitude")?,
    };
    if !(g.lat_deg.abs() <= 90.0 && g.lon_deg.abs() <= 180.0 && g.alt_m.is_finite()) {
        return Err(format!("home out of range: {s}"));
    }
    Ok(g)
}

// The numeric flags are checked by clap's value parsers, so a nonsense
// number (0 vehicles, NaN, inf, a negative spacing) is clap's usage error:
// exit code 2, a message naming the flag, before anything binds a socket.

fn parse_vehicles(s: &str) -> Result<usize, String> {
    let n: usize = s
        .trim()
        .parse()
        .map_err(|e| format!("not a whole number: {e}"))?;
    if !(1..=255).contains(&n) {
        return Err(format!(
            "must be 1..=255 (one MAVLink system id each), got {n}"
        ));
    }
    Ok(n)
}

/// A finite f64 in `[lo, hi]` (`lo_open`: `(lo, hi]`).
fn finite_in(s: &str, lo: f64, lo_open: bool, hi: f64) -> Result<f64, String> {
    let x: f64 = s.trim().parse().map_err(|e| format!("not a number: {e}"))?;
    let low_ok = if lo_open { x > lo } else { x >= lo };
    if !(x.is_finite() && low_ok && x <= hi) {
        let open = if lo_open { '(' } else { '[' };
        return Err(format!(
            "must be a finite number in {open}{lo}, {hi}], got {s}"
        ));
    }
    Ok(x)
}

fn parse_spacing_m(s: &str) -> Result<f64, String> {
    // 10 km between neighbours already spreads 255 vehicles over 160 km.
    finite_in(s, 0.0, true, 10_000.0)
}

fn parse_speedup(s: &str) -> Result<f64, String> {
    // The same bounds as FleetConfig::validate (sitl.speedup).
    finite_in(s, 0.01, false, 10_000.0)
}

fn parse_addr(s: &str) -> Result<SocketAddr, String> {
    s.to_socket_addrs()
        .map_err(|e| format!("{s:?} is not HOST:PORT: {e}"))?
        .next()
        .ok_or_else(|| format!("{s:?} resolves to no address"))
}

/// Bad input: exit code 2 (see `main`).
fn invalid(msg: String) -> anyhow::Error {
    mavdock_sitl::ConfigError::Invalid(msg).into()
}

fn build_config(a: &Args) -> anyhow::Result<FleetConfig> {
    let mut cfg = match (&a.config, a.vehicles) {
        (Some(path), _) => FleetConfig::from_file(path)?,
        (None, Some(n)) => {
            // Checked by the value parsers already; kept for callers of
            // build_config that bypass clap.
            if n == 0 || n > 255 {
                return Err(invalid(format!("--vehicles must be 1..=255, got {n}")));
            }
            if !(a.spacing_m.is_finite() && a.spacing_m > 0.0) {
                return Err(invalid(format!(
                    "--spacing-m must be > 0, got {}",
                    a.spacing_m
                )));
            }
            let mut c = FleetConfig::grid(n, a.spacing_m);
            if let Some(h) = a.home {
                c.origin = h;
            }
            c
        }
        (None, None) => return Err(invalid("give --config FILE or --vehicles N".into())),
    };
    if let Some(p) = a.base_port {
        cfg.base_port = p;
    }
    if a.gcs.is_some() {
        cfg.gcs = a.gcs;
    }
    if let Some(x) = a.speedup {
        cfg.speedup = x;
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if a.truth.is_some() {
        cfg.truth_path = a.truth.clone();
    }
    cfg.streams_on |= a.streams_on;
    cfg.fast_boot |= a.fast_boot;
    cfg.simple_guidance |= a.simple_guidance;
    cfg.pack_datagrams |= a.pack_datagrams;
    if a.signing_key.is_some() {
        cfg.signing_key = a.signing_key;
    }
    cfg.validate()?;
    Ok(cfg)
}

async fn wait_for_signal() -> anyhow::Result<()> {
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .context("installing SIGTERM handler")?;
        tokio::select! {
            r = tokio::signal::ctrl_c() => r.context("waiting for Ctrl-C")?,
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    tokio::signal::ctrl_c()
        .await
        .context("waiting for Ctrl-C")?;
    Ok(())
}

async fn run(a: Args) -> anyhow::Result<()> {
    let cfg = build_config(&a)?;
    let fleet = Fleet::start(cfg).await?;
    {
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        for v in fleet.vehicles() {
            writeln!(out, "sysid {} udp {}", v.sysid, v.addr)?;
        }
        out.flush()?;
    }
    wait_for_signal().await?;
    fleet.shutdown().await?;
    Ok(())
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .init();
    let args = Args::parse();
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return std::process::ExitCode::from(1);
        }
    };
    match rt.block_on(run(args)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprint!("error: {e}");
            for c in e.chain().skip(1) {
                eprint!(": {c}");
            }
            eprintln!();
            // Bad input (config) is exit code 2, as in mavdock; anything else 1.
            let bad_input = e.downcast_ref::<mavdock_sitl::ConfigError>().is_some()
                || matches!(
                    e.downcast_ref::<mavdock_sitl::FleetError>(),
                    Some(mavdock_sitl::FleetError::Config(_))
                );
            std::process::ExitCode::from(if bad_input { 2 } else { 1 })
        }
    }
}
