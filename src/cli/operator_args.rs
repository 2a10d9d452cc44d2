//! The operator's outputs that `run` and `demo` share: progress, the live
//! view, forwarding to other ground stations, and the per-vehicle plots.
//! Flattened into both commands so their flags and help cannot drift apart.

use std::path::PathBuf;

use clap::Args;

use crate::bridge::live::Live;
use crate::report::flight_plots::{self, FlownVehicle};

#[derive(Debug, Args)]
pub struct OperatorArgs {
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Forward every vehicle frame to this ground station, and its
    /// commands to the vehicles (link syntax, e.g. udpout:127.0.0.1:14550);
    /// repeatable.
    #[arg(long, value_name = "URL")]
    pub forward: Vec<String>,
    /// Write the fleet plot and per-vehicle time plots (each axis against
    /// time: planned, cell bounds, waypoints, flown) into DIR.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Serve the live view on ADDR (HOST:PORT, or a port on 127.0.0.1).
    #[arg(long, value_name = "ADDR", value_parser = crate::web::parse_addr)]
    pub web: Option<std::net::SocketAddr>,
}

impl OperatorArgs {
    /// The live view's state, when `--web` asks for one.
    pub fn live(&self) -> Option<Live> {
        self.web.map(|_| Live::new())
    }

    /// Writes the `--plots` files, if asked for.
    pub fn write_plots(
        &self,
        plots: &[FlownVehicle<'_>],
        epsilon_cells: f64,
    ) -> anyhow::Result<()> {
        if let Some(dir) = &self.plots {
            let files = flight_plots::write_plots(dir, plots, epsilon_cells)?;
            println!("wrote {} plots into {}", files.len(), dir.display());
        }
        Ok(())
    }
}
