//! The planning hierarchy: a pure core with no tokio, no sockets, no clock and
//! no file I/O, so it can be tested and benchmarked alone.
//!
//! One module per level, each with its predicate as a public function that
//! checks any plan, however it was made:
//! - Level 2 (`discrete`): strings of cells, predicate P2.
//! - Level 1 (`spline`, `separation`): monotone smoothing splines, predicate P1;
//!   `capability`: the splines' speed and acceleration against the vehicles'.
//! - Level 0 (`flight`): what the vehicles fly, predicate P0 on trajectories;
//!   `sample`: a spline as timed points in metres and seconds, for missions.
//!
//! Shared by the levels: `grid` (cells, levels, quadrants, the map Z) and
//! `start` (planning from measured positions and velocities: rest points,
//! the settle phase, crowded cells).

pub mod capability;
pub mod discrete;
pub mod flight;
pub mod grid;
pub mod sample;
pub mod separation;
pub mod spline;
pub mod start;
