//! Clean-up of a decoded graph: a trace that stopped where another starts, in line with it, is one
//! boundary cut in two (a false Terminate, or a recovery trace picking up where a trace ended);
//! stitch them. Short dead-end stubs are dropped.

use crate::error::Result;
use crate::{BoundaryId, BoundaryMeta, GraphBuilder, LaneGraph, VertexId, VertexState};
use dagmap_geom::{heading_of, wrap_angle};
use serde::{Deserialize, Serialize};

/// Settings of [`LaneGraph::stitched`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StitchConfig {
    /// Largest gap (metres) between one boundary's last vertex and another's first.
    pub max_gap_m: f64,
    /// Largest change of heading (radians) across the joint.
    pub max_turn_rad: f64,
    /// Boundaries shorter than this (metres) that nothing forks from or merges into, and that
    /// no stitch lengthened, are dropped.
    pub min_length_m: f64,
}

impl Default for StitchConfig {
    fn default() -> Self {
        Self {
            max_gap_m: 3.0,
            max_turn_rad: 0.5,
            min_length_m: 6.0,
        }
    }
}

fn find(up: &mut [usize], mut i: usize) -> usize {
    while up[i] != i {
        up[i] = up[up[i]];
        i = up[i];
    }
    i
}

impl LaneGraph {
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
        // Candidate joints (gap, tail boundary, head boundary).
        let mut joints = Vec::new();
        for (a, pa) in paths.iter().enumerate() {
            if pa.len() < 2 {
                continue;
            }
            let tail = pa[pa.len() - 1];
            let h_a = heading(pa[pa.len() - 2], tail);
            for b in 0..n {
                if a == b
                    || metas[b].parent.is_some()
                    || own[b].len() < 2
                    || merged_into_by_other(b, a)
                {
                    continue;
                }
                let head = own[b][0];
                let gap = (self.vertex(head).position - self.vertex(tail).position).norm();
                if gap > cfg.max_gap_m {
                    continue;
                }
                let h_b = heading(head, own[b][1]);
                let across = if gap > 1e-6 { heading(tail, head) } else { h_a };
                let turn = wrap_angle(h_b - h_a)
                    .abs()
                    .max(wrap_angle(across - h_a).abs());
                if turn <= cfg.max_turn_rad {
                    joints.push((gap, a, b));
                }
            }
        }
        joints.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut next: Vec<Option<usize>> = vec![None; n];
        let mut prev: Vec<Option<usize>> = vec![None; n];
        let mut up: Vec<usize> = (0..n).collect();
        for &(_, a, b) in &joints {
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
        let length = |b: usize| -> f64 {
            paths[b]
                .windows(2)
                .map(|w| (self.vertex(w[1]).position - self.vertex(w[0]).position).norm())
                .sum()
        };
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
        let mut builder = GraphBuilder::new();
        let mut new_index = vec![usize::MAX; chains.len()];
        for (ci, c) in chains.iter().enumerate() {
            if !keep[ci] {
                continue;
            }
            let first = &metas[c[0]];
            let last = &metas[c[c.len() - 1]];
            new_index[ci] = builder.add_boundary(BoundaryMeta {
                id: first.id,
                marking: first.marking,
                parent: first.parent.and_then(rename),
                merges_into: last.merges_into.and_then(rename),
            });
        }
        let mut new_id = vec![usize::MAX; self.num_vertices()];
        for (b, vs) in own.iter().enumerate() {
            let ci = chain_of[b];
            if !keep[ci] {
                continue;
            }
            for &v in vs.iter() {
                new_id[v] = builder.add_vertex(*self.vertex(v), new_index[ci]);
            }
        }
        for v in 0..self.num_vertices() {
            if new_id[v] == usize::MAX {
                continue;
            }
            for &c in self.children(v) {
                if new_id[c] != usize::MAX {
                    builder.add_edge(new_id[v], new_id[c]);
                }
            }
        }
        for a in 0..n {
            if let Some(b) = next[a]
                && keep[chain_of[a]]
            {
                let tail = *paths[a].last().expect("two vertices");
                builder.add_edge(new_id[tail], new_id[own[b][0]]);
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
