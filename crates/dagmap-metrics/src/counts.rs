//! Additive counts behind every score: what one image pair adds ([`Counts`]), summed over a
//! test set and scored once ([`crate::Report::from_counts`]). Neither the scorer nor the
//! report owns them, so each uses this module and not the other's.

use crate::error::{MetricsError, Result};
use crate::events::{EventCounts, RadiusEvents};
use serde::{Deserialize, Serialize};

/// Lengths (metres) behind precision and recall at one threshold.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ThresholdCounts {
    /// The threshold in pixels.
    pub threshold_px: f64,
    /// Predicted length within the threshold of the ground truth.
    pub pred_matched_m: f64,
    /// Ground-truth length within the threshold of the prediction.
    pub gt_matched_m: f64,
}

/// Additive counts of one or more image pairs: sum them over a test set, then score once
/// (pooled, as the paper does).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Counts {
    /// Number of image pairs summed.
    pub images: usize,
    /// Total predicted length (metres).
    pub pred_length_m: f64,
    /// Total ground-truth length (metres).
    pub gt_length_m: f64,
    /// Matched lengths per threshold.
    pub thresholds: Vec<ThresholdCounts>,
    /// Ground-truth boundaries considered for topology.
    pub gt_boundaries: usize,
    /// Of those, the ones with exactly one predicted polyline assigned.
    pub gt_topology_correct: usize,
    /// Predicted polylines assigned to no ground-truth boundary.
    pub pred_unassigned: usize,
    /// Fork events.
    pub forks: EventCounts,
    /// Merge events.
    pub merges: EventCounts,
    /// Forks and merges at each of [`crate::MetricsConfig::event_radii_m`].
    #[serde(default)]
    pub events_by_radius: Vec<RadiusEvents>,
}

impl Counts {
    /// Add another image's counts (same thresholds).
    pub fn add(&mut self, other: &Counts) -> Result<()> {
        if self.images == 0 && self.thresholds.is_empty() {
            *self = other.clone();
            return Ok(());
        }
        let same = self.thresholds.len() == other.thresholds.len()
            && self
                .thresholds
                .iter()
                .zip(&other.thresholds)
                .all(|(a, b)| a.threshold_px == b.threshold_px);
        if !same {
            return Err(MetricsError::ThresholdMismatch {
                left: self.thresholds.iter().map(|t| t.threshold_px).collect(),
                right: other.thresholds.iter().map(|t| t.threshold_px).collect(),
            });
        }
        self.images += other.images;
        self.pred_length_m += other.pred_length_m;
        self.gt_length_m += other.gt_length_m;
        for (a, b) in self.thresholds.iter_mut().zip(&other.thresholds) {
            a.pred_matched_m += b.pred_matched_m;
            a.gt_matched_m += b.gt_matched_m;
        }
        self.gt_boundaries += other.gt_boundaries;
        self.gt_topology_correct += other.gt_topology_correct;
        self.pred_unassigned += other.pred_unassigned;
        self.forks.add(&other.forks);
        self.merges.add(&other.merges);
        if self.events_by_radius.is_empty() {
            self.events_by_radius = other.events_by_radius.clone();
        } else {
            for (a, b) in self
                .events_by_radius
                .iter_mut()
                .zip(&other.events_by_radius)
            {
                a.forks.add(&b.forks);
                a.merges.add(&b.merges);
            }
        }
        Ok(())
    }
}
