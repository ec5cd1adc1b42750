//! Why a copter planning call was refused.

use wtm_belief::CameraError;

/// Why a copter planner could not be built or a problem was refused.
///
/// A problem with nothing feasible is not an error: it gives a plan without images (see
/// [`PlanStatus`](super::PlanStatus)).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CopterError {
    /// The camera preset or an altitude is invalid.
    #[error("copter camera: {0}")]
    Camera(#[from] CameraError),
    /// The altitude range is not finite, not positive, or empty.
    #[error("altitude range [{min} m, {max} m] must be finite, positive and non-empty (min <= max)")]
    AltitudeRange {
        /// `altitude_min_m`.
        min: f64,
        /// `altitude_max_m`.
        max: f64,
    },
    /// The lattice has no altitude.
    #[error("candidate lattice has no altitude")]
    NoLatticeAltitudes,
    /// A lattice altitude lies outside the altitude range.
    #[error("lattice altitude {altitude} m is outside the altitude range [{min} m, {max} m]")]
    LatticeAltitude {
        /// The altitude.
        altitude: f64,
        /// `altitude_min_m`.
        min: f64,
        /// `altitude_max_m`.
        max: f64,
    },
    /// The lattice spacing is not finite, not positive, or finer than the grid.
    #[error("lattice spacing {spacing_m} m must be finite and at least the grid resolution {resolution_m} m")]
    LatticeSpacing {
        /// The spacing.
        spacing_m: f64,
        /// The grid resolution.
        resolution_m: f64,
    },
    /// A flight-constraint number is not finite or out of its range.
    #[error("flight constraint {name} = {value} is invalid ({expected})")]
    BadConstraint {
        /// Field name.
        name: &'static str,
        /// The value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// The budget leaves no flight: `l_max(1)` is shorter than the straight take-off to
    /// landing leg.
    #[error(
        "flight budget leaves {l_max_1_m:.1} m for a one-image flight, less than the {direct_m:.1} m straight from take-off to landing"
    )]
    BudgetTooShort {
        /// `l_max(1)`, metres.
        l_max_1_m: f64,
        /// Straight take-off to landing distance, metres.
        direct_m: f64,
    },
    /// A point of the problem lies outside the map.
    #[error("{what} ({x} m, {y} m) is outside the {w} m x {h} m map")]
    OutOfMap {
        /// Which point.
        what: &'static str,
        /// x, metres.
        x: f64,
        /// y, metres.
        y: f64,
        /// Map width, metres.
        w: f64,
        /// Map height, metres.
        h: f64,
    },
    /// The rover path is empty.
    #[error("rover path is empty")]
    EmptyRoverPath,
    /// The rover path has more cells than the planner's capacity.
    #[error("rover path has {len} cells, more than the copter planner's capacity of {capacity}")]
    RoverPathTooLong {
        /// Cells in the path.
        len: usize,
        /// `max_path_cells`.
        capacity: usize,
    },
    /// A rover-path cell index is outside the grid.
    #[error("rover path position {position}: cell index {index} is outside the {cells}-cell map")]
    RoverPathCell {
        /// Position in the path.
        position: usize,
        /// The index.
        index: u32,
        /// Cells in the map.
        cells: usize,
    },
    /// Two consecutive rover-path cells are not 8-neighbours.
    #[error("rover path position {position} is not an 8-neighbour of the previous cell")]
    RoverPathNotConnected {
        /// Position in the path.
        position: usize,
    },
    /// More images requested than the planner's capacity.
    #[error("{requested} images requested, more than the copter planner's capacity of {capacity}")]
    TooManyImages {
        /// `max_images` of the constraints.
        requested: usize,
        /// The capacity.
        capacity: usize,
    },
    /// The planner's image capacity exceeds [`MAX_IMAGES`](super::MAX_IMAGES).
    #[error("copter planner image capacity {0} exceeds the supported maximum of {max}", max = super::MAX_IMAGES)]
    ImageCapacity(usize),
    /// More candidates than the planner's capacity.
    #[error(
        "{needed} copter candidates see the rover path, more than the capacity of {capacity} (coarsen the lattice or raise max_candidates)"
    )]
    TooManyCandidates {
        /// Candidates that qualify.
        needed: usize,
        /// `max_candidates`.
        capacity: usize,
    },
    /// More coverage entries than the planner's capacity.
    #[error(
        "copter candidates see {needed} rover-path cells in total, more than the capacity of {capacity} (raise max_coverage_entries)"
    )]
    TooManyCoverageEntries {
        /// Entries needed.
        needed: usize,
        /// `max_coverage_entries`.
        capacity: usize,
    },
    /// The problem's grid differs from the planner's.
    #[error("problem grid {got:?} differs from the copter planner's grid {expected:?}")]
    GridMismatch {
        /// The planner's grid.
        expected: wtm_belief::Grid,
        /// The problem's grid.
        got: wtm_belief::Grid,
    },
    /// A per-cell array does not match the grid.
    #[error("{what} has {got} cells, the grid needs {expected}")]
    SizeMismatch {
        /// Which array.
        what: &'static str,
        /// Cells expected.
        expected: usize,
        /// Cells given.
        got: usize,
    },
    /// A belief cell on the rover path is not a valid Gaussian with a valid split.
    #[error(
        "belief cell {index} on the rover path: var {var} must be finite and > 0, corr_sd {corr_sd} \
         finite with 0 <= corr_sd <= sqrt(var)"
    )]
    BadBeliefCell {
        /// Cell index.
        index: u32,
        /// Its variance.
        var: f32,
        /// Its correlated share of the sd.
        corr_sd: f32,
    },
    /// A texture factor is not positive and finite.
    #[error("texture factor of cell {index} is {value}, must be positive and finite")]
    BadTexture {
        /// Cell index.
        index: u32,
        /// The factor.
        value: f32,
    },
}
