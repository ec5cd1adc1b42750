//! Benchmarks of `wheretomap bench ...`: each runs in one process and prints its figures;
//! none asserts a time.

pub mod rover;

/// Why a benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The planner refused a plan.
    #[error("rover planner: {0}")]
    Rover(#[from] wtm_planner::rover::RoverError),
    /// The grid could not be built.
    #[error("grid: {0}")]
    Grid(String),
    /// The reference search found no path.
    #[error("pathfinding::dijkstra found no path from start to goal")]
    NoReferencePath,
    /// Writing the JSON report failed.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Serialising the report failed.
    #[error("serialising the report: {0}")]
    Json(#[from] serde_json::Error),
    /// The callgrind child process failed or printed no total.
    #[error("callgrind: {0}")]
    Callgrind(String),
}
