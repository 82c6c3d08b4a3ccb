use dagmap_geom::Point2;
use serde::{Deserialize, Serialize};

/// Counts of one kind of topological event (fork or merge).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EventCounts {
    /// Predicted events.
    pub predicted: usize,
    /// Ground-truth events.
    pub ground_truth: usize,
    /// One-to-one matches within the radius.
    pub matched: usize,
}

impl EventCounts {
    /// Add another image's counts.
    pub fn add(&mut self, o: &EventCounts) {
        self.predicted += o.predicted;
        self.ground_truth += o.ground_truth;
        self.matched += o.matched;
    }

    /// matched / predicted, `None` without predictions.
    pub fn precision(&self) -> Option<f64> {
        (self.predicted > 0).then(|| self.matched as f64 / self.predicted as f64)
    }

    /// matched / ground truth, `None` without ground-truth events.
    pub fn recall(&self) -> Option<f64> {
        (self.ground_truth > 0).then(|| self.matched as f64 / self.ground_truth as f64)
    }
}

/// Match predicted to ground-truth event positions one to one, closest pairs first, within
/// `radius` (metres).
pub fn match_events(pred: &[Point2], gt: &[Point2], radius: f64) -> EventCounts {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, p) in pred.iter().enumerate() {
        for (j, g) in gt.iter().enumerate() {
            let d = (p - g).norm();
            if d <= radius {
                pairs.push((d, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut used_p, mut used_g) = (vec![false; pred.len()], vec![false; gt.len()]);
    let mut matched = 0;
    for (_, i, j) in pairs {
        if !used_p[i] && !used_g[j] {
            used_p[i] = true;
            used_g[j] = true;
            matched += 1;
        }
    }
    EventCounts {
        predicted: pred.len(),
        ground_truth: gt.len(),
        matched,
    }
}

/// What a decoder's state predictions say about where the ground truth's events are: the mean
/// probability its vertices give a Fork or Terminate state (`1 - confidence` at a Normal vertex,
/// the confidence at a Fork or Terminate one; [`Vertex::confidence`](dagmap_graph::Vertex) is
/// the chosen state's probability), near a ground-truth fork or merge and far from every one.
/// A state header that has learned the paper's S (its "State Header") scores higher near.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StateSignal {
    /// Sum of the event probability over the vertices near an event, and their number.
    pub near_sum: f64,
    /// See `near_sum`.
    pub near_vertices: usize,
    /// The same over the vertices far from every event.
    pub far_sum: f64,
    /// See `far_sum`.
    pub far_vertices: usize,
}

impl StateSignal {
    /// Within this distance (metres) of a ground-truth fork or merge a vertex is "near".
    pub const NEAR_M: f64 = 10.0;
    /// Beyond this distance (metres) from every one it is "far".
    pub const FAR_M: f64 = 50.0;

    /// Add one image: `pred`'s vertices against `gt`'s Fork and Terminate vertices.
    pub fn add(&mut self, pred: &dagmap_graph::LaneGraph, gt: &dagmap_graph::LaneGraph) {
        let events: Vec<Point2> = gt
            .forks()
            .chain(gt.merges())
            .map(|v| gt.vertex(v).position)
            .collect();
        for v in 0..pred.num_vertices() {
            let x = pred.vertex(v);
            let p_event = match x.state {
                dagmap_graph::VertexState::Normal => 1.0 - f64::from(x.confidence),
                _ => f64::from(x.confidence),
            };
            let d = events
                .iter()
                .map(|e| (e - x.position).norm())
                .fold(f64::INFINITY, f64::min);
            if d <= Self::NEAR_M {
                self.near_sum += p_event;
                self.near_vertices += 1;
            } else if d > Self::FAR_M {
                self.far_sum += p_event;
                self.far_vertices += 1;
            }
        }
    }

    /// Pool another set's sums.
    pub fn merge(&mut self, o: &StateSignal) {
        self.near_sum += o.near_sum;
        self.near_vertices += o.near_vertices;
        self.far_sum += o.far_sum;
        self.far_vertices += o.far_vertices;
    }

    /// The mean event probability near an event, `None` without such vertices.
    pub fn near_mean(&self) -> Option<f64> {
        (self.near_vertices > 0).then(|| self.near_sum / self.near_vertices as f64)
    }

    /// The mean event probability far from every event, `None` without such vertices.
    pub fn far_mean(&self) -> Option<f64> {
        (self.far_vertices > 0).then(|| self.far_sum / self.far_vertices as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matching_is_one_to_one_and_closest_first() {
        let pred = [
            Point2::new(0.0, 0.0),
            Point2::new(0.5, 0.0),
            Point2::new(10.0, 0.0),
        ];
        let gt = [Point2::new(0.4, 0.0), Point2::new(1.8, 0.0)];
        let c = match_events(&pred, &gt, 1.5);
        // (0.5 -> 0.4) first; then (0.0 -> 1.8) is 1.8 > 1.5, so one match only.
        assert_eq!(
            c,
            EventCounts {
                predicted: 3,
                ground_truth: 2,
                matched: 1
            }
        );
        assert_eq!(c.precision(), Some(1.0 / 3.0));
        assert_eq!(c.recall(), Some(0.5));
        assert_eq!(match_events(&[], &[], 1.0).precision(), None);
    }
}
