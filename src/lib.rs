//! mavdock: a MAVLink ground-station bridge that brings many vehicles to one
//! terminal on provably conflict-free paths.
//!
//! # Layout
//!
//! One concept per module; each module's header says what it is and what it
//! may depend on. `docs/architecture.md` has the same map with the
//! dependency rules.
//!
//! The planning core, pure (no tokio, sockets, clock or files):
//!
//! - [`hierarchy`]: the three levels and their predicates, each a public
//!   function that checks any plan: Level 2 ([`hierarchy::discrete`], P2),
//!   Level 1 ([`hierarchy::spline`], [`hierarchy::separation`], P1;
//!   [`hierarchy::capability`] against the vehicles' limits), Level 0
//!   ([`hierarchy::flight`], P0), planning from measured states
//!   ([`hierarchy::start`]) and sampling splines into metres and seconds
//!   ([`hierarchy::sample`]).
//! - [`planner`]: the one pipeline over the core: a fleet's state and the
//!   config → Level 2, P2, Level 1, P1 and the vehicles' limits → a
//!   [`planner::CertifiedPlan`] (the only plan that may be flown) or a typed
//!   [`planner::Refusal`]. Pure too; knows no exit codes.
//!
//! The MAVLink side, which knows nothing of planning (never imports
//! [`hierarchy`]):
//!
//! - [`link`]: endpoints and routing by system id, fleet state, the I/O-free
//!   state machines (mission upload and download, commands, parameters,
//!   stream bring-up), signing, forwarding, tlogs; [`link::hub`] is the thin
//!   async part that owns the sockets and drives them.
//! - [`mission`]: the neutral mission model and its files (QGroundControl
//!   `.plan`, `QGC WPL 110`).
//!
//! Orchestration and the edges:
//!
//! - [`bridge`]: a flight from live telemetry to docked vehicles (wait,
//!   snapshot, plan, upload, start, setpoints, monitor, report), the
//!   in-process demo and replay of recorded flights; the only module that
//!   uses `mavdock_sitl` (for the demo).
//! - [`config`]: the TOML schema, defaults, scenario overlays, validation.
//! - [`report`]: renders the pipeline's result (JSON documents, print-out)
//!   and the flight plots; [`plot`]: Level 1
//!   pictures; [`web`]: the operator's live page and flight files.
//! - [`cli`]: clap definitions, one thin file per subcommand; [`exit`]: the
//!   exit codes, and the map from each module's error type (the core's and
//!   the planner's included) to them that the binary's `main` applies at
//!   the edge.
//! - [`geo`] (WGS84 ↔ local ENU), [`timing`] (seconds from outside to
//!   `Duration`s without a panic), [`num`] (numbers printed back readable).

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
pub mod planner;
pub mod plot;
pub mod report;
pub mod timing;
pub mod web;
