//! `mavdock telemetry --url URL [--duration SECONDS] [--tlog OUT]`: show the
//! fleet (sysid, mode, armed, position, age) once a second, requesting the
//! configured message rates from each new vehicle; `--tlog` records every
//! frame received and sent. No vehicle heard within `--wait-s` is a link
//! failure (exit 5), as for the other link commands.

use std::collections::HashSet;
use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

use super::link_common::{LinkArgs, with_hub};
use crate::exit;
use crate::link::HubError;
use crate::link::fleet::VehicleView;

#[derive(Debug, Args)]
pub struct TelemetryArgs {
    #[command(flatten)]
    pub link: LinkArgs,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Record every frame to this .tlog file.
    #[arg(long)]
    pub tlog: Option<PathBuf>,
    /// Forward every vehicle frame to this ground station, and its
    /// commands to the vehicles (link syntax, e.g. udpout:127.0.0.1:14550);
    /// repeatable.
    #[arg(long, value_name = "URL")]
    pub forward: Vec<String>,
}

/// One table line per vehicle.
pub fn format_fleet(view: &[VehicleView]) -> String {
    let mut s = format!(
        "{:>5} {:<10} {:<7} {:>12} {:>12} {:>8} {:>7}\n",
        "sysid", "mode", "armed", "lat_deg", "lon_deg", "alt_m", "age_s"
    );
    for v in view {
        let st = &v.state;
        let (mode, armed) = st
            .heartbeat
            .map(|h| (h.mode(), if h.armed { "ARMED" } else { "disarm" }))
            .unwrap_or_else(|| ("?".into(), "?"));
        let (lat, lon, alt) = st
            .global
            .map(|g| {
                (
                    format!("{:.7}", g.lat_deg),
                    format!("{:.7}", g.lon_deg),
                    format!("{:.1}", g.alt_rel_m),
                )
            })
            .unwrap_or_else(|| ("no fix".into(), "-".into(), "-".into()));
        s.push_str(&format!(
            "{:>5} {:<10} {:<7} {:>12} {:>12} {:>8} {:>7.1}{}\n",
            st.system_id,
            mode,
            armed,
            lat,
            lon,
            alt,
            v.age_s,
            if v.lost { "  LOST" } else { "" }
        ));
    }
    s
}

pub fn run(args: TelemetryArgs) -> anyhow::Result<u8> {
    // --wait-s bounds the wait for the first vehicle, as in upload and
    // download: none heard by then ends the session with exit 5.
    let wait = args.link.wait()?;
    let endpoints = args.link.urls.join(", ");
    let duration = args
        .duration
        .map(|d| crate::timing::checked_secs("--duration", d, false))
        .transpose()?;
    with_hub(&args.link, |hub| async move {
        if let Some(path) = &args.tlog {
            hub.record_tlog(path)?;
        }
        let _forward = crate::link::forward::start(&hub, &args.forward).await?;
        let started = tokio::time::Instant::now();
        let end = duration.map(|d| crate::timing::after(started, d));
        let give_up = crate::timing::after(started, wait);
        let mut asked = HashSet::new();
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        loop {
            let waiting = asked.is_empty() && hub.fleet_view().is_empty();
            tokio::select! {
                _ = tick.tick() => {}
                _ = tokio::time::sleep_until(give_up), if waiting => {}
                _ = tokio::signal::ctrl_c() => break,
            }
            let view = hub.fleet_view();
            if asked.is_empty() && view.is_empty() && tokio::time::Instant::now() >= give_up {
                hub.stop_tlog()?;
                return Err(HubError::NoVehicle {
                    waited_s: wait.as_secs_f64(),
                    endpoints,
                    signing: hub.signing_note(),
                }
                .into());
            }
            for v in &view {
                if asked.insert(v.state.system_id) {
                    let h = hub.clone();
                    let id = v.state.system_id;
                    tokio::spawn(async move {
                        for (name, r) in h.request_rates(id).await {
                            if let Err(e) = r {
                                tracing::warn!("rate of {name} for vehicle {id}: {e}");
                            }
                        }
                    });
                }
            }
            println!("{}", format_fleet(&view));
            if end.is_some_and(|e| tokio::time::Instant::now() >= e) {
                break;
            }
        }
        hub.stop_tlog()?;
        Ok(exit::OK)
    })
}
