use std::path::PathBuf;

/// Everything that can go wrong in `dagmap-nn`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NnError {
    /// A tensor operation failed (shapes, devices, dtypes).
    #[error("tensor operation failed: {0}")]
    Candle(#[from] candle_core::Error),
    /// A configuration value is out of range.
    #[error("invalid network configuration: {field}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A checkpoint is unreadable, truncated, or for another configuration.
    #[error("{path}: bad checkpoint: {reason}")]
    Checkpoint {
        /// The checkpoint file or directory.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Inference settings (a `map.json`, `--config`) that do not parse or are out of range.
    #[error("{origin}: not valid inference settings (MapConfig): {reason}")]
    MapConfig {
        /// The file.
        origin: String,
        /// What is wrong.
        reason: String,
    },
    /// An input cannot be mapped (too coarse, empty, too small for the network).
    #[error("{what}: {reason}")]
    Input {
        /// The input's name (a file).
        what: String,
        /// What is wrong.
        reason: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Geometry failed (a rasterized target, a polyline).
    #[error(transparent)]
    Geom(#[from] dagmap_geom::GeomError),
    /// A point cloud could not be read or rasterized.
    #[error(transparent)]
    Cloud(#[from] dagmap_cloud::CloudError),
    /// A lane graph could not be built.
    #[error(transparent)]
    Graph(#[from] dagmap_graph::GraphError),
}

/// `Result` with [`NnError`].
pub type Result<T, E = NnError> = std::result::Result<T, E>;
