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
//! [`steep_counts`] (ours) scores recall on the ground truth that runs at a steep angle to the
//! image's columns alone: ramps leaving at a right angle, loops.
//!
//! [`seam_counts`] (ours) says whether a region mapped crop by crop carries each ground-truth
//! boundary across the seams between the crops' cores.
//!
//! This crate reads [`dagmap_graph::LaneGraph`]s and nothing else: no images, no networks.
//!
//! ```
//! use dagmap_geom::Polyline;
//! use dagmap_graph::{AttachOptions, LaneBoundary, LaneGraph};
//! use dagmap_metrics::{Evaluator, MetricsConfig};
//! let line = |y: f64| {
//!     let b = LaneBoundary::new(0, Polyline::from_xy(&[(0.0, y), (40.0, y)]).unwrap());
//!     LaneGraph::from_boundaries(&[b], &AttachOptions::default())
//! };
//! // At 5 cm/px a prediction 12 cm off is within 3 px (15 cm) and not within 2 px (10 cm).
//! let mut ev = Evaluator::new(MetricsConfig::default())?;
//! ev.add(&line(0.12)?, &line(0.0)?)?;
//! let report = ev.report();
//! assert_eq!(report.at(3.0).and_then(|r| r.precision), Some(1.0));
//! assert_eq!(report.at(2.0).and_then(|r| r.precision), Some(0.0));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod counts;
mod error;
mod events;
mod index;
mod report;
mod score;
mod seams;
mod steep;

pub use counts::{Counts, ThresholdCounts};
pub use error::{MetricsError, Result};
pub use events::{
    EventCounts, EventsByOrigin, OriginCount, RadiusEvents, SIGNAL_BINS, StateSignal,
    event_matches, events_at_radii, events_by_origin, match_events,
};
pub use report::{
    EventScores, RadiusEventScores, Rates, Report, ThresholdScores, TopologyScores,
    scores_markdown, table1_markdown,
};
pub use score::{
    Evaluator, MAX_SCORE_COORDINATE_M, MAX_SCORE_INDEX_SEGMENTS, MAX_SCORE_PIECES, MetricsConfig,
    score_pair, score_polylines,
};
pub use seams::{SeamConfig, SeamCounts, seam_counts};
pub use steep::{steep_counts, steep_pieces};

/// A graph of one boundary per line (ids in order, no topology), for the unit tests.
#[cfg(test)]
fn test_graph(lines: &[&[(f64, f64)]]) -> dagmap_graph::LaneGraph {
    let b: Vec<dagmap_graph::LaneBoundary> = lines
        .iter()
        .enumerate()
        .map(|(k, l)| {
            dagmap_graph::LaneBoundary::new(k as u32, dagmap_geom::Polyline::from_xy(l).unwrap())
        })
        .collect();
    dagmap_graph::LaneGraph::from_boundaries(&b, &dagmap_graph::AttachOptions::default()).unwrap()
}
