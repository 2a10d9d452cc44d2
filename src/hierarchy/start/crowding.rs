//! Where the vehicles come to rest, who is too close to whom, and the
//! crowded cells: rest points, hazards, the crowding resolution, the
//! closing-pair refusal.

use super::*;

pub(super) fn rest_points(fleet: &[Measured], a_brake: f64) -> Vec<Start> {
    let mut starts: Vec<Start> = fleet
        .iter()
        .map(|m| {
            let v = m.vel_cells_per_step;
            let speed = v[0].hypot(v[1]);
            let k = if speed > 0.0 && a_brake > 0.0 {
                speed / (2.0 * a_brake)
            } else {
                0.0
            };
            let rest = [m.pos_cells[0] + v[0] * k, m.pos_cells[1] + v[1] * k];
            let measured_cell = z(m.pos_cells);
            let cell = if measured_cell == TERMINAL {
                TERMINAL
            } else {
                z(rest)
            };
            let settle =
                (cell != measured_cell && cell != TERMINAL).then_some(SettleReason::Leaving {
                    from: measured_cell,
                    to: cell,
                });
            Start {
                measured: *m,
                measured_cell,
                rest_cells: rest,
                cell,
                start_cells: m.pos_cells,
                settle,
                region: cell_box(&[measured_cell, cell]),
            }
        })
        .collect();
    starts.sort_by_key(|s| s.measured.sysid);
    starts
}

/// Every pair of vehicles closer than ρ at the snapshot (outside the
/// terminal cell).
pub(super) fn hazards(starts: &[Start], rho: f64) -> Vec<Hazard> {
    let mut out = Vec::new();
    for_near_pairs(starts, |a, b| {
        let d = dist(a.measured.pos_cells, b.measured.pos_cells);
        if d < rho && a.measured_cell != TERMINAL && b.measured_cell != TERMINAL {
            out.push(Hazard {
                sysids: [a.measured.sysid, b.measured.sysid],
                distance_cells: d,
            });
        }
    });
    out
}

/// Calls `f` on every pair whose measured cells are within one cell of each
/// other on both axes (every pair that can be less than one cell apart).
pub(super) fn for_near_pairs(starts: &[Start], mut f: impl FnMut(&Start, &Start)) {
    let mut buckets: HashMap<Cell, Vec<usize>> = HashMap::new();
    for (i, s) in starts.iter().enumerate() {
        buckets.entry(s.measured_cell).or_default().push(i);
    }
    for (i, a) in starts.iter().enumerate() {
        let c = a.measured_cell;
        for dx in -2..=2 {
            for dy in -2..=2 {
                let Some(js) = buckets.get(&Cell::new(c.x + dx, c.y + dy)) else {
                    continue;
                };
                for &j in js.iter().filter(|&&j| j > i) {
                    f(a, &starts[j]);
                }
            }
        }
    }
}

/// Several vehicles in one start cell: the one nearest the centre keeps it,
/// the others move to free neighbouring cells.
pub(super) fn resolve_crowding(starts: &mut [Start]) -> Result<(), StartError> {
    let mut by_cell: BTreeMap<Cell, Vec<usize>> = BTreeMap::new();
    for (i, s) in starts.iter().enumerate() {
        if s.cell != TERMINAL {
            by_cell.entry(s.cell).or_default().push(i);
        }
    }
    let mut taken: HashSet<Cell> = starts
        .iter()
        .flat_map(|s| [s.cell, s.measured_cell])
        .collect();
    taken.insert(TERMINAL);
    for (cell, mut group) in by_cell.into_iter().filter(|(_, g)| g.len() > 1) {
        let centre = cell.centre();
        group.sort_by(|&a, &b| {
            dist(starts[a].rest_cells, centre)
                .total_cmp(&dist(starts[b].rest_cells, centre))
                .then(starts[a].measured.sysid.cmp(&starts[b].measured.sysid))
        });
        let sysids: Vec<u32> = group.iter().map(|&i| starts[i].measured.sysid).collect();
        let others = |me: u32| sysids.iter().copied().filter(|&s| s != me).collect();
        let keeper = group[0];
        starts[keeper].settle = Some(SettleReason::Crowded {
            with: others(starts[keeper].measured.sysid),
            moved_to: None,
        });
        let mut leavers = group[1..].to_vec();
        leavers.sort_by_key(|&i| starts[i].measured.sysid);
        for i in leavers {
            let rest = starts[i].rest_cells;
            let mut candidates: Vec<Cell> = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                .into_iter()
                .map(|(dx, dy)| Cell::new(cell.x + dx, cell.y + dy))
                .filter(|n| !taken.contains(n))
                .collect();
            candidates.sort_by(|a, b| {
                dist(rest, a.centre())
                    .total_cmp(&dist(rest, b.centre()))
                    .then(a.level().cmp(&b.level()))
                    .then(a.cmp(b))
            });
            // The nearest free neighbour whose level stays feasible (a
            // neighbour that blocks its level would trade a crowded cell
            // for a refused fleet); else the nearest.
            let free = candidates
                .iter()
                .copied()
                .find(|&n| level_feasible_with(starts, n))
                .or(candidates.first().copied());
            let Some(n) = free else {
                let mut distances = Vec::new();
                for (k, &a) in group.iter().enumerate() {
                    for &b in &group[k + 1..] {
                        let (sa, sb) = (&starts[a], &starts[b]);
                        distances.push((
                            sa.measured.sysid,
                            sb.measured.sysid,
                            dist(sa.measured.pos_cells, sb.measured.pos_cells),
                        ));
                    }
                }
                return Err(StartError::Crowded {
                    cell,
                    sysids: sysids.clone(),
                    distances,
                });
            };
            taken.insert(n);
            let s = &mut starts[i];
            s.settle = Some(SettleReason::Crowded {
                with: others(s.measured.sysid),
                moved_to: Some(n),
            });
            s.region = cell_box(&[s.measured_cell, s.cell, n]);
            s.cell = n;
        }
    }
    Ok(())
}

/// Whether the level of `extra` is feasible (Assumption 3.1, no holds) with
/// a vehicle added in `extra` to the distinct start cells at that level.
pub(super) fn level_feasible_with(starts: &[Start], extra: Cell) -> bool {
    let level = extra.level();
    let mut cells: BTreeSet<Cell> = starts
        .iter()
        .map(|s| s.cell)
        .filter(|c| c.level() == level)
        .collect();
    cells.insert(extra);
    let fleet: Vec<Vehicle> = (1..)
        .zip(cells)
        .map(|(sysid, cell)| Vehicle { sysid, cell })
        .collect();
    discrete::plan_with(&fleet, &PlanOptions::default()).is_ok_and(|p| p.unplanned.is_empty())
}

/// A pair closer than ρ + 2ε at the snapshot and closing on each other
/// (their distance decreasing) cannot be planned: every plan starts from
/// the measured state, so its distance falls below the snapshot's at once,
/// and the settle predicate asks min(ρ + 2ε, d₀) (P1, ρ + 2ε). Refused
/// up front, with the pair, rather than after every settle length failed.
pub(super) fn refuse_closing(starts: &[Start], required: f64) -> Result<(), StartError> {
    let mut found = None;
    for_near_pairs(starts, |a, b| {
        if found.is_some() || a.measured_cell == TERMINAL || b.measured_cell == TERMINAL {
            return;
        }
        let (pa, pb) = (a.measured.pos_cells, b.measured.pos_cells);
        let (va, vb) = (a.measured.vel_cells_per_step, b.measured.vel_cells_per_step);
        let r = [pa[0] - pb[0], pa[1] - pb[1]];
        let d = r[0].hypot(r[1]);
        let rate = if d > 0.0 {
            (r[0] * (va[0] - vb[0]) + r[1] * (va[1] - vb[1])) / d
        } else {
            0.0
        };
        if d < required && rate < -TOL {
            let mut sysids = [a.measured.sysid, b.measured.sysid];
            sysids.sort_unstable();
            found = Some(StartError::Closing {
                sysids,
                distance_cells: d,
                required_cells: required,
                closing_cells_per_step: -rate,
            });
        }
    });
    found.map_or(Ok(()), Err)
}

/// Vehicles closer than `below` at their rest points or at the snapshot
/// settle to their centres.
pub(super) fn mark_close(starts: &mut [Start], below: f64) {
    let mut close: Vec<(usize, u32, f64)> = Vec::new();
    let index: HashMap<u32, usize> = starts
        .iter()
        .enumerate()
        .map(|(i, s)| (s.measured.sysid, i))
        .collect();
    for_near_pairs(starts, |a, b| {
        if a.cell == TERMINAL || b.cell == TERMINAL {
            return;
        }
        let d =
            dist(a.rest_cells, b.rest_cells).min(dist(a.measured.pos_cells, b.measured.pos_cells));
        if d < below {
            close.push((index[&a.measured.sysid], b.measured.sysid, d));
            close.push((index[&b.measured.sysid], a.measured.sysid, d));
        }
    });
    for (i, other, d) in close {
        if starts[i].settle.is_none() {
            starts[i].settle = Some(SettleReason::Close {
                other,
                distance_cells: d,
            });
        }
    }
}
