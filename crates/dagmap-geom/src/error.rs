use std::path::PathBuf;

/// Everything that can go wrong in `dagmap-geom`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GeomError {
    /// A polyline needs at least two distinct points.
    #[error("a polyline needs at least 2 distinct points, got {count}")]
    TooFewPoints {
        /// Number of distinct points given.
        count: usize,
    },
    /// A coordinate was NaN or infinite.
    #[error("point {index} has a non-finite coordinate ({x}, {y})")]
    NonFinite {
        /// Index of the offending point.
        index: usize,
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
    },
    /// A length parameter (spacing, tolerance, resolution) was not a positive finite number.
    #[error("{what} must be positive and finite, got {value}")]
    InvalidParameter {
        /// Which parameter.
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// A raster's buffer length did not match its grid.
    #[error("raster data has {found} cells but the grid is {width} x {height}")]
    SizeMismatch {
        /// Grid width in pixels.
        width: usize,
        /// Grid height in pixels.
        height: usize,
        /// Number of cells supplied.
        found: usize,
    },
    /// A raster would exceed the configured memory limit.
    #[error(
        "a {width} x {height} raster of {bytes_per_cell}-byte cells exceeds the limit of {limit_bytes} bytes"
    )]
    TooLarge {
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// Bytes per cell.
        bytes_per_cell: usize,
        /// The limit in bytes.
        limit_bytes: usize,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Decoding or encoding an image failed.
    #[error("{path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: image::ImageError,
    },
    /// An image had a pixel format this reader does not take.
    #[error("{path}: expected a {expected} image, found {found}")]
    PixelFormat {
        /// The file.
        path: PathBuf,
        /// What was expected.
        expected: &'static str,
        /// What the file holds.
        found: String,
    },
    /// An image's size differed from the size its sidecar or caller announced.
    #[error("{path}: image is {found_width} x {found_height} but the grid says {width} x {height}")]
    ImageSize {
        /// The file.
        path: PathBuf,
        /// Expected width.
        width: usize,
        /// Expected height.
        height: usize,
        /// Width in the file.
        found_width: usize,
        /// Height in the file.
        found_height: usize,
    },
    /// A JSON sidecar could not be parsed or written.
    #[error("{path}: sidecar JSON at line {line}, column {column}: {source}")]
    Sidecar {
        /// The sidecar file.
        path: PathBuf,
        /// Line of the error (1-based, 0 when unknown).
        line: usize,
        /// Column of the error (1-based, 0 when unknown).
        column: usize,
        /// The cause.
        source: serde_json::Error,
    },
    /// A sidecar parsed but describes no usable grid.
    #[error("{path}: sidecar field {field} is {value}: {reason}")]
    SidecarValue {
        /// The sidecar file.
        path: PathBuf,
        /// The offending field (`grid.metres_per_pixel`, ...).
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
}

/// `Result` with [`GeomError`].
pub type Result<T, E = GeomError> = std::result::Result<T, E>;

/// Check that a length-like parameter is positive and finite.
pub(crate) fn positive(what: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(GeomError::InvalidParameter { what, value })
    }
}
