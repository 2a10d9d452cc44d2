//! `mavdock download --url URL --sysid N OUT`: read a vehicle's mission back
//! into a `.plan` (JSON) or `QGC WPL 110` file, chosen by OUT's extension or
//! `--format`; then a summary line with the transfer time and re-requests,
//! or with `--json` one JSON object.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use super::link_common::{LinkArgs, with_hub};
use crate::exit;
use crate::mission::FileFormat;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum FormatArg {
    Plan,
    Wpl,
}

#[derive(Debug, Args)]
pub struct DownloadArgs {
    #[command(flatten)]
    pub link: LinkArgs,
    /// System id of the vehicle (1..=255; 0 is broadcast).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..))]
    pub sysid: u8,
    /// Output format (default: from OUT's extension, .plan → plan, else wpl).
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// Print the result as one JSON object instead of the summary line.
    #[arg(long)]
    pub json: bool,
    /// Output file.
    pub out: PathBuf,
}

pub fn run(args: DownloadArgs) -> anyhow::Result<u8> {
    let format = match args.format {
        Some(FormatArg::Plan) => FileFormat::Plan,
        Some(FormatArg::Wpl) => FileFormat::Wpl,
        None => FileFormat::from_path(&args.out).unwrap_or(FileFormat::Wpl),
    };
    let wait = args.link.wait()?;
    super::check_writable(&args.out, "the output file")?;
    with_hub(&args.link, |hub| async move {
        let (mission, stats) = hub.download_reported(args.sysid, wait, None).await?;
        std::fs::write(&args.out, mission.to_text(format))
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", args.out.display()))?;
        if args.json {
            println!(
                "{}",
                serde_json::json!({
                    "system_id": args.sysid,
                    "items": mission.items.len(),
                    "file": args.out.display().to_string(),
                    "transfer_s": stats.elapsed.as_secs_f64(),
                    "resends": stats.resends,
                    "attempts": stats.attempts,
                    "round_trip_s": stats.srtt.map(|d| d.as_secs_f64()),
                })
            );
        } else {
            println!(
                "downloaded {} items from vehicle {} to {} in {:.3} s ({} re-requests, {} attempt{}{})",
                mission.items.len(),
                args.sysid,
                args.out.display(),
                stats.elapsed.as_secs_f64(),
                stats.resends,
                stats.attempts,
                if stats.attempts == 1 { "" } else { "s" },
                stats
                    .srtt
                    .map(|d| format!(", round trip {:.1} ms", d.as_secs_f64() * 1e3))
                    .unwrap_or_default()
            );
        }
        Ok(exit::OK)
    })
}
