//! The stack's fixed capacities. Every buffer sized by one of these is allocated once, at
//! start-up; a scenario that needs more is refused when it loads, with the capacity's name.

/// The most cells a grid may have: 2^30. The rover search's queue links keep two flag bits
/// above a 30-bit cell index; a grid that large would need 32 GiB of search state alone.
pub const MAX_GRID_CELLS: usize = 1 << 30;

/// The most images one copter flight may take. The copter planner's plans and tour tables
/// and the `CopterPlan` message are sized from it, so nothing grows at run time; 16 keeps
/// the Held-Karp tour table at `2^16 x 16` entries.
pub const MAX_IMAGES: usize = 16;

/// The most cells one copter measurement may carry: a 20 m x 20 m footprint at 0.2 m
/// resolution is 10,000 cells, rounded up to the next power of two.
pub const MAX_CELLS_PER_MEASUREMENT: usize = 16384;

/// The most cells a rover path message may carry (grid cell indices along the path).
pub const MAX_PATH_CELLS: usize = 8192;

/// Pairs of cells farther apart than this many correlation lengths are left out of the
/// exact path variance `V` (`rho(5 l) = exp(-12.5) < 4e-6`), along each grid axis.
pub const CORRELATION_REACH_LENGTHS: f64 = 5.0;

/// The most cells the correlation may reach along an axis (`5 l / resolution`): beyond that
/// the kernel's table and the exact variance's pair sums grow without bound.
pub const MAX_CORRELATION_REACH: usize = 4096;
