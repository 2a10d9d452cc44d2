use mavdock::hierarchy::spline::{EndCondition, Params, Problem, solve};
use rand::{RngExt, SeedableRng};
fn path(n: usize, seed: u64) -> Problem {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let moves = n - 1;
    let holds = moves / 8;
    let d = moves - holds;
    let dx = d / 2;
    let mut c = [-(dx as i32), -((d - dx) as i32)];
    let mut cells = vec![c];
    let mut hold_left = holds;
    for step in 0..moves {
        let left = moves - step;
        if hold_left > 0 && rng.random_range(0..left) < hold_left && step > 0 {
            hold_left -= 1;
        } else if c[0] != 0 && (c[1] == 0 || rng.random_range(0..2) == 0) {
            c[0] += 1;
        } else {
            c[1] += 1;
        }
        cells.push(c);
    }
    while *cells.last().unwrap() != [0, 0] {
        let mut c = *cells.last().unwrap();
        if c[0] != 0 { c[0] += 1; } else { c[1] += 1; }
        cells.push(c);
    }
    let waypoints: Vec<[f64; 2]> = cells.iter().map(|c| [f64::from(c[0]), f64::from(c[1])]).collect();
    Problem { p0: waypoints[0], v0: [0.0, 0.0], waypoints }
}
#[test]
fn prof() {
    let params = Params { tau: 100.0, epsilon: 0.1, end: EndCondition::Dock };
    for n in [10usize, 50] {
        let p = path(n, n as u64);
        let t = std::time::Instant::now();
        let s = solve(0, &p, &params).unwrap();
        eprintln!("n={n} total={:?} obj={} one_cubic={} refinements={} pieces={}", t.elapsed(), s.objective, s.objective_one_cubic, s.refinements, s.spline.pieces.len());
    }
}
