//! `mavdock upload --url URL --sysid N FILE`: upload a QGroundControl
//! `.plan` or `QGC WPL 110` mission to one vehicle, with a progress bar and
//! the final result (optionally verified by downloading it again).

use std::path::PathBuf;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use tokio::sync::watch;

use super::link_common::{LinkArgs, with_hub};
use crate::exit;
use crate::link::{Progress, UploadOptions};
use crate::mission::Mission;

#[derive(Debug, Args)]
pub struct UploadArgs {
    #[command(flatten)]
    pub link: LinkArgs,
    /// System id of the vehicle (1..=255; 0 is broadcast).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..))]
    pub sysid: u8,
    /// Read the mission back after the upload and compare item by item.
    #[arg(long)]
    pub verify: bool,
    /// Mission file (.plan JSON or QGC WPL 110 text).
    pub file: PathBuf,
}

pub fn run(args: UploadArgs) -> anyhow::Result<u8> {
    let mission = Mission::read(&args.file)?;
    let wait = args.link.wait()?;
    let n = mission.items.len();
    with_hub(&args.link, |hub| async move {
        let (tx, mut rx) = watch::channel(Progress::default());
        let bar = ProgressBar::new(n as u64);
        bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} items")
                .expect("static template")
                .progress_chars("=> "),
        );
        bar.set_message(format!("vehicle {}", args.sysid));
        let bar2 = bar.clone();
        let watcher = tokio::spawn(async move {
            while rx.changed().await.is_ok() {
                let p = *rx.borrow();
                bar2.set_length(p.total as u64);
                bar2.set_position(p.done as u64);
            }
        });
        let options = UploadOptions {
            verify: args.verify,
            wait_vehicle_s: wait.as_secs_f64(),
            ..UploadOptions::default()
        };
        let result = hub.upload(args.sysid, &mission, options, Some(&tx)).await;
        drop(tx);
        let _ = watcher.await;
        match result {
            Ok(r) => {
                bar.finish();
                println!(
                    "uploaded {} items to vehicle {} ({} stored incl. home; {} item sends, {} re-sends){}",
                    n,
                    r.system_id,
                    r.items,
                    r.item_sends,
                    r.resends,
                    if args.verify {
                        ", verified by download"
                    } else {
                        ""
                    }
                );
                Ok(exit::OK)
            }
            Err(e) => {
                bar.abandon();
                Err(e.into())
            }
        }
    })
}
