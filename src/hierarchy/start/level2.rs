//! Level 2 from the start cells, with the offsets' forced first moves.

use super::*;

/// Level 2 from the start cells, with the offsets' forced first moves.
pub(super) fn level2(
    starts: &mut [Start],
    policy: Policy,
    r: f64,
) -> Result<(DiscretePlan, Vec<Vehicle>), StartError> {
    let fleet: Vec<Vehicle> = starts
        .iter()
        .map(|s| Vehicle {
            sysid: s.measured.sysid,
            cell: s.cell,
        })
        .collect();
    let mut plan = discrete::plan_with(
        &fleet,
        &PlanOptions {
            policy,
            ..PlanOptions::default()
        },
    )?;
    let index: HashMap<u32, usize> = starts
        .iter()
        .enumerate()
        .map(|(i, s)| (s.measured.sysid, i))
        .collect();
    // Per path, once: a vehicle not settling whose path does not fit its
    // offset.
    let misfits: Vec<bool> = plan
        .paths
        .iter()
        .map(|path| {
            let s = &starts[index[&path.sysid]];
            s.settle.is_none() && fits_cells(path.cells(), s.rest_cells, r).is_err()
        })
        .collect();
    let mut levels: BTreeSet<u32> = plan
        .paths
        .iter()
        .zip(&misfits)
        .filter(|(_, misfit)| **misfit)
        .map(|(path, _)| path.start.level())
        .collect();
    if plan.hold_method.is_some() {
        // Holds interleave the levels: the misfits settle to their centres,
        // from which any path fits.
        for (path, _) in plan.paths.iter().zip(&misfits).filter(|(_, m)| **m) {
            let s = &mut starts[index[&path.sysid]];
            s.settle = Some(SettleReason::Level2 {
                level: path.start.level(),
                offset_cells: signed_offset(s),
                forced_axis: forced_axis(s, r).unwrap_or(0),
            });
        }
        levels.clear();
    }
    for level in levels {
        let members: Vec<usize> = (0..plan.paths.len())
            .filter(|&k| plan.paths[k].start.level() == level)
            .collect();
        loop {
            let cells: Vec<Cell> = members.iter().map(|&k| plan.paths[k].start).collect();
            let forced: Vec<Option<Cell>> = members
                .iter()
                .map(|&k| {
                    let s = &starts[index[&plan.paths[k].sysid]];
                    if s.settle.is_some() {
                        return None;
                    }
                    forced_axis(s, r).map(|a| {
                        let c = s.cell;
                        if a == 0 {
                            Cell::new(c.x - c.x.signum(), c.y)
                        } else {
                            Cell::new(c.x, c.y - c.y.signum())
                        }
                    })
                })
                .collect();
            match exact::solve_level_forced(&cells, &forced) {
                exact::LevelSolution::Paths(ps) => {
                    for (&k, cells) in members.iter().zip(ps) {
                        let sysid = plan.paths[k].sysid;
                        plan.paths[k] = VehiclePath::from_cells(sysid, &cells);
                    }
                    break;
                }
                exact::LevelSolution::Blocked { .. } => {
                    // Settle the constrained vehicle with the lowest sysid
                    // and try again; with none constrained the level is
                    // the old, feasible one.
                    let Some(k) = members
                        .iter()
                        .zip(&forced)
                        .filter(|(_, f)| f.is_some())
                        .map(|(&k, _)| k)
                        .min_by_key(|&k| plan.paths[k].sysid)
                    else {
                        return Err(PlanError::SolverDisagreement {
                            level,
                            exact_feasible: false,
                            rule_feasible: true,
                        }
                        .into());
                    };
                    let s = &mut starts[index[&plan.paths[k].sysid]];
                    s.settle = Some(SettleReason::Level2 {
                        level,
                        offset_cells: signed_offset(s),
                        forced_axis: forced_axis(s, r).unwrap_or(0),
                    });
                }
            }
        }
    }
    Ok((plan, fleet))
}

/// The axis a start must move on first (its rest point is past the disc on
/// it), if any.
pub(super) fn forced_axis(s: &Start, r: f64) -> Option<usize> {
    let o = s.offset_toward_terminal();
    (0..2).find(|&a| o[a] > r)
}
