//! End to end from where the vehicles really are (issue 16): the default
//! fleet landed off its cell centres (`demo --scatter`), and two vehicles
//! landed in one cell closer than ρ, flown in setpoint mode in the SITL
//! from their true positions. Every vehicle docks at its planned step, P0
//! holds, nobody is held, and a vehicle that settles is seen, by ground
//! truth, to start where it landed and to be on its cell centre at plan
//! time 0.

mod e2e_common;

use e2e_common::{fly, opts, t0_s_of};
use mavdock::bridge::demo::{DemoOptions, DemoRun};
use mavdock::bridge::monitor::Status;
use mavdock::config::{Config, Position};
use mavdock::hierarchy::grid::Cell;

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The SITL's true position of `sysid` at plan time `t_steps`, cells.
fn true_at(cfg: &Config, d: &DemoRun, sysid: u8, t_steps: f64) -> [f64; 2] {
    let t0_s = t0_s_of(d, sysid);
    let t_s = t0_s + t_steps * cfg.grid.step_s;
    let r = d
        .truth
        .iter()
        .filter(|r| r.sysid == sysid)
        .min_by(|a, b| (a.time_s - t_s).abs().total_cmp(&(b.time_s - t_s).abs()))
        .expect("truth");
    assert!((r.time_s - t_s).abs() < 0.05, "truth near {t_s} s");
    [
        r.pos_enu_m[0] / cfg.grid.cell_m,
        r.pos_enu_m[1] / cfg.grid.cell_m,
    ]
}

/// The flights' speed-up: 5x keeps a loaded 2-core machine from starving
/// the 10 Hz setpoint streams (at 10x under load the whole fleet lagged
/// past ε at once).
fn slow() -> DemoOptions {
    DemoOptions {
        speedup: 5.0,
        ..opts()
    }
}

/// Flies `cfg` and checks the whole flight; returns the vehicles that
/// settled (spline starting before plan time 0 away from its time-0 point).
fn fly_and_check(cfg: &Config, o: DemoOptions, what: &str) -> (DemoRun, Vec<u8>) {
    let d = fly(cfg, o);
    let flight = d.outcome.flight.as_ref().expect("flown");
    let events: Vec<_> = flight
        .vehicles
        .iter()
        .filter(|v| !v.events.is_empty())
        .map(|v| (v.sysid, &v.events))
        .collect();
    let table = format!("{}\n{events:?}", d.outcome.report.table());
    assert_eq!(d.outcome.code, 0, "{what}:\n{table}");
    assert!(flight.p0.ok(), "{what}: {:?}", flight.p0.violations);
    for v in &flight.vehicles {
        assert_eq!(
            v.status,
            Status::Docked,
            "{what}: vehicle {}\n{table}",
            v.sysid
        );
        assert_eq!(
            v.holds, 0,
            "{what}: vehicle {} held: {:?}",
            v.sysid, v.events
        );
    }
    e2e_common::assert_docked_on_plan(cfg, &d);
    let eps = cfg.safety.epsilon_cells;
    let (_, fleet) = d.outcome.level1.as_ref().expect("planned");
    let mut settled = Vec::new();
    for (path, sol) in d.outcome.plan.paths.iter().zip(&fleet.solutions) {
        let (sysid, s) = (path.sysid as u8, &sol.spline);
        // Every vehicle starts, in the SITL's truth, where the plan says it
        // is (its landing point, after the take-off), settle phase or not.
        let start = s.start_time();
        let p = true_at(cfg, &d, sysid, start);
        assert!(
            dist(p, s.position(start)) < eps,
            "{what}: vehicle {sysid} at plan time {start}: true {p:?}, planned {:?}",
            s.position(start)
        );
        let at0 = s.position(0.0);
        if start < 0.0 && dist(s.position(start), at0) > 0.05 {
            settled.push(sysid);
            // The settle phase is flown: at plan time 0 it is at the start
            // point of its docking plan, not still where it landed.
            let q = true_at(cfg, &d, sysid, 0.0);
            assert!(
                dist(q, at0) < eps && dist(q, p) > 0.05,
                "{what}: vehicle {sysid} at plan time 0: true {q:?}, planned {at0:?}, landed {p:?}"
            );
            // ... and judged: the monitor's track covers it.
            let track = &flight
                .vehicles
                .iter()
                .find(|v| v.sysid == sysid)
                .unwrap()
                .track;
            let in_settle = track
                .points
                .iter()
                .filter(|q| q.t_steps >= start && q.t_steps < 0.0)
                .count();
            assert!(
                f64::from(in_settle as u32) >= 0.5 * -start * cfg.grid.step_s * 4.0,
                "{what}: vehicle {sysid}: {in_settle} monitored samples in the settle phase"
            );
        }
    }
    (d, settled)
}

#[test]
fn the_default_fleet_scattered_a_quarter_cell_docks_on_plan_from_its_offsets() {
    let cfg = Config::load(None, None).unwrap();
    let (d, settled) = fly_and_check(
        &cfg,
        DemoOptions {
            scatter_cells: 0.25,
            seed: 1,
            ..slow()
        },
        "scatter 0.25 seed 1",
    );
    // Planned from the offsets themselves: nobody needs to settle, and the
    // docking plans start off-centre.
    assert!(settled.is_empty(), "{settled:?}");
    let (_, fleet) = d.outcome.level1.as_ref().unwrap();
    let off = d
        .outcome
        .plan
        .paths
        .iter()
        .zip(&fleet.solutions)
        .filter(|(p, s)| dist(s.spline.position(0.0), p.start.centre()) > 0.1)
        .count();
    assert!(
        off >= 4,
        "{off} vehicles start more than 0.1 cells off-centre"
    );
}

#[test]
fn a_vehicle_past_both_discs_settles_to_its_centre_and_the_fleet_docks() {
    // Seed 9 at 0.45 cells lands vehicle 11 at (-0.42, -0.45) from the
    // centre of (4, 1), past the discs of its row and column: it settles.
    let cfg = Config::load(None, None).unwrap();
    let (_, settled) = fly_and_check(
        &cfg,
        DemoOptions {
            scatter_cells: 0.45,
            seed: 9,
            ..slow()
        },
        "scatter 0.45 seed 9",
    );
    assert_eq!(settled, vec![11]);
}

#[test]
fn two_vehicles_landed_in_one_cell_closer_than_rho_are_separated_and_dock() {
    // Vehicle 16 landed 1.6 m from vehicle 4, in its cell (2, 1): a hazard
    // (rho = 2 m). Vehicle 4 keeps the cell, 16 settles into (2, 0).
    let mut cfg = Config::load(None, None).unwrap();
    let v16 = cfg.vehicles.iter_mut().find(|v| v.sysid == 16).unwrap();
    v16.cell = None;
    v16.enu_m = Some([21.5, 10.5]);
    assert!(matches!(v16.position(), Some(Position::EnuM(_))));
    let (d, settled) = fly_and_check(&cfg, slow(), "crowded");
    assert!(settled.contains(&16), "{settled:?}");
    let p16 = d.outcome.plan.paths.iter().find(|p| p.sysid == 16).unwrap();
    assert_eq!(p16.start, Cell::new(2, 0));
    // The pair started closer than rho (the hazard), by ground truth; P0
    // (checked above) held it to no closer than that, less 2 eps.
    let (_, fleet) = d.outcome.level1.as_ref().unwrap();
    let start = fleet.solutions[0].spline.start_time();
    assert!(start < 0.0);
    let d0 = dist(true_at(&cfg, &d, 4, start), true_at(&cfg, &d, 16, start));
    assert!(d0 < cfg.safety.rho_cells, "{d0} cells apart at the start");
}
