//! Reports: machine-readable outputs of the commands (JSON now; SVG plots and
//! QGC .plan files later). Plain serde structs built from the hierarchy's
//! results; no planning here. Writes files only when a caller asks.

pub mod flight_plots;
pub mod level1;
pub mod plan;
