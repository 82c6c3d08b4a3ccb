use crate::{BoundaryId, VertexId, VertexState};
use std::path::PathBuf;

/// Everything that can go wrong in `dagmap-graph`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GraphError {
    /// A vertex position or direction was NaN or infinite.
    #[error("vertex {vertex} has a non-finite position or direction")]
    NonFiniteVertex {
        /// The vertex.
        vertex: VertexId,
    },
    /// An edge referred to a vertex that does not exist.
    #[error("edge {parent} -> {child} refers to a missing vertex (the graph has {len})")]
    MissingVertex {
        /// Parent side.
        parent: VertexId,
        /// Child side.
        child: VertexId,
        /// Number of vertices.
        len: usize,
    },
    /// A vertex had two parents (merges are Terminate vertices, not joined edges).
    #[error("vertex {vertex} has more than one parent ({first} and {second})")]
    MultipleParents {
        /// The vertex.
        vertex: VertexId,
        /// One parent.
        first: VertexId,
        /// Another parent.
        second: VertexId,
    },
    /// A vertex's number of children contradicts its state.
    #[error("vertex {vertex} is {state:?} but has {children} children ({rule})")]
    StateChildren {
        /// The vertex.
        vertex: VertexId,
        /// Its state.
        state: VertexState,
        /// Its number of children.
        children: usize,
        /// The rule broken.
        rule: &'static str,
    },
    /// The edges contain a cycle.
    #[error("the graph has a cycle through vertex {vertex}")]
    Cycle {
        /// A vertex on the cycle.
        vertex: VertexId,
    },
    /// Two boundaries share an id.
    #[error("boundary id {id} is used twice")]
    DuplicateBoundary {
        /// The id.
        id: BoundaryId,
    },
    /// A reference to a boundary that does not exist.
    #[error("boundary {boundary} refers to a missing boundary {missing} as its {role}")]
    MissingBoundary {
        /// The referring boundary.
        boundary: BoundaryId,
        /// The missing id.
        missing: BoundaryId,
        /// `parent` or `merges_into`.
        role: &'static str,
    },
    /// A vertex refers to a boundary index that does not exist.
    #[error("vertex {vertex} belongs to boundary index {index}, but there are only {len}")]
    MissingBoundaryIndex {
        /// The vertex.
        vertex: VertexId,
        /// The index.
        index: usize,
        /// Number of boundaries.
        len: usize,
    },
    /// The vertices of a boundary do not form one chain with the fork links its metadata says.
    #[error("boundary {boundary} is inconsistent: {reason}")]
    BoundaryStructure {
        /// The boundary.
        boundary: BoundaryId,
        /// What is wrong.
        reason: String,
    },
    /// The boundaries' parent links form a cycle.
    #[error("boundary {boundary} is its own ancestor through parent links")]
    ParentCycle {
        /// A boundary on the cycle.
        boundary: BoundaryId,
    },
    /// The boundaries' merge links form a cycle.
    #[error("boundary {boundary} merges, through merges_into links, into itself")]
    MergeCycle {
        /// A boundary on the cycle.
        boundary: BoundaryId,
    },
    /// A forking boundary does not start on its parent.
    #[error(
        "boundary {boundary} starts {distance:.3} m from its parent {parent} (tolerance {tolerance} m)"
    )]
    ForkOffParent {
        /// The forking boundary.
        boundary: BoundaryId,
        /// Its parent.
        parent: BoundaryId,
        /// Distance of its start from the parent.
        distance: f64,
        /// The allowed distance.
        tolerance: f64,
    },
    /// A forking boundary starts at the very end of its parent: that is a continuation (chain the
    /// boundaries) rather than a fork.
    #[error("boundary {boundary} forks at the end of its parent {parent}; chain them instead")]
    ForkAtEnd {
        /// The forking boundary.
        boundary: BoundaryId,
        /// Its parent.
        parent: BoundaryId,
    },
    /// A merging boundary does not end on the boundary it merges into.
    #[error(
        "boundary {boundary} ends {distance:.3} m from {target}, which it merges into (tolerance {tolerance} m)"
    )]
    MergeOffTarget {
        /// The merging boundary.
        boundary: BoundaryId,
        /// The target.
        target: BoundaryId,
        /// Distance of its end from the target.
        distance: f64,
        /// The allowed distance.
        tolerance: f64,
    },
    /// A polyline was invalid (too few points, NaN coordinates).
    #[error("boundary {boundary}: {source}")]
    Geometry {
        /// The boundary.
        boundary: BoundaryId,
        /// The cause.
        source: dagmap_geom::GeomError,
    },
    /// Malformed JSON.
    #[error("{context}: JSON error at line {line}, column {column}: {source}")]
    Json {
        /// The file or input.
        context: String,
        /// Line (1-based).
        line: usize,
        /// Column (1-based).
        column: usize,
        /// The cause.
        source: serde_json::Error,
    },
    /// Valid JSON but not a GeoJSON lane graph.
    #[error("{context}: {reason}")]
    GeoJson {
        /// The file or input, with the feature index when known.
        context: String,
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
    /// A predictor failed during decoding.
    #[error("predictor failed at boundary {boundary}, step {step}: {message}")]
    Predictor {
        /// The boundary being traced.
        boundary: BoundaryId,
        /// The step within it.
        step: usize,
        /// The predictor's message.
        message: String,
    },
    /// An extraction or evidence setting was out of its range.
    #[error("setting {field}: {reason}")]
    Config {
        /// The setting, as named in a `map.json`.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A decoder setting was invalid.
    #[error("invalid decoder setting {what} = {value}")]
    InvalidSetting {
        /// The setting.
        what: &'static str,
        /// The value.
        value: f64,
    },
}

/// `Result` with [`GraphError`].
pub type Result<T, E = GraphError> = std::result::Result<T, E>;
