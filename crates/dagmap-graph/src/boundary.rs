use crate::error::{GraphError, Result};
use crate::{
    BoundaryId, BoundaryMeta, EventOrigin, GraphBuilder, LaneGraph, Marking, Vertex, VertexId,
    VertexState,
};
use dagmap_geom::{Point2, Polyline, heading_of};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// One lane boundary as a polyline with its topology: the exchange form between the DAG and
/// map formats (GeoJSON, Lanelet2, CommonRoad).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LaneBoundary {
    /// Its id.
    pub id: BoundaryId,
    /// Its geometry, in the direction of travel, world frame (metres). A forked boundary's first
    /// point is the fork vertex on its parent.
    pub polyline: Polyline,
    /// Its marking.
    #[serde(default)]
    pub marking: Marking,
    /// The boundary it forks from (it starts on that boundary's interior).
    #[serde(default)]
    pub parent: Option<BoundaryId>,
    /// The boundary it merges into (it ends on that boundary's interior).
    #[serde(default)]
    pub merges_into: Option<BoundaryId>,
    /// Marking of each segment (`points[k]..points[k + 1]`) where it varies along the boundary
    /// (dashed, then solid before an exit); empty when every segment has `marking`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub segment_markings: Vec<Marking>,
    /// What placed the fork it starts at (with a `parent`).
    #[serde(default, skip_serializing_if = "EventOrigin::is_given")]
    pub fork_origin: EventOrigin,
    /// What placed the merge it ends at (with `merges_into`).
    #[serde(default, skip_serializing_if = "EventOrigin::is_given")]
    pub merge_origin: EventOrigin,
}

impl LaneBoundary {
    /// A boundary with no topology links and unknown marking.
    pub fn new(id: u32, polyline: Polyline) -> Self {
        Self {
            id: BoundaryId(id),
            polyline,
            marking: Marking::Unknown,
            parent: None,
            merges_into: None,
            segment_markings: Vec::new(),
            fork_origin: EventOrigin::Given,
            merge_origin: EventOrigin::Given,
        }
    }

    /// Marking of segment `k` (`points[k]..points[k + 1]`).
    pub fn segment_marking(&self, k: usize) -> Marking {
        self.segment_markings
            .get(k)
            .copied()
            .unwrap_or(self.marking)
    }

    /// Whether no segment is painted (every segment `Marking::None`).
    pub fn is_unmarked(&self) -> bool {
        (0..self.polyline.num_points() - 1).all(|k| self.segment_marking(k) == Marking::None)
    }

    fn meta(&self) -> BoundaryMeta {
        BoundaryMeta {
            id: self.id,
            marking: self.marking,
            parent: self.parent,
            merges_into: self.merges_into,
        }
    }
}

/// Settings of [`LaneGraph::from_boundaries`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AttachOptions {
    /// How far (metres) a forked boundary's start, or a merging boundary's end, may lie from the
    /// boundary it attaches to. The fork vertex is placed at the nearest point of the parent.
    pub tolerance_m: f64,
}

impl Default for AttachOptions {
    fn default() -> Self {
        Self { tolerance_m: 0.5 }
    }
}

/// Smallest arc gap (metres) between two fork vertices placed on one boundary.
const FORK_NUDGE_M: f64 = 1e-3;

impl LaneGraph {
    /// Build the DAG from lane-boundary polylines.
    ///
    /// A boundary with a `parent` starts a new branch at a Fork vertex inserted on the parent at
    /// the point nearest its start (or at an existing vertex there). A boundary with
    /// `merges_into` ends in a Terminate vertex. Every other end is a Normal vertex without
    /// children.
    pub fn from_boundaries(boundaries: &[LaneBoundary], options: &AttachOptions) -> Result<Self> {
        let tol = options.tolerance_m;
        let mut index = HashMap::new();
        for (i, b) in boundaries.iter().enumerate() {
            if index.insert(b.id, i).is_some() {
                return Err(GraphError::DuplicateBoundary { id: b.id });
            }
        }
        for b in boundaries {
            for (role, r) in [("parent", b.parent), ("merges_into", b.merges_into)] {
                if let Some(r) = r
                    && (!index.contains_key(&r) || r == b.id)
                {
                    return Err(GraphError::MissingBoundary {
                        boundary: b.id,
                        missing: r,
                        role,
                    });
                }
            }
        }
        for b in boundaries {
            let segments = b.polyline.num_points() - 1;
            if !b.segment_markings.is_empty() && b.segment_markings.len() != segments {
                return Err(GraphError::BoundaryStructure {
                    boundary: b.id,
                    reason: format!(
                        "{} segment markings for {segments} segments",
                        b.segment_markings.len()
                    ),
                });
            }
        }
        // Neither parent links nor merge links may cycle (a boundary its own ancestor, or one
        // that ends on one that, through merges, ends on it).
        let cycles_through = |b: &LaneBoundary, link: fn(&LaneBoundary) -> Option<BoundaryId>| {
            let mut cur = link(b);
            let mut steps = 0;
            while let Some(next) = cur {
                steps += 1;
                if steps > boundaries.len() {
                    return true;
                }
                cur = link(&boundaries[index[&next]]);
            }
            false
        };
        for b in boundaries {
            if cycles_through(b, |b| b.parent) {
                return Err(GraphError::ParentCycle { boundary: b.id });
            }
            if cycles_through(b, |b| b.merges_into) {
                return Err(GraphError::MergeCycle { boundary: b.id });
            }
        }
        // Fork requests on each parent: (arc, child index); merge checks.
        let mut forks: Vec<Vec<(f64, usize)>> = vec![Vec::new(); boundaries.len()];
        for (ci, b) in boundaries.iter().enumerate() {
            if let Some(pid) = b.parent {
                let pi = index[&pid];
                let parent = &boundaries[pi].polyline;
                let near = parent.nearest(b.polyline.start());
                if near.distance > tol {
                    return Err(GraphError::ForkOffParent {
                        boundary: b.id,
                        parent: pid,
                        distance: near.distance,
                        tolerance: tol,
                    });
                }
                forks[pi].push((near.arc, ci));
            }
            if let Some(tid) = b.merges_into {
                let near = boundaries[index[&tid]].polyline.nearest(b.polyline.end());
                if near.distance > tol {
                    return Err(GraphError::MergeOffTarget {
                        boundary: b.id,
                        target: tid,
                        distance: near.distance,
                        tolerance: tol,
                    });
                }
            }
        }
        let mut builder = GraphBuilder::new();
        let mut chains: Vec<Vec<VertexId>> = Vec::with_capacity(boundaries.len());
        let mut fork_vertex_of_child: HashMap<usize, VertexId> = HashMap::new();
        for (bi, b) in boundaries.iter().enumerate() {
            let meta_index = builder.add_boundary(b.meta());
            debug_assert_eq!(meta_index, bi);
            let pts = b.polyline.points();
            let cum = b.polyline.cumulative_lengths();
            let total = cum[cum.len() - 1];
            let first_own = usize::from(b.parent.is_some());
            // Own vertices with their arcs.
            // (arc, point, forked child, marking of the segment ending here)
            let mut items: Vec<(f64, Point2, Option<usize>, Marking)> = (first_own..pts.len())
                .map(|k| (cum[k], pts[k], None, b.segment_marking(k.saturating_sub(1))))
                .collect();
            let mut requests = forks[bi].clone();
            requests.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut last_arc = f64::NEG_INFINITY;
            for (arc, child) in requests {
                let mut arc = arc.max(if b.parent.is_some() {
                    FORK_NUDGE_M
                } else {
                    0.0
                });
                if arc < last_arc + FORK_NUDGE_M {
                    arc = last_arc + FORK_NUDGE_M;
                }
                if arc >= total - 1e-9 {
                    return Err(GraphError::ForkAtEnd {
                        boundary: boundaries[child].id,
                        parent: b.id,
                    });
                }
                last_arc = arc;
                // Reuse a vertex at (almost) the same arc that is not a fork yet.
                if let Some(item) = items
                    .iter_mut()
                    .find(|it| (it.0 - arc).abs() < 1e-9 && it.2.is_none())
                {
                    item.2 = Some(child);
                } else {
                    let seg = cum
                        .partition_point(|&c| c < arc)
                        .saturating_sub(1)
                        .min(pts.len() - 2);
                    items.push((
                        arc,
                        b.polyline.point_at(arc),
                        Some(child),
                        b.segment_marking(seg),
                    ));
                }
            }
            items.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut chain = Vec::with_capacity(items.len());
            for (k, &(_, p, fork_child, marking)) in items.iter().enumerate() {
                let (state, origin) = if let Some(c) = fork_child {
                    (VertexState::Fork, boundaries[c].fork_origin)
                } else if k + 1 == items.len() && b.merges_into.is_some() {
                    (VertexState::Terminate, b.merge_origin)
                } else {
                    (VertexState::Normal, EventOrigin::Given)
                };
                let v = builder.add_vertex(
                    Vertex {
                        marking,
                        origin,
                        ..Vertex::new(p, 0.0, state)
                    },
                    bi,
                );
                if let Some(c) = fork_child {
                    fork_vertex_of_child.insert(c, v);
                }
                chain.push(v);
            }
            chains.push(chain);
        }
        // Continuation edges first, so each fork's first child is its own boundary.
        for chain in &chains {
            for w in chain.windows(2) {
                builder.add_edge(w[0], w[1]);
            }
        }
        for (ci, chain) in chains.iter().enumerate() {
            if let Some(&f) = fork_vertex_of_child.get(&ci) {
                builder.add_edge(f, chain[0]);
            }
        }
        // Directions: heading of the incoming step (the outgoing one for roots).
        for (ci, chain) in chains.iter().enumerate() {
            let before = fork_vertex_of_child.get(&ci).copied();
            let positions: Vec<Point2> = before
                .iter()
                .chain(chain.iter())
                .map(|&v| builder_position(&builder, v))
                .collect();
            let offset = usize::from(before.is_some());
            for (k, &v) in chain.iter().enumerate() {
                let j = k + offset;
                let d = if j == 0 {
                    positions.get(1).map(|&n| n - positions[0])
                } else {
                    Some(positions[j] - positions[j - 1])
                };
                if let (Some(d), Some(vx)) = (d, builder.vertex_mut(v)) {
                    vx.direction = heading_of(d);
                }
            }
        }
        builder.build()
    }

    /// The boundaries as polylines with their topology, in graph order.
    ///
    /// Boundaries whose vertices all coincide (zero length) are left out: they carry no geometry.
    pub fn to_boundaries(&self) -> Vec<LaneBoundary> {
        self.boundary_paths()
            .into_iter()
            .zip(self.boundary_metas())
            .filter_map(|(path, m)| {
                let polyline =
                    Polyline::new(path.iter().map(|&v| self.vertex(v).position).collect()).ok()?;
                // A zero-length step was dropped by Polyline::new: markings then cannot be
                // matched to segments, so fall back to the boundary's marking.
                let per_segment: Vec<Marking> = path
                    .iter()
                    .skip(1)
                    .map(|&v| self.vertex(v).marking)
                    .collect();
                let segment_markings = if per_segment.len() == polyline.num_points() - 1
                    && per_segment.iter().any(|&x| x != m.marking)
                {
                    per_segment
                } else {
                    Vec::new()
                };
                let (fork_origin, merge_origin) = self.link_origins(&path, m);
                Some(LaneBoundary {
                    id: m.id,
                    polyline,
                    marking: m.marking,
                    parent: m.parent,
                    merges_into: m.merges_into,
                    segment_markings,
                    fork_origin,
                    merge_origin,
                })
            })
            .collect()
    }

    /// What placed the fork boundary `meta` starts at and the merge it ends at, from its path
    /// ([`LaneGraph::boundary_paths`]): the first and last vertices' origins, or
    /// [`EventOrigin::Given`] where it has no parent or no merge target.
    pub(crate) fn link_origins(
        &self,
        path: &[VertexId],
        meta: &BoundaryMeta,
    ) -> (EventOrigin, EventOrigin) {
        let at = |v: Option<&VertexId>, linked: bool| {
            v.filter(|_| linked)
                .map_or(EventOrigin::Given, |&v| self.vertex(v).origin)
        };
        (
            at(path.first(), meta.parent.is_some()),
            at(path.last(), meta.merges_into.is_some()),
        )
    }

    /// For every boundary, in [`LaneGraph::boundary_metas`] order, its vertex ids in order, the
    /// fork vertex it hangs off first: point `k` of its polyline is vertex `path[k]`. One pass
    /// over the graph.
    pub fn boundary_paths(&self) -> Vec<Vec<VertexId>> {
        let heads = self.heads();
        (0..self.boundary_metas().len())
            .map(|b| {
                let chain = self.chain(b, heads[b]);
                let mut out = Vec::with_capacity(chain.len() + 1);
                if let Some(p) = chain.first().and_then(|&h| self.parent(h)) {
                    out.push(p);
                }
                out.extend(chain);
                out
            })
            .collect()
    }

    /// The vertex ids of one boundary in order, a fork vertex it hangs off first.
    pub fn boundary_vertices(&self, id: BoundaryId) -> Option<Vec<VertexId>> {
        let bi = self.boundary_metas().iter().position(|m| m.id == id)?;
        let chain = self.chain(bi, self.heads()[bi]);
        let mut out = Vec::with_capacity(chain.len() + 1);
        if let Some(p) = chain.first().and_then(|&h| self.parent(h)) {
            out.push(p);
        }
        out.extend(chain);
        Some(out)
    }
}

fn builder_position(b: &GraphBuilder, v: VertexId) -> Point2 {
    b.vertex(v).position
}

/// Fill in missing `parent` and `merges_into` links from geometry: a boundary whose start lies
/// within `tolerance_m` of the interior of another boundary forks from it; one whose end does,
/// merges into it. "Interior" excludes `tolerance_m` at either end of the other boundary, where
/// touching means continuation, not a topology event. Links already set are kept.
pub fn infer_topology(boundaries: &mut [LaneBoundary], tolerance_m: f64) {
    let find = |bs: &[LaneBoundary], me: usize, p: Point2| -> Option<BoundaryId> {
        bs.iter()
            .enumerate()
            .filter(|&(i, _)| i != me)
            .filter_map(|(_, o)| {
                let n = o.polyline.nearest(p);
                let len = o.polyline.length();
                (n.distance <= tolerance_m && n.arc > tolerance_m && n.arc < len - tolerance_m)
                    .then_some((n.distance, o.id))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, id)| id)
    };
    for i in 0..boundaries.len() {
        if boundaries[i].parent.is_none() {
            let start = boundaries[i].polyline.start();
            boundaries[i].parent = find(boundaries, i, start);
        }
        if boundaries[i].merges_into.is_none() {
            let end = boundaries[i].polyline.end();
            boundaries[i].merges_into = find(boundaries, i, end);
        }
    }
}

/// Which boundaries count as visible ground truth.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct VisibilityOptions {
    /// Keep boundaries without any paint (`Marking::None` on every segment). Off by default:
    /// LiDAR intensity sees paint, not conventions. Boundaries painted on part of their length,
    /// and boundaries of unknown marking, are always kept.
    pub include_unmarked: bool,
}

impl LaneGraph {
    /// The graph restricted to visible boundaries (see [`VisibilityOptions`]). A boundary that
    /// forked from (merged into) a dropped one becomes a root (a plain end).
    pub fn visible(&self, options: &VisibilityOptions) -> Result<LaneGraph> {
        let all = self.to_boundaries();
        let keep: Vec<LaneBoundary> = all
            .into_iter()
            .filter(|b| options.include_unmarked || !b.is_unmarked())
            .collect();
        let ids: std::collections::HashSet<BoundaryId> = keep.iter().map(|b| b.id).collect();
        let fixed: Vec<LaneBoundary> = keep
            .into_iter()
            .map(|mut b| {
                b.parent = b.parent.filter(|p| ids.contains(p));
                b.merges_into = b.merges_into.filter(|p| ids.contains(p));
                b
            })
            .collect();
        // The links were valid in `self`, at whatever tolerance built it.
        LaneGraph::from_boundaries(
            &fixed,
            &AttachOptions {
                tolerance_m: f64::MAX,
            },
        )
    }
}
