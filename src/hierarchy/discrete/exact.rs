//! The exact per-level solver: vertex-disjoint geodesic paths in the
//! time-expanded graph of one level, by max-flow.
//!
//! Vehicles of level d reach level d − k at step k, so the layer of step k is
//! the set of cells of level d − k and "vertex-disjoint in the time-expanded
//! graph" is "cell-disjoint" (the terminal excepted). Each cell is split into
//! an in- and an out-node joined by a unit arc; arcs follow the geodesic
//! moves; the source feeds the start cells and the level-1 cells drain into
//! the sink. A flow equal to the number of vehicles gives the paths; a smaller
//! maximum flow is the proof that none exist (by max-flow/min-cut, some set
//! of fewer cells than vehicles meets every path).
//!
//! Cost O(d² · n) for n ≤ 4 augmentations: the ground truth for tests and for
//! [`super::Solver::Exact`], not the fast path. Pure.

use std::collections::{HashMap, VecDeque};

use crate::hierarchy::grid::{Cell, TERMINAL};

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LevelSolution {
    /// One path per input cell, in input order: cells from the start (step 0)
    /// to the terminal (step d).
    Paths(Vec<Vec<Cell>>),
    /// No disjoint paths exist: at most `max_disjoint` vehicles can dock.
    Blocked { max_disjoint: usize },
}

#[derive(Debug, Clone, Copy)]
struct Edge {
    to: usize,
    cap: u8,
    forward: bool,
    rev: usize,
}

struct Graph {
    adj: Vec<Vec<Edge>>,
}

impl Graph {
    fn add(&mut self, a: usize, b: usize) {
        let ra = self.adj[b].len();
        let rb = self.adj[a].len();
        self.adj[a].push(Edge {
            to: b,
            cap: 1,
            forward: true,
            rev: ra,
        });
        self.adj[b].push(Edge {
            to: a,
            cap: 0,
            forward: false,
            rev: rb,
        });
    }

    /// One BFS augmenting path of unit capacity; false when none is left.
    fn augment(&mut self, s: usize, t: usize) -> bool {
        let mut prev: Vec<Option<(usize, usize)>> = vec![None; self.adj.len()];
        let mut q = VecDeque::from([s]);
        let mut seen = vec![false; self.adj.len()];
        seen[s] = true;
        while let Some(u) = q.pop_front() {
            if u == t {
                break;
            }
            for (i, e) in self.adj[u].iter().enumerate() {
                if e.cap > 0 && !seen[e.to] {
                    seen[e.to] = true;
                    prev[e.to] = Some((u, i));
                    q.push_back(e.to);
                }
            }
        }
        if !seen[t] {
            return false;
        }
        let mut v = t;
        while let Some((u, i)) = prev[v] {
            let e = self.adj[u][i];
            self.adj[u][i].cap -= 1;
            self.adj[v][e.rev].cap += 1;
            v = u;
        }
        true
    }
}

/// Solves one level exactly. `cells` must be distinct cells of one level
/// d ≥ 1; otherwise the result is `Blocked { max_disjoint: 0 }`.
pub fn solve_level(cells: &[Cell]) -> LevelSolution {
    if cells.is_empty() {
        return LevelSolution::Paths(Vec::new());
    }
    let d = cells[0].level();
    let distinct = {
        let mut s = cells.to_vec();
        s.sort_unstable();
        s.windows(2).all(|w| w[0] != w[1])
    };
    if d == 0 || !distinct || cells.iter().any(|c| c.level() != d) {
        return LevelSolution::Blocked { max_disjoint: 0 };
    }
    // Index the cells reachable from the starts (levels 1..=d).
    let mut index: HashMap<Cell, usize> = HashMap::new();
    let mut order: Vec<Cell> = Vec::new();
    let mut q: VecDeque<Cell> = cells.iter().copied().collect();
    for &c in cells {
        index.insert(c, order.len());
        order.push(c);
    }
    while let Some(c) = q.pop_front() {
        for n in c.inward_neighbours() {
            if n != TERMINAL && !index.contains_key(&n) {
                index.insert(n, order.len());
                order.push(n);
                q.push_back(n);
            }
        }
    }
    let n = order.len();
    let (s, t) = (2 * n, 2 * n + 1);
    let mut g = Graph {
        adj: vec![Vec::new(); 2 * n + 2],
    };
    for (i, &c) in order.iter().enumerate() {
        g.add(2 * i, 2 * i + 1);
        if c.level() == 1 {
            g.add(2 * i + 1, t);
        }
        for nb in c.inward_neighbours() {
            if let Some(&j) = index.get(&nb) {
                g.add(2 * i + 1, 2 * j);
            }
        }
    }
    for i in 0..cells.len() {
        g.add(s, 2 * i);
    }
    let mut flow = 0;
    while flow < cells.len() && g.augment(s, t) {
        flow += 1;
    }
    if flow < cells.len() {
        return LevelSolution::Blocked { max_disjoint: flow };
    }
    // Follow the saturated forward arcs from every start.
    let paths = (0..cells.len())
        .map(|i| {
            let mut path = vec![order[i]];
            let mut u = 2 * i + 1;
            loop {
                let next = g.adj[u]
                    .iter()
                    .find(|e| e.forward && e.cap == 0)
                    .map(|e| e.to);
                match next {
                    Some(x) if x == t => break,
                    Some(x) => {
                        let j = x / 2;
                        path.push(order[j]);
                        u = 2 * j + 1;
                    }
                    None => break, // unreachable with a full flow
                }
            }
            path.push(TERMINAL);
            path
        })
        .collect();
    LevelSolution::Paths(paths)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simple_levels() {
        let sol = solve_level(&[Cell::new(2, 1), Cell::new(1, 2)]);
        let LevelSolution::Paths(p) = sol else {
            panic!("{sol:?}")
        };
        assert_eq!(p.len(), 2);
        assert!(
            p.iter()
                .all(|x| x.len() == 4 && *x.last().unwrap() == TERMINAL)
        );
        // Figure 1 (a): three in one closed quadrant.
        assert_eq!(
            solve_level(&[Cell::new(3, 0), Cell::new(2, 1), Cell::new(1, 2)]),
            LevelSolution::Blocked { max_disjoint: 2 }
        );
        // Bad input is not a panic.
        assert_eq!(
            solve_level(&[Cell::new(3, 0), Cell::new(1, 1)]),
            LevelSolution::Blocked { max_disjoint: 0 }
        );
    }
}
