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
}

/// `Result` with [`MetricsError`].
pub type Result<T, E = MetricsError> = std::result::Result<T, E>;
