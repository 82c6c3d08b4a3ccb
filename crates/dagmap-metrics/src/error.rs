/// Everything that can go wrong in `dagmap-metrics`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MetricsError {
    /// A setting was not a positive finite number, or a list was empty.
    #[error("invalid metrics setting {what} = {value}")]
    InvalidConfig {
        /// The setting.
        what: &'static str,
        /// The value.
        value: f64,
    },
    /// Counts computed with different thresholds were added together.
    #[error("cannot add counts for thresholds {left:?} px and {right:?} px")]
    ThresholdMismatch {
        /// Thresholds of the left side.
        left: Vec<f64>,
        /// Thresholds of the right side.
        right: Vec<f64>,
    },
    /// A vertex is not finite or lies beyond any map on Earth
    /// ([`MAX_SCORE_COORDINATE_M`](crate::MAX_SCORE_COORDINATE_M)).
    #[error(
        "{set}: line {line}, vertex {vertex}: coordinate ({x:?}, {y:?}) is not finite or beyond 1e8 m"
    )]
    Coordinate {
        /// `"prediction"` or `"ground truth"`.
        set: &'static str,
        /// The polyline's index.
        line: usize,
        /// The vertex's index in it.
        vertex: usize,
        /// Easting / x.
        x: f64,
        /// Northing / y.
        y: f64,
    },
    /// Scoring would take more memory or time than the caps allow (lines too long for the
    /// resolution, e.g. `--res` far below a centimetre).
    #[error(
        "scoring needs {n:.3e} {what}, over the cap of {max:.1e}: the lines are too long for the resolution"
    )]
    TooMuchWork {
        /// What is counted.
        what: &'static str,
        /// How many the inputs need.
        n: f64,
        /// The cap.
        max: f64,
    },
}

/// `Result` with [`MetricsError`].
pub type Result<T, E = MetricsError> = std::result::Result<T, E>;
