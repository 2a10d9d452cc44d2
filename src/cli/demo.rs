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
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Start the SITL's vehicles off their configured positions by a
    /// uniform random offset of up to CELLS per axis (seeded by --seed).
    #[arg(long, value_name = "CELLS", default_value_t = 0.0)]
    pub scatter: f64,
}

pub fn run(args: DemoArgs) -> anyhow::Result<u8> {
    let cfg = Config::load(args.config.as_deref(), args.scenario.as_deref())?;
    let opts = DemoOptions {
        speedup: args.speedup,
        wind_mps: args.wind,
        gps_sigma_m: args.gps_noise,
        loss: args.loss,
        seed: args.seed,
        truth_path: Some(args.out.join("truth.csv")),
        scatter_cells: args.scatter,
        ..DemoOptions::default()
    };
    opts.validate()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let run_opts = RunOptions {
        progress: !args.quiet,
        ..RunOptions::default()
    };
    let tlog = args.out.join("flight.tlog");
    let rt = tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
    let d = rt.block_on(demo(&cfg, &opts, &run_opts, Some(&tlog)))?;
    let code = super::run::finish(&d.outcome, Some(&args.out.join("report.json")))?;
    if let (Some((problems, fleet)), Some(flight)) = (&d.outcome.level1, &d.outcome.flight) {
        let svg = args.out.join("flight.svg");
        crate::bridge::report::flown_svg(&svg, problems, fleet, flight)?;
        println!("wrote {}", svg.display());
    }
    println!(
        "wrote {}, {}, {}",
        args.out.join("report.json").display(),
        tlog.display(),
        args.out.join("truth.csv").display()
    );
    Ok(code)
}
