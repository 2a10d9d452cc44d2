//! Tracking error against speed on the real ArduCopter SITL, setpoint mode
//! against mission mode: one copter, booted fresh, flown by `run` from cell
//! (4, 0) of a 20 m grid to the terminal with steps of 12, 8, 6 and 4 s
//! (planned peak speeds about 2.2 to 6.6 m/s; WP_ACC raised to 6 m/s²).
//!
//!     cargo run --release --example tracking            # needs ../shared/ardupilot or $ARDUCOPTER
//!     MODES=setpoints STEPS=8,6 LEAD_S=0.1 cargo run --release --example tracking
//!     RAMP_S=0.8 cargo run --release --example tracking   # [spline] ramp_s
//!     TRACK_CSV=/tmp cargo run --release --example tracking  # each track as CSV
//!
//! Prints one line per flight: mode, step, the plan's peak speed, the max
//! tracking error (m) and how the flight ended, then where the error was
//! (the first step, the steps between, the last step, after the end) and
//! the plan's acceleration at its start and end and its largest jerk. The prototype's baseline
//! (a GUIDED stream along a smooth path, ../shared/data/ardupilot/README.md):
//! 0.25–0.30 m at 3.75 m/s and 1.8 m at 7.5 m/s with position, velocity and
//! acceleration; 13.5 m at 7.5 m/s with position alone.

#[path = "../tests/ardupilot_common/mod.rs"]
mod ardupilot_common;

use mavdock::config::Config;

fn config(mode: &str, step_s: f64) -> Config {
    let lead: f64 = std::env::var("LEAD_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    // WP_ACC is raised to 6 m/s² on the vehicle (below): so are the limits.
    // In mission mode the vehicle flies on past ε to show its lag, held
    // only near a cell border.
    let mut cfg =
        ardupilot_common::fleet_config(step_s, mode, "hold_error_cells = 0.45", &[(1, [4, 0])]);
    cfg.limits.max_accel_mps2 = 6.0;
    cfg.level0.lead_s = lead;
    cfg.spline.ramp_s = std::env::var("RAMP_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(cfg.spline.ramp_s);
    cfg
}

fn main() {
    let Some(bin) = ardupilot_common::arducopter() else {
        eprintln!("no ArduCopter SITL binary: set ARDUCOPTER=/path/to/arducopter");
        std::process::exit(2);
    };
    println!(
        "{:>9} {:>6} {:>10} {:>12} {:>8}",
        "mode", "step_s", "peak m/s", "max err m", "status"
    );
    let mut instance = 0;
    let modes: Vec<String> = std::env::var("MODES")
        .map(|m| m.split(',').map(str::to_string).collect())
        .unwrap_or_else(|_| vec!["setpoints".into(), "mission".into()]);
    let steps: Vec<f64> = std::env::var("STEPS")
        .ok()
        .map(|m| m.split(',').filter_map(|v| v.parse().ok()).collect())
        .unwrap_or_else(|| vec![12.0, 8.0, 6.0, 4.0]);
    for mode in &modes {
        for &step_s in &steps {
            let cfg = config(mode, step_s);
            // WP_ACC (default 2.5 m/s²) caps the plans; raised so that the
            // short steps can be flown at all.
            let out = ardupilot_common::fly(&bin, &cfg, instance, "WP_ACC 6\n");
            instance += 1;
            let peak = out
                .level1
                .as_ref()
                .map(|(_, f)| f.solutions[0].spline.max_speed().1 * cfg.grid.cell_m / step_s)
                .unwrap_or(f64::NAN);
            let (err, status) = out
                .flight
                .as_ref()
                .map(|f| {
                    let v = &f.vehicles[0];
                    (
                        v.max_tracking_error_cells * cfg.grid.cell_m,
                        format!("{:?}", v.status).to_lowercase(),
                    )
                })
                .unwrap_or((f64::NAN, "not flown".into()));
            // Where the worst error was: plan time (steps) and error (m).
            let worst = out
                .level1
                .as_ref()
                .zip(out.flight.as_ref())
                .map(|((_, f), fl)| {
                    let sp = &f.solutions[0].spline;
                    fl.vehicles[0]
                        .track
                        .points
                        .iter()
                        .filter(|p| p.t_steps >= 0.0 && p.t_steps <= sp.end_time())
                        .map(|p| {
                            let q = sp.position(p.t_steps);
                            let e = (p.pos_cells[0] - q[0]).hypot(p.pos_cells[1] - q[1]);
                            (p.t_steps, e * cfg.grid.cell_m)
                        })
                        .fold((0.0, 0.0), |a, b| if b.1 > a.1 { b } else { a })
                })
                .unwrap_or((f64::NAN, f64::NAN));
            println!(
                "{mode:>9} {step_s:>6} {peak:>10.2} {err:>12.2} {status:>8}   worst at t = {:.2} steps ({:.2} m)",
                worst.0, worst.1
            );
            if let Some(((_, f), fl)) = out.level1.as_ref().zip(out.flight.as_ref()) {
                let sp = &f.solutions[0].spline;
                let (m, s) = (cfg.grid.cell_m, step_s);
                let end = sp.end_time();
                // Max error (m) in plan-time windows [lo, hi).
                let window = |lo: f64, hi: f64| {
                    fl.vehicles[0]
                        .track
                        .points
                        .iter()
                        .filter(|p| p.t_steps >= lo && p.t_steps < hi)
                        .map(|p| {
                            let q = sp.position(p.t_steps.min(end));
                            (p.pos_cells[0] - q[0]).hypot(p.pos_cells[1] - q[1]) * m
                        })
                        .fold(0.0, f64::max)
                };
                let norm = |a: [f64; 2]| a[0].hypot(a[1]) * m / (s * s);
                let jerk = sp
                    .pieces
                    .iter()
                    .map(|pc| {
                        let (cx, cy) = (pc.coeffs(0), pc.coeffs(1));
                        6.0 * cx[3].hypot(cy[3]) * m / (s * s * s)
                    })
                    .fold(0.0, f64::max);
                if let Ok(dir) = std::env::var("TRACK_CSV") {
                    // t (steps), plan and flown position (m), error (m), and
                    // the error along the plan's velocity (+: ahead).
                    let mut csv = String::from("t_steps,plan_e_m,plan_n_m,e_m,n_m,err_m,along_m\n");
                    for p in &fl.vehicles[0].track.points {
                        let st = sp.state(p.t_steps.clamp(sp.start_time(), end));
                        let d = [
                            (p.pos_cells[0] - st.p[0]) * m,
                            (p.pos_cells[1] - st.p[1]) * m,
                        ];
                        let speed = st.v[0].hypot(st.v[1]);
                        let along = if speed > 1e-9 {
                            (d[0] * st.v[0] + d[1] * st.v[1]) / speed
                        } else {
                            0.0
                        };
                        csv += &format!(
                            "{:.4},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3}\n",
                            p.t_steps,
                            st.p[0] * m,
                            st.p[1] * m,
                            p.pos_cells[0] * m,
                            p.pos_cells[1] * m,
                            d[0].hypot(d[1]),
                            along
                        );
                    }
                    let path = format!("{dir}/{mode}_{step_s}.csv");
                    std::fs::write(&path, csv).expect("TRACK_CSV is a writable directory");
                }
                println!(
                    "{:>9} error by phase (m): first step {:.2}, between {:.2}, last step {:.2}, after the end {:.2}; \
                     plan: accel at start {:.2} m/s², at end {:.2} m/s², max jerk {:.2} m/s³",
                    "",
                    window(0.0, 1.0),
                    window(1.0, end - 1.0),
                    window(end - 1.0, end),
                    window(end, f64::INFINITY),
                    norm(sp.state(0.0_f64.max(sp.start_time())).a),
                    norm(sp.state(end).a),
                    jerk
                );
            }
        }
    }
}
