//! The real-ArduCopter harness shared by `tests/ardupilot.rs` and
//! `examples/tracking.rs`: finding the binary, booting one instance per
//! configured vehicle at its cell centre, and flying `run` against them.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use mavdock::bridge::{RunOptions, RunOutcome, run};
use mavdock::config::{Config, Level0Mode};
use mavdock::geo::{Enu, Geo, LocalFrame};
use mavdock::link::Hub;

/// Simulation speed-up: 10x is what four instances sustain on two cores.
pub const SPEEDUP: f64 = 10.0;

pub fn arducopter() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("ARDUCOPTER") {
        return Some(PathBuf::from(p));
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // A clone has ../shared beside it; a worktree under /work/wt/NAME one more up.
    [
        "../shared/ardupilot/arducopter",
        "../../shared/ardupilot/arducopter",
    ]
    .iter()
    .map(|p| root.join(p))
    .find(|p| p.exists())
}

/// The binary, or None after saying why the test does not run.
pub fn binary_or_skip() -> Option<PathBuf> {
    match arducopter() {
        Some(p) => Some(p),
        None if std::env::var_os("MAVDOCK_REQUIRE_ARDUCOPTER").is_some() => panic!(
            "MAVDOCK_REQUIRE_ARDUCOPTER is set but no ArduCopter SITL binary was found \
             (../shared/ardupilot/arducopter or $ARDUCOPTER)"
        ),
        None => {
            eprintln!(
                "skipped: no ArduCopter SITL binary. Build one (ArduPilot: ./waf configure \
                 --board sitl && ./waf copter) and run with ARDUCOPTER=/path/to/arducopter"
            );
            None
        }
    }
}

pub fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static FLIGHT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    FLIGHT.lock().unwrap_or_else(|e| e.into_inner())
}

/// Running ArduCopter processes; killed on drop.
pub struct Copters {
    pub children: Vec<Child>,
    pub dir: PathBuf,
}

impl Drop for Copters {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Starts one ArduCopter per configured vehicle at its cell centre, sending
/// to `gcs_port` on 127.0.0.1, with `extra_params` (NAME value lines) laid
/// over the binary's own defaults file. `instance0` offsets the instances'
/// own ports (-I) so that flights one after another never share them.
pub fn start_copters(
    bin: &Path,
    cfg: &Config,
    gcs_port: u16,
    instance0: u32,
    extra_params: &str,
) -> Copters {
    let dir = std::env::temp_dir().join(format!(
        "mavdock-ardupilot-{}-{instance0}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let defaults = bin.with_file_name("copter.parm");
    let extra = dir.join("extra.parm");
    std::fs::write(&extra, extra_params).unwrap();
    let frame = LocalFrame::new(cfg.terminal.geo()).unwrap();
    let fleet = cfg.fleet().unwrap();
    let mut children = Vec::new();
    for (i, v) in fleet.iter().enumerate() {
        let [e, n] = v.cell.centre();
        let home: Geo = frame.to_geo(Enu {
            east_m: e * cfg.grid.cell_m,
            north_m: n * cfg.grid.cell_m,
            up_m: 0.0,
        });
        let wd = dir.join(format!("v{}", v.sysid));
        std::fs::create_dir_all(&wd).unwrap();
        let log = std::fs::File::create(wd.join("out.log")).unwrap();
        let child = Command::new(bin)
            .current_dir(&wd)
            .args(["--model", "+", "--speedup", &SPEEDUP.to_string()])
            .arg(format!("-I{}", instance0 + i as u32))
            .args(["--sysid", &v.sysid.to_string(), "-w"])
            .arg("--home")
            .arg(format!(
                "{:.7},{:.7},{},0",
                home.lat_deg, home.lon_deg, cfg.terminal.alt_m
            ))
            .arg("--defaults")
            .arg(format!("{},{}", defaults.display(), extra.display()))
            .arg("--serial0")
            .arg(format!("udpclient:127.0.0.1:{gcs_port}"))
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .expect("ArduCopter starts");
        children.push(child);
    }
    Copters { children, dir }
}

/// The recordings' geometry (../shared/data/ardupilot): 20 m cells around
/// their terminal, ε = 0.1 and ρ = 0.2 cells, ArduCopter's default limits;
/// `step_s`, the Level 0 `mode` ("setpoints" or "mission"), `extra` TOML
/// lines and the vehicles' (sysid, cell).
pub fn fleet_config(step_s: f64, mode: &str, extra: &str, vehicles: &[(u8, [i32; 2])]) -> Config {
    let mut text = format!(
        r#"
[terminal]
lat_deg = 47.397742
lon_deg = 8.545594
alt_m = 488.0
[grid]
cell_m = 20.0
step_s = {step_s}
[safety]
epsilon_cells = 0.1
rho_cells = 0.2
[limits]
max_speed_mps = 10.0
max_accel_mps2 = 2.5
[link]
endpoints = ["udpin:127.0.0.1:0"]
[mission]
wait_fleet_s = 60
{extra}
[level0]
mode = "{mode}"
"#
    );
    for (sysid, [x, y]) in vehicles {
        text += &format!("[[vehicle]]\nsysid = {sysid}\ncell = [{x}, {y}]\n");
    }
    Config::from_toml(&text, "ardupilot fleet").expect("valid config")
}

/// Four copters, as in the recordings: 8 s steps, levels 2 to 4.
pub fn config(mode: Level0Mode) -> Config {
    let mode = match mode {
        Level0Mode::Setpoints => "setpoints",
        Level0Mode::Mission => "mission",
    };
    fleet_config(
        8.0,
        mode,
        "",
        &[(1, [2, 0]), (2, [0, -3]), (3, [-1, 2]), (4, [3, 1])],
    )
}

/// Boots the fleet fresh and flies `run` against it.
pub fn fly(bin: &Path, cfg: &Config, instance0: u32, extra_params: &str) -> RunOutcome {
    let _one = one_at_a_time();
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let hub = Hub::open(cfg.link.clone()).await.unwrap();
        let port = hub.local_addr(0).unwrap().port();
        let mut copters = start_copters(bin, cfg, port, instance0, extra_params);
        // Once, 2 of 6 started together were gone with nothing in their logs.
        tokio::time::sleep(Duration::from_millis(300)).await;
        for (i, c) in copters.children.iter_mut().enumerate() {
            assert!(
                c.try_wait().unwrap().is_none(),
                "ArduCopter instance {i} exited at start (see {})",
                copters.dir.display()
            );
        }
        // The extra parameters really are in force (the --defaults list).
        for line in extra_params.lines() {
            let Some((name, value)) = line.split_once(' ') else {
                continue;
            };
            let sysid = cfg.mavlink_sysids("fly").unwrap()[0];
            hub.wait_for_vehicle(sysid, Duration::from_secs(30))
                .await
                .unwrap();
            let got = hub.read_params(sysid, &[name]).await.unwrap();
            assert_eq!(
                got[0].1,
                Some(value.trim().parse::<f32>().unwrap()),
                "{name} on vehicle {sysid}"
            );
        }
        let began = std::time::Instant::now();
        let out = tokio::time::timeout(
            Duration::from_secs(240),
            run(cfg, &hub, &RunOptions::default()),
        )
        .await
        .expect("the run ends within 240 s")
        .expect("the run completes");
        eprintln!(
            "flight took {:.1} s wall\n{}",
            began.elapsed().as_secs_f64(),
            out.report.table()
        );
        out
    })
}
