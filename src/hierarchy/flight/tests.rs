use super::*;
use crate::hierarchy::discrete::{Policy, Vehicle, plan};

/// A track that follows `cells` (one per step) in straight segments
/// between cell centres, sampled `per_step` times a step.
fn follow(sysid: u32, cells: &[Cell], per_step: u32) -> Track {
    let mut points = Vec::new();
    for (k, w) in cells.windows(2).enumerate() {
        for s in 0..per_step {
            let f = f64::from(s) / f64::from(per_step);
            points.push(TrackPoint {
                t_steps: k as f64 + f,
                pos_cells: lerp(w[0].centre(), w[1].centre(), f),
            });
        }
    }
    let last = *cells.last().unwrap();
    points.push(TrackPoint {
        t_steps: (cells.len() - 1) as f64,
        pos_cells: last.centre(),
    });
    Track { sysid, points }
}

fn c(x: i32, y: i32) -> Cell {
    Cell::new(x, y)
}

const PARAMS: P0Params = P0Params {
    rho_cells: 0.5,
    epsilon_cells: 0.1,
};

/// Two vehicles 0.3 cells apart at plan time -1 (a start-state hazard,
/// ρ = 0.5 here) that part during the settle phase: judged against
/// their start distance less 2ε (0.1) before 0, against ρ after.
#[test]
fn a_hazard_pair_in_the_settle_phase_is_judged_by_its_start_distance() {
    let pair = |closest_before: f64, at_zero: f64| {
        let line = |sysid: u32, sign: f64| Track {
            sysid,
            points: [
                (-1.0, 0.15),
                (-0.5, closest_before / 2.0),
                (0.0, at_zero / 2.0),
                (1.0, at_zero / 2.0),
            ]
            .iter()
            .map(|&(t, x)| TrackPoint {
                t_steps: t,
                pos_cells: [3.0 + sign * x, 2.0],
            })
            .collect(),
        };
        p0(&[line(1, 1.0), line(2, -1.0)], None, PARAMS)
    };
    let sep = |r: &P0Report| {
        r.violations
            .iter()
            .filter(|v| matches!(v, P0Violation::Separation { .. }))
            .count()
    };
    // Parts from 0.3 to 0.8: no separation violation, though the pair
    // was within ρ; the minimum is still reported as it was.
    let parted = pair(0.35, 0.8);
    assert_eq!(sep(&parted), 0, "{:?}", parted.violations);
    assert!((parted.min_separation.unwrap().distance_cells - 0.3).abs() < 1e-12);
    // Closes in to 0.05 < 0.3 - 2 eps before 0: a violation.
    let closed = pair(0.05, 0.8);
    assert_eq!(sep(&closed), 1, "{:?}", closed.violations);
    // Still within ρ at plan time 0 and after: a violation.
    let stayed = pair(0.35, 0.4);
    assert_eq!(sep(&stayed), 1, "{:?}", stayed.violations);
    // From the grid alone there is no plan time 0: ρ throughout.
    let t = |sysid: u32, sign: f64| Track {
        sysid,
        points: vec![
            TrackPoint {
                t_steps: -1.0,
                pos_cells: [3.0 + sign * 0.15, 2.0],
            },
            TrackPoint {
                t_steps: 0.0,
                pos_cells: [3.0 + sign * 0.4, 2.0],
            },
        ],
    };
    assert_eq!(sep(&grid_alone(&[t(1, 1.0), t(2, -1.0)], PARAMS)), 1);
}

#[test]
fn a_held_vehicle_s_remaining_steps_are_abandoned_not_violated() {
    let fleet = [Vehicle {
        sysid: 1,
        cell: c(3, 0),
    }];
    let plan = plan(&fleet, Policy::Refuse).unwrap();
    // Flew steps 0..1 on plan, then held in cell (2, 0) until the end.
    let mut tr = follow(1, &[c(3, 0), c(2, 0)], 4);
    tr.points.push(TrackPoint {
        t_steps: 3.5,
        pos_cells: [2.0, 0.0],
    });
    let plain = p0(std::slice::from_ref(&tr), Some(&plan), PARAMS);
    assert!(
        !plain.ok(),
        "without the hold it fails: {:?}",
        plain.violations
    );
    let held = p0_abandoned(std::slice::from_ref(&tr), Some(&plan), PARAMS, &[(1, 1.2)]);
    assert!(held.ok(), "{:?}", held.violations);
    assert_eq!(held.abandoned, vec![(1, 1.2)]);
    // What it flew before the hold is still judged: off plan at step 1.
    let off = follow(1, &[c(3, 0), c(3, 1)], 4);
    let r = p0_abandoned(std::slice::from_ref(&off), Some(&plan), PARAMS, &[(1, 1.2)]);
    assert!(
        r.violations
            .iter()
            .any(|v| matches!(v, P0Violation::Approach { step: 1, .. })),
        "{:?}",
        r.violations
    );
}

#[test]
fn a_flight_that_follows_its_plan_satisfies_p0() {
    let fleet = [
        Vehicle {
            sysid: 1,
            cell: c(3, 0),
        },
        Vehicle {
            sysid: 2,
            cell: c(0, 3),
        },
        Vehicle {
            sysid: 3,
            cell: c(-2, -1),
        },
    ];
    let plan = plan(&fleet, Policy::Refuse).unwrap();
    let tracks: Vec<Track> = plan
        .paths
        .iter()
        .map(|p| follow(p.sysid, &p.cells().collect::<Vec<_>>(), 10))
        .collect();
    let r = p0(&tracks, Some(&plan), PARAMS);
    assert!(r.ok(), "{:?}", r.violations);
    let docked: HashMap<u32, Option<u32>> = r.docked_step.iter().copied().collect();
    assert_eq!(docked[&1], Some(3));
    assert_eq!(docked[&3], Some(3));
    // Also without the plan: no holds, so the grid alone suffices.
    assert!(p0(&tracks, None, PARAMS).ok());
}

#[test]
fn lagging_a_step_behind_is_an_approach_violation() {
    // Planned (2,0)->(1,0)->(0,0); flown one step late.
    let planned = follow(1, &[c(2, 0), c(1, 0), c(0, 0)], 4);
    let fleet = [Vehicle {
        sysid: 1,
        cell: c(2, 0),
    }];
    let plan = plan(&fleet, Policy::Refuse).unwrap();
    assert!(p0(&[planned], Some(&plan), PARAMS).ok());
    let late = follow(1, &[c(2, 0), c(2, 0), c(1, 0), c(0, 0)], 4);
    let r = p0(&[late], Some(&plan), PARAMS);
    assert!(r.violations.contains(&P0Violation::Approach {
        sysid: 1,
        step: 1,
        expected: c(1, 0),
        actual: c(2, 0),
    }));
    assert!(r.violations.contains(&P0Violation::Dock {
        sysid: 1,
        dock_step: 2,
        actual: c(1, 0),
    }));
}

#[test]
fn a_crossing_between_samples_is_found_exactly() {
    // Two vehicles on crossing straight lines, far from the terminal
    // cell, meet at (5.5, 5) at t = 0.5; they are sampled only at t = 0
    // and t = 1.
    let a = Track {
        sysid: 1,
        points: vec![
            TrackPoint {
                t_steps: 0.0,
                pos_cells: [5.0, 4.0],
            },
            TrackPoint {
                t_steps: 1.0,
                pos_cells: [6.0, 6.0],
            },
        ],
    };
    let b = Track {
        sysid: 2,
        points: vec![
            TrackPoint {
                t_steps: 0.0,
                pos_cells: [6.0, 4.0],
            },
            TrackPoint {
                t_steps: 1.0,
                pos_cells: [5.0, 6.0],
            },
        ],
    };
    let (closest, v) = separation(&[&a, &b], 0.5, None);
    let closest = closest.unwrap();
    assert!((closest.t_steps - 0.5).abs() < 1e-12);
    assert!(closest.distance_cells.abs() < 1e-12);
    assert_eq!(v.len(), 1);
    // Both sampled endpoints are 1 cell apart, so a check on samples
    // alone would have passed.
    assert!((a.points[0].pos_cells[0] - b.points[0].pos_cells[0]).abs() >= 1.0);
}

#[test]
fn vehicles_inside_the_terminal_cell_are_not_separation_violations() {
    let a = follow(1, &[c(1, 0), c(0, 0), c(0, 0)], 4);
    let b = follow(2, &[c(0, 1), c(0, 0), c(0, 0)], 4);
    let r = p0(&[a, b], None, PARAMS);
    // They approach the terminal from two sides and meet only inside it.
    assert!(
        r.violations
            .iter()
            .all(|v| !matches!(v, P0Violation::Separation { .. })),
        "{:?}",
        r.violations
    );
}

#[test]
fn gaps_and_bad_samples_are_reported() {
    let mut t = follow(1, &[c(3, 0), c(2, 0), c(1, 0), c(0, 0)], 2);
    t.points.truncate(3); // ends at t = 1
    let r = p0(&[t], None, PARAMS);
    assert!(
        r.violations
            .contains(&P0Violation::Gap { sysid: 1, step: 2 })
    );
    let mut t = follow(1, &[c(1, 0), c(0, 0)], 2);
    t.points[1].pos_cells[0] = f64::NAN;
    let r = p0(&[t], None, PARAMS);
    assert_eq!(
        r.violations,
        vec![P0Violation::BadSample { sysid: 1, index: 1 }]
    );
}

#[test]
fn a_planned_vehicle_without_track_is_reported() {
    let fleet = [Vehicle {
        sysid: 7,
        cell: c(1, 1),
    }];
    let plan = plan(&fleet, Policy::Refuse).unwrap();
    let r = p0(&[], Some(&plan), PARAMS);
    assert_eq!(r.violations, vec![P0Violation::MissingTrack { sysid: 7 }]);
}

fn line(sysid: u32, pts: &[(f64, [f64; 2])]) -> Track {
    Track {
        sysid,
        points: pts
            .iter()
            .map(|&(t_steps, pos_cells)| TrackPoint { t_steps, pos_cells })
            .collect(),
    }
}

#[test]
fn grid_alone_accepts_a_flight_with_holds_and_sparse_samples() {
    // A hold at (2, 0), then two cells per sample: the border walk sees
    // (2,0) -> (1,0) -> (0,0), each an inward step.
    let a = line(
        1,
        &[
            (0.0, [2.0, 0.0]),
            (1.0, [2.1, 0.0]),
            (2.0, [2.0, 0.0]),
            (4.0, [0.0, 0.0]),
        ],
    );
    let b = follow(2, &[c(0, 3), c(0, 2), c(0, 1), c(0, 0)], 3);
    let r = grid_alone(&[a, b], PARAMS);
    assert!(r.ok(), "{:?}", r.violations);
    let docked: HashMap<u32, Option<u32>> = r.docked_step.iter().copied().collect();
    assert_eq!(docked[&2], Some(3));
    // Entered at t = 3.5 (x crosses 1/2 at 3.5): first whole step 4.
    assert_eq!(docked[&1], Some(4));
}

#[test]
fn grid_alone_finds_an_outward_move_at_the_border_crossing() {
    // From (1,0) out to (2,0): crosses x = 1.5 at t = 0.5, then comes
    // back and docks.
    let t = line(
        7,
        &[(0.0, [1.0, 0.0]), (1.0, [2.0, 0.0]), (3.0, [0.0, 0.0])],
    );
    let r = grid_alone(&[t], PARAMS);
    assert_eq!(r.violations.len(), 1, "{:?}", r.violations);
    match r.violations[0] {
        P0Violation::Outward {
            sysid,
            t_steps,
            from,
            to,
        } => {
            assert_eq!((sysid, from, to), (7, c(1, 0), c(2, 0)));
            assert!((t_steps - 0.5).abs() < 1e-12);
        }
        ref other => panic!("{other:?}"),
    }
    // A sideways move between two cells of the same level is outward too
    // (the distance does not drop), and leaving the terminal cell is.
    let side = line(
        1,
        &[(0.0, [1.0, 1.0]), (1.0, [-1.0, 1.0]), (2.0, [0.0, 0.0])],
    );
    let r = grid_alone(&[side], PARAMS);
    assert!(
        r.violations
            .iter()
            .any(|v| matches!(v, P0Violation::Outward { from, to, .. } if *from == c(0, 1) && *to == c(-1, 1))),
        "{:?}",
        r.violations
    );
    let leave = line(
        1,
        &[(0.0, [0.0, 0.0]), (1.0, [1.0, 0.0]), (2.0, [0.0, 0.0])],
    );
    assert!(!grid_alone(&[leave], PARAMS).ok());
}

#[test]
fn grid_alone_requires_the_track_to_end_docked() {
    let t = follow(3, &[c(0, -3), c(0, -2), c(0, -1)], 2);
    let r = grid_alone(&[t], PARAMS);
    assert_eq!(
        r.violations,
        vec![P0Violation::NotDocked {
            sysid: 3,
            t_steps: 2.0,
            actual: c(0, -1),
        }]
    );
}

#[test]
fn separation_uses_the_common_clock_when_given() {
    // On their own clocks both cross (5.5, 5) at t = 0.5; on the common
    // clock vehicle 2's clock is half a step ahead, so it passed that
    // point while vehicle 1 was still at (5, 4): they never meet.
    let a = line(1, &[(0.0, [5.0, 4.0]), (1.0, [6.0, 6.0])]);
    let b = line(2, &[(0.0, [6.0, 4.0]), (1.0, [5.0, 6.0])]);
    let b_common = line(2, &[(-0.5, [6.0, 4.0]), (0.5, [5.0, 6.0])]);
    let own = [a.clone(), b];
    let sep = |r: &P0Report| {
        r.violations
            .iter()
            .filter(|v| matches!(v, P0Violation::Separation { .. }))
            .count()
    };
    assert_eq!(sep(&p0(&own, None, PARAMS)), 1);
    let r = p0_clocks(&own, Some(&[a, b_common]), None, PARAMS);
    assert_eq!(sep(&r), 0, "{:?}", r.violations);
    assert!(r.min_separation.unwrap().distance_cells > PARAMS.rho_cells);
}
