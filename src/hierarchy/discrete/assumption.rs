//! Assumption 3.1 with closed quadrants, and the constructive plan it implies.
//!
//! Per level: (1) at most two vehicles in one closed quadrant, (2) at most
//! three in two adjacent closed quadrants (a closed half-plane), (3) at most
//! four in all. Why it is exactly the condition: every geodesic enters the
//! terminal along one of the four semi-axes, and two vehicles of one level
//! reach every cell at the same step, so their paths must be cell-disjoint
//! and end on distinct semi-axes. A vehicle can end on the (one or two)
//! semi-axes bounding its closed quadrants; the three rules are Hall's
//! condition for assigning distinct semi-axes. Given such an assignment,
//! two-leg paths (first to the assigned axis, then along it) are disjoint as
//! soon as, inside each quadrant, the vehicle nearer an axis takes that axis.
//! [`super::exact`] is the ground truth this is tested against.
//!
//! Pure; depends on [`crate::hierarchy::grid`].

use serde::Serialize;

use super::{Vehicle, VehiclePath, path::Run};
use crate::hierarchy::grid::{Cell, Quadrant, SemiAxis};

/// Which rule of Assumption 3.1 a level violates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    /// More than two vehicles in one closed quadrant.
    Quadrant,
    /// More than three vehicles in two adjacent closed quadrants.
    AdjacentQuadrants,
    /// More than four vehicles on the level.
    Level,
}

impl Rule {
    pub fn as_str(self) -> &'static str {
        match self {
            Rule::Quadrant => "quadrant",
            Rule::AdjacentQuadrants => "adjacent_quadrants",
            Rule::Level => "level",
        }
    }

    /// The largest number of vehicles the rule allows in its region.
    pub fn limit(self) -> usize {
        match self {
            Rule::Quadrant => 2,
            Rule::AdjacentQuadrants => 3,
            Rule::Level => 4,
        }
    }
}

/// One violation: a level, a rule, the region it is about (`NE`, `NE+NW`,
/// `all`) and the vehicles in that region, by sysid (ascending).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Violation {
    pub level: u32,
    pub rule: Rule,
    pub region: String,
    pub vehicles: Vec<u32>,
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "level {}: {} vehicles in {} (rule {}: at most {}): sysids {:?}",
            self.level,
            self.vehicles.len(),
            self.region,
            self.rule.as_str(),
            self.rule.limit(),
            self.vehicles
        )
    }
}

/// Every Assumption 3.1 violation of the fleet, ordered by level, rule and
/// region. Vehicles in the terminal cell are ignored (they are docked).
pub fn check_assumption(fleet: &[Vehicle]) -> Vec<Violation> {
    let mut sorted;
    let fleet = if fleet.is_sorted_by_key(|v| v.cell.level()) {
        fleet
    } else {
        sorted = fleet.to_vec();
        sorted.sort_by_key(|v| (v.cell.level(), v.sysid));
        &sorted
    };
    let mut out = Vec::new();
    for group in fleet.chunk_by(|a, b| a.cell.level() == b.cell.level()) {
        let level = group[0].cell.level();
        if level == 0 {
            continue;
        }
        check_level(level, group, &mut out);
    }
    out
}

fn check_level(level: u32, group: &[Vehicle], out: &mut Vec<Violation>) {
    if group.len() <= 2 {
        return; // No rule can fail.
    }
    let ids = |pred: &dyn Fn(Cell) -> bool| -> Vec<u32> {
        let mut v: Vec<u32> = group
            .iter()
            .filter(|v| pred(v.cell))
            .map(|v| v.sysid)
            .collect();
        v.sort_unstable();
        v
    };
    for q in Quadrant::ALL {
        let vs = ids(&|c| c.in_quadrant(q));
        if vs.len() > Rule::Quadrant.limit() {
            out.push(Violation {
                level,
                rule: Rule::Quadrant,
                region: q.name().to_string(),
                vehicles: vs,
            });
        }
    }
    for q in Quadrant::ALL {
        let r = q.next();
        let vs = ids(&|c| c.in_quadrant(q) || c.in_quadrant(r));
        if vs.len() > Rule::AdjacentQuadrants.limit() {
            out.push(Violation {
                level,
                rule: Rule::AdjacentQuadrants,
                region: format!("{}+{}", q.name(), r.name()),
                vehicles: vs,
            });
        }
    }
    if group.len() > Rule::Level.limit() {
        out.push(Violation {
            level,
            rule: Rule::Level,
            region: "all".to_string(),
            vehicles: ids(&|_| true),
        });
    }
}

/// A maximum assignment of distinct semi-axes to the cells of one level
/// (Kuhn's augmenting paths; at most four cells can be matched). Cells are
/// tried in order, so earlier cells are preferred.
pub fn assign_axes(cells: &[Cell]) -> Vec<Option<SemiAxis>> {
    let mut owner: [Option<usize>; 4] = [None; 4];
    let options: Vec<Vec<usize>> = cells
        .iter()
        .map(|c| (0..4).filter(|&a| c.can_reach(SemiAxis::ALL[a])).collect())
        .collect();
    fn augment(
        i: usize,
        options: &[Vec<usize>],
        owner: &mut [Option<usize>; 4],
        seen: &mut [bool; 4],
    ) -> bool {
        for &a in &options[i] {
            if seen[a] {
                continue;
            }
            seen[a] = true;
            if owner[a].is_none_or(|j| augment(j, options, owner, seen)) {
                owner[a] = Some(i);
                return true;
            }
        }
        false
    }
    let mut matched = 0;
    for i in 0..cells.len() {
        if matched == 4 {
            break;
        }
        let mut seen = [false; 4];
        if augment(i, &options, &mut owner, &mut seen) {
            matched += 1;
        }
    }
    let mut out = vec![None; cells.len()];
    for (a, o) in owner.iter().enumerate() {
        if let Some(i) = *o {
            out[i] = Some(SemiAxis::ALL[a]);
        }
    }
    // Inside each quadrant the vehicle nearer an axis must take that axis,
    // or the two legs cross. Both can reach both axes whenever a swap is
    // needed (the nearer-to-A one cannot lie on B's line, and vice versa).
    for q in Quadrant::ALL {
        let [a, b] = q.semi_axes();
        let ia = out.iter().position(|&x| x == Some(a));
        let ib = out.iter().position(|&x| x == Some(b));
        if let (Some(ia), Some(ib)) = (ia, ib) {
            let (ca, cb) = (cells[ia], cells[ib]);
            if ca.in_quadrant(q) && cb.in_quadrant(q) && dist_to_axis(ca, a) > dist_to_axis(cb, a) {
                out.swap(ia, ib);
            }
        }
    }
    out
}

/// Distance (cells) from a cell to the line of a semi-axis.
fn dist_to_axis(c: Cell, a: SemiAxis) -> u32 {
    match a {
        SemiAxis::East | SemiAxis::West => c.y.unsigned_abs(),
        SemiAxis::North | SemiAxis::South => c.x.unsigned_abs(),
    }
}

/// The two-leg geodesic from `start` that first moves onto the line of the
/// semi-axis `a` and then along it to the terminal, with `holds` hold steps
/// at the start.
pub fn two_leg(sysid: u32, start: Cell, a: SemiAxis, holds: u32) -> VehiclePath {
    let along_x = Run {
        dx: -start.x.signum() as i8,
        dy: 0,
        len: start.x.unsigned_abs(),
    };
    let along_y = Run {
        dx: 0,
        dy: -start.y.signum() as i8,
        len: start.y.unsigned_abs(),
    };
    let hold = Run {
        dx: 0,
        dy: 0,
        len: holds,
    };
    let legs = match a {
        SemiAxis::North | SemiAxis::South => [hold, along_x, along_y],
        SemiAxis::East | SemiAxis::West => [hold, along_y, along_x],
    };
    VehiclePath::new(sysid, start, legs)
}

/// Conflict-free zero-hold paths for one level's vehicles, or `None` when
/// the level violates Assumption 3.1 (no perfect semi-axis assignment).
pub fn constructive_paths(group: &[Vehicle]) -> Option<Vec<VehiclePath>> {
    if group.len() > 4 {
        return None;
    }
    let cells: Vec<Cell> = group.iter().map(|v| v.cell).collect();
    let axes = assign_axes(&cells);
    group
        .iter()
        .zip(axes)
        .map(|(v, a)| a.map(|a| two_leg(v.sysid, v.cell, a, 0)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hierarchy::discrete::{DiscretePlan, Policy, p2};

    use crate::hierarchy::discrete::test_util::v;

    fn plan_of(paths: Vec<VehiclePath>) -> DiscretePlan {
        crate::hierarchy::discrete::test_util::plan_of(Policy::Refuse, paths)
    }

    #[test]
    fn the_three_figures_are_blocked_by_their_rule() {
        // Figure 1 (a): three vehicles at level 3 in one quadrant.
        let a = check_assumption(&[v(1, 3, 0), v(2, 2, 1), v(3, 1, 2)]);
        assert_eq!(a.len(), 1, "{a:?}");
        assert_eq!((a[0].rule, a[0].region.as_str()), (Rule::Quadrant, "NE"));
        // (b): five vehicles on one level, no quadrant or half-plane overfull.
        let b = check_assumption(&[
            v(1, 2, 1),
            v(2, 1, 2),
            v(3, -1, 2),
            v(4, -2, -1),
            v(5, 1, -2),
        ]);
        assert_eq!(b.len(), 1, "{b:?}");
        assert_eq!((b[0].rule, b[0].vehicles.len()), (Rule::Level, 5));
        // (c): four vehicles on one level in two adjacent quadrants.
        let c = check_assumption(&[v(1, 3, 0), v(2, 1, 2), v(3, -1, 2), v(4, -3, 0)]);
        assert_eq!(c.len(), 1, "{c:?}");
        assert_eq!(c[0].rule, Rule::AdjacentQuadrants);
        assert_eq!(c[0].region, "NE+NW");
        assert_eq!(c[0].vehicles, vec![1, 2, 3, 4]);
        assert!(
            c[0].to_string()
                .contains("rule adjacent_quadrants: at most 3")
        );
    }

    #[test]
    fn closed_quadrants_count_axis_vehicles_twice() {
        // (0,3) is in NE and NW: NE holds three with the closed reading.
        let a = check_assumption(&[v(1, 0, 3), v(2, 1, 2), v(3, 3, 0)]);
        assert_eq!(a.len(), 1);
        assert_eq!(a[0].region, "NE");
        // Four on one level, one per semi-axis: allowed.
        assert!(check_assumption(&[v(1, 0, 3), v(2, 3, 0), v(3, 0, -3), v(4, -3, 0)]).is_empty());
    }

    #[test]
    fn constructive_paths_swap_crossing_legs() {
        // (1,2) must take North and (2,1) East, whatever the matching tried first.
        for fleet in [[v(1, 2, 1), v(2, 1, 2)], [v(1, 1, 2), v(2, 2, 1)]] {
            let paths = constructive_paths(&fleet).unwrap();
            let r = p2(&plan_of(paths));
            assert!(r.ok(), "{r:?}");
        }
    }

    #[test]
    fn two_leg_shapes() {
        let p = two_leg(1, Cell::new(-2, 3), SemiAxis::North, 1);
        let cells: Vec<Cell> = p.cells().collect();
        assert_eq!(
            cells,
            [(-2, 3), (-2, 3), (-1, 3), (0, 3), (0, 2), (0, 1), (0, 0)]
                .map(|(x, y)| Cell::new(x, y))
        );
        assert_eq!(p.holds(), 1);
    }
}
