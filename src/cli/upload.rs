//! `mavdock upload --url URL --sysid N FILE`: upload a QGroundControl
//! `.plan` or `QGC WPL 110` mission to one vehicle, with a progress bar and
//! the final result (optionally verified by downloading it again): a
//! summary line with the transfer time and re-sends, or with `--json` one
//! JSON object (see [`report_json`]).

use std::path::PathBuf;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use tokio::sync::watch;

use super::link_common::{LinkArgs, with_hub};
use crate::exit;
use crate::link::upload::UploadReport;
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
    /// Print the result as one JSON object instead of the summary line
    /// (and no progress bar).
    #[arg(long)]
    pub json: bool,
    /// Mission file (.plan JSON or QGC WPL 110 text).
    pub file: PathBuf,
}

pub fn run(args: UploadArgs) -> anyhow::Result<u8> {
    let mission = Mission::read(&args.file)?;
    let wait = args.link.wait()?;
    let n = mission.items.len();
    with_hub(&args.link, |hub| async move {
        let (tx, mut rx) = watch::channel(Progress::default());
        let bar = if args.json {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(n as u64)
        };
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
                if args.json {
                    println!("{}", report_json(n, &r));
                } else {
                    println!("{}", summary(n, &r));
                }
                Ok(exit::OK)
            }
            Err(e) => {
                bar.abandon();
                Err(e.into())
            }
        }
    })
}

/// Milliseconds, for reports.
fn ms(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// The summary line of a successful upload.
pub fn summary(items: usize, r: &UploadReport) -> String {
    let mut s = format!(
        "uploaded {items} items to vehicle {} in {:.3} s ({} stored incl. home; {} item sends, {} re-sends, {} attempt{}",
        r.system_id,
        r.transfer.as_secs_f64(),
        r.items,
        r.item_sends,
        r.resends,
        r.attempts,
        if r.attempts == 1 { "" } else { "s" },
    );
    if let Some(rtt) = r.srtt {
        s.push_str(&format!(", round trip {:.1} ms", ms(rtt)));
    }
    s.push(')');
    if let Some(rb) = &r.readback {
        s.push_str(&format!(
            ", {} by download in {:.3} s ({} re-requests)",
            if r.confirmed_by_download {
                "final ACK lost, confirmed"
            } else {
                "verified"
            },
            rb.elapsed.as_secs_f64(),
            rb.resends
        ));
    }
    s
}

/// `--json`: the same figures as [`summary`], times in seconds.
pub fn report_json(items: usize, r: &UploadReport) -> serde_json::Value {
    serde_json::json!({
        "system_id": r.system_id,
        "items": items,
        "stored": r.items,
        "transfer_s": r.transfer.as_secs_f64(),
        "item_sends": r.item_sends,
        "resends": r.resends,
        "attempts": r.attempts,
        "round_trip_s": r.srtt.map(|d| d.as_secs_f64()),
        "confirmed_by_download": r.confirmed_by_download,
        // A confirming download compares every item as a verifying one.
        "verified": r.readback.is_some(),
        "readback_s": r.readback.map(|rb| rb.elapsed.as_secs_f64()),
        "readback_resends": r.readback.map(|rb| rb.resends),
    })
}
