//! `mavdock spline`: the Level 1 method on its own for one axis, as in the
//! paper's Figure 2. Thin: the work is in `hierarchy::spline` and `plot`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::exit;
use crate::hierarchy::spline::{self, EndCondition, Params, Problem};

#[derive(Debug, Args)]
pub struct SplineArgs {
    /// Waypoints (cell centres) at t = 0, 1, 2, ..., comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        required = true
    )]
    pub waypoints: Vec<f64>,
    /// Waypoint weight τ.
    #[arg(long, default_value_t = 100.0)]
    pub tau: f64,
    /// Initial position x(0), cells (default: the first waypoint).
    #[arg(long, allow_negative_numbers = true)]
    pub x0: Option<f64>,
    /// Initial velocity, cells/step (clipped toward the terminal).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub v0: f64,
    /// Tracking bound ε, cells: the knot interval is ξ_k ± (1/2 − ε).
    #[arg(long, default_value_t = 0.0)]
    pub epsilon: f64,
    /// End condition: at the terminal at rest, or free.
    #[arg(long, value_enum, default_value_t = EndCondition::Dock)]
    pub end: EndCondition,
    /// Acceleration ramp, steps (in [0, 0.5)): start and dock with zero
    /// acceleration, reached over this long (0: none).
    #[arg(long, default_value_t = 0.0)]
    pub ramp_steps: f64,
    /// Write objective and knot states as JSON.
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
    /// Draw x(t) and dx/dt(t) with the waypoints as SVG.
    #[arg(long, value_name = "OUT")]
    pub svg: Option<PathBuf>,
}

#[derive(Debug, serde::Serialize)]
struct KnotJson {
    t: f64,
    x: f64,
    v: f64,
}

#[derive(Debug, serde::Serialize)]
struct SplineJson {
    objective: f64,
    energy: f64,
    penalty: f64,
    objective_one_cubic_per_interval: f64,
    refinements: usize,
    refinement_status: Option<String>,
    v0_clipped: bool,
    knots: Vec<KnotJson>,
    pieces: Vec<spline::Piece>,
}

pub fn run(args: SplineArgs) -> anyhow::Result<u8> {
    let x0 = args
        .x0
        .or(args.waypoints.first().copied())
        .context("--waypoints needs at least one value")?;
    // Level 1 is monotone: the waypoints approach 0 and never cross it.
    if let Some(w) = args.waypoints.iter().find(|w| !w.is_finite()) {
        Err(super::InputError(format!(
            "--waypoints must be finite, got {w}"
        )))?;
    }
    if let Some(k) = (1..args.waypoints.len()).find(|&k| {
        let (a, b) = (args.waypoints[k - 1], args.waypoints[k]);
        b.abs() > a.abs() || a * b < 0.0
    }) {
        Err(super::InputError(format!(
            "--waypoints must approach 0 monotonically (never farther, never across 0): waypoint {k} is {} after {}",
            args.waypoints[k],
            args.waypoints[k - 1]
        )))?;
    }
    let problem = Problem {
        waypoints: args.waypoints.iter().map(|&w| [w, 0.0]).collect(),
        p0: [x0, 0.0],
        v0: [args.v0, 0.0],
    };
    let params = Params {
        tau: args.tau,
        epsilon: args.epsilon,
        end: args.end,
        ramp_steps: args.ramp_steps,
    };
    let sol = spline::solve(0, &problem, &params)?;
    if sol.v0_clipped[0] {
        println!(
            "note: initial velocity {} moves away from the terminal; clipped to 0",
            args.v0
        );
    }
    println!(
        "objective {:.9} (energy {:.9} + penalty {:.9}); one cubic per interval: {:.9}; {} refinement round(s)",
        sol.objective, sol.energy, sol.penalty, sol.objective_one_cubic, sol.refinements
    );
    if let Some(why) = &sol.refinement_status {
        println!("note: refinement stopped early: {why}");
    }
    let knots: Vec<KnotJson> = sol
        .knot_states()
        .into_iter()
        .map(|(t, p, v)| KnotJson {
            t,
            x: p[0],
            v: v[0],
        })
        .collect();
    for k in &knots {
        println!("  t {:>4}  x {:>12.6}  v {:>10.6}", k.t, k.x, k.v);
    }
    if let Some(out) = &args.json {
        let doc = SplineJson {
            objective: sol.objective,
            energy: sol.energy,
            penalty: sol.penalty,
            objective_one_cubic_per_interval: sol.objective_one_cubic,
            refinements: sol.refinements,
            refinement_status: sol.refinement_status.clone(),
            v0_clipped: sol.v0_clipped[0],
            knots,
            pieces: sol.spline.pieces.clone(),
        };
        std::fs::write(out, serde_json::to_string_pretty(&doc)? + "\n")
            .with_context(|| format!("cannot write {}", out.display()))?;
    }
    if let Some(out) = &args.svg {
        crate::plot::spline_1d_svg(out, &sol.spline, &args.waypoints, args.epsilon)?;
    }
    Ok(exit::OK)
}
