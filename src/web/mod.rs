//! The operator's view in a browser: one page, its drawing JS and CSS
//! embedded in the binary (no CDN, no network), shown two ways:
//!
//! - live ([`serve`]): `run --web ADDR` / `demo --web ADDR` serve the page
//!   with the current [`Live`] state embedded, and push the state as
//!   server-sent events at [`EVENT_HZ`] (`/events`; `/state.json` is the
//!   same as one document);
//! - recorded ([`recorded`]): `mavdock view` and `demo` write one
//!   self-contained HTML file with the flight embedded as JSON, played back
//!   with a time slider by the same drawing code.
//!
//! The server runs on the caller's tokio runtime (axum over hyper).

pub mod recorded;

use std::convert::Infallible;
use std::net::SocketAddr;
use std::time::Duration;

use axum::Router;
use axum::http::header;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse};
use axum::routing::get;
use futures_util::stream::{self, Stream};

use crate::bridge::live::Live;

const PAGE: &str = include_str!("page.html");
const JS: &str = include_str!("view.js");
const CSS: &str = include_str!("view.css");

/// Server-sent events per second on `/events`.
pub const EVENT_HZ: f64 = 10.0;

/// The page with `data` (the JSON the drawing code reads) embedded.
pub fn page(title: &str, data: &serde_json::Value) -> String {
    // Inside a <script> element "</script" or "<!--" would end or change
    // it: in JSON "<" only occurs inside strings, where \u003c means "<".
    let json = data.to_string().replace('<', "\\u003c");
    PAGE.replace("/*MAVDOCK_CSS*/", CSS)
        .replace("/*MAVDOCK_JS*/", JS)
        .replace("__MAVDOCK_TITLE__", &html_escape(title))
        .replace("__MAVDOCK_DATA__", &json)
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The live page's data: the current plan and state.
fn live_data(live: &Live) -> serde_json::Value {
    let snap = live.snapshot();
    serde_json::json!({
        "mode": "live",
        "title": "mavdock live",
        "plan": snap.plan,
        "state": snap.state,
    })
}

/// Parses `--web`: `HOST:PORT`, or a bare port on loopback.
pub fn parse_addr(text: &str) -> Result<SocketAddr, String> {
    if let Ok(port) = text.parse::<u16>() {
        return Ok(SocketAddr::from(([127, 0, 0, 1], port)));
    }
    text.parse::<SocketAddr>().map_err(|e| {
        format!("--web {text}: {e} (give HOST:PORT such as 127.0.0.1:8080, or a port)")
    })
}

/// A running live-view server.
pub struct WebServer {
    pub addr: SocketAddr,
    task: tokio::task::JoinHandle<()>,
}

impl WebServer {
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }
}

impl Drop for WebServer {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// Serves the live view of `live` on `addr` until the returned server is
/// dropped.
pub async fn serve(addr: SocketAddr, live: Live) -> std::io::Result<WebServer> {
    let listener = tokio::net::TcpListener::bind(addr).await?;
    let addr = listener.local_addr()?;
    let app = Router::new()
        .route(
            "/",
            get({
                let live = live.clone();
                move || async move { Html(page("mavdock live", &live_data(&live))) }
            }),
        )
        .route(
            "/state.json",
            get({
                let live = live.clone();
                move || async move {
                    (
                        [(header::CONTENT_TYPE, "application/json")],
                        serde_json::to_string(&live.snapshot()).unwrap_or_default(),
                    )
                        .into_response()
                }
            }),
        )
        .route(
            "/events",
            get(move || {
                let live = live.clone();
                async move { Sse::new(events(live)).keep_alive(KeepAlive::default()) }
            }),
        );
    let task = tokio::spawn(async move {
        if let Err(e) = axum::serve(listener, app).await {
            tracing::warn!("live view server stopped: {e}");
        }
    });
    Ok(WebServer { addr, task })
}

/// The event stream: a `snapshot` (plan and state) first and whenever the
/// plan changes, else a `state`, every 1/[`EVENT_HZ`] s.
fn events(live: Live) -> impl Stream<Item = Result<Event, Infallible>> {
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / EVENT_HZ));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    stream::unfold(
        (live, tick, None::<u64>),
        |(live, mut tick, sent)| async move {
            tick.tick().await;
            let snap = live.snapshot();
            let event = if sent != Some(snap.plan_version) {
                Event::default()
                    .event("snapshot")
                    .data(serde_json::to_string(&snap).unwrap_or_default())
            } else {
                Event::default()
                    .event("state")
                    .data(serde_json::to_string(&snap.state).unwrap_or_default())
            };
            let version = snap.plan_version;
            Some((Ok(event), (live, tick, Some(version))))
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_json_cannot_close_the_script() {
        let html = page(
            "a <b>",
            &serde_json::json!({"mode": "recorded", "x": "</script><script>alert(1)</script>"}),
        );
        let start = html.find("id=\"mavdock-data\"").expect("data element");
        let body = &html[start..];
        let end = body.find("</script>").expect("end of data");
        assert!(body[..end].contains("\\u003c/script>"));
        assert!(html.contains("<title>a &lt;b&gt;</title>"));
        assert!(!html.contains("__MAVDOCK_DATA__") && !html.contains("/*MAVDOCK_JS*/"));
    }

    #[test]
    fn web_addresses() {
        assert_eq!(parse_addr("8080").unwrap().to_string(), "127.0.0.1:8080");
        assert_eq!(
            parse_addr("0.0.0.0:9000").unwrap().to_string(),
            "0.0.0.0:9000"
        );
        assert!(parse_addr("localhost").is_err());
    }
}
