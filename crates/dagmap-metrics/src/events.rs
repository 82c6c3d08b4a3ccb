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
