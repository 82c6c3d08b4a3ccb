//! # dagmap-metrics
//!
//! The evaluation of DAGMapper (section "Experimental Evaluation"):
//! - precision, recall and F1 at 2, 3, 5 and 10 px in the style of TorontoCity (Wang et al.
//!   2017): both sets of polylines are densified to pieces of at most 1 px; precision is the
//!   predicted length within `tau` of any ground-truth polyline over the total predicted length,
//!   recall the same with the roles swapped; lengths are **pooled over all images** before
//!   dividing (paragraph "Precision/Recall");
//! - topology: each predicted polyline is assigned to the ground-truth boundary with which it
//!   shares the most length within 20 px; a ground-truth boundary has the correct topology iff
//!   exactly one predicted polyline is assigned to it (paragraph "Topology");
//! - fork and merge events: precision and recall of predicted Fork / Terminate vertices against
//!   the ground truth's within a radius (our addition: the paper reports topology only).
//!
//! [`Counts`] are additive, so a test set is scored by summing per-image counts
//! ([`Evaluator`]); [`Report`] turns them into scores and renders the paper's Table 1 layout as
//! markdown, or serializes to JSON.
//!
//! This crate reads [`dagmap_graph::LaneGraph`]s and nothing else: no images, no networks.

mod error;
mod events;
mod index;
mod report;
mod score;

pub use error::{MetricsError, Result};
pub use events::{
    EventCounts, RadiusEvents, SIGNAL_BINS, StateSignal, events_at_radii, match_events,
};
pub use report::{
    EventScores, RadiusEventScores, Rates, Report, ThresholdScores, TopologyScores,
    scores_markdown, table1_markdown,
};
pub use score::{
    Counts, Evaluator, MAX_SCORE_COORDINATE_M, MAX_SCORE_INDEX_SEGMENTS, MAX_SCORE_PIECES,
    MetricsConfig, ThresholdCounts, score_pair, score_polylines,
};
