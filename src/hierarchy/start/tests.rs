use super::*;
use crate::hierarchy::spline::EndCondition;
use rand::{RngExt, SeedableRng};

/// The default config's fleet (config/default.toml), cells by sysid.
const DEFAULT_CELLS: [(u32, i32, i32); 16] = [
    (1, 1, 0),
    (2, 1, 1),
    (3, -2, 0),
    (4, 2, 1),
    (5, 1, 2),
    (6, -1, -2),
    (7, 0, 4),
    (8, 3, 1),
    (9, -2, -2),
    (10, 1, -3),
    (11, 4, 1),
    (12, -1, 4),
    (13, -3, -2),
    (14, 2, -4),
    (15, -5, 1),
    (16, 3, 3),
];

/// The default config's parameters (10 m cells, 4 s steps, eps 0.1,
/// rho 0.2, 15 m/s, 4 m/s²).
fn params(policy: Policy) -> StartParams {
    StartParams {
        policy,
        level1: Params {
            tau: 100.0,
            epsilon: 0.1,
            end: EndCondition::Dock,
            ramp_steps: 0.0,
        },
        rho_cells: 0.2,
        limits: Limits::default(),
        cell_m: 10.0,
        step_s: 4.0,
    }
}

fn scattered(seed: u64, spread: f64, speed: f64) -> Vec<Measured> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    DEFAULT_CELLS
        .iter()
        .map(|&(sysid, x, y)| {
            let pos = [
                f64::from(x) + rng.random_range(-spread..=spread),
                f64::from(y) + rng.random_range(-spread..=spread),
            ];
            let (s, a) = (
                speed * rng.random_range(0.0..=1.0f64),
                rng.random_range(0.0..std::f64::consts::TAU),
            );
            Measured {
                sysid,
                pos_cells: pos,
                vel_cells_per_step: [s * a.cos(), s * a.sin()],
            }
        })
        .collect()
}

/// The whole plan is certified: P1 of the docking part, and with a settle
/// phase the settle predicate too; within the limits.
fn assert_certified(sp: &StartPlan, what: &str) {
    assert!(
        sp.plan.unplanned.is_empty(),
        "{what}: {:?}",
        sp.plan.blocked
    );
    assert!(sp.capability.is_none(), "{what}: {:?}", sp.capability);
    let (problems, fleet) = sp.level1.as_ref().expect("planned");
    assert!(fleet.p1.holds(), "{what}: {:?}", fleet.p1.violations);
    let sysids: Vec<u32> = sp.plan.paths.iter().map(|p| p.sysid).collect();
    let waypoints: Vec<&[[f64; 2]]> = problems.iter().map(|q| q.waypoints.as_slice()).collect();
    let splines: Vec<&Spline> = fleet.solutions.iter().map(|s| &s.spline).collect();
    // The demands carried in the plan are the final splines' (settle phase
    // included), bit for bit, beside the right sysids.
    let demands: Vec<Demand> = sysids
        .iter()
        .zip(&splines)
        .map(|(&id, s)| Demand::of(id, s, 10.0, 4.0))
        .collect();
    assert_eq!(sp.demands, demands, "{what}");
    let regions: Vec<[Cell; 2]> = sysids
        .iter()
        .map(|&s| sp.start(s).unwrap().region)
        .collect();
    if sp.settle_steps > 0 {
        let r = p1_settled(&sysids, &waypoints, &splines, &regions, 0.1, 0.2);
        assert!(r.holds(), "{what}: {:?}", r.violations);
        for (s, id) in splines.iter().zip(&sysids) {
            assert_eq!(s.start_time(), -f64::from(sp.settle_steps), "vehicle {id}");
            let m = sp.start(*id).unwrap().measured;
            let p = s.position(s.start_time());
            assert!(
                dist(p, m.pos_cells) < 1e-9,
                "{what}: vehicle {id} starts off its state"
            );
        }
    }
}

/// The table: the default fleet moved off its centres by a uniform
/// offset per axis, 30 fleets per spread, at rest and with random
/// velocities up to one cell per step (the plan's cruise, 2.5 m/s): every
/// fleet at rest plans and is certified (before: 25/22/5 of 30). Moving,
/// a pair already closing on each other below rho + 2 eps cannot be kept
/// from closing a little more while braking; such a fleet is refused with
/// the pair named, never planned unsafely.
#[test]
fn every_scattered_default_fleet_plans() {
    let mut settled = 0;
    let mut braking_peaks = 0;
    let mut refused = Vec::new();
    for (k, spread) in [0.10, 0.25, 0.45].into_iter().enumerate() {
        for seed in 0..30u64 {
            for speed in [0.0, 1.0] {
                let fleet = scattered(1000 * k as u64 + seed, spread, speed);
                let what = format!("spread {spread} seed {seed} speed {speed}");
                match plan_from_states(&fleet, &params(Policy::Refuse)) {
                    Ok(sp) => {
                        assert_certified(&sp, &what);
                        settled += usize::from(sp.settle_steps > 0);
                        // Braking from the measured velocity often asks the
                        // most acceleration, which the docking part's
                        // demand misses.
                        braking_peaks += sp
                            .demands
                            .iter()
                            .filter(|d| d.speed_at_s < 0.0 || d.accel_at_s < 0.0)
                            .count();
                    }
                    Err(StartError::Closing {
                        sysids,
                        distance_cells,
                        ..
                    }) if speed > 0.0 => {
                        // Checked from the fleet itself: the pair is below
                        // rho + 2 eps and its distance is falling, so no
                        // plan from this state keeps it (see refuse_closing).
                        let m = |s: u32| fleet.iter().find(|m| m.sysid == s).unwrap();
                        let (a, b) = (m(sysids[0]), m(sysids[1]));
                        let r = [
                            a.pos_cells[0] - b.pos_cells[0],
                            a.pos_cells[1] - b.pos_cells[1],
                        ];
                        let dv = [
                            a.vel_cells_per_step[0] - b.vel_cells_per_step[0],
                            a.vel_cells_per_step[1] - b.vel_cells_per_step[1],
                        ];
                        let d = r[0].hypot(r[1]);
                        assert!((d - distance_cells).abs() < 1e-12 && d < 0.4, "{what}");
                        assert!(r[0] * dv[0] + r[1] * dv[1] < 0.0, "{what}: not closing");
                        refused.push(format!("{what}: {sysids:?} {d:.3} cells, closing"));
                    }
                    // A pair just beyond rho + 2 eps, closing too fast to
                    // brake (at half the limit) before it is within it.
                    Err(e @ StartError::Settle { .. }) if speed > 0.0 => {
                        assert!(e.to_string().contains("come within"), "{what}: {e}");
                        refused.push(format!("{what}: {e}"));
                    }
                    Err(e) => panic!("{what}: {e}"),
                }
            }
        }
    }
    eprintln!(
        "settled {settled} of 180 (peaks in the settle phase: {braking_peaks}); refused {refused:?}"
    );
    // The settle phase does real work on these fleets, and almost all of
    // the moving ones plan too.
    assert!(settled > 20, "{settled} of 180 fleets settled");
    assert!(braking_peaks > 0, "no vehicle peaked in its settle phase");
    assert!(refused.len() <= 4, "{refused:?}");
}

#[test]
fn centred_fleets_plan_exactly_as_before() {
    let fleet: Vec<Vehicle> = DEFAULT_CELLS
        .iter()
        .map(|&(sysid, x, y)| Vehicle {
            sysid,
            cell: Cell::new(x, y),
        })
        .collect();
    let measured: Vec<Measured> = fleet.iter().map(|&v| Measured::at_centre(v)).collect();
    let sp = plan_from_states(&measured, &params(Policy::Refuse)).unwrap();
    assert_eq!(sp.settle_steps, 0);
    let old = discrete::plan(&fleet, Policy::Refuse).unwrap();
    assert_eq!(sp.plan, old);
    let problems: Vec<Problem> = old
        .paths
        .iter()
        .map(|p| Problem::at_rest(p.cells().map(|c| c.centre()).collect()))
        .collect();
    let fp = solve_fleet(&problems, &params(Policy::Refuse).level1, 0.2).unwrap();
    let (_, new) = sp.level1.unwrap();
    for (a, b) in new.solutions.iter().zip(&fp.solutions) {
        assert_eq!(a.spline, b.spline);
    }
}

#[test]
fn fits_names_the_first_unreachable_knot() {
    let r = 0.4;
    let east_first = [Cell::new(2, 1), Cell::new(1, 1), Cell::new(1, 0)];
    let north_first = [Cell::new(2, 1), Cell::new(2, 0), Cell::new(1, 0)];
    // Past the disc of its row (y = 1) toward the terminal.
    let p = [2.0, 0.55];
    assert_eq!(fits(&east_first, p, r), Err(1));
    assert_eq!(fits(&north_first, p, r), Ok(()));
    // Outward offsets never bind; a hold in the start cell binds both axes.
    assert_eq!(fits(&east_first, [2.3, 1.45], r), Ok(()));
    let hold = [Cell::new(2, 1), Cell::new(2, 1), Cell::new(1, 1)];
    assert_eq!(fits(&hold, [1.7, 0.7], r), Err(1));
    assert_eq!(fits(&hold, [1.8, 0.9], r), Ok(()));
}

#[test]
fn a_vehicle_past_its_row_moves_on_that_axis_first() {
    // (2, 1) and (1, 2) at level 3; vehicle 4 sits low in its cell, so it
    // must leave north-first (to (2, 0)): no settle needed.
    let fleet = [
        Measured {
            sysid: 4,
            pos_cells: [2.0, 0.55],
            vel_cells_per_step: [0.0, 0.0],
        },
        Measured::at_centre(Vehicle {
            sysid: 5,
            cell: Cell::new(1, 2),
        }),
    ];
    let sp = plan_from_states(&fleet, &params(Policy::Refuse)).unwrap();
    assert_eq!(sp.settle_steps, 0, "{:?}", sp.starts);
    assert_eq!(sp.plan.path(4).unwrap().cell_at(1), Cell::new(2, 0));
    assert_certified(&sp, "past its row");
}

#[test]
fn two_vehicles_in_one_cell_are_separated_into_a_free_neighbour() {
    // 5 m apart in a 20 m cell: 0.25 cells.
    let fleet = [
        Measured {
            sysid: 1,
            pos_cells: [3.1, 1.0],
            vel_cells_per_step: [0.0, 0.0],
        },
        Measured {
            sysid: 2,
            pos_cells: [2.85, 1.0],
            vel_cells_per_step: [0.0, 0.0],
        },
    ];
    let sp = plan_from_states(&fleet, &params(Policy::Refuse)).unwrap();
    assert!(sp.hazards.is_empty(), "0.25 cells is not below rho");
    assert!(sp.settle_steps > 0);
    let moved = sp.start(2).unwrap();
    assert!(
        matches!(&moved.settle, Some(SettleReason::Crowded { moved_to: Some(c), .. }) if *c == moved.cell),
        "{moved:?}"
    );
    assert_ne!(moved.cell, Cell::new(3, 1));
    assert_eq!(sp.start(1).unwrap().cell, Cell::new(3, 1));
    assert_certified(&sp, "crowded");
}

#[test]
fn a_crowded_vehicle_moves_to_the_free_neighbour_that_keeps_its_level_feasible() {
    // Vehicle 16 landed 1.6 m from vehicle 4's centre in (2, 1), a hazard.
    // Its nearest free neighbour (2, 2) would be a fifth vehicle at level 4
    // (blocked: 3 in NE); (2, 0) is one more at level 2, which is feasible.
    let mut fleet: Vec<Measured> = DEFAULT_CELLS
        .iter()
        .map(|&(sysid, x, y)| {
            Measured::at_centre(Vehicle {
                sysid,
                cell: Cell::new(x, y),
            })
        })
        .collect();
    fleet[15].pos_cells = [2.15, 1.05];
    let sp = plan_from_states(&fleet, &params(Policy::Refuse)).unwrap();
    assert_eq!(sp.hazards.len(), 1, "{:?}", sp.hazards);
    assert_eq!(sp.hazards[0].sysids, [4, 16]);
    let moved = sp.start(16).unwrap();
    assert_eq!(moved.cell, Cell::new(2, 0), "{moved:?}");
    assert!(matches!(
        &moved.settle,
        Some(SettleReason::Crowded { with, moved_to: Some(c) }) if with == &vec![4] && *c == Cell::new(2, 0)
    ));
    assert_eq!(sp.start(4).unwrap().cell, Cell::new(2, 1));
    assert_certified(&sp, "crowded default fleet");
}

#[test]
fn vehicles_closer_than_rho_are_a_hazard_and_planned_only_if_certified() {
    let fleet = [
        Measured {
            sysid: 7,
            pos_cells: [2.05, 2.0],
            vel_cells_per_step: [0.0, 0.0],
        },
        Measured {
            sysid: 9,
            pos_cells: [1.95, 2.0],
            vel_cells_per_step: [0.0, 0.0],
        },
    ];
    let sp = plan_from_states(&fleet, &params(Policy::Refuse)).unwrap();
    assert_eq!(sp.hazards.len(), 1);
    assert_eq!(sp.hazards[0].sysids, [7, 9]);
    assert!((sp.hazards[0].distance_cells - 0.1).abs() < 1e-9);
    assert!(sp.hazards[0].to_string().contains("HAZARD"));
    assert_certified(&sp, "hazard");
}

#[test]
fn a_crowded_cell_without_free_neighbours_is_refused_with_sysids_and_distances() {
    let mut fleet = vec![
        Measured {
            sysid: 1,
            pos_cells: [2.1, 2.0],
            vel_cells_per_step: [0.0, 0.0],
        },
        Measured {
            sysid: 2,
            pos_cells: [1.8, 2.0],
            vel_cells_per_step: [0.0, 0.0],
        },
    ];
    for (sysid, (x, y)) in [(3, (3, 2)), (4, (1, 2)), (5, (2, 3)), (6, (2, 1))] {
        fleet.push(Measured::at_centre(Vehicle {
            sysid,
            cell: Cell::new(x, y),
        }));
    }
    match plan_from_states(&fleet, &params(Policy::Refuse)) {
        Err(e @ StartError::Crowded { .. }) => {
            let s = e.to_string();
            assert!(
                s.contains("[1, 2]") && s.contains("(2, 2)") && s.contains("1-2 0.300"),
                "{s}"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn the_papers_blockages_are_still_refused() {
    // Figure 1 (a): three vehicles of level 3 in one closed quadrant, off
    // their centres and moving: still blocked under refuse.
    let cells = [(1, 3, 0), (2, 2, 1), (3, 1, 2)];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let fleet: Vec<Measured> = cells
        .iter()
        .map(|&(sysid, x, y)| Measured {
            sysid,
            pos_cells: [
                f64::from(x) + rng.random_range(-0.45..=0.45),
                f64::from(y) + rng.random_range(-0.45..=0.45),
            ],
            vel_cells_per_step: [-0.3, -0.2],
        })
        .collect();
    let sp = plan_from_states(&fleet, &params(Policy::Refuse)).unwrap();
    assert_eq!(sp.plan.unplanned.len(), 3);
    assert_eq!(sp.plan.blocked[0].vehicles, vec![1, 2, 3]);
    assert!(sp.level1.is_none());
    // Under hold, they are planned, offsets and all.
    let sp = plan_from_states(&fleet, &params(Policy::Hold)).unwrap();
    assert!(sp.plan.unplanned.is_empty());
    assert!(sp.level1.is_some());
}

#[test]
fn the_settle_predicate_catches_a_vehicle_leaving_its_cell() {
    let settle = Piece {
        t0: -1.0,
        t1: 0.0,
        p0: [2.3, 0.0],
        v0: [0.0, 0.0],
        p1: [3.0, 0.0],
        v1: [0.0, 0.0],
    };
    let dock = Piece {
        t0: 0.0,
        t1: 3.0,
        p0: [3.0, 0.0],
        v0: [0.0, 0.0],
        p1: [0.0, 0.0],
        v1: [0.0, 0.0],
    };
    let s = Spline {
        pieces: vec![settle, dock],
    };
    let w: Vec<[f64; 2]> = vec![[3.0, 0.0], [2.0, 0.0], [1.0, 0.0], [0.0, 0.0]];
    let region = [Cell::new(3, 0), Cell::new(3, 0)];
    let r = p1_settled(&[42], &[w.as_slice()], &[&s], &[region], 0.1, 0.2);
    assert!(
        r.violations
            .iter()
            .any(|v| matches!(v, SettleViolation::LeavesRegion { sysid: 42, .. })),
        "{:?}",
        r.violations
    );
    let ok = [Cell::new(2, 0), Cell::new(3, 0)];
    let r = p1_settled(&[42], &[w.as_slice()], &[&s], &[ok], 0.1, 0.2);
    assert!(r.holds(), "{:?}", r.violations);
}
