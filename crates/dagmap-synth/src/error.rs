use std::path::PathBuf;

/// Everything that can go wrong making synthetic data.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SynthError {
    /// A configuration value is out of range or inconsistent.
    #[error("invalid synthetic-data configuration: {field}: {reason}")]
    Config {
        /// The field (dotted path, as in the config file).
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A map gives no world: nothing painted, no drivable lane, too short.
    #[error("{path}: {reason}")]
    Map {
        /// The map file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Reading a map failed.
    #[error(transparent)]
    Maps(#[from] dagmap_maps::MapError),
    /// Geometry failed (a degenerate polyline, a grid too large).
    #[error(transparent)]
    Geom(#[from] dagmap_geom::GeomError),
    /// The lane graph could not be built.
    #[error(transparent)]
    Graph(#[from] dagmap_graph::GraphError),
    /// Rasterizing or writing the cloud failed.
    #[error(transparent)]
    Cloud(#[from] dagmap_cloud::CloudError),
    /// A dataset manifest holds a value readers must not follow.
    #[error("{path}: {place}: {reason}")]
    Manifest {
        /// The manifest file.
        path: PathBuf,
        /// Where in it (`crops[3].id`).
        place: String,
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
}

/// `Result` with [`SynthError`].
pub type Result<T, E = SynthError> = std::result::Result<T, E>;

pub(crate) fn config_err(field: &'static str, reason: impl Into<String>) -> SynthError {
    SynthError::Config {
        field,
        reason: reason.into(),
    }
}
