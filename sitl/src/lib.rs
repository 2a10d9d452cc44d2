//! mavdock-sitl: a multi-vehicle, ArduPilot-like MAVLink simulator over UDP.
//!
//! Independent of the `mavdock` crate on purpose: a protocol mistake must not be
//! mirrored on both sides of the link.
