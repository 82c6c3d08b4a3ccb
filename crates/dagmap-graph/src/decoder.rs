//! The greedy DAG discovery of Algorithm 1 ("Deep DAG Topology Discovery").

use crate::error::{GraphError, Result};
use crate::{
    BoundaryId, BoundaryMeta, EventOrigin, GraphBuilder, LaneGraph, Marking, Vertex, VertexId,
    VertexState,
};
use dagmap_geom::{BevGrid, Point2, Polyline};
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, VecDeque};

/// Why the decoder asks a predictor to start a trace.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TraceStart {
    /// From an initial vertex of the queue (for example a skeleton end point of the DT).
    Initial,
    /// From a Fork vertex, to draw the boundary it spawns.
    ForkBranch,
}

/// One predicted vertex: `argmax` of the three factors of Eq. 3.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction {
    /// `theta_i`: heading (radians, world) of the rotated RoI from the parent.
    pub direction: f64,
    /// `x_i`: the vertex position (world, metres).
    pub position: Point2,
    /// `s_i`: the vertex state.
    pub state: VertexState,
    /// Confidence in `[0, 1]`.
    pub confidence: f32,
}

/// What a predictor proposes after a parent vertex.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Step {
    /// The next vertex.
    Vertex(Prediction),
    /// The predictor sees no continuation (a boundary that simply ends, no merge).
    End,
}

/// Predicts `p(theta_i | ...)`, `p(x_i | ...)` and `p(s_i | ...)` from the parent vertex
/// (Eq. 3), owning whatever recurrent state it needs. The decoder drives any implementation: the
/// network's headers, or [`crate::GroundTruthPredictor`].
pub trait VertexPredictor {
    /// The predictor's error type.
    type Error: std::fmt::Display;

    /// Start a new boundary from `start`: reset the recurrent state.
    fn begin(&mut self, start: &Vertex, why: TraceStart) -> Result<(), Self::Error>;

    /// Predict the child of `parent`, the last vertex of the current trace.
    fn step(&mut self, parent: &Vertex) -> Result<Step, Self::Error>;
}

/// Settings of [`decode`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DecoderConfig {
    /// Most vertices per boundary (the step limit).
    pub max_steps: usize,
    /// Most boundaries per image (a guard against fork storms).
    pub max_boundaries: usize,
    /// Cell size of the coverage map in pixels: a vertex within one cell of a cell crossed by
    /// another boundary (or by its own trace, more than three steps back) counts as retracing.
    pub coverage_cell_px: f64,
    /// Retracing this many metres of already covered road ends the trace (the loop guard); the
    /// covered run is cut back to its first vertex, which becomes a Terminate vertex.
    pub loop_patience_m: f64,
    /// A forked boundary may run over its parent's coverage for this many steps before the loop
    /// guard watches it (it starts on its parent).
    pub fork_grace_steps: usize,
    /// A Terminate vertex within this distance (metres) of another boundary merges into it.
    pub merge_tolerance_m: f64,
    /// One branch per fork event (for a state header taught the paper's RoI labels, which
    /// says Fork at every step whose RoI holds the fork point, so a few steps in a row): of a
    /// run of Fork vertices, with gaps of at most [`FORK_RUN_GAP`] Normal vertices, only the
    /// last stays Fork, the one nearest the split; the others become Normal. Off, every Fork
    /// vertex spawns a branch (Algorithm 1 as written).
    pub one_branch_per_run: bool,
}

/// Normal vertices a run of Fork vertices may skip and stay one run
/// ([`DecoderConfig::one_branch_per_run`]).
pub const FORK_RUN_GAP: usize = 1;

/// Keep the last Fork of each run of Fork vertices (gaps of at most [`FORK_RUN_GAP`] Normal
/// vertices) and make the others Normal: one branch per fork event.
pub fn last_fork_of_runs(states: &mut [VertexState]) {
    let forks: Vec<usize> = (0..states.len())
        .filter(|&i| states[i] == VertexState::Fork)
        .collect();
    for w in forks.windows(2) {
        let (a, b) = (w[0], w[1]);
        let gap_is_normal = states[a + 1..b].iter().all(|&s| s == VertexState::Normal);
        if b - a - 1 <= FORK_RUN_GAP && gap_is_normal {
            states[a] = VertexState::Normal;
        }
    }
}

impl Default for DecoderConfig {
    fn default() -> Self {
        Self {
            max_steps: 4000,
            max_boundaries: 1000,
            coverage_cell_px: 1.5,
            loop_patience_m: 10.0,
            fork_grace_steps: 100,
            merge_tolerance_m: 0.5,
            one_branch_per_run: false,
        }
    }
}

/// How a trace ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TraceEnd {
    /// A Terminate state was predicted.
    Terminate,
    /// The predictor returned [`Step::End`].
    End,
    /// The next vertex left the image.
    LeftImage,
    /// [`DecoderConfig::max_steps`] was reached.
    StepLimit,
    /// The loop guard stopped a retrace.
    Retrace,
}

/// What happened while decoding.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DecodeStats {
    /// Traces by the way they ended.
    pub ends: HashMap<TraceEnd, usize>,
    /// Initial vertices skipped because they lay outside the image or on a drawn boundary.
    pub skipped_initial: usize,
    /// Traces dropped for being too short to form a boundary.
    pub dropped_traces: usize,
    /// Whether [`DecoderConfig::max_boundaries`] cut decoding short.
    pub boundary_limit_hit: bool,
}

impl DecodeStats {
    /// Add another decoding's statistics to these.
    pub fn merge(&mut self, other: &DecodeStats) {
        for (k, n) in &other.ends {
            *self.ends.entry(*k).or_insert(0) += n;
        }
        self.skipped_initial += other.skipped_initial;
        self.dropped_traces += other.dropped_traces;
        self.boundary_limit_hit |= other.boundary_limit_hit;
    }
}

/// The decoded graph and how it was obtained.
#[derive(Clone, Debug, PartialEq)]
pub struct Decoded {
    /// The lane graph.
    pub graph: LaneGraph,
    /// Statistics.
    pub stats: DecodeStats,
}

struct Coverage {
    cell_m: f64,
    grid: BevGrid,
    /// cell -> (trace, step at which it was first covered)
    owner: HashMap<(i64, i64), (usize, usize)>,
    /// Cells first marked by the trace in progress, to hand over when it ends.
    fresh: Vec<(i64, i64)>,
}

impl Coverage {
    fn cell(&self, p: Point2) -> (i64, i64) {
        let px = self.grid.pixel_from_world(p);
        let c = self.cell_m / self.grid.metres_per_pixel;
        ((px.x / c).floor() as i64, (px.y / c).floor() as i64)
    }

    /// Whether the 3 x 3 cells around `p` hold a mark for which `counts(trace, step)` holds.
    fn covered(&self, p: Point2, counts: impl Fn(usize, usize) -> bool) -> bool {
        let (cx, cy) = self.cell(p);
        (-1..=1).any(|dy| {
            (-1..=1).any(|dx| {
                self.owner
                    .get(&(cx + dx, cy + dy))
                    .is_some_and(|&(t, s)| counts(t, s))
            })
        })
    }

    fn mark_segment(&mut self, a: Point2, b: Point2, trace: usize, step: usize) {
        let n = (((b - a).norm() / (self.cell_m * 0.5)).ceil() as usize).max(1);
        for k in 0..=n {
            let cell = self.cell(a + (b - a) * (k as f64 / n as f64));
            if let std::collections::hash_map::Entry::Vacant(e) = self.owner.entry(cell) {
                e.insert((trace, step));
                self.fresh.push(cell);
            }
        }
    }
}

/// Owner of the coverage marks of a dropped trace.
const FORGOTTEN: usize = usize::MAX;

struct Pending {
    start: Vertex,
    why: TraceStart,
    /// The fork vertex (already committed) a branch hangs off, and its trace.
    fork: Option<(VertexId, usize)>,
}

/// Run Algorithm 1: pop an initial vertex, trace its boundary vertex by vertex with `predictor`
/// until a Terminate state, the image border (`grid`), the step limit or the loop guard; queue a
/// new trace at every Fork; repeat until the queue is empty.
///
/// Returned boundaries get ids `0, 1, ...` in the order they were traced; forked boundaries name
/// their parent, and a boundary ending in Terminate names the boundary it ends on when one lies
/// within [`DecoderConfig::merge_tolerance_m`]. A Fork predicted as the very last vertex of a
/// trace has no continuation and is recorded as Normal.
pub fn decode<P: VertexPredictor>(
    predictor: &mut P,
    grid: &BevGrid,
    initial: &[Vertex],
    config: &DecoderConfig,
) -> Result<Decoded> {
    for (what, v) in [
        ("coverage_cell_px", config.coverage_cell_px),
        ("loop_patience_m", config.loop_patience_m),
        ("merge_tolerance_m", config.merge_tolerance_m),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(GraphError::InvalidSetting { what, value: v });
        }
    }
    let mut coverage = Coverage {
        cell_m: config.coverage_cell_px * grid.metres_per_pixel,
        grid: *grid,
        owner: HashMap::new(),
        fresh: Vec::new(),
    };
    let mut stats = DecodeStats::default();
    let mut builder = GraphBuilder::new();
    // Committed traces: boundary index in builder == trace index.
    let mut trace_points: Vec<Vec<Point2>> = Vec::new();
    let mut trace_tail: Vec<VertexId> = Vec::new();
    let mut queue: VecDeque<Pending> = initial
        .iter()
        .map(|v| Pending {
            start: Vertex {
                state: VertexState::Normal,
                ..*v
            },
            why: TraceStart::Initial,
            fork: None,
        })
        .collect();
    while let Some(job) = queue.pop_front() {
        if trace_points.len() >= config.max_boundaries {
            stats.boundary_limit_hit = true;
            // The forks whose branches are left undrawn become plain vertices: a Fork needs
            // two children.
            for left in std::iter::once(job).chain(queue.drain(..)) {
                if let Some((f, _)) = left.fork
                    && let Some(fv) = builder.vertex_mut(f)
                {
                    fv.state = VertexState::Normal;
                }
            }
            break;
        }
        let trace = trace_points.len();
        let id = BoundaryId(trace as u32);
        if job.why == TraceStart::Initial {
            let covered = coverage.covered(job.start.position, |t, _| t != FORGOTTEN);
            if !grid.contains_world(job.start.position) || covered {
                stats.skipped_initial += 1;
                continue;
            }
        }
        predictor
            .begin(&job.start, job.why)
            .map_err(|e| GraphError::Predictor {
                boundary: id,
                step: 0,
                message: e.to_string(),
            })?;
        let mut own: Vec<Vertex> = Vec::new();
        let mut covered_run_m = 0.0;
        let mut run_start: Option<usize> = None;
        let mut parent = job.start;
        let parent_trace = job.fork.map(|(_, t)| t);
        let mut end = TraceEnd::StepLimit;
        // The loop-guard mark of a vertex is made with a private trace id until committed.
        let scratch = usize::MAX - 1 - trace;
        if job.why == TraceStart::Initial {
            coverage.mark_segment(parent.position, parent.position, scratch, 0);
        }
        for step in 1..=config.max_steps {
            let next = predictor.step(&parent).map_err(|e| GraphError::Predictor {
                boundary: id,
                step,
                message: e.to_string(),
            })?;
            let pred = match next {
                Step::End => {
                    end = TraceEnd::End;
                    break;
                }
                Step::Vertex(p) => p,
            };
            if !(pred.position.x.is_finite()
                && pred.position.y.is_finite()
                && pred.direction.is_finite())
            {
                return Err(GraphError::Predictor {
                    boundary: id,
                    step,
                    message: "non-finite position or direction".into(),
                });
            }
            if !grid.contains_world(pred.position) {
                end = TraceEnd::LeftImage;
                break;
            }
            let in_grace = job.why == TraceStart::ForkBranch && step <= config.fork_grace_steps;
            let covered = coverage.covered(pred.position, |t, s| {
                if t == scratch {
                    s + 3 < step
                } else {
                    !(in_grace && Some(t) == parent_trace)
                }
            });
            let seg = (pred.position - parent.position).norm();
            if covered {
                if run_start.is_none() {
                    run_start = Some(own.len());
                }
                covered_run_m += seg;
            } else {
                run_start = None;
                covered_run_m = 0.0;
            }
            coverage.mark_segment(parent.position, pred.position, scratch, step);
            let v = Vertex {
                position: pred.position,
                direction: pred.direction,
                state: pred.state,
                confidence: pred.confidence,
                marking: Marking::Unknown,
                origin: EventOrigin::StateHeader,
            };
            own.push(v);
            parent = v;
            if covered_run_m >= config.loop_patience_m {
                let keep = run_start.unwrap_or(own.len() - 1) + 1;
                own.truncate(keep);
                if let Some(last) = own.last_mut() {
                    last.state = VertexState::Terminate;
                    last.origin = EventOrigin::Geometry;
                }
                end = TraceEnd::Retrace;
                break;
            }
            if pred.state == VertexState::Terminate {
                end = TraceEnd::Terminate;
                break;
            }
        }
        if config.one_branch_per_run {
            let mut states: Vec<VertexState> = own.iter().map(|v| v.state).collect();
            last_fork_of_runs(&mut states);
            for (v, s) in own.iter_mut().zip(states) {
                v.state = s;
            }
        }
        // A Fork as the last vertex has no continuation.
        if let Some(last) = own.last_mut()
            && last.state == VertexState::Fork
        {
            last.state = VertexState::Normal;
        }
        // A root trace needs its start and one vertex; a branch one vertex after its fork.
        let too_short = own.is_empty();
        // Hand the scratch marks to the committed trace (or forget them).
        let owner = if too_short { FORGOTTEN } else { trace };
        for cell in std::mem::take(&mut coverage.fresh) {
            if let Some(o) = coverage.owner.get_mut(&cell) {
                o.0 = owner;
            }
        }
        if too_short {
            stats.dropped_traces += 1;
            if let Some((f, _)) = job.fork
                && let Some(fv) = builder.vertex_mut(f)
            {
                fv.state = VertexState::Normal;
            }
            continue;
        }
        *stats.ends.entry(end).or_default() += 1;
        let b = builder.add_boundary(BoundaryMeta {
            id,
            marking: Marking::Unknown,
            parent: job.fork.map(|(_, t)| BoundaryId(t as u32)),
            merges_into: None,
        });
        debug_assert_eq!(b, trace);
        let mut points = Vec::with_capacity(own.len() + 1);
        let mut prev = match job.fork {
            Some((f, _)) => {
                points.push(builder.vertex(f).position);
                f
            }
            None => {
                points.push(job.start.position);
                builder.add_vertex(job.start, b)
            }
        };
        let mut forks = Vec::new();
        for v in own {
            let id = builder.add_vertex(v, b);
            // For a fork branch the edge from the fork vertex is its second child: the
            // continuation of the parent trace was committed before the branch was queued.
            builder.add_edge(prev, id);
            if v.state == VertexState::Fork {
                forks.push(id);
            }
            points.push(v.position);
            prev = id;
        }
        trace_tail.push(prev);
        trace_points.push(points);
        for f in forks {
            let start = *builder.vertex(f);
            queue.push_back(Pending {
                start,
                why: TraceStart::ForkBranch,
                fork: Some((f, trace)),
            });
        }
    }
    // A boundary that ends in Terminate merges into the nearest other boundary, if close, and
    // if that one does not, through its own merges, end on this one (two traces that stop
    // beside each other's ends would otherwise each end on the other).
    let lines: Vec<Option<Polyline>> = trace_points
        .iter()
        .map(|p| Polyline::new(p.clone()).ok())
        .collect();
    let mut merges: Vec<Option<usize>> = vec![None; trace_tail.len()];
    for (t, &tail) in trace_tail.iter().enumerate() {
        if builder.vertex(tail).state != VertexState::Terminate {
            continue;
        }
        let end = builder.vertex(tail).position;
        let mut near: Vec<(usize, f64)> = lines
            .iter()
            .enumerate()
            .filter(|&(o, _)| o != t)
            .filter_map(|(o, l)| l.as_ref().map(|l| (o, l.nearest(end).distance)))
            .filter(|&(_, d)| d <= config.merge_tolerance_m)
            .collect();
        near.sort_by(|a, b| a.1.total_cmp(&b.1));
        let ends_on_me = |mut o: usize| {
            while let Some(next) = merges[o] {
                if next == t {
                    return true;
                }
                o = next;
            }
            false
        };
        let target = near.into_iter().map(|(o, _)| o).find(|&o| !ends_on_me(o));
        if let (Some(o), Some(meta)) = (target, builder.boundary_mut(t)) {
            meta.merges_into = Some(BoundaryId(o as u32));
            merges[t] = Some(o);
        }
    }
    let graph = builder.build()?;
    Ok(Decoded { graph, stats })
}

#[cfg(test)]
mod tests {
    use super::*;
    use VertexState::{Fork as F, Normal as N, Terminate as T};

    fn check(input: &[VertexState], expect: &[VertexState]) {
        let mut s = input.to_vec();
        last_fork_of_runs(&mut s);
        assert_eq!(s, expect, "from {input:?}");
    }

    #[test]
    fn one_branch_per_run_of_forks() {
        // A run keeps its last Fork.
        check(&[N, F, F, F, N, N], &[N, N, N, F, N, N]);
        // One Normal inside a run does not split it; two do.
        check(&[F, N, F, N, N], &[N, N, F, N, N]);
        check(&[F, N, N, F, N], &[F, N, N, F, N]);
        // A Terminate between two Forks separates them.
        check(&[F, T, F], &[F, T, F]);
        // Lone forks and no forks stay as they are.
        check(&[N, F, N], &[N, F, N]);
        check(&[N, N, T], &[N, N, T]);
        check(&[], &[]);
    }
}
