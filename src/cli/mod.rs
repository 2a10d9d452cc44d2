//! Command-line interface: clap definitions, one file per subcommand.
//!
//! Each subcommand's `run` returns the process exit code for an outcome that
//! is not an error (for example 3 for a fleet refused as blocked), or an error
//! whose cause chain `main` prints and maps with [`crate::exit::code_of`].

use clap::{Parser, Subcommand};

pub mod demo;
pub mod download;
pub mod link_common;
pub mod operator_args;
pub mod plan;
pub mod replay;
pub mod run;
pub mod spline;
pub mod telemetry;
pub mod upload;
pub mod verify;
pub mod view;

#[derive(Debug, Parser)]
#[command(
    name = "mavdock",
    version,
    about = "Dock many MAVLink vehicles at one terminal on provably conflict-free paths"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    // One variant per subcommand; each lives in its own file.
    /// Level 2: plan conflict-free discrete paths for the configured fleet.
    Plan(plan::PlanArgs),
    /// Level 1 on one axis: the exact monotone smoothing spline of waypoints.
    Spline(spline::SplineArgs),
    /// Upload a mission file (.plan or QGC WPL 110) to one vehicle.
    Upload(upload::UploadArgs),
    /// Download a vehicle's mission to a file.
    Download(download::DownloadArgs),
    /// Show the fleet live; optionally record a tlog.
    Telemetry(telemetry::TelemetryArgs),
    /// Fly the fleet to the terminal: snapshot, plan, upload, start, monitor.
    Run(run::RunArgs),
    /// The SITL in-process and `run` against it: table, report, tlog, SVG.
    Demo(demo::DemoArgs),
    /// P0 (Def. 2.2) on a flown trajectory (SITL ground truth or a tlog)
    /// against a run report's plan.
    Verify(verify::VerifyArgs),
    /// A recorded flight (tlog): plan from its state at a moment, audit it
    /// with Def. 2.2 (--verify), or play it back to a ground station (--to).
    Replay(replay::ReplayArgs),
    /// One self-contained HTML file that plays a flight back (report and
    /// its tlog or ground truth).
    View(view::ViewArgs),
}

/// A command-line input that cannot be used (a missing or unreadable input
/// file, an unwritable output, a value out of range): exit 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct InputError(pub String);

impl crate::exit::Coded for InputError {
    fn exit_code(&self) -> u8 {
        crate::exit::BAD_INPUT
    }
}

/// Checks, before any waiting or flying, that `path` can be written (an
/// existing file is left as it is; one created for the check is removed).
pub fn check_writable(path: &std::path::Path, what: &str) -> Result<(), InputError> {
    let existed = path.exists();
    std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| InputError(format!("{what} {} cannot be written: {e}", path.display())))?;
    if !existed {
        let _ = std::fs::remove_file(path);
    }
    Ok(())
}

/// Reads an input file named by an option; a missing one is bad input.
pub fn read_input(path: &std::path::Path) -> Result<String, InputError> {
    std::fs::read_to_string(path)
        .map_err(|e| InputError(format!("cannot read {}: {e}", path.display())))
}

/// Runs the parsed command; returns the exit code.
pub fn run(cli: Cli) -> anyhow::Result<u8> {
    match cli.command {
        Command::Plan(args) => plan::run(args),
        Command::Spline(args) => spline::run(args),
        Command::Upload(a) => upload::run(a),
        Command::Download(a) => download::run(a),
        Command::Telemetry(a) => telemetry::run(a),
        Command::Run(a) => run::run(a),
        Command::Demo(a) => demo::run(a),
        Command::Verify(a) => verify::run(a),
        Command::Replay(a) => replay::run(a),
        Command::View(a) => view::run(a),
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// The help's list of built-in scenarios is written by hand: it must
    /// name every scenario the config knows.
    #[test]
    fn plan_help_names_every_built_in_scenario() {
        let mut cli = super::Cli::command();
        let help = cli
            .find_subcommand_mut("plan")
            .expect("plan subcommand")
            .render_long_help()
            .to_string();
        for (name, _) in crate::config::SCENARIOS {
            assert!(help.contains(name), "plan --help does not name {name}");
        }
    }
}
