//! A tlog's frames re-sent byte for byte with their original timing
//! (scaled), like MAVProxy's mavplayback; the only async part of replay.

use std::path::Path;
use std::time::Duration;

use crate::link::endpoint::{self, EndpointSpec};
use crate::link::tlog::{TimeRepair, TlogEvent, TlogReader};

use super::*;

/// What [`play`] sent.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlayStats {
    pub frames: u64,
    pub skipped_bytes: u64,
    /// Stopped by Ctrl-C before the end.
    pub interrupted: bool,
}

/// Re-sends every frame of the tlog at `path` to `url` (the link layer's
/// endpoint syntax), byte for byte, at the original intervals divided by
/// `rate`. Progress (and skipped regions) go to stderr when `progress`;
/// Ctrl-C stops it.
pub async fn play(
    path: &Path,
    url: &str,
    rate: f64,
    progress: bool,
) -> Result<PlayStats, ReplayError> {
    if !(rate.is_finite() && (1e-3..=1e6).contains(&rate)) {
        return Err(ReplayError::Rate(rate));
    }
    let spec = EndpointSpec::parse(url)?;
    let tlog_err = |source| ReplayError::Tlog {
        path: path.to_owned(),
        source,
    };
    let mut reader = TlogReader::open(path).map_err(tlog_err)?;
    let (tx, mut rx) = tokio::sync::mpsc::channel(64);
    let opened = endpoint::open(spec, 0, tx).await?;
    // A `udpin:` endpoint sends to whoever has sent to it.
    let mut peers: Vec<std::net::SocketAddr> = Vec::new();
    let mut stats = PlayStats::default();
    let start = tokio::time::Instant::now();
    let mut first_us = None;
    let mut time: TimeRepair<Vec<u8>> = TimeRepair::default();
    let mut last_report = start;
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let mut at_end = false;
    loop {
        let ev = if at_end {
            None
        } else {
            reader.next_event().map_err(tlog_err)?
        };
        // Frames come out of the time repair a few records late; a damaged
        // timestamp is sent at its predecessor's time.
        let (ts_us, frame) = match ev {
            None => {
                at_end = true;
                match time.finish() {
                    Some((t, _, f)) => (t, f),
                    None => break,
                }
            }
            Some(TlogEvent::Record(r)) => {
                match time.push(r.timestamp_us, reader.last_frame().to_vec()) {
                    Some((t, _, f)) => (t, f),
                    None => continue,
                }
            }
            Some(TlogEvent::Skipped {
                offset,
                len,
                reason,
            }) => {
                stats.skipped_bytes += len;
                if progress {
                    eprintln!(
                        "warning: {}: skipped {}",
                        path.display(),
                        Skipped {
                            offset,
                            len,
                            reason
                        }
                    );
                }
                continue;
            }
        };
        let t0 = *first_us.get_or_insert(ts_us);
        // A timestamp before the first (a clock step back) is sent at once.
        let due_s = ts_us.saturating_sub(t0) as f64 * 1e-6 / rate;
        let due = crate::timing::after(start, crate::timing::secs(due_s));
        tokio::select! {
            _ = tokio::time::sleep_until(due) => {}
            _ = &mut ctrl_c => {
                stats.interrupted = true;
                break;
            }
        }
        while let Ok(chunk) = rx.try_recv() {
            if let endpoint::Peer::Udp(a) = chunk.peer
                && !peers.contains(&a)
            {
                peers.push(a);
            }
        }
        opened.sender.send(None, &peers, &frame).await;
        stats.frames += 1;
        if progress && last_report.elapsed() >= Duration::from_secs(1) {
            last_report = tokio::time::Instant::now();
            eprintln!(
                "replay: {} frames sent, log time {:.1} s",
                stats.frames,
                ts_us.saturating_sub(t0) as f64 * 1e-6
            );
        }
    }
    Ok(stats)
}
