//! The one error type of this crate: every message names the TOML key, the file or the
//! raster position it is about, and what is wrong.

use std::path::PathBuf;

/// Why a scenario, a site or a raster was refused.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The TOML text is malformed, misses a key, has an unknown key or a value of the wrong
    /// type. `line` and `column` are 1-based (0 when toml gave no position).
    #[error("{origin}:{line}:{column}: {message}")]
    Parse {
        /// The file name, or `<string>`.
        origin: String,
        /// 1-based line of the offending text.
        line: usize,
        /// 1-based column of the offending text.
        column: usize,
        /// toml's message (without its own position prefix).
        message: String,
    },
    /// A number that must be finite is NaN or infinite.
    #[error("{key} = {value} is not a finite number")]
    NotFinite {
        /// The TOML key, e.g. `copter.speed_mps`.
        key: String,
        /// The value given.
        value: f64,
    },
    /// A value outside its allowed range.
    #[error("{key} = {value} {requirement}")]
    OutOfRange {
        /// The TOML key.
        key: String,
        /// The value given, as written.
        value: String,
        /// What it must be, e.g. `must be > 0`.
        requirement: String,
    },
    /// Two or more values that cannot hold together.
    #[error("{0}")]
    Contradiction(String),
    /// A key that the chosen configuration needs is missing.
    #[error("{key} is required: {why}")]
    Missing {
        /// The TOML key.
        key: String,
        /// Why it is needed.
        why: String,
    },
    /// A camera name that no `[[cameras]]` entry defines.
    #[error("{key} = \"{name}\": unknown camera (defined: {known})")]
    UnknownCamera {
        /// Where the name was used.
        key: String,
        /// The name given.
        name: String,
        /// The defined names, comma-separated.
        known: String,
    },
    /// A terrain class name or role that the class table lacks.
    #[error("{key}: unknown terrain class '{name}' (defined: {known})")]
    UnknownClass {
        /// Where the name was used.
        key: String,
        /// The name or role asked for.
        name: String,
        /// The defined names, comma-separated.
        known: String,
    },
    /// Two entries share a name, id or colour that must be unique.
    #[error("{key}: {what} is used twice")]
    Duplicate {
        /// The TOML key of the second use.
        key: String,
        /// The repeated value, e.g. `name 'sand'`.
        what: String,
    },
    /// The grid has more cells than the rover planner (2^30) or the configured capacity
    /// allows.
    #[error("site.width x site.height = {width} x {height} = {cells} cells exceeds {limit_name} = {limit}")]
    GridTooLarge {
        /// Width, cells.
        width: u64,
        /// Height, cells.
        height: u64,
        /// Their product.
        cells: u64,
        /// The limit exceeded.
        limit: u64,
        /// Which limit (`capacities.max_cells` or `the rover planner's limit`).
        limit_name: String,
    },
    /// A camera preset was refused.
    #[error("{key}: {source}")]
    Camera {
        /// The camera's key, e.g. `cameras['high-res']`.
        key: String,
        /// The camera model's error.
        #[source]
        source: wtm_belief::CameraError,
    },
    /// The grid was refused.
    #[error("[site]: {0}")]
    Grid(#[from] wtm_belief::GridError),
    /// The belief built from the rasters was refused.
    #[error("prior belief: {0}")]
    Belief(#[from] wtm_belief::BeliefError),
    /// A raster file (PNG or .npy) is unreadable, has the wrong size, type or layout.
    #[error("{}: {message}", path.display())]
    RasterFormat {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A raster has the wrong size for the grid.
    #[error("{}: raster is {got_width} x {got_height} (width x height), the scenario's site is {width} x {height}", path.display())]
    RasterSize {
        /// The file.
        path: PathBuf,
        /// Width found.
        got_width: u64,
        /// Height found.
        got_height: u64,
        /// Width expected (`site.width`).
        width: u32,
        /// Height expected (`site.height`).
        height: u32,
    },
    /// A raster value that is not allowed. `x`, `y` are the image pixel (PNG: row 0 at the
    /// top; .npy: `[row, col]` = `[iy, ix]`), `ix`, `iy` the map cell.
    #[error("{}: {position} (cell ix {ix}, iy {iy}): value {value} {problem}", path.display())]
    RasterValue {
        /// The file.
        path: PathBuf,
        /// The position in the file's own terms, e.g. `pixel (x 3, y 7)` or `[7, 3]`.
        position: String,
        /// Map cell column.
        ix: u32,
        /// Map cell row (0 = south).
        iy: u32,
        /// The value, as text (`12`, `#ff0000`, `NaN`).
        value: String,
        /// What is wrong, e.g. `is not a class id of [terrain.classes]`.
        problem: String,
    },
    /// A raster to write does not match the grid.
    #[error("cannot write {}: {got} values for a {expected}-cell grid", path.display())]
    WrongLength {
        /// The file.
        path: PathBuf,
        /// Values given.
        got: usize,
        /// Cells in the grid.
        expected: usize,
    },
}

impl ScenarioError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }

    pub(crate) fn range(key: impl Into<String>, value: impl std::fmt::Display, requirement: &str) -> Self {
        Self::OutOfRange { key: key.into(), value: value.to_string(), requirement: requirement.into() }
    }

    pub(crate) fn format(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::RasterFormat { path: path.into(), message: message.into() }
    }

    /// Builds a [`ScenarioError::Parse`] from toml's error, with 1-based line and column.
    pub(crate) fn parse(origin: &str, text: &str, err: &toml::de::Error) -> Self {
        let (line, column) = match err.span() {
            Some(span) => line_column(text, span.start),
            None => (0, 0),
        };
        Self::Parse { origin: origin.to_string(), line, column, message: err.message().trim().to_string() }
    }
}

/// 1-based line and column (in characters) of byte offset `at` in `text`.
fn line_column(text: &str, at: usize) -> (usize, usize) {
    let at = at.min(text.len());
    let mut at = at;
    while !text.is_char_boundary(at) {
        at -= 1;
    }
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (line, before[line_start..].chars().count() + 1)
}

#[cfg(test)]
mod tests {
    #[test]
    fn line_column_is_one_based() {
        assert_eq!(super::line_column("ab\ncd", 0), (1, 1));
        assert_eq!(super::line_column("ab\ncd", 4), (2, 2));
        assert_eq!(super::line_column("ab", 99), (1, 3));
    }
}
