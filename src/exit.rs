//! Process exit codes: one distinct code per kind of outcome, so scripts can
//! tell a blocked fleet from a bad config from a lost link.
//!
//! Depends on nothing but the error types of the modules it classifies.

/// A plan satisfying the predicates was produced, or the command succeeded.
pub const OK: u8 = 0;
/// An unexpected failure (a bug, or an I/O error not attributed to input).
pub const FAILURE: u8 = 1;
/// Bad input: a malformed config, a corrupt file, a duplicate cell, a NaN.
pub const BAD_INPUT: u8 = 2;
/// The fleet is blocked (Assumption 3.1 fails) and the policy is `refuse`.
pub const BLOCKED: u8 = 3;
/// A plan was made but fails a safety predicate (P1 separation, an
/// infeasible spline): nothing was or will be uploaded.
pub const UNSAFE: u8 = 4;
/// The link failed: a vehicle did not answer, a timeout, a lost vehicle.
pub const LINK: u8 = 5;
/// A vehicle answered but refused (a mission NACK, a command DENIED).
pub const REJECTED: u8 = 6;

/// Implemented by every module's error type: which exit code it means.
pub trait Coded {
    fn exit_code(&self) -> u8;
}

/// The exit code for an error: the first cause in its chain whose type is
/// known to carry one, else [`FAILURE`].
pub fn code_of(err: &anyhow::Error) -> u8 {
    for cause in err.chain() {
        // One line per module error type that implements `Coded`.
        if let Some(code) = coded(cause) {
            return code;
        }
    }
    FAILURE
}

fn coded(cause: &(dyn std::error::Error + 'static)) -> Option<u8> {
    macro_rules! try_types {
        ($($t:ty),* $(,)?) => {
            $( if let Some(e) = cause.downcast_ref::<$t>() { return Some(e.exit_code()); } )*
        };
    }
    // Add each module's error type here.
    try_types!(
        crate::config::ConfigError,
        crate::hierarchy::discrete::PlanError,
        crate::hierarchy::spline::SplineError,
        crate::hierarchy::spline::FleetError,
        crate::hierarchy::separation::P1Violation,
        crate::hierarchy::capability::CapabilityError,
        crate::hierarchy::sample::SampleError,
        crate::hierarchy::start::StartError,
        crate::plot::PlotError,
        crate::link::settings::SettingsError,
        crate::link::signing::SigningError,
        crate::link::endpoint::EndpointError,
        crate::link::tlog::TlogError,
        crate::link::transfer::MissionError,
        crate::link::command::CommandError,
        crate::link::hub::HubError,
        crate::mission::MissionFileError,
        crate::bridge::BridgeError,
        crate::bridge::replay::ReplayError,
        crate::cli::verify::ReportError,
        crate::cli::replay::PlanTimeError,
        crate::timing::DurationError,
        crate::bridge::demo::DemoOptionError,
        crate::bridge::mission::MissionDeviation,
        crate::cli::InputError,
    );
    None
}
