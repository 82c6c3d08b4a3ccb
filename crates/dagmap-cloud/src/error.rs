use std::path::PathBuf;

/// Everything that can go wrong reading point clouds and rasterizing them.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CloudError {
    /// The `las` crate could not read or write the file (truncated, corrupt, unsupported).
    #[error("{path}: {what} (after {points_read} points): {source}")]
    Las {
        /// The file.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// Points read successfully before the error.
        points_read: u64,
        /// The cause.
        source: las::Error,
    },
    /// The file ended before the number of points its header announces.
    #[error(
        "{path}: truncated: the header announces {expected} points, the file ends after {points_read} (or within the batch after them)"
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Points read.
        points_read: u64,
        /// Points announced.
        expected: u64,
    },
    /// A file is not what its format promises (missing columns, wrong types, corrupt Arrow data).
    #[error("{path}: {what}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A point had a NaN or infinite coordinate.
    #[error("{path}: point {index} has a non-finite coordinate ({x}, {y}, {z})")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// Index of the point in the file.
        index: u64,
        /// x.
        x: f64,
        /// y.
        y: f64,
        /// z.
        z: f64,
    },
    /// No trajectory position has returns near it on the grid: there is no road to grow
    /// ([`crate::RoadSurface::grow`]).
    #[error(
        "no trajectory position of {positions} has returns within {radius_m} m on the grid: the road surface cannot be grown"
    )]
    NoRoadSeed {
        /// Trajectory positions given.
        positions: usize,
        /// The seed radius (metres).
        radius_m: f64,
    },
    /// The cloud holds no points (or none inside the grid).
    #[error("{path}: {reason}")]
    Empty {
        /// The file.
        path: PathBuf,
        /// What is empty.
        reason: String,
    },
    /// The cloud's intensity is zero everywhere: there is nothing to rasterize.
    #[error("{path}: every point has intensity 0; this cloud carries no intensity to rasterize")]
    NoIntensity {
        /// The file.
        path: PathBuf,
    },
    /// A setting is out of range or inconsistent.
    #[error("invalid configuration: {reason}")]
    Config {
        /// What is wrong.
        reason: String,
    },
    /// A raster or grid problem (too large, bad resolution, PNG writing).
    #[error(transparent)]
    Geom(#[from] dagmap_geom::GeomError),
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// `Result` with [`CloudError`].
pub type Result<T, E = CloudError> = std::result::Result<T, E>;
