//! mavdock: a MAVLink ground-station bridge that brings many vehicles to one
//! terminal on provably conflict-free paths.
//!
//! Layers (each module header says what it may depend on):
//! - [`hierarchy`]: the pure planning core (no tokio, sockets, clock or files).
//! - `link`: MAVLink endpoints, fleet state, protocol state machines, tlog.
//!   Knows nothing of planning.
//! - `bridge`: orchestration; the only place that spawns tasks.
//! - `cli`: clap definitions, one file per subcommand.

pub mod bridge;
pub mod cli;
pub mod config;
pub mod exit;
#[doc(hidden)]
pub mod fuzzing;
pub mod geo;
pub mod hierarchy;
pub mod link;
pub mod mission;
pub mod num;
pub mod plot;
pub mod report;
pub mod timing;
pub mod web;
