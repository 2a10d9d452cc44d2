//! `mavdock view REPORT.json [--tlog LOG | --truth CSV] --out flight.html`:
//! one self-contained HTML file that plays a flight back (time slider,
//! play/pause) with the live view's drawing ([`crate::web::recorded`]).
//! Without `--tlog` or `--truth` it shows the plan alone. Thin.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;

use crate::bridge::replay::Recording as TlogRecording;
use crate::geo::{Geo, LocalFrame};
use crate::web::recorded;

#[derive(Debug, Args)]
pub struct ViewArgs {
    /// The run report (`run --report`, `demo`'s report.json).
    #[arg(value_name = "REPORT")]
    pub report: PathBuf,
    /// The flown tracks from the flight's tlog (telemetry).
    #[arg(long, value_name = "LOG", conflicts_with = "truth")]
    pub tlog: Option<PathBuf>,
    /// The flown tracks from the SITL's ground truth (`demo`'s truth.csv).
    #[arg(long, value_name = "CSV")]
    pub truth: Option<PathBuf>,
    /// The HTML file to write.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// Writes `html` to `out`.
pub fn write(out: &Path, html: &str) -> anyhow::Result<()> {
    std::fs::write(out, html).with_context(|| format!("cannot write {}", out.display()))
}

pub fn run(args: ViewArgs) -> anyhow::Result<u8> {
    let text = std::fs::read_to_string(&args.report)
        .with_context(|| format!("cannot read {}", args.report.display()))?;
    let r: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not JSON", args.report.display()))?;
    let plan = recorded::plan_of_report(&r)
        .with_context(|| format!("{} is not a run report", args.report.display()))?;
    let rp = super::verify::load_run_report(&args.report)?;
    let (tracks, source) = if let Some(log) = &args.tlog {
        let t = rp.terminal;
        let frame = LocalFrame::new(Geo {
            lat_deg: t[0],
            lon_deg: t[1],
            alt_m: t[2],
        })?;
        let own = crate::link::LinkSettings::default().system_id;
        let rec = TlogRecording::open(log, &frame, own)
            .with_context(|| format!("cannot read {}", log.display()))?;
        (
            rec.own_tracks(&rp.planned.t0_s, rp.grid.cell_m, rp.grid.step_s),
            format!("tlog {}", file_name(log)),
        )
    } else if let Some(csv) = &args.truth {
        (
            recorded::truth_tracks(csv, &rp.planned.t0_s, rp.grid.cell_m, rp.grid.step_s)?,
            format!("ground truth {}", file_name(csv)),
        )
    } else {
        (Vec::new(), "plan only".to_string())
    };
    let rec = recorded::recording(&r, &tracks, &source);
    let title = format!("mavdock flight: {}", file_name(&args.report));
    write(&args.out, &recorded::html(&title, &plan, &rec))?;
    println!(
        "wrote {} ({} vehicles, {} tracks, t = {:.2} .. {:.2} steps, {source})",
        args.out.display(),
        plan.vehicles.len(),
        tracks.len(),
        rec.t_min,
        rec.t_max
    );
    Ok(crate::exit::OK)
}

fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// `--web ADDR`: serves the live view of `live` (on the current runtime)
/// and says where.
pub async fn serve_live(
    addr: Option<std::net::SocketAddr>,
    live: &crate::bridge::live::Live,
) -> anyhow::Result<Option<crate::web::WebServer>> {
    let Some(addr) = addr else { return Ok(None) };
    let server = crate::web::serve(addr, live.clone())
        .await
        .with_context(|| format!("cannot serve the live view on {addr}"))?;
    eprintln!("live view: {}", server.url());
    Ok(Some(server))
}
