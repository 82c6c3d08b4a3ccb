//! From bound pieces (one per lanelet side or lane-segment side) to maximal lane boundaries with
//! their forks and merges: the part every map reader shares.

use dagmap_geom::{Point2, Polyline, wrap_angle};
use dagmap_graph::{
    AttachOptions, BoundaryId, GraphError, LaneBoundary, LaneGraph, Marking, infer_topology,
};
use serde::{Deserialize, Serialize};

/// One bound of one map element, in the direction of travel.
#[derive(Clone, Debug, PartialEq)]
pub struct Piece {
    /// Geometry in the map's metric frame.
    pub line: Polyline,
    /// Its marking.
    pub marking: Marking,
    /// Where it came from, for messages (for example `lanelet 290 leftBound`).
    pub source: String,
}

/// Settings of [`assemble`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AssembleOptions {
    /// Pieces closer than this on average (metres), and nowhere farther than twice this, are the
    /// same line (shared bounds of neighbours).
    pub same_line_m: f64,
    /// A piece that runs along another for more than this (metres) before leaving it is cut
    /// where it leaves: it forks there (or, at its end, merges there).
    pub min_overlap_m: f64,
    /// A boundary starting (ending) within this distance (metres) of another's interior forks
    /// from (merges into) it.
    pub attach_m: f64,
    /// Largest heading change (radians) at which two pieces meeting end to start continue one
    /// boundary.
    pub max_turn_rad: f64,
}

impl Default for AssembleOptions {
    fn default() -> Self {
        Self {
            same_line_m: 0.05,
            min_overlap_m: 1.0,
            attach_m: 0.1,
            max_turn_rad: 1.0,
        }
    }
}

/// What assembly did, for reports and tests.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AssembleStats {
    /// Pieces given.
    pub pieces: usize,
    /// Pieces dropped as duplicates of (or contained in) another.
    pub duplicates: usize,
    /// Pieces cut where they leave another they started or ended along.
    pub trimmed: usize,
    /// Maximal boundaries made.
    pub boundaries: usize,
}

/// Combine two markings of the same line: a known marking beats `Unknown`; paint beats `None`.
fn combine(a: Marking, b: Marking) -> Marking {
    match (a, b) {
        (Marking::Unknown, x) | (x, Marking::Unknown) => x,
        (Marking::None, x) | (x, Marking::None) => x,
        (x, _) => x,
    }
}

/// Whether `a` (densified) lies along `b`: mean distance at most `tol`, none beyond `2 tol`.
/// Maps sample one line with different vertices on either side of a shared bound, so the
/// chords of one stray a few centimetres from the other.
fn within(a: &Polyline, b: &Polyline, tol: f64) -> bool {
    // At most a few thousand samples, however long the line.
    let Ok(d) = a.densify((a.length() / 4000.0).max(0.25)) else {
        return false;
    };
    let mut sum = 0.0;
    for p in d.points() {
        let e = b.nearest(*p).distance;
        if e > 2.0 * tol {
            return false;
        }
        sum += e;
    }
    sum / d.num_points() as f64 <= tol
}

/// How far along `a` from its start it stays within `2 tol` of `b` (metres of `a`).
fn overlap_from_start(a: &Polyline, b: &Polyline, tol: f64) -> f64 {
    let total = a.length();
    let step = (total / 4000.0).max(0.25);
    let mut s = 0.0;
    while s <= total {
        if b.nearest(a.point_at(s)).distance > 2.0 * tol {
            return (s - step).max(0.0);
        }
        s += step;
    }
    total
}

fn boxes_near(a: &Polyline, b: &Polyline, tol: f64) -> bool {
    let (alo, ahi) = a.bounds();
    let (blo, bhi) = b.bounds();
    alo.x <= bhi.x + tol && blo.x <= ahi.x + tol && alo.y <= bhi.y + tol && blo.y <= ahi.y + tol
}

/// Turn pieces into maximal lane boundaries with topology, and build the graph.
///
/// 1. Pieces that are the same line (within `same_line_m`, either direction) become one, their
///    markings combined; a piece lying entirely along another is dropped.
/// 2. A piece that starts (ends) running along another for more than `min_overlap_m` is cut
///    where it leaves it, so it forks from (merges into) that line there.
/// 3. Pieces meeting end to start are chained into maximal boundaries, pairing at each meeting
///    point the incoming and outgoing pieces with the smallest turn. An outgoing piece left
///    unpaired at a point another boundary passes through forks from it; an incoming one left
///    unpaired merges into it. Two or more boundaries that start (end) at one free point: the
///    longest is kept whole, the others fork from (merge into) it there.
/// 4. A boundary that starts (ends) on another's interior forks from (merges into) it.
///
/// Boundary ids are `0..n` in assembly order; the marking of a boundary is the one covering most
/// of its length, and each segment keeps the marking of the piece it came from
/// (`LaneBoundary::segment_markings`).
pub fn assemble(
    pieces: Vec<Piece>,
    options: &AssembleOptions,
) -> Result<(LaneGraph, AssembleStats), GraphError> {
    let tol = options.same_line_m;
    let mut stats = AssembleStats {
        pieces: pieces.len(),
        ..AssembleStats::default()
    };
    let mut alive: Vec<Option<Piece>> = pieces.into_iter().map(Some).collect();
    let n = alive.len();
    // 1. Duplicates and contained pieces.
    for i in 0..n {
        for j in 0..n {
            if i == j {
                continue;
            }
            let (Some(a), Some(b)) = (&alive[i], &alive[j]) else {
                continue;
            };
            if !boxes_near(&a.line, &b.line, tol) {
                continue;
            }
            // Drop `a` if it lies along `b` (for equal lines, keep the earlier one).
            let la = a.line.length();
            let lb = b.line.length();
            let drop_a = (la < lb || (la == lb && i > j)) && within(&a.line, &b.line, tol);
            let equal = (la == lb || (la - lb).abs() < tol)
                && within(&a.line, &b.line, tol)
                && within(&b.line, &a.line, tol);
            if drop_a || (equal && i > j) {
                let m = a.marking;
                if let Some(b) = alive[j].as_mut() {
                    b.marking = combine(b.marking, m);
                }
                alive[i] = None;
                stats.duplicates += 1;
            }
        }
    }
    // 2. Trim runs along other pieces at starts and ends.
    for _pass in 0..3 {
        let mut changed = false;
        for i in 0..n {
            for j in 0..n {
                if i == j {
                    continue;
                }
                let (Some(a), Some(b)) = (&alive[i], &alive[j]) else {
                    continue;
                };
                if !boxes_near(&a.line, &b.line, tol) {
                    continue;
                }
                let same_way = |s: f64, sb: f64| {
                    wrap_angle(a.line.heading_at(s) - b.line.heading_at(sb)).abs() < 0.5
                };
                let len = a.line.length();
                let mut cut = a.line.clone();
                let near_start = b.line.nearest(a.line.start());
                if near_start.distance <= tol && same_way(0.0, near_start.arc) {
                    let s = overlap_from_start(&a.line, &b.line, tol);
                    if s > options.min_overlap_m
                        && s < len - tol
                        && let Some(c) = cut.slice(s, len)
                    {
                        cut = c;
                    }
                }
                let rev = cut.reversed();
                let near_end = b.line.nearest(cut.end());
                if near_end.distance <= tol && same_way(len, near_end.arc) {
                    let s = overlap_from_start(&rev, &b.line.reversed(), tol);
                    let l = cut.length();
                    if s > options.min_overlap_m
                        && s < l - tol
                        && let Some(c) = cut.slice(0.0, l - s)
                    {
                        cut = c;
                    }
                }
                if cut != a.line {
                    stats.trimmed += 1;
                    changed = true;
                    if let Some(a) = alive[i].as_mut() {
                        a.line = cut;
                    }
                }
            }
        }
        if !changed {
            break;
        }
    }
    let pieces: Vec<Piece> = alive.into_iter().flatten().collect();
    // 3. Meeting points: cluster end points.
    let mut nodes: Vec<Point2> = Vec::new();
    let node_of = |p: Point2, nodes: &mut Vec<Point2>| -> usize {
        if let Some(k) = nodes.iter().position(|q| (q - p).norm() <= tol) {
            k
        } else {
            nodes.push(p);
            nodes.len() - 1
        }
    };
    let ends: Vec<(usize, usize)> = pieces
        .iter()
        .map(|p| {
            (
                node_of(p.line.start(), &mut nodes),
                node_of(p.line.end(), &mut nodes),
            )
        })
        .collect();
    let mut incoming = vec![Vec::new(); nodes.len()];
    let mut outgoing = vec![Vec::new(); nodes.len()];
    for (k, &(s, e)) in ends.iter().enumerate() {
        outgoing[s].push(k);
        incoming[e].push(k);
    }
    let mut next: Vec<Option<usize>> = vec![None; pieces.len()];
    let mut prev: Vec<Option<usize>> = vec![None; pieces.len()];
    for node in 0..nodes.len() {
        let mut pairs = Vec::new();
        for &i in &incoming[node] {
            let hi = pieces[i].line.heading_at(pieces[i].line.length());
            for &o in &outgoing[node] {
                if i == o {
                    continue;
                }
                let turn = wrap_angle(pieces[o].line.heading_at(0.0) - hi).abs();
                if turn <= options.max_turn_rad {
                    pairs.push((turn, i, o));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, i, o) in pairs {
            if next[i].is_none() && prev[o].is_none() {
                next[i] = Some(o);
                prev[o] = Some(i);
            }
        }
    }
    // Chains from pieces without a predecessor; leftovers are cycles.
    let mut chain_of = vec![usize::MAX; pieces.len()];
    let mut chains: Vec<Vec<usize>> = Vec::new();
    let heads: Vec<usize> = (0..pieces.len()).filter(|&k| prev[k].is_none()).collect();
    for h in heads {
        let mut c = vec![h];
        chain_of[h] = chains.len();
        let mut cur = h;
        while let Some(nx) = next[cur] {
            if chain_of[nx] != usize::MAX {
                break;
            }
            chain_of[nx] = chains.len();
            c.push(nx);
            cur = nx;
        }
        chains.push(c);
    }
    if let Some(k) = (0..pieces.len()).find(|&k| chain_of[k] == usize::MAX) {
        return Err(GraphError::BoundaryStructure {
            boundary: BoundaryId(0),
            reason: format!("{} closes a loop of bounds", pieces[k].source),
        });
    }
    let mut boundaries: Vec<LaneBoundary> = Vec::with_capacity(chains.len());
    for (ci, c) in chains.iter().enumerate() {
        let mut pts: Vec<Point2> = Vec::new();
        let mut seg_markings: Vec<Marking> = Vec::new();
        let mut by_marking: Vec<(Marking, f64)> = Vec::new();
        for &k in c {
            let p = &pieces[k];
            let skip = usize::from(!pts.is_empty());
            let before = pts.len();
            pts.extend(p.line.points().iter().skip(skip));
            let added = pts.len() - before;
            let segs = if before == 0 {
                added.saturating_sub(1)
            } else {
                added
            };
            seg_markings.extend(std::iter::repeat_n(p.marking, segs));
            let l = p.line.length();
            match by_marking.iter_mut().find(|(m, _)| *m == p.marking) {
                Some(e) => e.1 += l,
                None => by_marking.push((p.marking, l)),
            }
        }
        let known = by_marking
            .iter()
            .filter(|(m, _)| *m != Marking::Unknown)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        let marking = known.map_or(Marking::Unknown, |(m, _)| *m);
        let line = Polyline::new(pts).map_err(|source| GraphError::Geometry {
            boundary: BoundaryId(ci as u32),
            source,
        })?;
        let mut b = LaneBoundary::new(ci as u32, line);
        b.marking = marking;
        // Per-segment markings where they vary (and still match the segments after duplicate
        // points at joints were dropped).
        if seg_markings.len() == b.polyline.num_points() - 1
            && seg_markings.iter().any(|&m| m != marking)
        {
            b.segment_markings = seg_markings;
        }
        boundaries.push(b);
    }
    // Topology at meeting points.
    for node in 0..nodes.len() {
        let through: Option<usize> = incoming[node]
            .iter()
            .find_map(|&i| next[i])
            .map(|o| chain_of[o]);
        let starting: Vec<usize> = outgoing[node]
            .iter()
            .filter(|&&o| prev[o].is_none())
            .map(|&o| chain_of[o])
            .collect();
        let ending: Vec<usize> = incoming[node]
            .iter()
            .filter(|&&i| next[i].is_none())
            .map(|&i| chain_of[i])
            .collect();
        let longest = |cs: &[usize], bs: &[LaneBoundary]| {
            cs.iter()
                .copied()
                .max_by(|&a, &b| bs[a].polyline.length().total_cmp(&bs[b].polyline.length()))
        };
        let fork_host = through.or_else(|| {
            if ending.is_empty() {
                longest(&starting, &boundaries)
            } else {
                None
            }
        });
        if let Some(host) = fork_host {
            for &c in &starting {
                if c != host && boundaries[c].parent.is_none() {
                    boundaries[c].parent = Some(BoundaryId(host as u32));
                }
            }
        }
        let merge_host = through.or_else(|| {
            if starting.is_empty() {
                longest(&ending, &boundaries)
            } else {
                None
            }
        });
        if let Some(host) = merge_host {
            for &c in &ending {
                if c != host && boundaries[c].merges_into.is_none() {
                    boundaries[c].merges_into = Some(BoundaryId(host as u32));
                }
            }
        }
    }
    infer_topology(&mut boundaries, options.attach_m);
    // A boundary may not fork from one of its own descendants: drop such links.
    for i in 0..boundaries.len() {
        let mut cur = boundaries[i].parent;
        let mut steps = 0;
        while let Some(p) = cur {
            steps += 1;
            if p.0 as usize == i || steps > boundaries.len() {
                boundaries[i].parent = None;
                break;
            }
            cur = boundaries[p.0 as usize].parent;
        }
    }
    stats.boundaries = boundaries.len();
    let graph = LaneGraph::from_boundaries(
        &boundaries,
        &AttachOptions {
            tolerance_m: options.attach_m.max(tol),
        },
    )?;
    Ok((graph, stats))
}

/// Pairs of boundaries that overlap: for more than `min_length_m` of one, it lies within `tol_m`
/// of the other. A correct map has none (shared bounds were merged).
///
/// Where a boundary forks from or merges into another, the two necessarily run within `tol_m`
/// for a while (about 2 m for a 3 degree taper at 10 cm): a run that touches the boundary's
/// own start or end, or the other's, may be up to [`JUNCTION_ALLOWANCE_M`] long.
pub fn overlapping_boundaries(
    graph: &LaneGraph,
    min_length_m: f64,
    tol_m: f64,
) -> Vec<(BoundaryId, BoundaryId, f64)> {
    let bs = graph.to_boundaries();
    let mut out = Vec::new();
    for (i, a) in bs.iter().enumerate() {
        let Ok(dense) = a.polyline.densify(0.25) else {
            continue;
        };
        let segs: Vec<(Point2, Point2)> = dense.segments().collect();
        for (j, b) in bs.iter().enumerate() {
            if i == j || !boxes_near(&a.polyline, &b.polyline, tol_m) {
                continue;
            }
            let near: Vec<bool> = segs
                .iter()
                .map(|(p, q)| b.polyline.nearest(p + (q - p) * 0.5).distance <= tol_m)
                .collect();
            let mut k = 0;
            while k < segs.len() {
                if !near[k] {
                    k += 1;
                    continue;
                }
                let start = k;
                let mut len = 0.0;
                while k < segs.len() && near[k] {
                    len += (segs[k].1 - segs[k].0).norm();
                    k += 1;
                }
                // A junction run touches the start or end of either boundary.
                let touches = |p: Point2| {
                    segs[start..k]
                        .iter()
                        .any(|&(u, v)| dagmap_geom::segment_distance(p, u, v).0 <= 2.0 * tol_m)
                };
                let at_junction = start == 0
                    || k == segs.len()
                    || touches(b.polyline.start())
                    || touches(b.polyline.end());
                let allowed = if at_junction {
                    JUNCTION_ALLOWANCE_M.max(min_length_m)
                } else {
                    min_length_m
                };
                if len > allowed {
                    out.push((a.id, b.id, len));
                }
            }
        }
    }
    out
}

/// How long (metres) a boundary may run along another from its own start or end, where it
/// forks or merges, before [`overlapping_boundaries`] calls it a duplicate.
pub const JUNCTION_ALLOWANCE_M: f64 = 5.0;
