//! `mavdock demo`: the SITL in-process with the configured fleet, the
//! bridge against it over loopback UDP, the final table, the report, the
//! tlog and an SVG of planned versus flown paths. Thin: see
//! [`crate::bridge::demo`].

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::bridge::RunOptions;
use crate::bridge::demo::{DemoOptions, demo};
use crate::config::Config;

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Config file (TOML); default: the embedded config/default.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Scenario laid over the config (built-in name or TOML file).
    #[arg(long, value_name = "NAME|FILE")]
    pub scenario: Option<String>,
    /// Mean wind from the west, m/s.
    #[arg(long, default_value_t = 0.0)]
    pub wind: f64,
    /// Packet loss on every link, both directions, 0..1.
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// GPS error standard deviation per axis, m.
    #[arg(long, default_value_t = 0.0)]
    pub gps_noise: f64,
    /// Simulation time per wall-clock time.
    #[arg(long, default_value_t = 10.0)]
    pub speedup: f64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory for report.json, flight.tlog, flight.svg, truth.csv.
    #[arg(long, value_name = "DIR", default_value = "mavdock-demo")]
    pub out: PathBuf,
    /// Start the SITL's vehicles off their configured positions by a
    /// uniform random offset of up to CELLS per axis (seeded by --seed).
    #[arg(long, value_name = "CELLS", default_value_t = 0.0)]
    pub scatter: f64,
    #[command(flatten)]
    pub operator: super::operator_args::OperatorArgs,
}

pub fn run(args: DemoArgs) -> anyhow::Result<u8> {
    let cfg = Config::load(args.config.as_deref(), args.scenario.as_deref())?;
    // Refused before any socket, server or file: `demo` talks MAVLink.
    cfg.mavlink_sysids("demo")?;
    let opts = DemoOptions {
        speedup: args.speedup,
        wind_mps: args.wind,
        gps_sigma_m: args.gps_noise,
        loss: args.loss,
        seed: args.seed,
        truth_path: Some(args.out.join("truth.csv")),
        scatter_cells: args.scatter,
        forward: args.operator.forward.clone(),
        ..DemoOptions::default()
    };
    opts.validate()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let run_opts = RunOptions {
        progress: !args.operator.quiet,
        live: args.operator.live(),
        ..RunOptions::default()
    };
    let tlog = args.out.join("flight.tlog");
    let rt = tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
    let d = rt.block_on(async {
        let _web = match &run_opts.live {
            Some(live) => super::view::serve_live(args.operator.web, live).await?,
            None => None,
        };
        anyhow::Ok(demo(&cfg, &opts, &run_opts, Some(&tlog)).await?)
    })?;
    let code = super::run::finish(&d.outcome, Some(&args.out.join("report.json")))?;
    let html = args.out.join("flight.html");
    write_html(&html, &d.outcome)?;
    println!("wrote {}", html.display());
    if let Some((problems, fleet)) = &d.outcome.level1 {
        use crate::report::flight_plots;
        let vs = flight_plots::of_run(&d.outcome.plan, problems, fleet, d.outcome.flight.as_ref());
        let svg = args.out.join("flight.svg");
        flight_plots::fleet_svg(&svg, &vs)?;
        println!("wrote {}", svg.display());
        args.operator.write_plots(&vs, cfg.safety.epsilon_cells)?;
    }
    println!(
        "wrote {}, {}, {}",
        args.out.join("report.json").display(),
        tlog.display(),
        args.out.join("truth.csv").display()
    );
    Ok(code)
}

/// The flight as one HTML file (the monitor's telemetry tracks), as
/// `mavdock view` writes it.
fn write_html(out: &std::path::Path, outcome: &crate::bridge::RunOutcome) -> anyhow::Result<()> {
    use crate::web::recorded;
    let r = serde_json::to_value(&outcome.report)?;
    let plan = recorded::plan_of_report(&r)?;
    let tracks = outcome
        .flight
        .as_ref()
        .map(recorded::flight_tracks)
        .unwrap_or_default();
    let rec = recorded::recording(&r, &tracks, "telemetry");
    super::view::write(out, &recorded::html("mavdock demo flight", &plan, &rec))
}
