//! What the link subcommands (upload, download, telemetry) share: the
//! connection flags, building [`LinkSettings`] from them, and the runtime.

use std::time::Duration;

use clap::Args;

use crate::link::{Hub, LinkSettings};

/// Connection flags of the link subcommands.
#[derive(Debug, Clone, Args)]
pub struct LinkArgs {
    /// Connection string: udpin:HOST:PORT, udpout:HOST:PORT, tcpout:HOST:PORT,
    /// tcpin:HOST:PORT or serial:DEVICE:BAUD. Repeat for several endpoints.
    #[arg(long = "url", required = true)]
    pub urls: Vec<String>,
    /// MAVLink 2 signing key (64 hex digits); frames are then signed and
    /// unsigned ones dropped.
    #[arg(long)]
    pub signing_key: Option<String>,
    /// Our system id.
    #[arg(long, default_value_t = 255)]
    pub own_sysid: u8,
    /// Seconds to wait for the vehicle's first HEARTBEAT (telemetry: for
    /// any vehicle's); none by then is a link failure, exit 5.
    #[arg(long, default_value_t = 10.0)]
    pub wait_s: f64,
}

impl LinkArgs {
    pub fn settings(&self) -> LinkSettings {
        LinkSettings {
            endpoints: self.urls.clone(),
            signing_key: self.signing_key.clone(),
            system_id: self.own_sysid,
            ..LinkSettings::default()
        }
    }

    pub fn wait(&self) -> anyhow::Result<Duration> {
        Ok(crate::timing::checked_secs("--wait-s", self.wait_s, false)?)
    }
}

/// Runs `f` on a fresh multi-threaded tokio runtime with an open hub.
pub fn with_hub<T, F, Fut>(args: &LinkArgs, f: F) -> anyhow::Result<T>
where
    F: FnOnce(Hub) -> Fut,
    Fut: std::future::Future<Output = anyhow::Result<T>>,
{
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let settings = args.settings();
    rt.block_on(async move {
        let hub = Hub::open(settings).await?;
        f(hub).await
    })
}
