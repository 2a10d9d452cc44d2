//! The exact `hold` planner: A* over joint positions, cost = hold steps
//! (see the parent module's header). Small fleets only: the state space
//! grows exponentially with the vehicles.
//!
//! Pure; depends on [`crate::hierarchy::grid`] and the parent module.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};

use super::super::{Vehicle, VehiclePath};
use super::dock_rate_bound;
use crate::hierarchy::grid::{Cell, TERMINAL};

/// The minimum-hold plan by A* over joint positions, or `None` when more
/// than `max_states` states would be stored.
pub fn exact_joint(fleet: &[Vehicle], max_states: usize) -> Option<Vec<VehiclePath>> {
    let n = fleet.len();
    let start: Vec<Cell> = fleet.iter().map(|v| v.cell).collect();
    let h = |s: &[Cell]| {
        let mut ls: Vec<u32> = s.iter().map(|c| c.level()).collect();
        dock_rate_bound(&mut ls)
    };
    // Arena of states: positions, parent, best cost.
    let mut states: Vec<(Vec<Cell>, usize, u64)> = vec![(start.clone(), usize::MAX, 0)];
    let mut index: HashMap<Vec<Cell>, usize> = HashMap::from([(start.clone(), 0)]);
    let mut heap = BinaryHeap::from([Reverse((h(&start), 0u64, 0usize))]);
    let mut next: Vec<Cell> = vec![TERMINAL; n];
    let mut succ: Vec<(Vec<Cell>, u64)> = Vec::new();
    while let Some(Reverse((_, g, i))) = heap.pop() {
        if g > states[i].2 {
            continue; // stale entry
        }
        if states[i].0.iter().all(|&c| c == TERMINAL) {
            return Some(reconstruct(fleet, &states, i));
        }
        succ.clear();
        let cur = states[i].0.clone();
        successors(&cur, 0, 0, &mut next, &mut succ);
        for (s, cost) in succ.drain(..) {
            let ng = g + cost;
            match index.get(&s) {
                Some(&j) if states[j].2 <= ng => {}
                Some(&j) => {
                    states[j].1 = i;
                    states[j].2 = ng;
                    heap.push(Reverse((ng + h(&s), ng, j)));
                }
                None => {
                    if states.len() >= max_states {
                        return None;
                    }
                    let j = states.len();
                    heap.push(Reverse((ng + h(&s), ng, j)));
                    index.insert(s.clone(), j);
                    states.push((s, i, ng));
                }
            }
        }
    }
    None // unreachable: waiting in place always leads to the goal eventually
}

/// All joint successors of `cur` (each vehicle holds or moves inward; docked
/// ones stay), with no two vehicles in one non-terminal cell; cost = holds.
fn successors(
    cur: &[Cell],
    k: usize,
    holds: u64,
    next: &mut Vec<Cell>,
    out: &mut Vec<(Vec<Cell>, u64)>,
) {
    if k == cur.len() {
        if holds < cur.iter().filter(|&&c| c != TERMINAL).count() as u64 {
            out.push((next.clone(), holds)); // everyone holding is a self-loop
        }
        return;
    }
    let c = cur[k];
    let free = |x: Cell, next: &[Cell]| x == TERMINAL || !next[..k].contains(&x);
    if c == TERMINAL {
        next[k] = TERMINAL;
        successors(cur, k + 1, holds, next, out);
        return;
    }
    for nb in c.inward_neighbours() {
        if free(nb, next) {
            next[k] = nb;
            successors(cur, k + 1, holds, next, out);
        }
    }
    if free(c, next) {
        next[k] = c;
        successors(cur, k + 1, holds + 1, next, out);
    }
}

fn reconstruct(
    fleet: &[Vehicle],
    states: &[(Vec<Cell>, usize, u64)],
    goal: usize,
) -> Vec<VehiclePath> {
    let mut chain = vec![goal];
    let mut cur = goal;
    while states[cur].1 != usize::MAX {
        cur = states[cur].1;
        chain.push(cur);
    }
    chain.reverse();
    fleet
        .iter()
        .enumerate()
        .map(|(k, v)| {
            let mut cells: Vec<Cell> = Vec::new();
            for &s in &chain {
                let c = states[s].0[k];
                cells.push(c);
                if c == TERMINAL {
                    break;
                }
            }
            VehiclePath::from_cells(v.sysid, &cells)
        })
        .collect()
}
