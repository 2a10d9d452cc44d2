//! The live view's server without a browser: the page is self-contained
//! (nothing fetched from elsewhere), `/state.json` is the live state, and
//! `/events` pushes it as server-sent events at 10 Hz (≥ 5 Hz required),
//! with a new `snapshot` whenever the plan changes.

use std::time::Duration;

use mavdock::bridge::live::Live;
use mavdock::config::Config;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

async fn get(addr: std::net::SocketAddr, path: &str) -> String {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(
        format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").as_bytes(),
    )
    .await
    .unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    String::from_utf8(buf).unwrap()
}

/// Reads the event stream for `for_s` seconds: (event name, data) pairs.
async fn events(addr: std::net::SocketAddr, for_s: f64) -> Vec<(String, String)> {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(format!("GET /events HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
        .await
        .unwrap();
    let mut buf = Vec::new();
    let end = tokio::time::Instant::now() + Duration::from_secs_f64(for_s);
    let mut chunk = [0u8; 65536];
    while let Ok(Ok(n)) = tokio::time::timeout_at(end, s.read(&mut chunk)).await {
        if n == 0 {
            break;
        }
        buf.extend_from_slice(&chunk[..n]);
    }
    let text = String::from_utf8_lossy(&buf).into_owned();
    // The body is chunked: events are "event: NAME\ndata: JSON\n\n"; data
    // lines hold one JSON document each and never contain a newline.
    let mut out = Vec::new();
    let mut name = None;
    for line in text.lines() {
        if let Some(n) = line.strip_prefix("event: ") {
            name = Some(n.to_string());
        } else if let Some(d) = line.strip_prefix("data: ")
            && let Some(n) = name.take()
        {
            out.push((n, d.to_string()));
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn page_state_and_events() {
    let cfg = Config::load(None, None).unwrap();
    let live = Live::new();
    live.config(&cfg);
    live.phase("waiting for the fleet", None);
    live.position(5, [3.0, 1.0], 20.0);
    let server = mavdock::web::serve("127.0.0.1:0".parse().unwrap(), live.clone())
        .await
        .unwrap();
    assert!(server.addr.ip().is_loopback());

    let page = get(server.addr, "/").await;
    assert!(page.starts_with("HTTP/1.1 200"), "{page}");
    assert!(page.contains("id=\"mavdock-data\""));
    assert!(page.contains("\"mode\":\"live\""));
    assert!(page.contains("new EventSource('events')"));
    // Offline: no script, style or image from anywhere else.
    for attr in [
        "src=\"http",
        "href=\"http",
        "src='http",
        "@import",
        "url(http",
    ] {
        assert!(!page.contains(attr), "page refers to {attr}");
    }

    let state = get(server.addr, "/state.json").await;
    let body = state.split_once("\r\n\r\n").unwrap().1;
    let v: serde_json::Value = serde_json::from_str(body).unwrap();
    assert_eq!(v["state"]["phase"], "waiting for the fleet");
    assert_eq!(v["state"]["vehicles"][0]["sysid"], 5);
    assert_eq!(v["plan"]["epsilon_cells"], cfg.safety.epsilon_cells);

    // While the stream is read, vehicle 5 moves and the plan changes once.
    let mover = {
        let live = live.clone();
        let cfg = cfg.clone();
        tokio::spawn(async move {
            for k in 0..20 {
                live.position(5, [3.0 - 0.05 * f64::from(k), 1.0], 20.0);
                if k == 10 {
                    live.config(&cfg);
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        })
    };
    let evs = events(server.addr, 1.5).await;
    mover.await.unwrap();
    // 10 Hz for 1.5 s is 15 events; at least 5 Hz.
    assert!(evs.len() >= 8, "{} events in 1.5 s", evs.len());
    assert_eq!(evs[0].0, "snapshot", "the first event carries the plan");
    let snapshots = evs.iter().filter(|e| e.0 == "snapshot").count();
    assert_eq!(snapshots, 2, "one at the start, one for the plan change");
    let xs: Vec<f64> = evs
        .iter()
        .map(|(name, d)| {
            let v: serde_json::Value = serde_json::from_str(d).unwrap();
            let st = if name == "snapshot" { &v["state"] } else { &v };
            st["vehicles"][0]["pos"][0].as_f64().unwrap()
        })
        .collect();
    assert!(
        xs.windows(2).all(|w| w[1] <= w[0]) && xs.last() < xs.first(),
        "the position moves west in the stream: {xs:?}"
    );
}
