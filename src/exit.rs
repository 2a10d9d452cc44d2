//! Process exit codes: one distinct code per kind of outcome, so scripts can
//! tell a blocked fleet from a bad config from a lost link.
//!
//! Depends on nothing but the error types of the modules it classifies.
//! The planning core (`hierarchy`) and the pipeline (`planner`) know no
//! exit codes: their errors are mapped here, at the edge, by the functions
//! below; the other modules' errors implement [`Coded`].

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
    macro_rules! try_mapped {
        ($($t:ty => $f:expr),* $(,)?) => {
            $( if let Some(e) = cause.downcast_ref::<$t>() { return Some($f(e)); } )*
        };
    }
    // The core's and the pipeline's errors, mapped here.
    try_mapped!(
        crate::hierarchy::discrete::PlanError => of_plan,
        crate::hierarchy::spline::SplineError => of_spline,
        crate::hierarchy::spline::FleetError => of_fleet,
        crate::hierarchy::separation::P1Violation => |_| UNSAFE,
        crate::hierarchy::capability::CapabilityError => |_| UNSAFE,
        crate::hierarchy::sample::SampleError => |_| BAD_INPUT,
        crate::hierarchy::start::StartError => of_start,
        crate::planner::Refusal => of_refusal,
        crate::planner::WideSysid => |_| BAD_INPUT,
        crate::planner::PlannerError => of_planner,
    );
    // Add each other module's error type here.
    try_types!(
        crate::config::ConfigError,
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

/// Level 2's errors: a solver disagreement is a bug; the rest is input.
pub fn of_plan(e: &crate::hierarchy::discrete::PlanError) -> u8 {
    match e {
        crate::hierarchy::discrete::PlanError::SolverDisagreement { .. } => FAILURE,
        _ => BAD_INPUT,
    }
}

/// A vehicle's spline: bad input, or no safe spline.
pub fn of_spline(e: &crate::hierarchy::spline::SplineError) -> u8 {
    use crate::hierarchy::spline::SplineError as E;
    match e {
        E::BadInput { .. } => BAD_INPUT,
        E::Infeasible { .. } | E::Solver { .. } => UNSAFE,
    }
}

/// The fleet at Level 1: a bad rho is input; the rest is unsafe.
pub fn of_fleet(e: &crate::hierarchy::spline::FleetError) -> u8 {
    use crate::hierarchy::spline::FleetError as E;
    match e {
        E::Spline(e) => of_spline(e),
        E::BadRho(_) => BAD_INPUT,
        _ => UNSAFE,
    }
}

/// Planning from measured states.
pub fn of_start(e: &crate::hierarchy::start::StartError) -> u8 {
    use crate::hierarchy::start::StartError as E;
    match e {
        E::Plan(e) => of_plan(e),
        E::NotFinite { .. } | E::OutOfRange { .. } => BAD_INPUT,
        E::Level1 { source, .. } => of_fleet(source),
        E::Crowded { .. } | E::Settle { .. } | E::Closing { .. } => UNSAFE,
    }
}

/// The pipeline's refusal: blocked (3), or unsafe or beyond the vehicles'
/// limits (4).
pub fn of_refusal(r: &crate::planner::Refusal) -> u8 {
    use crate::planner::Refusal as R;
    match r {
        R::Blocked { .. } => BLOCKED,
        R::Unsafe { .. } | R::BeyondLimits { .. } => UNSAFE,
    }
}

/// The pipeline's error: its start-state error or its refusal.
pub fn of_planner(e: &crate::planner::PlannerError) -> u8 {
    match e {
        crate::planner::PlannerError::Start(e) => of_start(e),
        crate::planner::PlannerError::Refused(r) => of_refusal(r),
    }
}
