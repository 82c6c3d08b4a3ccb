//! Which line goes on through a fork or a merge (ours, issue 19).
//!
//! The decoded DAG has the right vertices and edges at a fork, but which of the two lines
//! leaving the Fork vertex belongs to the parent boundary is whatever the trace happened to
//! follow. The paper's topology metric ("Topology", each predicted polyline assigned to the
//! ground-truth boundary it shares most length with) counts a parent that carries on along the
//! branch as two boundaries wrong. [`LaneGraph::with_through_lines`] relabels the boundaries so
//! that the line that goes on is the one painted on through the event, the convention of
//! highway markings (and of our simulator's ground truth: it holds at every fork and merge of
//! the dev set and of 30 training crops, `tools/through_convention.py`; not of the ground truth
//! that `dagmap-maps` assembles from CommonRoad lanelets, which docs/inference.md discusses):
//! - a **taper** (a lane added or dropped): the two lines end up one lane apart and run on side
//!   by side; the edge line bends out (in) and goes on, and the lane line between them starts
//!   (ends) there, straight;
//! - a **gore** (an exit or entry ramp): the lines keep diverging (converging); the road's line
//!   goes on straight and the ramp's edge starts (ends) at the gore.
//!
//! Only boundary labels change at a fork (every vertex, edge, state and confidence stays); at a
//! merge the merging line takes over the target's downstream vertices and the target's
//! upstream part ends there instead, as a merge into it.

use crate::error::Result;
use crate::{BoundaryId, BoundaryMeta, GraphBuilder, LaneGraph, Vertex, VertexId, VertexState};
use dagmap_geom::{Point2, Polyline, heading_of, wrap_angle};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Settings of [`LaneGraph::with_through_lines`]. Distances in metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ThroughConfig {
    /// Headings are chords over this length on each side of the event; an event with less
    /// than this of the through line before a fork (after a merge) is left as it is.
    pub heading_m: f64,
    /// The two lines' separation is measured this far from the event.
    pub probe_m: f64,
    /// Closer than this at `probe_m` (both lines at least that long): a taper, the lines run on
    /// a lane apart (lanes are about 3.5 m wide; a ramp is 7-12 m off by 60 m). Otherwise a gore.
    pub taper_max_m: f64,
}

impl Default for ThroughConfig {
    fn default() -> Self {
        Self {
            heading_m: 30.0,
            probe_m: 60.0,
            taper_max_m: 5.0,
        }
    }
}

impl ThroughConfig {
    /// Refuse non-finite or non-positive distances.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("through.heading_m", self.heading_m),
            ("through.probe_m", self.probe_m),
            ("through.taper_max_m", self.taper_max_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(crate::GraphError::Config {
                    field,
                    reason: format!("{v} must be a finite number > 0"),
                });
            }
        }
        Ok(())
    }
}

/// Heading of the chord of `line` from arc `s0` to `s1` (clamped to the line).
fn chord_heading(line: &Polyline, s0: f64, s1: f64) -> f64 {
    let len = line.length();
    heading_of(line.point_at(s1.clamp(0.0, len)) - line.point_at(s0.clamp(0.0, len)))
}

/// `incoming` ends at the event point, `a` and `b` leave it (for a merge, all three reversed).
/// Whether `b` rather than `a` is the line that goes on: at a taper the one that bends away
/// from the incoming heading, at a gore the straighter one.
fn second_goes_on(incoming: &Polyline, a: &Polyline, b: &Polyline, cfg: &ThroughConfig) -> bool {
    let h = cfg.heading_m;
    let len = incoming.length();
    let h_in = chord_heading(incoming, len - h, len);
    let da = wrap_angle(chord_heading(a, 0.0, h) - h_in).abs();
    let db = wrap_angle(chord_heading(b, 0.0, h) - h_in).abs();
    let p = cfg.probe_m;
    let taper = a.length() >= p && b.length() >= p && {
        let sep_b = a.nearest(b.point_at(p)).distance;
        let sep_a = b.nearest(a.point_at(p)).distance;
        sep_a.min(sep_b) < cfg.taper_max_m
    };
    if taper { da <= db } else { da > db }
}

/// A graph being relabelled: the same vertices, boundary labels and edges that may change.
#[derive(Clone)]
struct Edit {
    vertices: Vec<Vertex>,
    boundary_of: Vec<usize>,
    children: Vec<Vec<VertexId>>,
    metas: Vec<BoundaryMeta>,
}

impl Edit {
    fn of(g: &LaneGraph) -> Self {
        let metas = g.boundary_metas().to_vec();
        let index: HashMap<_, _> = metas.iter().enumerate().map(|(i, m)| (m.id, i)).collect();
        let boundary_of = (0..g.num_vertices())
            .map(|v| index[&g.boundary_of(v).id])
            .collect();
        Self {
            vertices: g.vertices().to_vec(),
            boundary_of,
            children: (0..g.num_vertices())
                .map(|v| g.children(v).to_vec())
                .collect(),
            metas,
        }
    }

    fn parent(&self) -> Vec<Option<VertexId>> {
        let mut parent = vec![None; self.vertices.len()];
        for (p, cs) in self.children.iter().enumerate() {
            for &c in cs {
                parent[c] = Some(p);
            }
        }
        parent
    }

    /// `v` and the vertices after it in boundary `b`.
    fn chain_from(&self, v: VertexId, b: usize) -> Vec<VertexId> {
        let mut out = vec![v];
        let mut cur = v;
        while let Some(&c) = self.children[cur]
            .iter()
            .find(|&&c| self.boundary_of[c] == b)
        {
            out.push(c);
            cur = c;
        }
        out
    }

    /// The vertices of `v`'s boundary up to and including `v`, from its head (or the fork vertex
    /// it hangs off).
    fn chain_to(&self, v: VertexId, parent: &[Option<VertexId>]) -> Vec<VertexId> {
        let b = self.boundary_of[v];
        let mut out = vec![v];
        let mut cur = v;
        while let Some(p) = parent[cur] {
            out.push(p);
            if self.boundary_of[p] != b {
                break;
            }
            cur = p;
        }
        out.reverse();
        out
    }

    fn points(&self, vs: &[VertexId]) -> Vec<Point2> {
        vs.iter().map(|&v| self.vertices[v].position).collect()
    }

    fn line(&self, vs: &[VertexId]) -> Option<Polyline> {
        Polyline::new(self.points(vs)).ok()
    }

    /// Boundary `b`'s vertices, from the fork vertex it hangs off, if any, to its last.
    fn boundary_chain(&self, b: usize, parent: &[Option<VertexId>]) -> Option<Vec<VertexId>> {
        let tail = (0..self.vertices.len()).find(|&v| {
            self.boundary_of[v] == b && !self.children[v].iter().any(|&c| self.boundary_of[c] == b)
        })?;
        Some(self.chain_to(tail, parent))
    }

    /// Boundaries other than `pair` that merge into one of `pair` merge into the nearer of the
    /// two (after a relabelling, the part of the old target they end on may have changed hands).
    fn retarget(&mut self, pair: [usize; 2]) {
        let parent = self.parent();
        let lines = pair.map(|b| {
            self.boundary_chain(b, &parent)
                .and_then(|vs| self.line(&vs))
        });
        let ids = pair.map(|b| self.metas[b].id);
        for m in 0..self.metas.len() {
            let Some(t) = self.metas[m].merges_into else {
                continue;
            };
            if pair.contains(&m) || !ids.contains(&t) {
                continue;
            }
            let Some(tail) = (0..self.vertices.len()).find(|&v| {
                self.boundary_of[v] == m && self.vertices[v].state == VertexState::Terminate
            }) else {
                continue;
            };
            let p = self.vertices[tail].position;
            let d = lines
                .each_ref()
                .map(|l| l.as_ref().map_or(f64::INFINITY, |l| l.nearest(p).distance));
            self.metas[m].merges_into = Some(if d[1] < d[0] { ids[1] } else { ids[0] });
        }
    }

    /// Validate and build, parents re-read from the edges and each fork's continuation first.
    fn build(&self) -> Result<LaneGraph> {
        let parent = self.parent();
        let mut metas = self.metas.clone();
        let mut seen = vec![false; metas.len()];
        for (v, &b) in self.boundary_of.iter().enumerate() {
            if seen[b] {
                continue;
            }
            if let Some(p) = parent[v].filter(|&p| self.boundary_of[p] != b) {
                metas[b].parent = Some(self.metas[self.boundary_of[p]].id);
                seen[b] = true;
            } else if parent[v].is_none() {
                metas[b].parent = None;
                seen[b] = true;
            }
        }
        let mut builder = GraphBuilder::new();
        for m in metas {
            builder.add_boundary(m);
        }
        for (v, &b) in self.vertices.iter().zip(&self.boundary_of) {
            builder.add_vertex(*v, b);
        }
        for (p, cs) in self.children.iter().enumerate() {
            let own = self.boundary_of[p];
            let mut cs = cs.clone();
            cs.sort_by_key(|&c| self.boundary_of[c] != own);
            for c in cs {
                builder.add_edge(p, c);
            }
        }
        builder.build()
    }

    /// At fork `f`, make the branch the parent's continuation (and the parent's old
    /// continuation the branch) when the rule says so. Whether it changed anything.
    fn fork(&mut self, f: VertexId, cfg: &ThroughConfig) -> Option<bool> {
        let parent = self.parent();
        let p = self.boundary_of[f];
        let cont = *self.children[f]
            .iter()
            .find(|&&c| self.boundary_of[c] == p)?;
        let head = *self.children[f]
            .iter()
            .find(|&&c| self.boundary_of[c] != p)?;
        let c = self.boundary_of[head];
        let up = self.line(&self.chain_to(f, &parent))?;
        if up.length() < cfg.heading_m {
            return Some(false);
        }
        let down_vs = self.chain_from(cont, p);
        let branch_vs = self.chain_from(head, c);
        let with_f = |vs: &[VertexId]| [&[f][..], vs].concat();
        let down = self.line(&with_f(&down_vs))?;
        let branch = self.line(&with_f(&branch_vs))?;
        if !second_goes_on(&up, &down, &branch, cfg) {
            return Some(false);
        }
        for &v in &down_vs {
            self.boundary_of[v] = c;
        }
        for &v in &branch_vs {
            self.boundary_of[v] = p;
        }
        // The two lines trade their tails, and with them their merge targets. A target that is
        // one of the pair trades names too: a branch that rejoined its parent's continuation now
        // ends on the line that holds that continuation (a fork and merge back, a diamond).
        let (ip, ic) = (self.metas[p].id, self.metas[c].id);
        let swapped = |t: Option<BoundaryId>| {
            t.map(|t| match t {
                t if t == ip => ic,
                t if t == ic => ip,
                t => t,
            })
        };
        let (mp, mc) = (self.metas[p].merges_into, self.metas[c].merges_into);
        self.metas[p].merges_into = swapped(mc);
        self.metas[c].merges_into = swapped(mp);
        self.retarget([p, c]);
        Some(true)
    }

    /// At the Terminate vertex `e` of a boundary merging into another, let the merging line go
    /// on along the target's downstream vertices (and the target's upstream part end there)
    /// when the rule says so. Whether it changed anything.
    fn merge(&mut self, e: VertexId, cfg: &ThroughConfig) -> Option<bool> {
        let parent = self.parent();
        let m = self.boundary_of[e];
        let target_id = self.metas[m].merges_into?;
        let t = self.metas.iter().position(|x| x.id == target_id)?;
        let t_line_vs = self.boundary_chain(t, &parent)?;
        let t_line = self.line(&t_line_vs)?;
        if t_line.num_points() != t_line_vs.len() {
            // A repeated point was dropped: the line's segments no longer index the vertices.
            return Some(false);
        }
        let at = t_line.nearest(self.vertices[e].position);
        let arcs = t_line.arc_lengths();
        // The target's last vertex before the merge point (its own, Normal) and the first after,
        // at least half a metre on.
        let mut j = at.segment;
        while j + 1 < t_line_vs.len() && arcs[j + 1] - at.arc < 0.5 {
            j += 1;
        }
        if j + 1 >= t_line_vs.len() || at.arc < 1.0 {
            return Some(false);
        }
        let (tj, tk) = (t_line_vs[j], t_line_vs[j + 1]);
        if self.boundary_of[tj] != t || self.vertices[tj].state != VertexState::Normal {
            return Some(false);
        }
        let after_vs = self.chain_from(tk, t);
        let mut after_pts = vec![at.point];
        after_pts.extend(self.points(&after_vs));
        let Ok(after) = Polyline::new(after_pts) else {
            return Some(false);
        };
        if after.length() < cfg.heading_m {
            return Some(false);
        }
        // Reversed, a merge is a fork: the incoming line is `after` run backwards.
        let reversed = |mut pts: Vec<Point2>| {
            pts.reverse();
            Polyline::new(pts).ok()
        };
        let incoming = reversed(after.points().to_vec())?;
        let mut up_pts = self.points(&t_line_vs[..=j]);
        up_pts.push(at.point);
        let up = reversed(up_pts)?;
        let mine = reversed(self.points(&self.chain_to(e, &parent)))?;
        if !second_goes_on(&incoming, &up, &mine, cfg) {
            return Some(false);
        }
        self.children[tj].retain(|&c| c != tk);
        self.children[e].push(tk);
        self.vertices[e].state = VertexState::Normal;
        self.vertices[tj].state = VertexState::Terminate;
        self.vertices[tj].origin = self.vertices[e].origin;
        let step = self.vertices[tk].position - self.vertices[e].position;
        if step.norm() > 0.0 {
            self.vertices[tk].direction = heading_of(step);
        }
        for &v in &after_vs {
            self.boundary_of[v] = m;
        }
        self.metas[m].merges_into = self.metas[t].merges_into;
        self.metas[t].merges_into = Some(self.metas[m].id);
        self.retarget([t, m]);
        Some(true)
    }
}

impl LaneGraph {
    /// The same lines with each fork's and merge's through line chosen as highway paint runs
    /// (module doc: at a taper the line that bends goes on, at a gore the straighter one), forks
    /// first, then merges. An event with less than [`ThroughConfig::heading_m`] of through line
    /// before (after) it is left alone, and so is any relabelling that would not give a valid
    /// graph.
    pub fn with_through_lines(&self, cfg: &ThroughConfig) -> Result<LaneGraph> {
        let mut edit = Edit::of(self);
        let forks: Vec<VertexId> = self.forks().collect();
        for f in forks {
            let mut trial = edit.clone();
            if trial.fork(f, cfg) == Some(true) && trial.build().is_ok() {
                edit = trial;
            }
        }
        let ends: Vec<VertexId> = (0..edit.vertices.len())
            .filter(|&v| {
                edit.vertices[v].state == VertexState::Terminate
                    && edit.metas[edit.boundary_of[v]].merges_into.is_some()
            })
            .collect();
        for e in ends {
            let mut trial = edit.clone();
            if trial.merge(e, cfg) == Some(true) && trial.build().is_ok() {
                edit = trial;
            }
        }
        edit.build()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{AttachOptions, LaneBoundary};

    /// Points every 2 m of `f(x)` for `x` from `x0` to `x1`.
    fn line(x0: f64, x1: f64, f: impl Fn(f64) -> f64) -> Polyline {
        let n = ((x1 - x0) / 2.0).round() as usize;
        let pts: Vec<(f64, f64)> = (0..=n)
            .map(|k| {
                let x = x0 + (x1 - x0) * k as f64 / n as f64;
                (x, f(x))
            })
            .collect();
        Polyline::from_xy(&pts).unwrap()
    }

    fn joined(a: &Polyline, b: &Polyline) -> Polyline {
        let mut pts = a.points().to_vec();
        pts.extend_from_slice(&b.points()[1..]);
        Polyline::new(pts).unwrap()
    }

    fn smooth(t: f64) -> f64 {
        let t = t.clamp(0.0, 1.0);
        t * t * (3.0 - 2.0 * t)
    }

    /// A ramp leaving (or, run backwards, joining) y = 0 at x = 100 with a 200 m radius.
    fn ramp(x: f64) -> f64 {
        -(x - 100.0).powi(2) / 400.0
    }

    /// Taper of a lane added at x = 100 over 50 m.
    fn taper(x: f64) -> f64 {
        -3.5 * smooth((x - 100.0) / 50.0)
    }

    /// Relabel `boundaries` and compare, per boundary id, the end point of its line, its parent
    /// and its merge target; every vertex and its state stay where it was.
    #[allow(clippy::type_complexity)]
    fn check(
        boundaries: Vec<LaneBoundary>,
        expect: &[(u32, (f64, f64), Option<u32>, Option<u32>)],
    ) {
        let g = LaneGraph::from_boundaries(&boundaries, &AttachOptions::default()).unwrap();
        let out = g.with_through_lines(&ThroughConfig::default()).unwrap();
        assert_eq!(out.num_vertices(), g.num_vertices());
        // The rule agrees with its own output: a second pass changes nothing.
        let again = out.with_through_lines(&ThroughConfig::default()).unwrap();
        assert_eq!(again.to_boundaries(), out.to_boundaries());
        let states = |g: &LaneGraph| {
            let mut s: Vec<_> = g.vertices().iter().map(|v| v.state.index()).collect();
            s.sort();
            s
        };
        assert_eq!(states(&out), states(&g));
        let got = out.to_boundaries();
        assert_eq!(got.len(), expect.len());
        for &(id, end, parent, merges_into) in expect {
            let b = got.iter().find(|b| b.id.0 == id).unwrap();
            let e = b.polyline.end();
            assert!(
                (e.x - end.0).abs() < 1e-6 && (e.y - end.1).abs() < 1e-6,
                "boundary {id} ends at {e:?}, expected {end:?}"
            );
            assert_eq!(b.parent.map(|p| p.0), parent, "parent of {id}");
            assert_eq!(b.merges_into.map(|p| p.0), merges_into, "target of {id}");
        }
    }

    fn boundary(
        id: u32,
        polyline: Polyline,
        parent: Option<u32>,
        merges_into: Option<u32>,
    ) -> LaneBoundary {
        LaneBoundary {
            parent: parent.map(BoundaryId),
            merges_into: merges_into.map(BoundaryId),
            ..LaneBoundary::new(id, polyline)
        }
    }

    /// A gore at x = 100 where the trace followed the ramp from `up` on, and the road's line
    /// was traced as the branch.
    fn traced_onto_the_ramp(up: &Polyline) -> Vec<LaneBoundary> {
        vec![
            boundary(0, joined(up, &line(100.0, 220.0, ramp)), None, None),
            boundary(1, line(100.0, 300.0, |_| 0.0), Some(0), None),
        ]
    }

    #[test]
    fn at_a_gore_the_straight_line_goes_on() {
        let up = line(0.0, 100.0, |_| 0.0);
        check(
            traced_onto_the_ramp(&up),
            &[
                (0, (300.0, 0.0), None, None),
                (1, (220.0, -36.0), Some(0), None),
            ],
        );
        // Already so: nothing changes.
        check(
            vec![
                boundary(0, line(0.0, 300.0, |_| 0.0), None, None),
                boundary(1, line(100.0, 220.0, ramp), Some(0), None),
            ],
            &[
                (0, (300.0, 0.0), None, None),
                (1, (220.0, -36.0), Some(0), None),
            ],
        );
    }

    #[test]
    fn at_a_taper_the_bending_edge_goes_on() {
        let up = line(0.0, 100.0, |_| 0.0);
        // The trace went straight on, onto the new lane line.
        check(
            vec![
                boundary(0, joined(&up, &line(100.0, 300.0, |_| 0.0)), None, None),
                boundary(1, line(100.0, 300.0, taper), Some(0), None),
            ],
            &[(0, (300.0, -3.5)), (1, (300.0, 0.0))]
                .map(|(id, end)| (id, end, (id == 1).then_some(0), None)),
        );
    }

    #[test]
    fn at_a_merging_gore_the_straight_line_goes_on() {
        // The ramp's line was traced on past the gore; the road's line merges into it.
        let ramp_in = line(0.0, 100.0, |x| ramp(200.0 - x));
        check(
            vec![
                boundary(
                    0,
                    joined(&ramp_in, &line(100.0, 300.0, |_| 0.0)),
                    None,
                    None,
                ),
                boundary(1, line(-100.0, 100.0, |_| 0.0), None, Some(0)),
            ],
            &[
                (0, (100.0, 0.0), None, Some(1)),
                (1, (300.0, 0.0), None, None),
            ],
        );
    }

    #[test]
    fn a_fork_near_the_start_or_a_branch_merging_downstream_is_handled() {
        // Less than `heading_m` before the fork: left as traced.
        check(
            traced_onto_the_ramp(&line(80.0, 100.0, |_| 0.0)),
            &[
                (0, (220.0, -36.0), None, None),
                (1, (300.0, 0.0), Some(0), None),
            ],
        );
        // A ramp merging into the parent's old continuation follows it to its new boundary.
        let mut boundaries = traced_onto_the_ramp(&line(0.0, 100.0, |_| 0.0));
        boundaries.push(boundary(
            2,
            line(150.0, 250.0, |x| ramp(350.0 - x).abs()),
            None,
            Some(1),
        ));
        check(
            boundaries,
            &[
                (0, (300.0, 0.0), None, None),
                (1, (220.0, -36.0), Some(0), None),
                (2, (250.0, 0.0), None, Some(0)),
            ],
        );
    }

    #[test]
    fn a_branch_that_rejoins_its_parent_keeps_a_valid_merge_when_the_lines_trade() {
        // The trace followed a loop that leaves y = 0 at x = 100 and rejoins it at x = 250,
        // ending on the road's line, which was traced as the branch. At the gore the straight
        // line goes on: the loop becomes the branch, and it now merges into the line that holds
        // the road (before, the traded links made boundary 1 merge into itself, and the trade
        // was refused).
        let up = line(0.0, 100.0, |_| 0.0);
        let out_and_back = |x: f64| -(x - 100.0).powi(2) * (250.0 - x) / 20_000.0;
        let boundaries = vec![
            boundary(
                0,
                joined(&up, &line(100.0, 250.0, out_and_back)),
                None,
                Some(1),
            ),
            boundary(1, line(100.0, 300.0, |_| 0.0), Some(0), None),
        ];
        check(
            boundaries,
            &[
                (0, (300.0, 0.0), None, None),
                (1, (250.0, 0.0), Some(0), Some(0)),
            ],
        );
    }
}
