//! The settle phase: each settling vehicle's move inside its cells to its
//! start point at rest, on negative plan time.

use super::*;

/// The settle pieces on [−S, 0] of every planned vehicle (in `planned`
/// order) for the shortest S in [`SETTLE_STEPS`] within the limits.
///
/// A vehicle's move is straight from its rest point to its start point
/// unless that brings it closer to another than they started: then it first
/// moves radially away from the other, inside its cells, and turns from
/// there (a crowded cell's leaver passing its keeper).
pub(super) fn settle_phase(
    planned: &[&Start],
    p: &StartParams,
    a_brake: f64,
    required: f64,
) -> Result<(u32, Vec<Vec<Piece>>), StartError> {
    let mut why = String::new();
    let mut vias: Vec<Option<[f64; 2]>> = vec![None; planned.len()];
    let mut steps_k = 0;
    while let Some(&steps) = SETTLE_STEPS.get(steps_k) {
        steps_k += 1;
        let s = f64::from(steps);
        let mut all = Vec::with_capacity(planned.len());
        let mut ok = true;
        for (st, via) in planned.iter().zip(&vias) {
            let pieces = settle_pieces(st, *via, s, a_brake);
            let Some(pieces) = pieces else {
                ok = false;
                why = format!(
                    "vehicle {} needs more than {steps} steps to brake",
                    st.measured.sysid
                );
                break;
            };
            let spline = Spline {
                pieces: pieces.clone(),
            };
            let d = Demand::of(st.measured.sysid, &spline, p.cell_m, p.step_s);
            let moves = Spline {
                pieces: pieces
                    .iter()
                    .filter(|q| q.v0 == [0.0, 0.0])
                    .copied()
                    .collect(),
            };
            let gentle = Limits {
                max_accel_mps2: p.limits.max_accel_mps2 * SETTLE_ACCEL_FRACTION,
                ..p.limits
            };
            let dm = Demand::of(st.measured.sysid, &moves, p.cell_m, p.step_s);
            if let Err(e) =
                capability::check(&[d], &p.limits).and_then(|()| capability::check(&[dm], &gentle))
            {
                ok = false;
                why = e.to_string();
                break;
            }
            all.push(pieces);
        }
        if !ok {
            continue;
        }
        let splines: Vec<Spline> = all.iter().map(|ps| Spline { pieces: ps.clone() }).collect();
        let refs: Vec<&Spline> = splines.iter().collect();
        let sysids: Vec<u32> = planned.iter().map(|st| st.measured.sysid).collect();
        let bad = settle_separation(&sysids, &refs, required, -s);
        if let Some(v) = bad.first() {
            why = v.to_string();
            if let SettleViolation::TooClose { a, b, .. } = v
                && detour(planned, &mut vias, *a, *b).is_some()
            {
                // The same S again, with the detour.
                steps_k -= 1;
            }
            continue;
        }
        return Ok((steps, all));
    }
    Err(StartError::Settle {
        max_steps: *SETTLE_STEPS.last().expect("non-empty"),
        why,
    })
}

/// Gives the one of `a`, `b` that moves farther (and has no detour yet) a
/// via point radially away from the other's rest point, as far as its own
/// measured cell allows; its index, or `None` if both have one already.
pub(super) fn detour(
    planned: &[&Start],
    vias: &mut [Option<[f64; 2]>],
    a: u32,
    b: u32,
) -> Option<usize> {
    let ia = planned.iter().position(|s| s.measured.sysid == a)?;
    let ib = planned.iter().position(|s| s.measured.sysid == b)?;
    let moves = |i: usize| dist(planned[i].rest_cells, planned[i].start_cells);
    let mut order = [(ia, ib), (ib, ia)];
    order.sort_by(|x, y| moves(y.0).total_cmp(&moves(x.0)));
    let (me, other) = order.into_iter().find(|(me, _)| vias[*me].is_none())?;
    let (p, q) = (planned[me].rest_cells, planned[other].rest_cells);
    let d = dist(p, q);
    let dir = if d > 1e-6 {
        [(p[0] - q[0]) / d, (p[1] - q[1]) / d]
    } else {
        // On top of each other: any direction is as good.
        [1.0, 0.0]
    };
    // As far out as 0.45 cells from the other, clipped into its measured
    // cell (a margin inside the border).
    let c = planned[me].measured_cell.centre();
    let mut via = [q[0] + dir[0] * 0.45, q[1] + dir[1] * 0.45];
    for k in 0..2 {
        via[k] = via[k].clamp(c[k] - 0.45, c[k] + 0.45);
    }
    vias[me] = Some(via);
    Some(me)
}

/// Brake (constant deceleration) to the rest point, then move at rest-to-rest
/// to the start point (through `via`, at rest there, if given), on [−s, 0];
/// `None` if braking takes longer than s.
pub(super) fn settle_pieces(
    st: &Start,
    via: Option<[f64; 2]>,
    s: f64,
    a_brake: f64,
) -> Option<Vec<Piece>> {
    let v = st.measured.vel_cells_per_step;
    let speed = v[0].hypot(v[1]);
    let t_brake = if speed > 0.0 { speed / a_brake } else { 0.0 };
    if t_brake > s * 0.75 {
        return None;
    }
    let mut pieces = Vec::new();
    let mut t = -s;
    if t_brake > 0.0 {
        pieces.push(Piece {
            t0: t,
            t1: t + t_brake,
            p0: st.measured.pos_cells,
            v0: v,
            p1: st.rest_cells,
            v1: [0.0, 0.0],
        });
        t += t_brake;
    }
    let mut from = st.rest_cells;
    if let Some(v) = via {
        // Time split by length: the two legs at about the same pace.
        let (l1, l2) = (dist(from, v), dist(v, st.start_cells));
        let mid = t + (0.0 - t) * l1 / (l1 + l2).max(1e-9);
        pieces.push(Piece {
            t0: t,
            t1: mid,
            p0: from,
            v0: [0.0, 0.0],
            p1: v,
            v1: [0.0, 0.0],
        });
        t = mid;
        from = v;
    }
    pieces.push(Piece {
        t0: t,
        t1: 0.0,
        p0: from,
        v0: [0.0, 0.0],
        p1: st.start_cells,
        v1: [0.0, 0.0],
    });
    Some(pieces)
}
