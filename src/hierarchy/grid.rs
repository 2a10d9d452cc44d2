//! The Level 2 grid: cells, Manhattan levels, closed quadrants, the four
//! semi-axes that lead into the terminal, and the map Z from local ENU metres
//! to cells.
//!
//! Pure and dimensionless inside (cell = 1); metres appear only in [`z_enu`].
//! Depends on nothing but serde and thiserror.

use serde::{Deserialize, Serialize};

/// One grid cell, in cells from the terminal cell (0, 0): `x` east, `y` north.
/// Serialised as `[x, y]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(from = "[i32; 2]", into = "[i32; 2]")]
pub struct Cell {
    pub x: i32,
    pub y: i32,
}

impl From<[i32; 2]> for Cell {
    fn from([x, y]: [i32; 2]) -> Self {
        Cell { x, y }
    }
}

impl From<Cell> for [i32; 2] {
    fn from(c: Cell) -> Self {
        [c.x, c.y]
    }
}

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({}, {})", self.x, self.y)
    }
}

/// The terminal cell.
pub const TERMINAL: Cell = Cell { x: 0, y: 0 };

impl Cell {
    pub const fn new(x: i32, y: i32) -> Self {
        Cell { x, y }
    }

    /// Manhattan distance to the terminal: the level line the cell lies on,
    /// and the number of steps a vehicle needs from here without holds.
    /// Exact for coordinates within [`MAX_COORD_CELLS`], which every entry
    /// point (config, planner input) enforces.
    pub fn level(self) -> u32 {
        self.x.unsigned_abs() + self.y.unsigned_abs()
    }

    /// The cell centre in dimensionless grid units (cell = 1).
    pub fn centre(self) -> [f64; 2] {
        [f64::from(self.x), f64::from(self.y)]
    }

    /// Whether the cell lies in the closed quadrant `q` (an axis cell belongs
    /// to both quadrants it touches; the terminal cell to all four).
    pub fn in_quadrant(self, q: Quadrant) -> bool {
        let (sx, sy) = q.signs();
        self.x * sx >= 0 && self.y * sy >= 0
    }

    /// The closed quadrants containing the cell.
    pub fn quadrants(self) -> impl Iterator<Item = Quadrant> {
        Quadrant::ALL
            .into_iter()
            .filter(move |&q| self.in_quadrant(q))
    }

    /// Whether a vehicle here may use the semi-axis `a` for its final approach:
    /// it must reach the axis without crossing the other one, that is the cell
    /// lies in one of the two closed quadrants touching `a`, and is not on the
    /// opposite half of `a`'s line.
    pub fn can_reach(self, a: SemiAxis) -> bool {
        let (ax, ay) = a.unit();
        if ax != 0 {
            self.x * ax > 0
        } else {
            self.y * ay > 0
        }
    }

    /// The cells one step closer to the terminal that a geodesic move may
    /// reach (|x| or |y| decreases by one, never crossing an axis): zero
    /// cells for the terminal, one on an axis, two elsewhere.
    pub fn inward_neighbours(self) -> impl Iterator<Item = Cell> {
        let a = (self.x != 0).then(|| Cell::new(self.x - self.x.signum(), self.y));
        let b = (self.y != 0).then(|| Cell::new(self.x, self.y - self.y.signum()));
        a.into_iter().chain(b)
    }

    /// Whether `next` is a legal one-step geodesic move from `self`.
    pub fn is_inward_step_to(self, next: Cell) -> bool {
        self.inward_neighbours().any(|c| c == next)
    }
}

/// The four closed quadrants, counter-clockwise from north-east.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum Quadrant {
    /// x ≥ 0, y ≥ 0
    NorthEast,
    /// x ≤ 0, y ≥ 0
    NorthWest,
    /// x ≤ 0, y ≤ 0
    SouthWest,
    /// x ≥ 0, y ≤ 0
    SouthEast,
}

impl Quadrant {
    pub const ALL: [Quadrant; 4] = [
        Quadrant::NorthEast,
        Quadrant::NorthWest,
        Quadrant::SouthWest,
        Quadrant::SouthEast,
    ];

    fn signs(self) -> (i32, i32) {
        match self {
            Quadrant::NorthEast => (1, 1),
            Quadrant::NorthWest => (-1, 1),
            Quadrant::SouthWest => (-1, -1),
            Quadrant::SouthEast => (1, -1),
        }
    }

    /// The next quadrant counter-clockwise; `q` and `q.next()` are adjacent
    /// and their closed union is a closed half-plane.
    pub fn next(self) -> Quadrant {
        Quadrant::ALL[(self as usize + 1) % 4]
    }

    /// The two semi-axes bounding the quadrant.
    pub fn semi_axes(self) -> [SemiAxis; 2] {
        match self {
            Quadrant::NorthEast => [SemiAxis::East, SemiAxis::North],
            Quadrant::NorthWest => [SemiAxis::North, SemiAxis::West],
            Quadrant::SouthWest => [SemiAxis::West, SemiAxis::South],
            Quadrant::SouthEast => [SemiAxis::South, SemiAxis::East],
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Quadrant::NorthEast => "NE",
            Quadrant::NorthWest => "NW",
            Quadrant::SouthWest => "SW",
            Quadrant::SouthEast => "SE",
        }
    }
}

/// The four half-lines from the terminal along the axes. Every geodesic path
/// enters the terminal from one of the four level-1 cells, so it ends along
/// exactly one semi-axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SemiAxis {
    East,
    North,
    West,
    South,
}

impl SemiAxis {
    pub const ALL: [SemiAxis; 4] = [
        SemiAxis::East,
        SemiAxis::North,
        SemiAxis::West,
        SemiAxis::South,
    ];

    /// Unit vector pointing away from the terminal along the semi-axis.
    pub fn unit(self) -> (i32, i32) {
        match self {
            SemiAxis::East => (1, 0),
            SemiAxis::North => (0, 1),
            SemiAxis::West => (-1, 0),
            SemiAxis::South => (0, -1),
        }
    }
}

/// Errors of the ENU → cell map.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    #[error("{what} must be finite, got {value}")]
    NotFinite { what: String, value: f64 },
    #[error("{what} = {value} m is outside the grid (more than {max} cells from the terminal)")]
    OutOfRange { what: String, value: f64, max: i64 },
    #[error("grid.cell_m must be > 0 and finite, got {0}")]
    BadCellSize(f64),
}

/// Coordinates are kept well inside i32 so that levels and sums never
/// overflow anywhere in the planner.
pub const MAX_COORD_CELLS: i64 = 1 << 28;

/// Z: the cell whose centre is nearest to the ENU point (`east_m`, `north_m`),
/// centres at (i·cell_m, j·cell_m).
///
/// Tie-break on a cell border (a coordinate exactly half-way between two
/// centres): the cell nearer the terminal, i.e. rounding half toward zero per
/// axis. So a point is never mapped to a cell farther from the terminal than
/// some cell it touches, and Z is symmetric under reflection about both axes.
/// `what` names the input in errors (for example `vehicle[3].enu_m`).
pub fn z_enu(east_m: f64, north_m: f64, cell_m: f64, what: &str) -> Result<Cell, GridError> {
    if !(cell_m.is_finite() && cell_m > 0.0) {
        return Err(GridError::BadCellSize(cell_m));
    }
    let x = z_axis(east_m, cell_m, &format!("{what}[0] (east)"))?;
    let y = z_axis(north_m, cell_m, &format!("{what}[1] (north)"))?;
    Ok(Cell::new(x, y))
}

fn z_axis(v_m: f64, cell_m: f64, what: &str) -> Result<i32, GridError> {
    if !v_m.is_finite() {
        return Err(GridError::NotFinite {
            what: what.to_string(),
            value: v_m,
        });
    }
    let v = v_m / cell_m;
    // Half toward zero: round the magnitude, and on an exact .5 take the floor.
    let mag = v.abs();
    let floor = mag.floor();
    let r = if mag - floor > 0.5 {
        floor + 1.0
    } else {
        floor
    };
    if r > MAX_COORD_CELLS as f64 {
        return Err(GridError::OutOfRange {
            what: what.to_string(),
            value: v_m,
            max: MAX_COORD_CELLS,
        });
    }
    let r = r as i32;
    Ok(if v < 0.0 { -r } else { r })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_is_manhattan() {
        assert_eq!(Cell::new(3, -4).level(), 7);
        assert_eq!(TERMINAL.level(), 0);
        assert_eq!(Cell::new(-(1 << 28), 1 << 28).level(), 1 << 29);
    }

    #[test]
    fn closed_quadrants() {
        let on_north_axis = Cell::new(0, 3);
        let qs: Vec<_> = on_north_axis.quadrants().collect();
        assert_eq!(qs, vec![Quadrant::NorthEast, Quadrant::NorthWest]);
        assert_eq!(
            Cell::new(2, -1).quadrants().collect::<Vec<_>>(),
            vec![Quadrant::SouthEast]
        );
        assert_eq!(TERMINAL.quadrants().count(), 4);
        for q in Quadrant::ALL {
            // Adjacent quadrants share exactly one semi-axis.
            let a = q.semi_axes();
            let b = q.next().semi_axes();
            assert_eq!(a[1], b[0]);
        }
    }

    #[test]
    fn semi_axis_reach() {
        let c = Cell::new(2, 1);
        assert!(c.can_reach(SemiAxis::East) && c.can_reach(SemiAxis::North));
        assert!(!c.can_reach(SemiAxis::West) && !c.can_reach(SemiAxis::South));
        let axis = Cell::new(0, -5);
        let reach: Vec<_> = SemiAxis::ALL
            .into_iter()
            .filter(|&a| axis.can_reach(a))
            .collect();
        assert_eq!(reach, vec![SemiAxis::South]);
    }

    #[test]
    fn inward_moves_never_cross_an_axis() {
        assert_eq!(
            Cell::new(2, -1).inward_neighbours().collect::<Vec<_>>(),
            vec![Cell::new(1, -1), Cell::new(2, 0)]
        );
        assert_eq!(
            Cell::new(0, 3).inward_neighbours().collect::<Vec<_>>(),
            vec![Cell::new(0, 2)]
        );
        assert_eq!(TERMINAL.inward_neighbours().count(), 0);
        assert!(!Cell::new(0, 3).is_inward_step_to(Cell::new(1, 2)));
    }

    #[test]
    fn z_rounds_to_nearest_centre() {
        assert_eq!(z_enu(0.0, 0.0, 10.0, "p").unwrap(), TERMINAL);
        assert_eq!(z_enu(14.9, -15.1, 10.0, "p").unwrap(), Cell::new(1, -2));
        assert_eq!(z_enu(-4.99, 4.99, 10.0, "p").unwrap(), TERMINAL);
        assert_eq!(z_enu(-5.01, 5.01, 10.0, "p").unwrap(), Cell::new(-1, 1));
    }

    #[test]
    fn z_tie_break_goes_toward_the_terminal() {
        // Exactly on borders: half toward zero on each axis.
        assert_eq!(z_enu(5.0, -5.0, 10.0, "p").unwrap(), TERMINAL);
        assert_eq!(z_enu(15.0, 25.0, 10.0, "p").unwrap(), Cell::new(1, 2));
        assert_eq!(z_enu(-15.0, -25.0, 10.0, "p").unwrap(), Cell::new(-1, -2));
        // Just past the border it flips.
        assert_eq!(z_enu(15.000001, 0.0, 10.0, "p").unwrap(), Cell::new(2, 0));
    }

    #[test]
    fn z_rejects_bad_input() {
        let e = z_enu(f64::NAN, 0.0, 10.0, "vehicle[2].enu_m").unwrap_err();
        assert!(
            e.to_string()
                .contains("vehicle[2].enu_m[0] (east) must be finite"),
            "{e}"
        );
        assert!(matches!(
            z_enu(0.0, f64::INFINITY, 1.0, "p"),
            Err(GridError::NotFinite { .. })
        ));
        assert!(matches!(
            z_enu(1e300, 0.0, 1.0, "p"),
            Err(GridError::OutOfRange { .. })
        ));
        assert!(matches!(
            z_enu(0.0, 0.0, -3.0, "p"),
            Err(GridError::BadCellSize(_))
        ));
    }

    #[test]
    fn serde_as_pair() {
        let c = Cell::new(-3, 7);
        assert_eq!(serde_json::to_string(&c).unwrap(), "[-3,7]");
        let back: Cell = serde_json::from_str("[-3,7]").unwrap();
        assert_eq!(back, c);
    }
}
