//! Clean-up of a decoded graph: a trace that stopped where another starts, in line with it, is one
//! boundary cut in two (a false Terminate, or a recovery trace picking up where a trace ended);
//! stitch them. Short dead-end stubs are dropped.

use crate::error::Result;
use crate::{
    BoundaryId, BoundaryMeta, EventKind, EventOrigin, EventPoint, GraphBuilder, LaneGraph, Vertex,
    VertexId, VertexState,
};
use dagmap_geom::{Nearest, Point2, Polyline, heading_of, wrap_angle};
use serde::{Deserialize, Serialize};

/// Settings of [`LaneGraph::stitched`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StitchConfig {
    /// Largest gap (metres) from one boundary's last vertex to another's first, measured along
    /// the first boundary's heading (a head up to 2 m behind the tail also counts).
    pub max_gap_m: f64,
    /// Largest offset (metres) of the second boundary's first vertex across the first's
    /// heading (lane boundaries are about 3.5 m apart).
    pub max_lateral_m: f64,
    /// Largest change of heading (radians) across the joint.
    pub max_turn_rad: f64,
    /// A head may start this far (metres) back along the tail boundary, within
    /// `max_lateral_m` of it; its vertices beside the tail are dropped.
    pub max_overlap_m: f64,
    /// Boundaries shorter than this (metres) that nothing forks from or merges into, and that
    /// no stitch lengthened, are dropped.
    pub min_length_m: f64,
}

impl StitchConfig {
    /// How far a head's first vertex may sit off the tail boundary when it overlaps it.
    fn max_offset_first_m(&self) -> f64 {
        2.0 * self.max_lateral_m
    }
}

impl Default for StitchConfig {
    fn default() -> Self {
        Self {
            max_gap_m: 15.0,
            max_lateral_m: 1.0,
            max_turn_rad: 0.3,
            max_overlap_m: 30.0,
            min_length_m: 15.0,
        }
    }
}

/// Boundaries shorter than this (metres) are never joined ([`LaneGraph::stitched`]): about
/// four vertex spacings, the stretch a tail's heading is measured over.
const MIN_PARTNER_M: f64 = 6.0;

fn find(up: &mut [usize], mut i: usize) -> usize {
    while up[i] != i {
        up[i] = up[up[i]];
        i = up[i];
    }
    i
}

impl LaneGraph {
    /// Each boundary path's vertex positions as a polyline (`None` for a path too short to be
    /// one).
    fn path_lines(&self, paths: &[Vec<VertexId>]) -> Vec<Option<Polyline>> {
        paths
            .iter()
            .map(|p| Polyline::new(p.iter().map(|&v| self.vertex(v).position).collect()).ok())
            .collect()
    }

    /// Join boundaries that continue one another, then drop short stubs (see [`StitchConfig`]).
    /// Vertices keep their states and confidences, except that a Terminate vertex that gains a
    /// continuation becomes Normal (and so does a Fork whose branch was dropped).
    pub fn stitched(&self, cfg: &StitchConfig) -> Result<LaneGraph> {
        let metas = self.boundary_metas();
        let paths = self.boundary_paths();
        let n = metas.len();
        // Each boundary's own vertices (a forked boundary's path starts on its parent).
        let own: Vec<&[VertexId]> = paths
            .iter()
            .zip(metas)
            .map(|(p, m)| if m.parent.is_some() { &p[1..] } else { &p[..] })
            .collect();
        let heading = |a: VertexId, b: VertexId| {
            heading_of(self.vertex(b).position - self.vertex(a).position)
        };
        // Whether a boundary other than `a` ends on `b`.
        let merged_into_by_other = |b: usize, a: usize| {
            metas
                .iter()
                .enumerate()
                .any(|(i, m)| i != a && m.merges_into == Some(metas[b].id))
        };
        let lines = self.path_lines(&paths);
        // A boundary shorter than this (a recovery trace of two or three vertices, often
        // zigzagging) is no stitch partner: its heading cannot be measured, and joined first
        // (its gaps are the shortest) it blocks the joint of the two traces around it. Those
        // join across it, and it is dropped as a stub.
        let length = |b: usize| -> f64 {
            paths[b]
                .windows(2)
                .map(|w| (self.vertex(w[1]).position - self.vertex(w[0]).position).norm())
                .sum()
        };
        let too_short: Vec<bool> = (0..n).map(|b| length(b) < MIN_PARTNER_M).collect();
        // Candidate joints (gap, tail boundary, head boundary, head vertices dropped).
        let mut joints = Vec::new();
        for (a, pa) in paths.iter().enumerate() {
            if pa.len() < 2 || too_short[a] {
                continue;
            }
            let tail = pa[pa.len() - 1];
            // Headings over a few vertices: a trace often hooks in its last step.
            let h_a = heading(pa[pa.len().saturating_sub(4)], pa[pa.len() - 2]);
            let u = dagmap_geom::unit_from_heading(h_a);
            let Some(line_a) = lines[a].as_ref() else {
                continue;
            };
            for b in 0..n {
                if a == b
                    || too_short[b]
                    || metas[b].parent.is_some()
                    || own[b].len() < 2
                    || merged_into_by_other(b, a)
                {
                    continue;
                }
                // A head that starts alongside the tail's last stretch (a recovery trace picks
                // a line up where the trace before it had drifted off it) joins at its first
                // vertex past the tail; the overlapping ones are dropped.
                let mut k0 = 0;
                while k0 + 1 < own[b].len() {
                    let q = self.vertex(own[b][k0]).position;
                    if (q - self.vertex(tail).position).dot(&u) >= -2.0 {
                        break;
                    }
                    let near = line_a.nearest(q);
                    // (The first may sit off, as below.)
                    if (k0 > 0 && near.distance > cfg.max_lateral_m)
                        || near.distance > cfg.max_offset_first_m()
                        || line_a.length() - near.arc > cfg.max_overlap_m
                    {
                        k0 = usize::MAX;
                        break;
                    }
                    k0 += 1;
                }
                if k0 == usize::MAX || k0 + 1 >= own[b].len() {
                    continue;
                }
                // A trace's first vertex (a skeleton end point) can sit off its line: the head
                // may join at its first, second or third vertex, the ones before it dropped
                // (unless something forks from them).
                let joint = (k0..own[b].len().saturating_sub(1).min(k0 + 3))
                    .take_while(|&k| own[b][..k].iter().all(|&v| self.children(v).len() <= 1))
                    .filter_map(|k| {
                        let d = self.vertex(own[b][k]).position - self.vertex(tail).position;
                        let along = d.dot(&u);
                        let lateral = (d.x * u.y - d.y * u.x).abs();
                        ((-2.0..=cfg.max_gap_m).contains(&along) && lateral <= cfg.max_lateral_m)
                            .then_some((lateral, k, d.norm()))
                    })
                    .min_by(|x, y| x.0.total_cmp(&y.0));
                let Some((_, k, gap)) = joint else {
                    continue;
                };
                let h_b = heading(own[b][k], own[b][(k + 3).min(own[b].len() - 1)]);
                if wrap_angle(h_b - h_a).abs() <= cfg.max_turn_rad {
                    joints.push((gap, a, b, k));
                }
            }
        }
        joints.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut next: Vec<Option<usize>> = vec![None; n];
        let mut prev: Vec<Option<usize>> = vec![None; n];
        let mut up: Vec<usize> = (0..n).collect();
        // Head vertices dropped by a joint: boundary -> how many of its first own vertices.
        let mut skip = vec![0usize; n];
        for &(_, a, b, k) in &joints {
            if next[a].is_some() || prev[b].is_some() {
                continue;
            }
            let (ra, rb) = (find(&mut up, a), find(&mut up, b));
            if ra == rb {
                continue; // would close a cycle
            }
            up[rb] = ra;
            next[a] = Some(b);
            prev[b] = Some(a);
            skip[b] = k;
        }
        // Chains from their first boundary.
        let mut chain_of = vec![usize::MAX; n];
        let mut chains: Vec<Vec<usize>> = Vec::new();
        for (s, p) in prev.iter().enumerate() {
            if p.is_some() {
                continue;
            }
            let mut c = vec![s];
            let mut k = s;
            while let Some(b) = next[k] {
                c.push(b);
                k = b;
            }
            for &b in &c {
                chain_of[b] = chains.len();
            }
            chains.push(c);
        }
        // Stubs: short, unstitched, nothing hangs off them or ends on them.
        let referenced = |c: &[usize]| {
            metas.iter().any(|m| {
                c.iter()
                    .any(|&b| m.parent == Some(metas[b].id) || m.merges_into == Some(metas[b].id))
            })
        };
        let keep: Vec<bool> = chains
            .iter()
            .map(|c| c.len() > 1 || length(c[0]) >= cfg.min_length_m || referenced(c))
            .collect();
        // The new graph: one boundary per kept chain, named after its first boundary.
        let rename = |id: BoundaryId| -> Option<BoundaryId> {
            let b = metas.iter().position(|m| m.id == id)?;
            let c = chain_of[b];
            keep[c].then(|| metas[chains[c][0]].id)
        };
        let mut new_index = vec![usize::MAX; chains.len()];
        let mut new_metas = Vec::new();
        for (ci, c) in chains.iter().enumerate() {
            if !keep[ci] {
                continue;
            }
            let first = &metas[c[0]];
            let last = &metas[c[c.len() - 1]];
            new_index[ci] = new_metas.len();
            new_metas.push(BoundaryMeta {
                id: first.id,
                marking: first.marking,
                parent: first.parent.and_then(rename),
                merges_into: last.merges_into.and_then(rename),
            });
        }
        // A chain whose last piece ended on a piece of its own chain, or on a chain that ends on
        // it, would merge into itself: that end becomes a plain end.
        for i in 0..new_metas.len() {
            if reaches_through_merges(&new_metas, i) {
                new_metas[i].merges_into = None;
            }
        }
        let mut builder = GraphBuilder::new();
        for m in new_metas {
            builder.add_boundary(m);
        }
        let mut new_id = vec![usize::MAX; self.num_vertices()];
        for (b, vs) in own.iter().enumerate() {
            let ci = chain_of[b];
            if !keep[ci] {
                continue;
            }
            for &v in &vs[skip[b]..] {
                new_id[v] = builder.add_vertex(*self.vertex(v), new_index[ci]);
            }
        }
        self.copy_kept_edges(&new_id, &mut builder);
        for a in 0..n {
            if let Some(b) = next[a]
                && keep[chain_of[a]]
            {
                let tail = *paths[a].last().expect("two vertices");
                builder.add_edge(new_id[tail], new_id[own[b][skip[b]]]);
            }
        }
        // States that must follow the new edges.
        let mut kids = vec![0usize; builder.num_vertices()];
        for v in 0..self.num_vertices() {
            if new_id[v] == usize::MAX {
                continue;
            }
            kids[new_id[v]] = self
                .children(v)
                .iter()
                .filter(|&&c| new_id[c] != usize::MAX)
                .count();
        }
        for a in 0..n {
            if next[a].is_some() && keep[chain_of[a]] {
                kids[new_id[*paths[a].last().expect("two vertices")]] += 1;
            }
        }
        for (v, &k) in kids.iter().enumerate() {
            if let Some(x) = builder.vertex_mut(v) {
                x.state = match (x.state, k) {
                    (VertexState::Fork, k) if k < 2 => VertexState::Normal,
                    (VertexState::Terminate, k) if k > 0 => VertexState::Normal,
                    (s, _) => s,
                };
            }
        }
        // A chain that ended in a merge keeps it only if its tail is still a Terminate.
        builder.build()
    }
}

/// Settings of [`LaneGraph::attached`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AttachLooseConfig {
    /// How far (metres) a boundary's free start (end) may lie from another boundary's interior
    /// to fork from (merge into) it.
    pub tolerance_m: f64,
    /// "Interior": at least this far (metres) along the other boundary from either of its ends.
    pub min_arc_m: f64,
    /// Largest angle (radians) between the two boundaries at the attachment.
    pub max_angle_rad: f64,
    /// The loose end's heading for that angle is its chord over this many metres (ours,
    /// session 22): a trace's first vertex is a skeleton end point and can sit a metre off
    /// its line, so its first segment may point anywhere. 0: the end segment's heading.
    pub heading_chord_m: f64,
    /// How far (metres) a loose end may be extended along the other boundary to the point
    /// where it meets it; 0 turns the extension off. A branch leaves its parent tangentially
    /// (a taper, a ramp's curve: the offset grows with the square of the distance), so
    /// where the decoded branch starts, already apart, is downstream of the true fork.
    pub extend_m: f64,
    /// Length (metres) of the loose end's first (last) stretch the departure is fitted to.
    pub fit_m: f64,
    /// Fit a departure at an angle too (the offset growing with the distance, not with its
    /// square) and keep the model closer to the end's offsets (ours, session 31): the real
    /// maps' exits leave their line at an angle, where the tangential model puts the meeting
    /// point tens of metres too far back, beyond `extend_m`, and the end stays loose.
    pub angled_fit: bool,
    /// A loose end up to this far (metres) from another boundary attaches when its fitted
    /// departure meets that boundary within `extend_m` (further than `tolerance_m`: a parallel
    /// neighbour never meets).
    pub max_offset_m: f64,
    /// With event points ([`LaneGraph::attached_at_events`]): a fork (merge) point up to this
    /// far (metres) from a loose start (end), on another boundary upstream (downstream) of it,
    /// anchors the attachment there.
    pub event_reach_m: f64,
    /// An event point anchors only on a boundary that passes within this distance (metres).
    pub event_snap_m: f64,
    /// Vertices every this many metres on the stretch from an event anchor to the loose end:
    /// the branch leaves along its parent and parts from it with the square of the distance
    /// (the model of `extend_m`), not by one straight chord.
    pub event_spacing_m: f64,
}

impl Default for AttachLooseConfig {
    fn default() -> Self {
        Self {
            tolerance_m: 2.0,
            min_arc_m: 3.0,
            max_angle_rad: 0.8,
            heading_chord_m: 4.0,
            extend_m: 60.0,
            fit_m: 30.0,
            angled_fit: true,
            max_offset_m: 3.5,
            event_reach_m: 40.0,
            event_snap_m: 2.0,
            event_spacing_m: 2.0,
        }
    }
}

/// A merging boundary whose last vertex lies within this distance (metres) of the boundary it
/// merges into has landed on it; a further one gets a last vertex on it.
pub const MERGE_LANDED_M: f64 = 0.05;

/// Slowest departure (d(sqrt(offset)) per metre along, in m^-1/2) counted as converging: a
/// ramp of radius R departs at `1 / sqrt(2 R)` (0.045 for R = 250 m); a parallel line at 0.
const MIN_DEPARTURE_SLOPE: f64 = 0.015;

/// The heading of `line` at its start (`at_start`) or end, along the line: the chord over
/// [`AttachLooseConfig::heading_chord_m`] (the whole line if shorter), or the end segment's
/// heading when that is 0.
fn end_heading(line: &Polyline, at_start: bool, cfg: &AttachLooseConfig) -> f64 {
    let len = line.length();
    let chord = cfg.heading_chord_m.min(len);
    if chord <= 0.0 {
        return line.heading_at(if at_start { 0.0 } else { len });
    }
    let (a, b) = if at_start {
        (line.point_at(0.0), line.point_at(chord))
    } else {
        (line.point_at(len - chord), line.point_at(len))
    };
    heading_of(b - a)
}

/// A straight line `y = slope * x + intercept` fitted to `(xs, ys)` by least squares; `None`
/// when the xs do not spread.
fn line_fit(xs: &[f64], ys: &[f64]) -> Option<(f64, f64)> {
    let k = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / k, ys.iter().sum::<f64>() / k);
    let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    let sxy: f64 = xs.iter().zip(ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    (sxx > 0.0).then(|| {
        let slope = sxy / sxx;
        (slope, my - slope * mx)
    })
}

/// Where the loose end of `branch` (its start when `at_start`, else its end) meets `other`,
/// as an arc length along `other`: the offset d from `other` is sampled every metre over the
/// end's first `fit_m`, and sqrt(d) fitted by least squares as a line in the arc along `other`
/// (a tangential departure: d grows with the square of the distance from the meeting point),
/// whose zero is the meeting point. With [`AttachLooseConfig::angled_fit`], d itself is also
/// fitted as a line (a line leaving at an angle, as the real maps' exits and tapers do: d
/// grows with the distance), and the model whose offsets are closer to the samples (sum of
/// squares) gives the meeting point. `None` when the end does not converge on `other` within
/// `extend_m`.
fn meeting_arc(
    branch: &Polyline,
    at_start: bool,
    other: &Polyline,
    cfg: &AttachLooseConfig,
) -> Option<f64> {
    let len = branch.length();
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    let mut t = 0.0;
    while t <= cfg.fit_m.min(len) {
        let s = if at_start { t } else { len - t };
        let q = branch.point_at(s);
        let n = other.nearest(q);
        let angle = wrap_angle(branch.heading_at(s) - other.heading_at(n.arc)).abs();
        if n.distance <= cfg.max_offset_m + 1.0 && angle <= cfg.max_angle_rad {
            xs.push(n.arc);
            ys.push(n.distance.sqrt());
        }
        t += 1.0;
    }
    if xs.len() < 5 {
        return None;
    }
    let span =
        xs.iter().cloned().fold(f64::MIN, f64::max) - xs.iter().cloned().fold(f64::MAX, f64::min);
    if span < 5.0 {
        return None;
    }
    let (slope, intercept) = line_fit(&xs, &ys)?;
    // Departing along +arc at a start, converging along +arc at an end.
    let slope_out = if at_start { slope } else { -slope };
    if slope_out < MIN_DEPARTURE_SLOPE {
        return None;
    }
    let mut meet = -intercept / slope;
    if cfg.angled_fit {
        // The same samples as offsets: which model is closer to them, in metres.
        let ds: Vec<f64> = ys.iter().map(|y| y * y).collect();
        let rss = |f: &dyn Fn(f64) -> f64| -> f64 {
            xs.iter().zip(&ds).map(|(&x, d)| (f(x) - d).powi(2)).sum()
        };
        let tangential = rss(&|x| (slope * x + intercept).max(0.0).powi(2));
        if let Some((k, b)) = line_fit(&xs, &ds)
            && (if at_start { k } else { -k }) > 0.0
            && rss(&|x| k * x + b) < tangential
        {
            meet = -b / k;
        }
    }
    let end_arc = xs[0];
    let back = if at_start {
        end_arc - meet
    } else {
        meet - end_arc
    };
    (back >= -1.0 && back <= cfg.extend_m).then_some(meet)
}

/// The points strictly between `line` at `anchor_arc` and `end` (a loose end beside `line`),
/// every `spacing` metres or so, ordered from the anchor: along `line`, parting from it with
/// the square of the distance so that the last lands on `end` (the tangential departure of
/// [`meeting_arc`]). Empty when `end` is not beyond the anchor along `line`.
fn departure(line: &Polyline, anchor_arc: f64, end: Point2, spacing: f64) -> Vec<Point2> {
    let end_arc = line.nearest(end).arc;
    let span = end_arc - anchor_arc;
    if span.abs() < 2.0 * spacing.max(0.1) {
        return Vec::new();
    }
    let offset = end - line.point_at(end_arc);
    let k = (span.abs() / spacing.max(0.1)).ceil() as usize;
    (1..k)
        .map(|i| {
            let t = i as f64 / k as f64;
            line.point_at(anchor_arc + t * span) + offset * (t * t)
        })
        .collect()
}

impl LaneGraph {
    /// Give loose ends their topology: a root boundary that starts beside another boundary's
    /// interior forks from it (a Fork vertex is inserted on the other boundary at the nearest
    /// point), and a boundary whose last vertex (Normal) lies beside another's interior merges
    /// into it (that vertex becomes Terminate). A decoded branch often starts a little off its
    /// parent: recovery traces it from the end of D's skeleton left uncovered beside the
    /// parent's trace. With [`AttachLooseConfig::extend_m`] the end is extended instead to
    /// where its fitted tangential departure meets the other boundary: the Fork vertex goes
    /// there (the branch's first edge runs from it to the branch's first vertex), and a merging
    /// boundary gets a new Terminate vertex there. Other vertices keep their states and
    /// confidences.
    pub fn attached(&self, cfg: &AttachLooseConfig) -> Result<LaneGraph> {
        self.attached_at_events(cfg, &[])
    }

    /// [`LaneGraph::attached`], anchored at event points (an event map's peaks,
    /// [`crate::event_peaks`]): a loose start with a fork point within
    /// [`AttachLooseConfig::event_reach_m`] that lies on another boundary (within
    /// `event_snap_m`), not downstream of the start, and a loose end with a merge point so
    /// placed downstream, attach there, before the geometric rules are tried; the stretch
    /// between the anchor and the loose end gets vertices that leave the other boundary
    /// tangentially. Without points, the same as `attached`.
    pub fn attached_at_events(
        &self,
        cfg: &AttachLooseConfig,
        events: &[EventPoint],
    ) -> Result<LaneGraph> {
        let metas = self.boundary_metas();
        let paths = self.boundary_paths();
        let n = metas.len();
        let index_of = |id: BoundaryId| metas.iter().position(|m| m.id == id);
        let lines = self.path_lines(&paths);
        // The boundary whose interior `me`'s loose end (its start when `at_start`) attaches to,
        // the attachment point on it, and whether that point is the fitted meeting point
        // (the end extended) rather than the point nearest the end.
        // An event point anchoring `me`'s loose end on another boundary's interior: the
        // boundary and the anchor on it, the most probable point first.
        let anchored = |me: usize, at_start: bool| -> Option<(usize, Nearest)> {
            let mine = lines[me].as_ref()?;
            let s_end = if at_start { 0.0 } else { mine.length() };
            let (p, heading) = (mine.point_at(s_end), end_heading(mine, at_start, cfg));
            let kind = if at_start {
                EventKind::Fork
            } else {
                EventKind::Merge
            };
            let mut best: Option<(f32, usize, Nearest)> = None;
            for e in events.iter().filter(|e| e.kind == kind) {
                if (e.position_in_world - p).norm() > cfg.event_reach_m {
                    continue;
                }
                for (o, line) in lines.iter().enumerate() {
                    let Some(line) = line.as_ref().filter(|_| o != me) else {
                        continue;
                    };
                    let at = line.nearest(e.position_in_world);
                    let end = line.nearest(p);
                    let interior = at.arc > cfg.min_arc_m && at.arc < line.length() - cfg.min_arc_m;
                    // Upstream of a start, downstream of an end (2 m of slack).
                    let ordered = if at_start {
                        at.arc <= end.arc + 2.0
                    } else {
                        at.arc >= end.arc - 2.0
                    };
                    let angle = wrap_angle(heading - line.heading_at(end.arc)).abs();
                    if at.distance <= cfg.event_snap_m
                        && end.distance <= cfg.max_offset_m + cfg.event_snap_m
                        && interior
                        && ordered
                        && angle <= cfg.max_angle_rad
                        && best.as_ref().is_none_or(|b| e.probability > b.0)
                    {
                        best = Some((e.probability, o, at));
                    }
                }
            }
            best.map(|(_, o, at)| (o, at))
        };
        let beside = |me: usize, at_start: bool| -> Option<(usize, Nearest, bool)> {
            let mine = lines[me].as_ref()?;
            let s_end = if at_start { 0.0 } else { mine.length() };
            let (p, heading) = (mine.point_at(s_end), end_heading(mine, at_start, cfg));
            (0..n)
                .filter(|&o| o != me)
                .filter_map(|o| {
                    let line = lines[o].as_ref()?;
                    let near = line.nearest(p);
                    let interior =
                        |arc: f64| arc > cfg.min_arc_m && arc < line.length() - cfg.min_arc_m;
                    let angle = wrap_angle(heading - line.heading_at(near.arc)).abs();
                    if angle > cfg.max_angle_rad {
                        return None;
                    }
                    if cfg.extend_m > 0.0
                        && near.distance <= cfg.max_offset_m
                        && let Some(arc) = meeting_arc(mine, at_start, line, cfg)
                        && interior(arc)
                    {
                        let meet = line.nearest(line.point_at(arc));
                        return Some((o, meet, near.distance, true));
                    }
                    (near.distance <= cfg.tolerance_m && interior(near.arc)).then_some((
                        o,
                        near,
                        near.distance,
                        false,
                    ))
                })
                .min_by(|a, b| a.2.total_cmp(&b.2))
                .map(|(o, at, _, extended)| (o, at, extended))
        };
        let mut metas_new: Vec<BoundaryMeta> = metas.to_vec();
        // New forks: (parent boundary, segment of its path, point, arc, child boundary, what
        // placed it).
        let mut forks: Vec<(usize, usize, Point2, f64, usize, EventOrigin)> = Vec::new();
        let mut terminate: Vec<(VertexId, EventOrigin)> = Vec::new();
        // Merges at a fitted meeting point: (boundary, the Terminate vertex appended to it,
        // what placed it).
        let mut merge_at: Vec<(usize, Point2, EventOrigin)> = Vec::new();
        // Event-anchored ends: the vertices between the anchor and a branch's first vertex
        // (in order from the anchor), or between a merging boundary's last vertex and its
        // anchor (in order along the boundary).
        let mut lead_in: Vec<(usize, Vec<Point2>)> = Vec::new();
        let mut lead_out: Vec<(usize, Vec<Point2>)> = Vec::new();
        for b in 0..n {
            let p = &paths[b];
            if p.len() < 2 {
                continue;
            }
            let head = self.vertex(p[0]).position;
            if metas[b].parent.is_none() {
                let found = match anchored(b, true) {
                    Some((a, at)) => Some((a, at, true)),
                    None => beside(b, true).map(|(a, near, _)| (a, near, false)),
                };
                if let Some((a, near, anchor)) = found
                    // Not if `a` hangs, through forks (old or made in this pass), below `b`.
                    && !reaches(&metas_new, a, b, |m| m.parent)
                {
                    let origin = if anchor {
                        EventOrigin::EventMap
                    } else {
                        EventOrigin::Geometry
                    };
                    forks.push((a, near.segment, near.point, near.arc, b, origin));
                    metas_new[b].parent = Some(metas[a].id);
                    if anchor && let Some(line) = &lines[a] {
                        lead_in.push((b, departure(line, near.arc, head, cfg.event_spacing_m)));
                    }
                }
            }
            let tail = p[p.len() - 1];
            let t = self.vertex(tail);
            let found = match anchored(b, false) {
                Some((a, at)) => Some((a, at, true, true)),
                None => beside(b, false).map(|(a, near, ext)| (a, near, ext, false)),
            };
            // A loose end, or one the state header ended; or a merge the decoder made (a trace
            // that ran onto its target, cut back by the loop guard) with a merge point on that
            // target downstream of its end: it moves there.
            let open = metas[b].merges_into.is_none()
                && matches!(t.state, VertexState::Normal | VertexState::Terminate);
            let re_anchored = metas[b].merges_into.is_some()
                && t.state == VertexState::Terminate
                && matches!(found, Some((a, _, _, true)) if Some(metas[a].id) == metas[b].merges_into);
            if (open || re_anchored)
                && let Some((a, near, extended, anchor)) = found
                && (re_anchored || !reaches(&metas_new, a, b, |m| m.merges_into))
            {
                // An event-map anchor places the merge; else a Terminate the state header
                // predicted keeps its origin, and geometry alone made the rest.
                let origin = if anchor {
                    EventOrigin::EventMap
                } else if t.state == VertexState::Terminate {
                    t.origin
                } else {
                    EventOrigin::Geometry
                };
                // The merge ends on its target (a reader of the graph's GeoJSON checks it):
                // the point reached is appended unless the tail is already there.
                if (extended || near.distance > MERGE_LANDED_M)
                    && (near.point - t.position).norm() > MERGE_LANDED_M
                {
                    if anchor && let Some(line) = &lines[a] {
                        let mut way = departure(line, near.arc, t.position, cfg.event_spacing_m);
                        way.reverse();
                        lead_out.push((b, way));
                    }
                    merge_at.push((b, near.point, origin));
                } else {
                    terminate.push((tail, origin));
                }
                metas_new[b].merges_into = Some(metas[a].id);
            }
        }
        if forks.is_empty() && terminate.is_empty() && merge_at.is_empty() {
            return Ok(self.clone());
        }
        let mut builder = GraphBuilder::new();
        for m in &metas_new {
            builder.add_boundary(*m);
        }
        let owner: Vec<usize> = (0..self.num_vertices())
            .map(|v| {
                let id = self.boundary_of(v).id;
                index_of(id).expect("own boundary")
            })
            .collect();
        let mut new_id = vec![usize::MAX; self.num_vertices()];
        for v in 0..self.num_vertices() {
            let mut x = *self.vertex(v);
            if let Some(&(_, origin)) = terminate.iter().find(|t| t.0 == v) {
                x.state = VertexState::Terminate;
                x.origin = origin;
            } else if x.state == VertexState::Terminate
                && merge_at.iter().any(|m| paths[m.0].last() == Some(&v))
            {
                // A trace the state header ended early: the merge moves to the vertex appended
                // on the target.
                x.state = VertexState::Normal;
            }
            new_id[v] = builder.add_vertex(x, owner[v]);
        }
        // Each boundary's chain with the new fork vertices spliced in (ordered along it).
        let mut branch_edges: Vec<(VertexId, VertexId)> = Vec::new();
        for (b, p) in paths.iter().enumerate() {
            let start = usize::from(metas[b].parent.is_some());
            let mut here: Vec<&(usize, usize, Point2, f64, usize, EventOrigin)> =
                forks.iter().filter(|f| f.0 == b).collect();
            here.sort_by(|x, y| x.3.total_cmp(&y.3));
            let mut chain: Vec<VertexId> = Vec::new();
            let mut next_fork = 0;
            for (k, &v) in p.iter().enumerate() {
                if k >= start {
                    chain.push(new_id[v]);
                }
                while next_fork < here.len() && here[next_fork].1 == k {
                    let (_, _, q, _, child, origin) = *here[next_fork];
                    let conf = self.vertex(v).confidence;
                    let f = builder.add_vertex(
                        Vertex {
                            confidence: conf,
                            origin,
                            ..Vertex::new(q, self.vertex(v).direction, VertexState::Fork)
                        },
                        b,
                    );
                    if k >= start {
                        chain.push(f);
                    } else {
                        // On the segment leaving the parent's fork vertex: this boundary's
                        // first own vertex is the new fork.
                        chain.insert(0, f);
                    }
                    let child_head = paths[child][0];
                    let mut from = f;
                    if let Some((_, way)) = lead_in.iter().find(|l| l.0 == child) {
                        let h = *self.vertex(child_head);
                        for &q in way {
                            let v = builder.add_vertex(
                                Vertex {
                                    confidence: h.confidence,
                                    ..Vertex::new(q, h.direction, VertexState::Normal)
                                },
                                child,
                            );
                            branch_edges.push((from, v));
                            from = v;
                        }
                    }
                    branch_edges.push((from, new_id[child_head]));
                    next_fork += 1;
                }
            }
            if start == 1
                && let Some(&first) = chain.first()
            {
                // Every branch edge after every continuation: a Fork's first child is its
                // continuation.
                branch_edges.push((new_id[p[0]], first));
            }
            if let Some(&(_, q, origin)) = merge_at.iter().find(|m| m.0 == b) {
                let last = *self.vertex(p[p.len() - 1]);
                if let Some((_, way)) = lead_out.iter().find(|l| l.0 == b) {
                    for &w in way {
                        chain.push(builder.add_vertex(
                            Vertex {
                                confidence: last.confidence,
                                ..Vertex::new(w, last.direction, VertexState::Normal)
                            },
                            b,
                        ));
                    }
                }
                let v = builder.add_vertex(
                    Vertex {
                        confidence: last.confidence,
                        origin,
                        ..Vertex::new(q, heading_of(q - last.position), VertexState::Terminate)
                    },
                    b,
                );
                chain.push(v);
            }
            for w in chain.windows(2) {
                builder.add_edge(w[0], w[1]);
            }
        }
        for (f, h) in branch_edges {
            builder.add_edge(f, h);
        }
        builder.build()
    }

    /// Every merging boundary ends on the boundary it merges into: one whose last vertex lies
    /// more than [`MERGE_LANDED_M`] from it gets a new Terminate vertex at the nearest point
    /// of it (its old last vertex becomes Normal). The decoder merges a trace that ends within
    /// `merge_tolerance_m` of another boundary, and [`LaneGraph::snapped_to_ridge`] moves
    /// both; readers of the GeoJSON (`AttachOptions::tolerance_m`, 0.5 m) require the end on
    /// the target.
    pub fn with_merges_on_target(&self) -> Result<LaneGraph> {
        let metas = self.boundary_metas();
        let paths = self.boundary_paths();
        let lines = self.path_lines(&paths);
        let index_of = |id: BoundaryId| metas.iter().position(|m| m.id == id);
        let landing: Vec<(usize, VertexId, Point2)> = (0..metas.len())
            .filter_map(|b| {
                let target = metas[b].merges_into.and_then(index_of)?;
                let line = lines[target].as_ref()?;
                let &tail = paths[b].last()?;
                let near = line.nearest(self.vertex(tail).position);
                (near.distance > MERGE_LANDED_M).then_some((b, tail, near.point))
            })
            .collect();
        if landing.is_empty() {
            return Ok(self.clone());
        }
        let mut builder = GraphBuilder::new();
        for m in metas {
            builder.add_boundary(*m);
        }
        for v in 0..self.num_vertices() {
            let mut x = *self.vertex(v);
            if landing.iter().any(|l| l.1 == v) {
                x.state = VertexState::Normal;
            }
            builder.add_vertex(x, self.boundary_index_of(v));
        }
        let same: Vec<VertexId> = (0..self.num_vertices()).collect();
        self.copy_kept_edges(&same, &mut builder);
        for (b, tail, q) in landing {
            let last = *self.vertex(tail);
            let v = builder.add_vertex(
                Vertex {
                    confidence: last.confidence,
                    origin: last.origin,
                    ..Vertex::new(q, heading_of(q - last.position), VertexState::Terminate)
                },
                b,
            );
            builder.add_edge(tail, v);
        }
        builder.build()
    }
}

/// Whether following `link` (a boundary's parent, or its merge target) from boundary index
/// `from` reaches index `to`: a new link from `to` to `from` would then close a cycle (two loose
/// ends that each attach to the other).
fn reaches(
    metas: &[BoundaryMeta],
    mut from: usize,
    to: usize,
    link: impl Fn(&BoundaryMeta) -> Option<BoundaryId>,
) -> bool {
    for _ in 0..=metas.len() {
        if from == to {
            return true;
        }
        match link(&metas[from]).and_then(|id| metas.iter().position(|m| m.id == id)) {
            Some(next) => from = next,
            None => return false,
        }
    }
    true
}

/// Whether following merge targets from boundary index `me` comes back to it.
fn reaches_through_merges(metas: &[BoundaryMeta], me: usize) -> bool {
    match metas[me]
        .merges_into
        .and_then(|id| metas.iter().position(|m| m.id == id))
    {
        Some(next) => reaches(metas, next, me, |m| m.merges_into),
        None => false,
    }
}
