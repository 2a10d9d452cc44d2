//! The operator's view in a real browser: headless Chromium (Debian's
//! `chromium`, installed by `.ci/run`) loads the live page of a running
//! `mavdock demo --web` and the HTML files `demo` and `mavdock view` write;
//! the drawn state is read back from the DOM (every vehicle present, its
//! status, the clock advancing) and screenshots are kept under
//! `target/tmp/browser-artefacts/`.
//!
//! Without Chromium the tests say so and pass, unless
//! `MAVDOCK_REQUIRE_CHROMIUM` is set (CI sets it): then they fail.

mod cli_common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use cli_common::{TempDir, mavdock};

/// The Chromium binary, or `None` (with the skip message printed) when
/// there is none and it is not required.
fn chromium() -> Option<PathBuf> {
    let names = ["chromium", "chromium-browser", "google-chrome"];
    let found = std::env::var_os("CHROMIUM").map(PathBuf::from).or_else(|| {
        let path = std::env::var_os("PATH")?;
        std::env::split_paths(&path)
            .flat_map(|d| names.iter().map(move |n| d.join(n)))
            .find(|p| p.is_file())
    });
    if found.is_none() {
        assert!(
            std::env::var_os("MAVDOCK_REQUIRE_CHROMIUM").is_none(),
            "MAVDOCK_REQUIRE_CHROMIUM is set but no chromium on PATH (apt-get install chromium)"
        );
        eprintln!("skipped: no chromium on PATH (apt-get install chromium; CI requires it)");
    }
    found
}

fn artefacts() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("browser-artefacts");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs headless Chromium on `url` with a fresh profile; `what` is
/// `--dump-dom` or `--screenshot=FILE`. Returns standard output.
fn chrome(bin: &Path, url: &str, what: &str) -> String {
    let profile = TempDir::new(&format!("chromium-{}", rand_suffix()));
    let out = Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-dev-shm-usage",
            "--window-size=1400,900",
            // Let the page run (and its event stream deliver) before the
            // DOM is taken. 1.5 s once ran out before the first event, at
            // the first launch of a CI run (an idle machine).
            "--timeout=4000",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(what)
        .arg(url)
        .stdin(Stdio::null())
        .output()
        .expect("run chromium");
    assert!(
        out.status.success(),
        "chromium failed on {url}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn rand_suffix() -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    format!("{}", N.fetch_add(1, Ordering::Relaxed))
}

/// What the page drew, read back from its DOM.
#[derive(Debug)]
struct Drawn {
    /// sysid → status, from the fleet table.
    table: BTreeMap<u32, String>,
    /// sysid → status, from the vehicle markers on the map.
    markers: BTreeMap<u32, String>,
    clock: Option<f64>,
    updates: u64,
    verdict: String,
}

fn attr_after<'a>(s: &'a str, name: &str) -> Option<&'a str> {
    let i = s.find(&format!("{name}=\""))? + name.len() + 2;
    let rest = &s[i..];
    Some(&rest[..rest.find('"')?])
}

fn drawn(dom: &str) -> Drawn {
    let pairs = |prefix: &str| -> BTreeMap<u32, String> {
        dom.match_indices(prefix)
            .filter_map(|(i, _)| {
                let tag = &dom[i..i + dom[i..].find('>')?];
                Some((
                    attr_after(tag, "data-sysid")?.parse().ok()?,
                    attr_after(tag, "data-status")?.to_string(),
                ))
            })
            .collect()
    };
    let clock = dom
        .find("id=\"clock\"")
        .and_then(|i| {
            let tag = &dom[i..i + dom[i..].find('>')?];
            attr_after(tag, "data-t")
        })
        .and_then(|t| t.parse().ok());
    let updates = dom
        .find("<body")
        .and_then(|i| attr_after(&dom[i..i + dom[i..].find('>')?], "data-updates"))
        .and_then(|u| u.parse().ok())
        .unwrap_or(0);
    let verdict = dom
        .find("id=\"verdict\"")
        .and_then(|i| {
            let rest = &dom[i..];
            let a = rest.find('>')? + 1;
            Some(rest[a..a + rest[a..].find('<')?].to_string())
        })
        .unwrap_or_default();
    Drawn {
        table: pairs("<tr data-sysid="),
        markers: pairs("<g class=\"vehicle\""),
        clock,
        updates,
        verdict,
    }
}

/// GET `path` from `addr` (HTTP/1.1, no client crate); the body.
fn http_get(addr: &str, path: &str) -> std::io::Result<String> {
    let mut s = TcpStream::connect(addr)?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )?;
    let mut buf = String::new();
    s.read_to_string(&mut buf)?;
    Ok(buf
        .split_once("\r\n\r\n")
        .map(|x| x.1.to_string())
        .unwrap_or_default())
}

const SYSIDS: std::ops::RangeInclusive<u32> = 1..=16;
const FLIGHT_STATUSES: [&str; 6] = ["starting", "flying", "landing", "held", "docked", "lost"];

struct Demo {
    child: Child,
    addr: String,
}

impl Drop for Demo {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `mavdock demo --web 127.0.0.1:0` on the default fleet; waits for its
/// "live view: URL" line.
///
/// The view is under test here, not the tracking: the vehicles are held
/// only past 0.45 cells, so that the flight lasts its whole plan (with the
/// default bound ε the whole fleet has been held within 0.3 steps, which
/// leaves no flight to look at).
fn start_demo(out: &Path, speedup: &str) -> Demo {
    let scenario = out.join("lenient.toml");
    std::fs::write(&scenario, "[mission]\nhold_error_cells = 0.45\n").unwrap();
    let mut child = mavdock()
        .args(["demo", "--quiet", "--web", "127.0.0.1:0"])
        .args(["--speedup", speedup, "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start demo");
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(url) = line.strip_prefix("live view: ") {
                let _ = tx.send(url.to_string());
            }
        }
    });
    let url = rx
        .recv_timeout(Duration::from_secs(60))
        .expect("demo printed its live view address");
    let addr = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string();
    Demo { child, addr }
}

#[test]
fn live_page_during_a_demo_and_the_written_html() {
    let Some(bin) = chromium() else { return };
    let dir = TempDir::new("demo");
    let shots = artefacts();
    let mut demo = start_demo(dir.path(), "2");
    let url = format!("http://{}/", demo.addr);
    // Chromium's first launch on a machine builds its caches: not while a
    // timed page is open.
    chrome(&bin, "about:blank", "--dump-dom");

    // Wait for the flight (plan time 0 passed on some vehicle).
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let s: serde_json::Value = http_get(&demo.addr, "/state.json")
            .ok()
            .and_then(|b| serde_json::from_str(&b).ok())
            .unwrap_or_default();
        if s["state"]["phase"] == "flying"
            && s["state"]["t_steps"].as_f64().is_some_and(|t| t > 0.0)
        {
            break;
        }
        assert!(Instant::now() < deadline, "no flight within 120 s: {s}");
        std::thread::sleep(Duration::from_millis(50));
    }
    let first = drawn(&chrome(&bin, &url, "--dump-dom"));
    let second = drawn(&chrome(&bin, &url, "--dump-dom"));
    let shot = shots.join("live.png");
    chrome(&bin, &url, &format!("--screenshot={}", shot.display()));
    for d in [&first, &second] {
        let ids: Vec<u32> = d.table.keys().copied().collect();
        assert_eq!(ids, SYSIDS.collect::<Vec<_>>(), "{d:?}");
        assert_eq!(d.markers.keys().count(), SYSIDS.count(), "{d:?}");
        for (id, st) in &d.table {
            assert!(FLIGHT_STATUSES.contains(&st.as_str()), "vehicle {id}: {st}");
            assert_eq!(d.markers.get(id), Some(st), "map and table agree on {id}");
        }
        // The page was drawn from the event stream, not only the state
        // embedded at load.
        assert!(d.updates >= 1, "{d:?}");
    }
    let (t1, t2) = (first.clock.expect("clock"), second.clock.expect("clock"));
    assert!(t2 > t1, "the clock advanced: {t1} then {t2}");
    assert!(std::fs::metadata(&shot).unwrap().len() > 10_000);

    // The demo ends and writes flight.html next to its report.
    let status = demo.child.wait().unwrap();
    assert!(status.code().is_some(), "demo ended: {status:?}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let final_status: BTreeMap<u32, String> = report["vehicles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| {
            (
                v["sysid"].as_u64().unwrap() as u32,
                v["status"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let html = dir.join("flight.html");
    let file_url = |p: &Path, frag: &str| format!("file://{}{frag}", p.display());
    let end = drawn(&chrome(&bin, &file_url(&html, "#t=end"), "--dump-dom"));
    assert_eq!(end.table, final_status, "flight.html at its end");
    assert_eq!(end.markers, final_status);
    assert!(end.verdict.contains("docked"), "{end:?}");
    let start = drawn(&chrome(&bin, &file_url(&html, "#t=0"), "--dump-dom"));
    assert_eq!(start.clock, Some(0.0));
    assert_eq!(start.table.len(), final_status.len());
    assert!(end.clock.unwrap() > 0.0);
    chrome(
        &bin,
        &file_url(&html, "#t=end"),
        &format!("--screenshot={}", shots.join("flight-end.png").display()),
    );

    // `mavdock view` from the report and the tlog draws the same fleet.
    let view = dir.join("view.html");
    let o = mavdock()
        .arg("view")
        .arg(dir.join("report.json"))
        .arg("--tlog")
        .arg(dir.join("flight.tlog"))
        .arg("--out")
        .arg(&view)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", cli_common::text(&o));
    let v = drawn(&chrome(&bin, &file_url(&view, "#t=end"), "--dump-dom"));
    assert_eq!(v.table, final_status, "view of the tlog at its end");
    // A marker needs a position: every vehicle has its track from the tlog.
    assert_eq!(v.markers, final_status);
    chrome(
        &bin,
        &file_url(&view, "#t=0.5"),
        &format!("--screenshot={}", shots.join("view-tlog.png").display()),
    );
    eprintln!("screenshots in {}", shots.display());
}
