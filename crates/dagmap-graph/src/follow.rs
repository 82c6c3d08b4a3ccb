//! A predictor that follows a known lane graph: decoding with it reproduces the graph, which
//! tests the decoder, and it is the teacher for training the headers.

use crate::decoder::{Prediction, Step, TraceStart, VertexPredictor};
use crate::{LaneGraph, Vertex, VertexState};
use dagmap_geom::{Point2, Polyline, heading_of};

/// Follows the ground-truth boundaries of a [`LaneGraph`] in steps of `step_m` metres, placing a
/// vertex exactly on every fork and at every boundary end.
#[derive(Clone, Debug)]
pub struct GroundTruthPredictor {
    boundaries: Vec<Followed>,
    step_m: f64,
    /// (boundary index, arc) of the current trace.
    cursor: Option<(usize, f64)>,
    /// Forked boundaries not yet handed to a branch trace.
    unclaimed: Vec<bool>,
}

#[derive(Clone, Debug)]
struct Followed {
    line: Polyline,
    length: f64,
    merges: bool,
    forked: bool,
    /// Arcs of the fork vertices on this boundary.
    fork_arcs: Vec<f64>,
}

/// The error of [`GroundTruthPredictor`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FollowError {
    /// No ground-truth boundary starts near the requested start.
    #[error("no ground-truth boundary starts within {tolerance_m} m of ({x:.3}, {y:.3})")]
    NoBoundaryHere {
        /// Start x.
        x: f64,
        /// Start y.
        y: f64,
        /// Search radius.
        tolerance_m: f64,
    },
    /// `step` was called before `begin`.
    #[error("step called before begin")]
    NotStarted,
}

const START_TOLERANCE_M: f64 = 0.05;
const EPS: f64 = 1e-9;

impl GroundTruthPredictor {
    /// Follow `graph` in steps of `step_m` metres.
    pub fn new(graph: &LaneGraph, step_m: f64) -> Self {
        let mut boundaries = Vec::new();
        for (path, m) in graph
            .boundary_paths()
            .into_iter()
            .zip(graph.boundary_metas())
        {
            let Ok(line) = Polyline::new(path.iter().map(|&v| graph.vertex(v).position).collect())
            else {
                continue;
            };
            let cum = line.cumulative_lengths();
            // Point k of the polyline is vertex path[k]; a forked boundary's first vertex is its
            // parent's fork, not one of its own.
            let skip = usize::from(m.parent.is_some());
            let fork_arcs = if cum.len() == path.len() {
                path.iter()
                    .zip(&cum)
                    .skip(skip)
                    .filter(|&(&v, _)| graph.vertex(v).state == VertexState::Fork)
                    .map(|(_, &s)| s)
                    .collect()
            } else {
                Vec::new()
            };
            let ends_in_terminate = path
                .last()
                .is_some_and(|&v| graph.vertex(v).state == VertexState::Terminate);
            boundaries.push(Followed {
                length: line.length(),
                line,
                merges: m.merges_into.is_some() || ends_in_terminate,
                forked: m.parent.is_some(),
                fork_arcs,
            });
        }
        let unclaimed = boundaries.iter().map(|b| b.forked).collect();
        Self {
            boundaries,
            step_m: step_m.max(1e-3),
            cursor: None,
            unclaimed,
        }
    }

    /// The first vertex of every boundary that does not fork off another: the queue of
    /// Algorithm 1 for a perfect initializer.
    pub fn initial_vertices(&self) -> Vec<Vertex> {
        self.boundaries
            .iter()
            .filter(|b| !b.forked)
            .map(|b| Vertex::new(b.line.start(), b.line.heading_at(0.0), VertexState::Normal))
            .collect()
    }

    fn nearest_start(&self, p: Point2, forked: bool) -> Option<usize> {
        self.boundaries
            .iter()
            .enumerate()
            .filter(|(i, b)| b.forked == forked && (!forked || self.unclaimed[*i]))
            .map(|(i, b)| (i, (b.line.start() - p).norm()))
            .filter(|&(_, d)| d <= START_TOLERANCE_M)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }
}

impl VertexPredictor for GroundTruthPredictor {
    type Error = FollowError;

    fn begin(&mut self, start: &Vertex, why: TraceStart) -> Result<(), FollowError> {
        let forked = why == TraceStart::ForkBranch;
        let b = self
            .nearest_start(start.position, forked)
            .ok_or(FollowError::NoBoundaryHere {
                x: start.position.x,
                y: start.position.y,
                tolerance_m: START_TOLERANCE_M,
            })?;
        if forked {
            self.unclaimed[b] = false;
        }
        self.cursor = Some((b, 0.0));
        Ok(())
    }

    fn step(&mut self, parent: &Vertex) -> Result<Step, FollowError> {
        let (bi, s) = self.cursor.ok_or(FollowError::NotStarted)?;
        let b = &self.boundaries[bi];
        if s >= b.length - EPS {
            return Ok(Step::End);
        }
        let mut next = s + self.step_m;
        let mut state = VertexState::Normal;
        if let Some(&f) = b
            .fork_arcs
            .iter()
            .find(|&&f| f > s + EPS && f <= next + EPS)
        {
            next = f;
            state = VertexState::Fork;
        }
        if next >= b.length - EPS {
            next = b.length;
            state = if b.merges {
                VertexState::Terminate
            } else {
                VertexState::Normal
            };
        }
        let position = b.line.point_at(next);
        self.cursor = Some((bi, next));
        Ok(Step::Vertex(Prediction {
            direction: heading_of(position - parent.position),
            position,
            state,
            confidence: 1.0,
        }))
    }
}
