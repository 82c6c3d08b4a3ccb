//! # dagmap-graph
//!
//! The lane-boundary DAG of DAGMapper (Homayounfar et al., ICCV 2019, section "Problem
//! Formulation and DAG Extraction") and the greedy decoder that discovers it (Algorithm 1).
//!
//! This crate owns:
//! - [`LaneGraph`]: vertices `v_i = (x_i, theta_i, s_i)` with states [`VertexState`] `Normal`,
//!   `Fork`, `Terminate`, parent-to-child edges, and per-boundary metadata ([`BoundaryMeta`]:
//!   id, marking, parent boundary, merge target), with its invariants checked on every
//!   construction ([`LaneGraph::validate`]);
//! - conversions between the DAG and lane-boundary polylines ([`LaneBoundary`],
//!   [`LaneGraph::from_boundaries`], [`LaneGraph::to_boundaries`], [`infer_topology`]);
//! - serde JSON of the graph, and GeoJSON FeatureCollection export and import;
//! - [`decode`], Algorithm 1, generic over any [`VertexPredictor`], and
//!   [`GroundTruthPredictor`], which follows a known graph;
//! - [`extract_topology`], the paper's topology extraction around Algorithm 1, also generic
//!   over the predictor: initial vertices from D's skeleton, recovery rounds, and the clean-up
//!   chain (dedupe, stitch, attach, through lines, ridge snapping), with its own [`ExtractConfig`]; and the DT
//!   baseline ([`dt_baseline`]);
//! - [`Evidence`]: "no evidence, no line", boundaries cut where the input has no return;
//! - [`CoreJoin`]: crops' lane graphs (a drive, a region) joined into one by their cores.
//!
//! It does not own map formats beyond GeoJSON (CommonRoad, Argoverse 2, Lanelet2 have their own
//! module tree, see ARCHITECTURE.md), metrics (`dagmap-metrics`) or networks (`dagmap-nn`).
//! Coordinates are metres in a world frame; images enter only through a
//! [`dagmap_geom::BevGrid`] that bounds decoding.
//!
//! ```
//! use dagmap_geom::Polyline;
//! use dagmap_graph::{AttachOptions, LaneBoundary, LaneGraph, infer_topology};
//! // A boundary, and a branch leaving it 50 m along: the geometry says it forks.
//! let mut boundaries = vec![
//!     LaneBoundary::new(0, Polyline::from_xy(&[(0.0, 0.0), (100.0, 0.0)])?),
//!     LaneBoundary::new(1, Polyline::from_xy(&[(50.0, 0.0), (100.0, -8.0)])?),
//! ];
//! infer_topology(&mut boundaries, 0.5);
//! let graph = LaneGraph::from_boundaries(&boundaries, &AttachOptions::default())?;
//! assert_eq!((graph.boundary_metas().len(), graph.forks().count()), (2, 1));
//! let geojson = graph.to_geojson().to_string();
//! assert!(geojson.contains("fork"));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod boundary;
mod clip;
mod decoder;
mod dedupe;
mod error;
mod event_peaks;
mod evidence;
mod extract;
mod follow;
mod geojson_io;
mod graph;
mod join;
mod paint;
mod ridge;
mod stitch;
mod through;

pub use boundary::{AttachOptions, LaneBoundary, VisibilityOptions, infer_topology};
pub use clip::{MIN_CLIPPED_LENGTH_PX, clip_boundaries_to_grid, clip_boundaries_to_observed};
pub use decoder::{
    DecodeStats, Decoded, DecoderConfig, FORK_RUN_GAP, Prediction, Step, TraceEnd, TraceStart,
    VertexPredictor, decode, last_fork_of_runs,
};
pub use dedupe::DuplicateConfig;
pub use error::{GraphError, Result};
pub use event_peaks::{
    EventKind, EventMaps, EventPeakConfig, EventPoint, event_peaks, priority_union,
};
pub use evidence::{
    BoundaryEvidence, Evidence, EvidenceConfig, MIN_GT_PIECE_M, ObservedRoadConfig, observed_cells,
    observed_gt, observed_gt_with,
};
pub use extract::{
    ExtractConfig, ExtractTimes, Extracted, dt_band, dt_baseline, extract_topology,
    initial_vertices,
};
pub use follow::{FollowError, GroundTruthPredictor};
pub use geojson_io::{KIND_BOUNDARY, KIND_FORK, KIND_MERGE, boundaries_from_geojson};
pub use graph::{
    BoundaryId, BoundaryMeta, EventOrigin, GraphBuilder, LaneGraph, Marking, Vertex, VertexId,
    VertexState,
};
pub use join::{CoreJoin, JoinConfig, MIN_CORE_PIECE_M};
pub use paint::PaintSnapConfig;
pub use ridge::{RidgeConfig, RidgeFit, RidgeShift};
pub use stitch::{AttachLooseConfig, MERGE_LANDED_M, StitchConfig};
pub use through::ThroughConfig;
