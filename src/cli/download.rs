//! `mavdock download --url URL --sysid N OUT`: read a vehicle's mission back
//! into a `.plan` (JSON) or `QGC WPL 110` file, chosen by OUT's extension or
//! `--format`.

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
        let mission = hub.download(args.sysid, wait, None).await?;
        std::fs::write(&args.out, mission.to_text(format))
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", args.out.display()))?;
        println!(
            "downloaded {} items from vehicle {} to {}",
            mission.items.len(),
            args.sysid,
            args.out.display()
        );
        Ok(exit::OK)
    })
}
