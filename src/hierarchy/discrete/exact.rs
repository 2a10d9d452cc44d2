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
    solve_level_forced(cells, &[])
}

/// [`solve_level`] with start constraints: `forced[i]`, when `Some(c)`,
/// is the only cell vehicle i may move to at step 1 (a vehicle whose in-cell
/// offset is past the disc of its row or column must first move on that
/// axis). `forced` may be shorter than `cells` (missing = free). Still
/// exact: the start cells of one level are left only by their own vehicle,
/// so dropping a start's other arc removes exactly the paths it forbids.
pub fn solve_level_forced(cells: &[Cell], forced: &[Option<Cell>]) -> LevelSolution {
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
        let only = if i < cells.len() {
            forced.get(i).copied().flatten()
        } else {
            None
        };
        if c.level() == 1 && only.is_none_or(|o| o == TERMINAL) {
            g.add(2 * i + 1, t);
        }
        for nb in c.inward_neighbours() {
            if only.is_some_and(|o| o != nb) {
                continue;
            }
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

    /// Every geodesic path from `c` to the terminal.
    fn all_paths(c: Cell) -> Vec<Vec<Cell>> {
        if c == TERMINAL {
            return vec![vec![TERMINAL]];
        }
        c.inward_neighbours()
            .flat_map(|n| {
                all_paths(n).into_iter().map(move |mut p| {
                    p.insert(0, c);
                    p
                })
            })
            .collect()
    }

    /// The brute-force reference: some choice of one allowed path per
    /// vehicle with no shared non-terminal cell at any step.
    fn brute_force(cells: &[Cell], forced: &[Option<Cell>]) -> bool {
        let options: Vec<Vec<Vec<Cell>>> = cells
            .iter()
            .zip(forced)
            .map(|(&c, f)| {
                all_paths(c)
                    .into_iter()
                    .filter(|p| f.is_none_or(|f| p[1] == f))
                    .collect()
            })
            .collect();
        fn go(options: &[Vec<Vec<Cell>>], chosen: &mut Vec<Vec<Cell>>) -> bool {
            let Some((first, rest)) = options.split_first() else {
                return true;
            };
            for p in first {
                let clash = chosen
                    .iter()
                    .any(|q| p.iter().zip(q).any(|(a, b)| a == b && *a != TERMINAL));
                if !clash {
                    chosen.push(p.clone());
                    if go(rest, chosen) {
                        return true;
                    }
                    chosen.pop();
                }
            }
            false
        }
        go(&options, &mut Vec::new())
    }

    #[test]
    fn forced_first_moves_agree_with_brute_force_on_levels_1_to_4() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed_0016);
        let mut checked = [0usize; 2];
        for _ in 0..4000 {
            let d: i32 = rng.random_range(1..=4);
            let mut level: Vec<Cell> = Vec::new();
            for i in 0..d {
                level.extend([
                    Cell::new(d - i, i),
                    Cell::new(-i, d - i),
                    Cell::new(-(d - i), -i),
                    Cell::new(i, -(d - i)),
                ]);
            }
            let n = rng.random_range(1..=5usize.min(level.len()));
            let mut cells = Vec::new();
            while cells.len() < n {
                let c = level[rng.random_range(0..level.len())];
                if !cells.contains(&c) {
                    cells.push(c);
                }
            }
            let forced: Vec<Option<Cell>> = cells
                .iter()
                .map(|c| {
                    let nbs: Vec<Cell> = c.inward_neighbours().collect();
                    match rng.random_range(0..3) {
                        0 => None,
                        k => nbs.get(k - 1).copied(),
                    }
                })
                .collect();
            let reference = brute_force(&cells, &forced);
            match solve_level_forced(&cells, &forced) {
                LevelSolution::Paths(ps) => {
                    assert!(reference, "{cells:?} {forced:?}: max-flow found {ps:?}");
                    for (p, f) in ps.iter().zip(&forced) {
                        assert!(f.is_none_or(|f| p[1] == f), "{p:?} ignores {f:?}");
                    }
                    for (a, pa) in ps.iter().enumerate() {
                        for pb in &ps[a + 1..] {
                            assert!(
                                pa.iter().zip(pb).all(|(x, y)| x != y || *x == TERMINAL),
                                "{pa:?} and {pb:?} meet"
                            );
                        }
                    }
                    checked[0] += 1;
                }
                LevelSolution::Blocked { .. } => {
                    assert!(!reference, "{cells:?} {forced:?}: brute force has paths");
                    checked[1] += 1;
                }
            }
        }
        // Both answers occur often enough for the comparison to mean something.
        assert!(checked[0] > 500 && checked[1] > 200, "{checked:?}");
    }
}
