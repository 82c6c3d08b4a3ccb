use dagmap_geom::Point2;
use dagmap_graph::EventOrigin;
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

    /// UrbanLaneGraph's split-detection figure, `TP / (TP + FP + FN)`: matched over predicted
    /// plus ground truth minus matched; `None` with neither predictions nor ground truth.
    pub fn split_detection(&self) -> Option<f64> {
        let denom = self.predicted + self.ground_truth - self.matched;
        (denom > 0).then(|| self.matched as f64 / denom as f64)
    }
}

/// Fork and merge counts at one matching radius (one-to-one, [`match_events`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RadiusEvents {
    /// The matching radius in metres.
    pub radius_m: f64,
    /// Forks.
    pub forks: EventCounts,
    /// Merges.
    pub merges: EventCounts,
}

/// Match forks and merges of `pred` against `gt` at each radius (metres).
pub fn events_at_radii(
    pred: &dagmap_graph::LaneGraph,
    gt: &dagmap_graph::LaneGraph,
    radii_m: &[f64],
) -> Vec<RadiusEvents> {
    let (pf, gf) = (
        positions(pred, &pred.forks().collect::<Vec<_>>()),
        positions(gt, &gt.forks().collect::<Vec<_>>()),
    );
    let (pm, gm) = (
        positions(pred, &pred.merges().collect::<Vec<_>>()),
        positions(gt, &gt.merges().collect::<Vec<_>>()),
    );
    radii_m
        .iter()
        .map(|&r| RadiusEvents {
            radius_m: r,
            forks: match_events(&pf, &gf, r),
            merges: match_events(&pm, &gm, r),
        })
        .collect()
}

/// The positions of vertices `ids` of `graph`.
fn positions(graph: &dagmap_graph::LaneGraph, ids: &[usize]) -> Vec<Point2> {
    ids.iter().map(|&v| graph.vertex(v).position).collect()
}

/// Predicted events of one kind placed by one [`EventOrigin`], and how many of them match a
/// ground-truth event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct OriginCount {
    /// What placed them.
    pub origin: EventOrigin,
    /// Predicted events.
    pub predicted: usize,
    /// Of those, matched one to one.
    pub matched: usize,
}

/// Forks and merges by what placed them, matched one to one within `radius_m` as in
/// [`events_at_radii`] (the matching is over all predicted events of a kind; each match is
/// counted under its predicted event's origin). Issue 19 asks which events the network found
/// and which the clean-up's attachment of loose ends made.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EventsByOrigin {
    /// The matching radius in metres.
    pub radius_m: f64,
    /// Forks, one entry per [`EventOrigin::ALL`].
    pub forks: Vec<OriginCount>,
    /// Merges, the same.
    pub merges: Vec<OriginCount>,
}

impl EventsByOrigin {
    /// The matching radius `dagmap eval`, `dagmap score` and `dagmap demo` count origins at
    /// (metres): issue 19's event targets are at 5 m.
    pub const RADIUS_M: f64 = 5.0;

    /// Add another image's counts (at the same radius; an empty `self` takes `other`'s).
    pub fn add(&mut self, other: &EventsByOrigin) {
        if self.forks.is_empty() && self.merges.is_empty() {
            *self = other.clone();
            return;
        }
        for (mine, theirs) in [
            (&mut self.forks, &other.forks),
            (&mut self.merges, &other.merges),
        ] {
            for t in theirs {
                match mine.iter_mut().find(|m| m.origin == t.origin) {
                    Some(m) => {
                        m.predicted += t.predicted;
                        m.matched += t.matched;
                    }
                    None => mine.push(*t),
                }
            }
        }
    }

    /// One line: `Events by origin, matched of predicted within 5 m: forks: state header 1 of
    /// 1, event map 0 of 1, ...; merges: ...` (`given` only where a predicted event has that
    /// origin).
    pub fn to_line(&self) -> String {
        format!(
            "Events by origin, matched of predicted within {} m: {}.",
            self.radius_m,
            self.counts()
        )
    }

    /// The counts part of [`Self::to_line`]: `forks: ...; merges: ...`.
    pub fn counts(&self) -> String {
        let part = |counts: &[OriginCount]| {
            let known: Vec<String> = counts
                .iter()
                .filter(|c| c.predicted > 0 || c.origin != EventOrigin::Given)
                .map(|c| {
                    format!(
                        "{} {} of {}",
                        c.origin.name().replace('_', " "),
                        c.matched,
                        c.predicted
                    )
                })
                .collect();
            known.join(", ")
        };
        format!(
            "forks: {}; merges: {}",
            part(&self.forks),
            part(&self.merges)
        )
    }
}

/// Count `pred`'s forks and merges by origin, and their matches to `gt`'s within `radius_m`.
pub fn events_by_origin(
    pred: &dagmap_graph::LaneGraph,
    gt: &dagmap_graph::LaneGraph,
    radius_m: f64,
) -> EventsByOrigin {
    let count = |p: Vec<usize>, g: Vec<usize>| -> Vec<OriginCount> {
        let to = event_matches(&positions(pred, &p), &positions(gt, &g), radius_m);
        EventOrigin::ALL
            .iter()
            .map(|&origin| {
                let mine: Vec<usize> = (0..p.len())
                    .filter(|&i| pred.vertex(p[i]).origin == origin)
                    .collect();
                OriginCount {
                    origin,
                    predicted: mine.len(),
                    matched: mine.iter().filter(|&&i| to[i].is_some()).count(),
                }
            })
            .collect()
    };
    EventsByOrigin {
        radius_m,
        forks: count(pred.forks().collect(), gt.forks().collect()),
        merges: count(pred.merges().collect(), gt.merges().collect()),
    }
}

/// Bins over `[0, 1]` of the event-probability histograms behind [`StateSignal::auroc`].
pub const SIGNAL_BINS: usize = 200;

/// Match predicted to ground-truth event positions one to one, closest pairs first, within
/// `radius` (metres).
pub fn match_events(pred: &[Point2], gt: &[Point2], radius: f64) -> EventCounts {
    EventCounts {
        predicted: pred.len(),
        ground_truth: gt.len(),
        matched: event_matches(pred, gt, radius).iter().flatten().count(),
    }
}

/// The one-to-one matching behind [`match_events`]: for each predicted event, the index of the
/// ground-truth event it is matched to, if any (closest pairs first, within `radius` metres).
pub fn event_matches(pred: &[Point2], gt: &[Point2], radius: f64) -> Vec<Option<usize>> {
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
    let mut to: Vec<Option<usize>> = vec![None; pred.len()];
    let mut used_g = vec![false; gt.len()];
    for (_, i, j) in pairs {
        if to[i].is_none() && !used_g[j] {
            to[i] = Some(j);
            used_g[j] = true;
        }
    }
    to
}

/// What a decoder's state predictions say about where the ground truth's events are: the mean
/// probability its vertices give a Fork or Terminate state (`1 - confidence` at a Normal vertex,
/// the confidence at a Fork or Terminate one; [`Vertex::confidence`](dagmap_graph::Vertex) is
/// the chosen state's probability), near a ground-truth fork or merge and far from every one.
/// A state header that has learned the paper's S (its "State Header") scores higher near.
///
/// It also ranks: every predicted vertex is a step whose RoI (the box [`Self::ROI_AHEAD_M`]
/// ahead of its parent along the vertex's direction, [`Self::ROI_ACROSS_M`] wide, the CPU
/// configuration's 16 x 12 feature pixels at 40 cm) holds a ground-truth fork or merge point or
/// not, and [`Self::auroc`] is the area under the ROC curve of the event probability for that
/// label: 0.5 is no signal, 1 a perfect ranking.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StateSignal {
    /// Sum of the event probability over the vertices near an event, and their number.
    pub near_sum: f64,
    /// See `near_sum`.
    pub near_vertices: usize,
    /// The same over the vertices far from every event.
    pub far_sum: f64,
    /// See `far_sum`.
    pub far_vertices: usize,
    /// Histogram ([`SIGNAL_BINS`] bins over `[0, 1]`) of the event probability of steps whose
    /// RoI holds a ground-truth event.
    pub roi_event: Vec<u64>,
    /// The same for the other steps.
    pub roi_no_event: Vec<u64>,
}

fn bin(p: f64) -> usize {
    ((p.clamp(0.0, 1.0) * SIGNAL_BINS as f64) as usize).min(SIGNAL_BINS - 1)
}

fn add_hist(a: &mut Vec<u64>, b: &[u64]) {
    if a.len() < b.len() {
        a.resize(b.len(), 0);
    }
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
}

/// Whether `point` lies in the box `ahead` long and `across` wide anchored at `parent` along
/// the heading `theta` (radians, world).
fn in_roi(parent: Point2, theta: f64, point: Point2, ahead: f64, across: f64) -> bool {
    let v = point - parent;
    let (c, s) = (theta.cos(), theta.sin());
    let along = v.x * c + v.y * s;
    let side = -v.x * s + v.y * c;
    (0.0..ahead).contains(&along) && side.abs() <= across / 2.0
}

impl StateSignal {
    /// Within this distance (metres) of a ground-truth fork or merge a vertex is "near".
    pub const NEAR_M: f64 = 10.0;
    /// Beyond this distance (metres) from every one it is "far".
    pub const FAR_M: f64 = 50.0;
    /// Length (metres) of the RoI ahead of a parent for [`Self::auroc`].
    pub const ROI_AHEAD_M: f64 = 6.4;
    /// Width (metres) of that RoI.
    pub const ROI_ACROSS_M: f64 = 4.8;

    /// Add one image: `pred`'s vertices against `gt`'s Fork and Terminate vertices.
    pub fn add(&mut self, pred: &dagmap_graph::LaneGraph, gt: &dagmap_graph::LaneGraph) {
        self.add_scored(pred, gt, |v| {
            let x = pred.vertex(v);
            match x.state {
                dagmap_graph::VertexState::Normal => 1.0 - f64::from(x.confidence),
                _ => f64::from(x.confidence),
            }
        });
    }

    /// [`Self::add`] with another event probability per vertex of `pred` (`p_event(v)` in
    /// `[0, 1]`): the same near, far and RoI bookkeeping for any per-step signal, such as an
    /// event map read inside each step's RoI.
    pub fn add_scored(
        &mut self,
        pred: &dagmap_graph::LaneGraph,
        gt: &dagmap_graph::LaneGraph,
        p_event: impl Fn(dagmap_graph::VertexId) -> f64,
    ) {
        let events: Vec<Point2> = gt
            .forks()
            .chain(gt.merges())
            .map(|v| gt.vertex(v).position)
            .collect();
        for v in 0..pred.num_vertices() {
            let x = pred.vertex(v);
            let p_event = p_event(v);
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
            if let Some(parent) = pred.parent(v) {
                let from = pred.vertex(parent).position;
                let holds = events
                    .iter()
                    .any(|&e| in_roi(from, x.direction, e, Self::ROI_AHEAD_M, Self::ROI_ACROSS_M));
                let hist = if holds {
                    &mut self.roi_event
                } else {
                    &mut self.roi_no_event
                };
                if hist.len() < SIGNAL_BINS {
                    hist.resize(SIGNAL_BINS, 0);
                }
                hist[bin(p_event)] += 1;
            }
        }
    }

    /// The area under the ROC curve of the event probability for "this step's RoI holds a
    /// ground-truth event" (ties within a histogram bin count half); `None` without steps of
    /// either kind.
    pub fn auroc(&self) -> Option<f64> {
        let pos: u64 = self.roi_event.iter().sum();
        let neg: u64 = self.roi_no_event.iter().sum();
        if pos == 0 || neg == 0 {
            return None;
        }
        let (mut below, mut area) = (0u64, 0f64);
        for b in 0..SIGNAL_BINS {
            let p = self.roi_event.get(b).copied().unwrap_or(0);
            let n = self.roi_no_event.get(b).copied().unwrap_or(0);
            area += p as f64 * (below as f64 + 0.5 * n as f64);
            below += n;
        }
        Some(area / (pos as f64 * neg as f64))
    }

    /// Steps whose RoI holds a ground-truth event, and the others.
    pub fn roi_steps(&self) -> (u64, u64) {
        (self.roi_event.iter().sum(), self.roi_no_event.iter().sum())
    }

    /// Pool another set's sums.
    pub fn merge(&mut self, o: &StateSignal) {
        self.near_sum += o.near_sum;
        self.near_vertices += o.near_vertices;
        self.far_sum += o.far_sum;
        self.far_vertices += o.far_vertices;
        add_hist(&mut self.roi_event, &o.roi_event);
        add_hist(&mut self.roi_no_event, &o.roi_no_event);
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
        assert_eq!(event_matches(&pred, &gt, 1.5), vec![None, Some(0), None]);
    }

    fn count_in(e: &EventsByOrigin, o: EventOrigin) -> (usize, usize) {
        e.forks
            .iter()
            .find(|c| c.origin == o)
            .map_or((0, 0), |c| (c.predicted, c.matched))
    }

    #[test]
    fn events_are_counted_by_origin() {
        use dagmap_graph::{AttachOptions, LaneBoundary, LaneGraph};
        let line = |pts: &[(f64, f64)]| {
            dagmap_geom::Polyline::new(pts.iter().map(|&(x, y)| Point2::new(x, y)).collect())
                .expect("line")
        };
        let edge = LaneBoundary::new(0, line(&[(0.0, 0.0), (100.0, 0.0)]));
        let mut exit = LaneBoundary::new(1, line(&[(40.0, 0.0), (100.0, -6.0)]));
        exit.parent = Some(dagmap_graph::BoundaryId(0));
        let gt =
            LaneGraph::from_boundaries(&[edge.clone(), exit.clone()], &AttachOptions::default())
                .expect("gt");
        // The prediction forks 3 m downstream; its fork vertex was placed at an event peak.
        let mut exit_late = LaneBoundary::new(1, line(&[(43.0, 0.0), (100.0, -6.0)]));
        exit_late.parent = exit.parent;
        let mut pred = LaneGraph::from_boundaries(&[edge, exit_late], &AttachOptions::default())
            .expect("pred");
        let f = pred.forks().next().expect("a fork");
        pred.set_origin(f, EventOrigin::EventMap);
        let near = events_by_origin(&pred, &gt, 5.0);
        assert_eq!(count_in(&near, EventOrigin::EventMap), (1, 1));
        assert_eq!(count_in(&near, EventOrigin::StateHeader), (0, 0));
        assert_eq!(
            near.to_line(),
            "Events by origin, matched of predicted within 5 m: forks: state header 0 of 0, \
             event map 1 of 1, geometry 0 of 0; merges: state header 0 of 0, event map 0 of 0, \
             geometry 0 of 0."
        );
        // Within 2 m it is predicted but not matched.
        let far = events_by_origin(&pred, &gt, 2.0);
        assert_eq!(far.forks.iter().map(|c| c.matched).sum::<usize>(), 0);
        // Summed over two images.
        let mut both = EventsByOrigin::default();
        both.add(&near);
        both.add(&near);
        assert_eq!(count_in(&both, EventOrigin::EventMap), (2, 2));
        assert_eq!(count_in(&both, EventOrigin::Geometry), (0, 0));
    }
}
