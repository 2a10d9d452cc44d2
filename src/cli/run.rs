//! `mavdock run --config FILE`: fly the configured fleet to the terminal
//! through the bridge ([`crate::bridge::run`]); thin.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::bridge::{self, RunOptions, RunOutcome};
use crate::config::Config;
use crate::link::Hub;

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Config file (TOML) with `[link] endpoints`; default: the embedded one.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Scenario laid over the config (built-in name or TOML file).
    #[arg(long, value_name = "NAME|FILE")]
    pub scenario: Option<String>,
    /// Plan every vehicle heard within `mission.wait_fleet_s`, not the configured sysids.
    #[arg(long)]
    pub discover: bool,
    /// Write the run report (JSON).
    #[arg(long, value_name = "OUT")]
    pub report: Option<PathBuf>,
    /// Record every frame in and out.
    #[arg(long, value_name = "OUT")]
    pub tlog: Option<PathBuf>,
    /// Write each mission as a QGroundControl .plan file into this directory.
    #[arg(long, value_name = "DIR")]
    pub plans: Option<PathBuf>,
    #[command(flatten)]
    pub operator: super::operator_args::OperatorArgs,
}

pub fn run(args: RunArgs) -> anyhow::Result<u8> {
    let cfg = Config::load(args.config.as_deref(), args.scenario.as_deref())?;
    // Refused before any socket, server or file: `run` talks MAVLink.
    cfg.mavlink_sysids("run")?;
    if cfg.link.endpoints.is_empty() {
        Err(super::InputError(
            "run needs at least one [link] endpoints entry (udpin:HOST:PORT, udpout:..., tcpout:..., serial:...)".into(),
        ))?;
    }
    if let Some(p) = &args.report {
        super::check_writable(p, "--report")?;
    }
    let opts = RunOptions {
        discover: args.discover,
        plan_dir: args.plans.clone(),
        progress: !args.operator.quiet,
        live: args.operator.live(),
    };
    let rt = tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
    let outcome = rt.block_on(async {
        let _web = match &opts.live {
            Some(live) => super::view::serve_live(args.operator.web, live).await?,
            None => None,
        };
        let hub = Hub::open(cfg.link.clone()).await?;
        let _forward = crate::link::forward::start(&hub, &args.operator.forward).await?;
        if let Some(p) = &args.tlog {
            hub.record_tlog(p)?;
        }
        let out = bridge::run(&cfg, &hub, &opts).await;
        hub.stop_tlog()?;
        anyhow::Ok(out?)
    })?;
    if let Some((problems, fleet)) = &outcome.level1 {
        use crate::report::flight_plots;
        let vs = flight_plots::of_run(&outcome.plan, problems, fleet, outcome.flight.as_ref());
        args.operator.write_plots(&vs, cfg.safety.epsilon_cells)?;
    }
    finish(&outcome, args.report.as_deref())
}

/// Prints the final table and writes the report; returns the exit code.
pub fn finish(outcome: &RunOutcome, report: Option<&std::path::Path>) -> anyhow::Result<u8> {
    print!("{}", outcome.report.table());
    if let Some(out) = report {
        let text = serde_json::to_string_pretty(&outcome.report)?;
        std::fs::write(out, text + "\n")
            .with_context(|| format!("cannot write {}", out.display()))?;
    }
    Ok(outcome.code)
}
