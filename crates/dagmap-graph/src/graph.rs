use crate::error::{GraphError, Result};
use dagmap_geom::Point2;
use serde::{Deserialize, Serialize};

/// Index of a vertex in a [`LaneGraph`].
pub type VertexId = usize;

/// Stable identifier of a lane boundary (kept through GeoJSON and Lanelet2 round trips).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct BoundaryId(pub u32);

impl std::fmt::Display for BoundaryId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

/// The topological state `s_i` of a vertex (section "Problem Formulation and DAG Extraction").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum VertexState {
    /// Continue the boundary without a change of topology: at most one child.
    #[default]
    Normal,
    /// A fork: continue the boundary and spawn a new one here: exactly two children.
    Fork,
    /// The boundary ends on another one (a merge): no children.
    Terminate,
}

impl VertexState {
    /// All states in one-hot order.
    pub const ALL: [VertexState; 3] = [
        VertexState::Normal,
        VertexState::Fork,
        VertexState::Terminate,
    ];

    /// Position in the one-hot encoding (`Normal` 0, `Fork` 1, `Terminate` 2).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The one-hot vector fed to the headers as channels.
    pub fn one_hot(self) -> [f32; 3] {
        let mut v = [0.0; 3];
        v[self.index()] = 1.0;
        v
    }

    /// Lower-case name, as in JSON.
    pub fn name(self) -> &'static str {
        match self {
            VertexState::Normal => "normal",
            VertexState::Fork => "fork",
            VertexState::Terminate => "terminate",
        }
    }
}

/// A lane-boundary marking type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Marking {
    /// Continuous paint.
    Solid,
    /// Broken paint.
    Dashed,
    /// No paint (a virtual or conventional boundary).
    None,
    /// Not known.
    #[default]
    Unknown,
}

impl Marking {
    /// Lower-case name, as in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Marking::Solid => "solid",
            Marking::Dashed => "dashed",
            Marking::None => "none",
            Marking::Unknown => "unknown",
        }
    }
}

/// What put a Fork or Terminate state on a vertex: the tracer's own state header, a peak of
/// the event header's map, or geometry alone; or nothing we know of (ground truth, a graph
/// read from a file). A reviewer can sort events by it; `dagmap demo` counts matched events
/// by it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum EventOrigin {
    /// The state was given: ground truth, or a graph read from a file. The default.
    #[default]
    Given,
    /// Decided while tracing: the state header predicted Fork or Terminate (Section 3.3).
    StateHeader,
    /// A loose end attached at a peak of the event header's fork or merge map
    /// ([`LaneGraph::attached_at_events`]).
    EventMap,
    /// Geometry alone: a loose end attached because it lies beside another boundary
    /// ([`LaneGraph::attached`]), or a trace the loop guard stopped on a line already drawn.
    Geometry,
}

impl EventOrigin {
    /// All origins, in declaration order.
    pub const ALL: [EventOrigin; 4] = [
        EventOrigin::Given,
        EventOrigin::StateHeader,
        EventOrigin::EventMap,
        EventOrigin::Geometry,
    ];

    /// Whether it is [`EventOrigin::Given`], the default, which JSON leaves out.
    pub fn is_given(&self) -> bool {
        *self == EventOrigin::Given
    }

    /// Snake-case name, as in JSON.
    pub fn name(self) -> &'static str {
        match self {
            EventOrigin::Given => "given",
            EventOrigin::StateHeader => "state_header",
            EventOrigin::EventMap => "event_map",
            EventOrigin::Geometry => "geometry",
        }
    }
}

/// A vertex `v_i = (x_i, theta_i, s_i)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Vertex {
    /// Position `x_i` in the world frame (metres).
    pub position: Point2,
    /// Direction `theta_i`: the heading (radians, counter-clockwise from +x) of the step from the
    /// parent vertex to this one; for a boundary's first vertex, of the step to its child. The
    /// paper's turning angle is the difference of consecutive directions.
    pub direction: f64,
    /// State `s_i`.
    pub state: VertexState,
    /// Confidence of the prediction in `[0, 1]` (1 for ground truth).
    #[serde(default = "one")]
    pub confidence: f32,
    /// Marking of the boundary segment from the parent vertex to this one (for a boundary's
    /// first vertex, of the segment to its child): markings change along a boundary.
    #[serde(default)]
    pub marking: Marking,
    /// What put this vertex's Fork or Terminate state on it ([`EventOrigin::Given`] when
    /// nothing we know of did, and on Normal vertices). Left out of JSON when given, so a
    /// ground-truth graph is written as it was before origins existed (datasets keep the
    /// content hash their models record).
    #[serde(default, skip_serializing_if = "EventOrigin::is_given")]
    pub origin: EventOrigin,
}

fn one() -> f32 {
    1.0
}

impl Vertex {
    /// A ground-truth vertex (confidence 1).
    pub fn new(position: Point2, direction: f64, state: VertexState) -> Self {
        Self {
            position,
            direction,
            state,
            confidence: 1.0,
            marking: Marking::Unknown,
            origin: EventOrigin::Given,
        }
    }
}

/// What a graph knows about one lane boundary besides its vertices.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoundaryMeta {
    /// Its id.
    pub id: BoundaryId,
    /// Its marking.
    #[serde(default)]
    pub marking: Marking,
    /// The boundary it forks from, if it starts at a Fork vertex of another boundary.
    #[serde(default)]
    pub parent: Option<BoundaryId>,
    /// The boundary it ends on (a merge), if it ends in a Terminate vertex and the target is known.
    #[serde(default)]
    pub merges_into: Option<BoundaryId>,
}

/// The lane-boundary DAG `G = (V, E)`.
///
/// Every vertex belongs to one boundary. A boundary is a chain of vertices; a forked boundary's
/// chain hangs off a Fork vertex of its parent (the fork vertex is the first point of its
/// polyline). Invariants, checked by [`LaneGraph::validate`] whenever a graph is built or
/// deserialized:
/// - positions and directions are finite;
/// - a vertex has at most one parent, and the edges are acyclic;
/// - a `Fork` has exactly two children (the continuation in its own boundary first, then the head
///   of the forked boundary), a `Terminate` none, a `Normal` at most one;
/// - boundary ids are unique, and `parent` / `merges_into` name existing boundaries, agree with
///   the edges and with the final state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawLaneGraph", into = "RawLaneGraph")]
pub struct LaneGraph {
    vertices: Vec<Vertex>,
    boundary_of: Vec<usize>,
    parent: Vec<Option<VertexId>>,
    children: Vec<Vec<VertexId>>,
    boundaries: Vec<BoundaryMeta>,
}

/// Serialized form of a [`LaneGraph`]: flat vertex and edge lists.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct RawLaneGraph {
    boundaries: Vec<BoundaryMeta>,
    vertices: Vec<RawVertex>,
    /// `[parent, child]`, children of a fork in order.
    edges: Vec<[VertexId; 2]>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct RawVertex {
    #[serde(flatten)]
    vertex: Vertex,
    /// Boundary id.
    boundary: BoundaryId,
}

impl TryFrom<RawLaneGraph> for LaneGraph {
    type Error = GraphError;
    fn try_from(raw: RawLaneGraph) -> Result<Self> {
        let mut b = GraphBuilder::new();
        let mut index = std::collections::HashMap::new();
        for meta in raw.boundaries {
            if index.insert(meta.id, b.add_boundary(meta)).is_some() {
                return Err(GraphError::DuplicateBoundary { id: meta.id });
            }
        }
        for (i, v) in raw.vertices.into_iter().enumerate() {
            let bi = *index
                .get(&v.boundary)
                .ok_or_else(|| GraphError::BoundaryStructure {
                    boundary: v.boundary,
                    reason: format!("vertex {i} names a boundary that is not listed"),
                })?;
            b.add_vertex(v.vertex, bi);
        }
        for [p, c] in raw.edges {
            b.add_edge(p, c);
        }
        b.build()
    }
}

impl From<LaneGraph> for RawLaneGraph {
    fn from(g: LaneGraph) -> Self {
        let mut edges = Vec::new();
        for (p, cs) in g.children.iter().enumerate() {
            for &c in cs {
                edges.push([p, c]);
            }
        }
        RawLaneGraph {
            vertices: g
                .vertices
                .iter()
                .zip(&g.boundary_of)
                .map(|(v, &b)| RawVertex {
                    vertex: *v,
                    boundary: g.boundaries[b].id,
                })
                .collect(),
            boundaries: g.boundaries,
            edges,
        }
    }
}

/// Builds a [`LaneGraph`] vertex by vertex; [`GraphBuilder::build`] validates.
#[derive(Clone, Debug, Default)]
pub struct GraphBuilder {
    vertices: Vec<Vertex>,
    boundary_of: Vec<usize>,
    edges: Vec<(VertexId, VertexId)>,
    boundaries: Vec<BoundaryMeta>,
}

impl GraphBuilder {
    /// An empty builder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Add a boundary; returns its index for [`GraphBuilder::add_vertex`].
    pub fn add_boundary(&mut self, meta: BoundaryMeta) -> usize {
        self.boundaries.push(meta);
        self.boundaries.len() - 1
    }

    /// Mutable access to a boundary's metadata.
    pub fn boundary_mut(&mut self, index: usize) -> Option<&mut BoundaryMeta> {
        self.boundaries.get_mut(index)
    }

    /// Add a vertex of boundary `boundary_index`.
    pub fn add_vertex(&mut self, vertex: Vertex, boundary_index: usize) -> VertexId {
        self.vertices.push(vertex);
        self.boundary_of.push(boundary_index);
        self.vertices.len() - 1
    }

    /// A vertex added so far.
    pub fn vertex(&self, id: VertexId) -> &Vertex {
        &self.vertices[id]
    }

    /// Mutable access to a vertex.
    pub fn vertex_mut(&mut self, id: VertexId) -> Option<&mut Vertex> {
        self.vertices.get_mut(id)
    }

    /// Add an edge; a fork's continuation edge must be added before its branch edge.
    pub fn add_edge(&mut self, parent: VertexId, child: VertexId) {
        self.edges.push((parent, child));
    }

    /// Number of vertices so far.
    pub fn num_vertices(&self) -> usize {
        self.vertices.len()
    }

    /// Validate and build.
    pub fn build(self) -> Result<LaneGraph> {
        let n = self.vertices.len();
        let mut parent = vec![None; n];
        let mut children = vec![Vec::new(); n];
        for &(p, c) in &self.edges {
            if p >= n || c >= n {
                return Err(GraphError::MissingVertex {
                    parent: p,
                    child: c,
                    len: n,
                });
            }
            if let Some(first) = parent[c] {
                return Err(GraphError::MultipleParents {
                    vertex: c,
                    first,
                    second: p,
                });
            }
            parent[c] = Some(p);
            children[p].push(c);
        }
        let g = LaneGraph {
            vertices: self.vertices,
            boundary_of: self.boundary_of,
            parent,
            children,
            boundaries: self.boundaries,
        };
        g.validate()?;
        Ok(g)
    }
}

impl LaneGraph {
    /// Both graphs in one: `other`'s boundaries get ids after the largest of `self`'s, with their
    /// fork and merge links renamed to match (a second decoding pass, the recovery of "Topology
    /// Extraction", adds its traces this way).
    pub fn union(&self, other: &LaneGraph) -> Result<LaneGraph> {
        let offset = self
            .boundaries
            .iter()
            .map(|m| m.id.0 + 1)
            .max()
            .unwrap_or(0);
        let mut b = GraphBuilder::new();
        for (g, shift) in [(self, 0u32), (other, offset)] {
            let base_boundary = b.boundaries.len();
            let base_vertex = b.vertices.len();
            let rename = |id: BoundaryId| BoundaryId(id.0 + shift);
            for m in &g.boundaries {
                b.add_boundary(BoundaryMeta {
                    id: rename(m.id),
                    parent: m.parent.map(rename),
                    merges_into: m.merges_into.map(rename),
                    ..*m
                });
            }
            for (v, &bi) in g.vertices.iter().zip(&g.boundary_of) {
                b.add_vertex(*v, base_boundary + bi);
            }
            for (p, children) in g.children.iter().enumerate() {
                for &c in children {
                    b.add_edge(base_vertex + p, base_vertex + c);
                }
            }
        }
        b.build()
    }

    /// Add to `builder` every edge of `self` whose two vertices were kept: `new_id[v]` is the
    /// builder's id of vertex `v`, `usize::MAX` for one that was dropped. Children keep their
    /// order (a Fork's continuation first).
    pub(crate) fn copy_kept_edges(&self, new_id: &[VertexId], builder: &mut GraphBuilder) {
        for (v, children) in self.children.iter().enumerate() {
            if new_id[v] == usize::MAX {
                continue;
            }
            for &c in children {
                if new_id[c] != usize::MAX {
                    builder.add_edge(new_id[v], new_id[c]);
                }
            }
        }
    }

    /// The empty graph.
    pub fn empty() -> Self {
        Self {
            vertices: Vec::new(),
            boundary_of: Vec::new(),
            parent: Vec::new(),
            children: Vec::new(),
            boundaries: Vec::new(),
        }
    }

    /// Set a vertex's confidence (clamped to `[0, 1]`): a vertex field that no invariant
    /// depends on, so it may change after the graph is built.
    pub fn set_confidence(&mut self, id: VertexId, confidence: f32) {
        if let Some(v) = self.vertices.get_mut(id) {
            v.confidence = confidence.clamp(0.0, 1.0);
        }
    }

    /// Set what placed a vertex's event ([`EventOrigin`]): like the confidence, no invariant
    /// depends on it.
    pub fn set_origin(&mut self, id: VertexId, origin: EventOrigin) {
        if let Some(v) = self.vertices.get_mut(id) {
            v.origin = origin;
        }
    }

    /// All vertices.
    pub fn vertices(&self) -> &[Vertex] {
        &self.vertices
    }

    /// One vertex.
    pub fn vertex(&self, id: VertexId) -> &Vertex {
        &self.vertices[id]
    }

    /// Children of a vertex (a fork's continuation first).
    pub fn children(&self, id: VertexId) -> &[VertexId] {
        &self.children[id]
    }

    /// Parent of a vertex.
    pub fn parent(&self, id: VertexId) -> Option<VertexId> {
        self.parent[id]
    }

    /// Metadata of the boundary vertex `id` belongs to.
    pub fn boundary_of(&self, id: VertexId) -> &BoundaryMeta {
        &self.boundaries[self.boundary_of[id]]
    }

    /// The index in [`LaneGraph::boundary_metas`] of the boundary vertex `id` belongs to.
    pub(crate) fn boundary_index_of(&self, id: VertexId) -> usize {
        self.boundary_of[id]
    }

    /// All boundary metadata, in graph order.
    pub fn boundary_metas(&self) -> &[BoundaryMeta] {
        &self.boundaries
    }

    /// Vertices without a parent.
    pub fn roots(&self) -> impl Iterator<Item = VertexId> + '_ {
        (0..self.vertices.len()).filter(|&v| self.parent[v].is_none())
    }

    /// Number of vertices.
    pub fn num_vertices(&self) -> usize {
        self.vertices.len()
    }

    /// Number of edges.
    pub fn num_edges(&self) -> usize {
        self.children.iter().map(Vec::len).sum()
    }

    /// Fork vertices.
    pub fn forks(&self) -> impl Iterator<Item = VertexId> + '_ {
        (0..self.vertices.len()).filter(|&v| self.vertices[v].state == VertexState::Fork)
    }

    /// Terminate (merge) vertices.
    pub fn merges(&self) -> impl Iterator<Item = VertexId> + '_ {
        (0..self.vertices.len()).filter(|&v| self.vertices[v].state == VertexState::Terminate)
    }

    /// The first vertex of each boundary (by boundary index): the vertex of that boundary whose
    /// parent is absent or belongs to another boundary. `None` for a boundary without vertices.
    pub(crate) fn heads(&self) -> Vec<Option<VertexId>> {
        let mut heads = vec![None; self.boundaries.len()];
        for (v, &b) in self.boundary_of.iter().enumerate() {
            if heads[b].is_none() && self.parent[v].is_none_or(|p| self.boundary_of[p] != b) {
                heads[b] = Some(v);
            }
        }
        heads
    }

    /// The vertex chain of boundary index `b` from its head, not including a fork vertex it hangs
    /// off.
    pub(crate) fn chain(&self, b: usize, head: Option<VertexId>) -> Vec<VertexId> {
        let mut out = Vec::new();
        let mut cur = head;
        while let Some(v) = cur {
            out.push(v);
            cur = self.children[v]
                .iter()
                .copied()
                .find(|&c| self.boundary_of[c] == b);
        }
        out
    }

    /// Check every invariant listed on [`LaneGraph`].
    pub fn validate(&self) -> Result<()> {
        let n = self.vertices.len();
        for (i, v) in self.vertices.iter().enumerate() {
            if !(v.position.x.is_finite() && v.position.y.is_finite() && v.direction.is_finite()) {
                return Err(GraphError::NonFiniteVertex { vertex: i });
            }
            let k = self.children[i].len();
            let rule = match v.state {
                VertexState::Normal if k > 1 => Some("a Normal vertex has at most one child"),
                VertexState::Fork if k != 2 => Some("a Fork has exactly two children"),
                VertexState::Terminate if k != 0 => Some("a Terminate vertex has no children"),
                _ => None,
            };
            if let Some(rule) = rule {
                return Err(GraphError::StateChildren {
                    vertex: i,
                    state: v.state,
                    children: k,
                    rule,
                });
            }
        }
        // Acyclic: with at most one parent each, every vertex must be reachable from a root.
        let mut seen = vec![false; n];
        let mut stack: Vec<VertexId> = self.roots().collect();
        while let Some(v) = stack.pop() {
            seen[v] = true;
            stack.extend(self.children[v].iter().copied());
        }
        if let Some(vertex) = seen.iter().position(|s| !s) {
            return Err(GraphError::Cycle { vertex });
        }
        // Boundaries.
        let mut ids = std::collections::HashMap::new();
        for (bi, m) in self.boundaries.iter().enumerate() {
            if ids.insert(m.id, bi).is_some() {
                return Err(GraphError::DuplicateBoundary { id: m.id });
            }
        }
        for (vertex, &b) in self.boundary_of.iter().enumerate() {
            if b >= self.boundaries.len() {
                return Err(GraphError::MissingBoundaryIndex {
                    vertex,
                    index: b,
                    len: self.boundaries.len(),
                });
            }
        }
        let mut count = vec![0usize; self.boundaries.len()];
        for &b in &self.boundary_of {
            count[b] += 1;
        }
        let heads = self.heads();
        for (bi, m) in self.boundaries.iter().enumerate() {
            let bad = |reason: String| GraphError::BoundaryStructure {
                boundary: m.id,
                reason,
            };
            for (role, r) in [("parent", m.parent), ("merges_into", m.merges_into)] {
                if let Some(r) = r
                    && (!ids.contains_key(&r) || r == m.id)
                {
                    return Err(GraphError::MissingBoundary {
                        boundary: m.id,
                        missing: r,
                        role,
                    });
                }
            }
            let chain = self.chain(bi, heads[bi]);
            if chain.is_empty() {
                return Err(bad("it has no vertices".into()));
            }
            if chain.len() != count[bi] {
                return Err(bad(format!(
                    "its {} vertices do not form one chain (the chain from its head has {})",
                    count[bi],
                    chain.len()
                )));
            }
            let head = chain[0];
            match (self.parent[head], m.parent) {
                (None, None) if chain.len() < 2 => {
                    return Err(bad("a boundary needs at least two points".into()));
                }
                (None, None) => {}
                (Some(p), Some(pid)) => {
                    let pm = &self.boundaries[self.boundary_of[p]];
                    if pm.id != pid || self.vertices[p].state != VertexState::Fork {
                        return Err(bad(format!(
                            "its head hangs off vertex {p} of boundary {} ({:?}), but its parent is {pid}",
                            pm.id, self.vertices[p].state
                        )));
                    }
                    if self.children[p].first() == Some(&head) {
                        return Err(bad(format!(
                            "it is the first child of fork {p}; the continuation comes first"
                        )));
                    }
                }
                (Some(p), None) => {
                    return Err(bad(format!(
                        "its head hangs off vertex {p} but it names no parent"
                    )));
                }
                (None, Some(pid)) => {
                    return Err(bad(format!(
                        "it names parent {pid} but its head has no parent vertex"
                    )));
                }
            }
            let tail = chain[chain.len() - 1];
            if m.merges_into.is_some() && self.vertices[tail].state != VertexState::Terminate {
                return Err(bad(
                    "it names merges_into but does not end in a Terminate vertex".into(),
                ));
            }
        }
        // Merge links may not cycle: a boundary that ends on one that, through merges, ends on
        // it has no downstream line to end on (the vertex edges cannot show this: a merge is a
        // Terminate vertex and a link, not an edge).
        for m in &self.boundaries {
            let mut cur = m.merges_into;
            let mut steps = 0;
            while let Some(next) = cur {
                steps += 1;
                if steps > self.boundaries.len() {
                    return Err(GraphError::MergeCycle { boundary: m.id });
                }
                cur = self.boundaries[ids[&next]].merges_into;
            }
        }
        for (f, cs) in self.children.iter().enumerate() {
            if self.vertices[f].state == VertexState::Fork {
                let b = self.boundary_of[f];
                if self.boundary_of[cs[0]] != b || self.boundary_of[cs[1]] == b {
                    return Err(GraphError::BoundaryStructure {
                        boundary: self.boundaries[b].id,
                        reason: format!(
                            "fork {f} must continue its own boundary with its first child and start another with its second"
                        ),
                    });
                }
            }
        }
        Ok(())
    }
}
