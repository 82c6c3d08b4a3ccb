use crate::error::Result;
use crate::{BevGrid, Point2, Polyline, Raster, heading_of};

/// 8-neighbour offsets counter-clockwise from east, in pixel `(dx, dy)` (rows grow downwards,
/// so "north" is `dy = -1`).
const RING: [(i64, i64); 8] = [
    (1, 0),
    (1, -1),
    (0, -1),
    (-1, -1),
    (-1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

fn ring(mask: &Raster<bool>, c: usize, r: usize) -> [bool; 8] {
    let mut out = [false; 8];
    for (o, (dx, dy)) in out.iter_mut().zip(RING) {
        let (x, y) = (c as i64 + dx, r as i64 + dy);
        *o = x >= 0 && y >= 0 && mask.get(x as usize, y as usize).copied().unwrap_or(false);
    }
    out
}

/// Number of 8-connected components formed by the set neighbours among themselves (within the
/// ring: consecutive ring cells touch, and so do 4-neighbours two steps apart, like E and N).
fn neighbour_components(n: &[bool; 8]) -> usize {
    let mut label = [usize::MAX; 8];
    let mut count = 0;
    for start in 0..8 {
        if !n[start] || label[start] != usize::MAX {
            continue;
        }
        let mut stack = vec![start];
        label[start] = count;
        while let Some(k) = stack.pop() {
            let mut adj = vec![(k + 1) % 8, (k + 7) % 8];
            if k % 2 == 0 {
                adj.extend([(k + 2) % 8, (k + 6) % 8]);
            }
            for j in adj {
                if n[j] && label[j] == usize::MAX {
                    label[j] = count;
                    stack.push(j);
                }
            }
        }
        count += 1;
    }
    count
}

/// Morphological skeleton of a binary mask: Zhang-Suen thinning, then a pass that removes the
/// remaining corner pixels of staircases, so the result is a one-pixel-wide, 8-connected
/// centre line that keeps the mask's connectivity. Ends are kept (lines shorten by at most a
/// pixel or two).
#[allow(clippy::nonminimal_bool)] // the conditions as Zhang & Suen (1984) state them
pub fn skeletonize(mask: &Raster<bool>) -> Raster<bool> {
    let mut img = mask.clone();
    let (w, h) = (img.width(), img.height());
    let mut candidates: Vec<(usize, usize)> = (0..h)
        .flat_map(|r| (0..w).map(move |c| (c, r)))
        .filter(|&(c, r)| img[(c, r)])
        .collect();
    let mut to_clear = Vec::new();
    loop {
        let mut changed = false;
        for step in 0..2 {
            to_clear.clear();
            for &(c, r) in &candidates {
                if !img[(c, r)] {
                    continue;
                }
                let n = ring(&img, c, r);
                // Zhang-Suen names: P2 = N, P3 = NE, P4 = E, P5 = SE, P6 = S, P7 = SW, P8 = W, P9 = NW.
                let (p2, p3, p4, p5, p6, p7, p8, p9) =
                    (n[2], n[1], n[0], n[7], n[6], n[5], n[4], n[3]);
                let b = n.iter().filter(|&&v| v).count();
                if !(2..=6).contains(&b) {
                    continue;
                }
                let seq = [p2, p3, p4, p5, p6, p7, p8, p9, p2];
                let a = seq.windows(2).filter(|s| !s[0] && s[1]).count();
                if a != 1 {
                    continue;
                }
                let ok = if step == 0 {
                    !(p2 && p4 && p6) && !(p4 && p6 && p8)
                } else {
                    !(p2 && p4 && p8) && !(p2 && p6 && p8)
                };
                if ok {
                    to_clear.push((c, r));
                }
            }
            for &(c, r) in &to_clear {
                img[(c, r)] = false;
            }
            changed |= !to_clear.is_empty();
        }
        candidates.retain(|&(c, r)| img[(c, r)]);
        if !changed {
            break;
        }
    }
    // Clean-up of what Zhang-Suen leaves two pixels thick (staircases, 2 x 2 blocks at
    // junctions): drop 4-corner pixels whose neighbours stay 8-connected without them, until
    // none is left. End pixels (one neighbour) are never touched.
    loop {
        let mut changed = false;
        for &(c, r) in &candidates {
            if !img[(c, r)] {
                continue;
            }
            let n = ring(&img, c, r);
            let b = n.iter().filter(|&&v| v).count();
            let corner = (n[0] && n[2]) || (n[2] && n[4]) || (n[4] && n[6]) || (n[6] && n[0]);
            if b >= 2 && corner && neighbour_components(&n) == 1 {
                img[(c, r)] = false;
                changed = true;
            }
        }
        candidates.retain(|&(c, r)| img[(c, r)]);
        if !changed {
            break;
        }
    }
    img
}

/// What a skeleton path ends on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeKind {
    /// A free end (one neighbour).
    End,
    /// A junction (three or more neighbours, or a cluster of such pixels).
    Junction,
    /// The path is a closed loop without junctions.
    Loop,
}

/// A traced run of skeleton pixels between two nodes.
#[derive(Clone, Debug, PartialEq)]
pub struct SkeletonPath {
    /// Pixels `(col, row)` in order.
    pub pixels: Vec<(usize, usize)>,
    /// Kind of the first pixel.
    pub start: NodeKind,
    /// Kind of the last pixel.
    pub end: NodeKind,
}

impl SkeletonPath {
    /// The path through the pixel centres, in the world frame of `grid`.
    pub fn to_polyline(&self, grid: &BevGrid) -> Result<Polyline> {
        Polyline::new(
            self.pixels
                .iter()
                .map(|&(c, r)| grid.world_from_pixel_centre(c, r))
                .collect(),
        )
    }

    /// Length in pixels (sum of the 1 and sqrt(2) steps).
    pub fn length_px(&self) -> f64 {
        self.pixels
            .windows(2)
            .map(|w| {
                let dx = w[0].0.abs_diff(w[1].0) as f64;
                let dy = w[0].1.abs_diff(w[1].1) as f64;
                (dx * dx + dy * dy).sqrt()
            })
            .sum()
    }
}

/// Split a one-pixel-wide skeleton into paths between end points and junctions.
///
/// Adjacent junction pixels form one junction. Spurs (paths with a free end on one side and a
/// junction on the other) and isolated paths shorter than `min_length_px` are dropped.
pub fn trace_skeleton(skeleton: &Raster<bool>, min_length_px: f64) -> Vec<SkeletonPath> {
    let (w, h) = (skeleton.width(), skeleton.height());
    let idx = |c: usize, r: usize| r * w + c;
    let on = |c: i64, r: i64| -> bool {
        c >= 0
            && r >= 0
            && skeleton
                .get(c as usize, r as usize)
                .copied()
                .unwrap_or(false)
    };
    let neighbours = |c: usize, r: usize| -> Vec<(usize, usize)> {
        RING.iter()
            .map(|&(dx, dy)| (c as i64 + dx, r as i64 + dy))
            .filter(|&(x, y)| on(x, y))
            .map(|(x, y)| (x as usize, y as usize))
            .collect()
    };
    // Degree and junction clusters.
    let mut degree = vec![0u8; w * h];
    let mut pixels = Vec::new();
    for r in 0..h {
        for c in 0..w {
            if skeleton[(c, r)] {
                degree[idx(c, r)] = neighbours(c, r).len() as u8;
                pixels.push((c, r));
            }
        }
    }
    let mut cluster = vec![u32::MAX; w * h];
    let mut next_cluster = 0u32;
    for &(c, r) in &pixels {
        if degree[idx(c, r)] >= 3 && cluster[idx(c, r)] == u32::MAX {
            let mut stack = vec![(c, r)];
            cluster[idx(c, r)] = next_cluster;
            while let Some((x, y)) = stack.pop() {
                for (nx, ny) in neighbours(x, y) {
                    if degree[idx(nx, ny)] >= 3 && cluster[idx(nx, ny)] == u32::MAX {
                        cluster[idx(nx, ny)] = next_cluster;
                        stack.push((nx, ny));
                    }
                }
            }
            next_cluster += 1;
        }
    }
    let is_node = |c: usize, r: usize| degree[idx(c, r)] != 2;
    let kind = |c: usize, r: usize| {
        if degree[idx(c, r)] >= 3 {
            NodeKind::Junction
        } else {
            NodeKind::End
        }
    };
    let mut visited = vec![false; w * h];
    let mut paths = Vec::new();
    let walk = |start: (usize, usize), first: (usize, usize), visited: &mut Vec<bool>| {
        let mut path = vec![start, first];
        let (mut prev, mut cur) = (start, first);
        while !is_node(cur.0, cur.1) {
            visited[idx(cur.0, cur.1)] = true;
            let next = neighbours(cur.0, cur.1)
                .into_iter()
                .find(|&n| n != prev && !(n == start && path.len() == 2));
            match next {
                Some(n) if n == start || !visited[idx(n.0, n.1)] || is_node(n.0, n.1) => {
                    path.push(n);
                    prev = cur;
                    cur = n;
                    if n == start {
                        break;
                    }
                }
                _ => break,
            }
        }
        path
    };
    for &(c, r) in &pixels {
        if !is_node(c, r) || degree[idx(c, r)] == 0 {
            continue;
        }
        for n in neighbours(c, r) {
            let same_cluster =
                cluster[idx(c, r)] != u32::MAX && cluster[idx(c, r)] == cluster[idx(n.0, n.1)];
            if same_cluster || visited[idx(n.0, n.1)] {
                continue;
            }
            if is_node(n.0, n.1) && idx(n.0, n.1) < idx(c, r) {
                continue; // node-node adjacency, traced from the other side
            }
            let path = walk((c, r), n, &mut visited);
            let last = path[path.len() - 1];
            paths.push(SkeletonPath {
                start: kind(c, r),
                end: if is_node(last.0, last.1) {
                    kind(last.0, last.1)
                } else {
                    NodeKind::End
                },
                pixels: path,
            });
        }
    }
    // Closed loops without nodes.
    for &(c, r) in &pixels {
        if is_node(c, r) || visited[idx(c, r)] {
            continue;
        }
        visited[idx(c, r)] = true;
        let first = neighbours(c, r)[0];
        let mut path = walk((c, r), first, &mut visited);
        if path.last() != Some(&(c, r)) {
            path.push((c, r));
        }
        paths.push(SkeletonPath {
            pixels: path,
            start: NodeKind::Loop,
            end: NodeKind::Loop,
        });
    }
    paths.retain(|p| {
        let spur_or_isolated = p.start == NodeKind::End || p.end == NodeKind::End;
        !(spur_or_isolated && p.length_px() < min_length_px)
    });
    // A junction whose other branches were all dropped as spurs is a free end of the path left.
    let junction_of = |(c, r): (usize, usize)| cluster[idx(c, r)];
    let mut ends_at = std::collections::HashMap::<u32, usize>::new();
    for p in &paths {
        for (kind, px) in [
            (p.start, p.pixels[0]),
            (p.end, p.pixels[p.pixels.len() - 1]),
        ] {
            if kind == NodeKind::Junction {
                *ends_at.entry(junction_of(px)).or_default() += 1;
            }
        }
    }
    for p in &mut paths {
        let (first, last) = (p.pixels[0], p.pixels[p.pixels.len() - 1]);
        if p.start == NodeKind::Junction && ends_at.get(&junction_of(first)) == Some(&1) {
            p.start = NodeKind::End;
        }
        if p.end == NodeKind::Junction && ends_at.get(&junction_of(last)) == Some(&1) {
            p.end = NodeKind::End;
        }
    }
    paths
}

/// A free end of a skeleton with the direction of the line leaving it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SkeletonEndpoint {
    /// The end pixel `(col, row)`.
    pub pixel: (usize, usize),
    /// Its centre in the world.
    pub position_in_world: Point2,
    /// Heading (radians, world frame) from the end into the skeleton: the direction in which a
    /// tracer starting here would walk.
    pub heading_in_world: f64,
}

/// The free ends of traced skeleton paths, each with the direction into its path measured over
/// `lookahead_px` pixels. These are DAGMapper's initial vertices (section "Distance Transform
/// Network", use 2).
pub fn skeleton_endpoints(
    paths: &[SkeletonPath],
    grid: &BevGrid,
    lookahead_px: usize,
) -> Vec<SkeletonEndpoint> {
    let mut out = Vec::new();
    let mut push = |end: (usize, usize), inner: (usize, usize)| {
        let a = grid.world_from_pixel_centre(end.0, end.1);
        let b = grid.world_from_pixel_centre(inner.0, inner.1);
        if a != b {
            out.push(SkeletonEndpoint {
                pixel: end,
                position_in_world: a,
                heading_in_world: heading_of(b - a),
            });
        }
    };
    for p in paths {
        let k = lookahead_px.max(1).min(p.pixels.len() - 1);
        if p.start == NodeKind::End {
            push(p.pixels[0], p.pixels[k]);
        }
        if p.end == NodeKind::End {
            let n = p.pixels.len();
            push(p.pixels[n - 1], p.pixels[n - 1 - k]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::draw_polyline_with;

    fn grid(w: usize, h: usize) -> BevGrid {
        BevGrid::new(Point2::origin(), 1.0, w, h).expect("grid")
    }

    fn band(g: BevGrid, lines: &[Polyline], radius: f64) -> Raster<bool> {
        let mut m = Raster::new(g, false).expect("raster");
        for l in lines {
            draw_polyline_with(&mut m, l, radius, |v| *v = true);
        }
        m
    }

    #[test]
    fn thick_band_thins_to_its_centre_line() {
        let g = grid(100, 40);
        let line = Polyline::from_xy(&[(10.0, -20.0), (90.0, -20.0)]).expect("line");
        let skel = skeletonize(&band(g, std::slice::from_ref(&line), 4.0));
        let paths = trace_skeleton(&skel, 5.0);
        assert_eq!(paths.len(), 1, "{paths:?}");
        let p = &paths[0];
        assert_eq!((p.start, p.end), (NodeKind::End, NodeKind::End));
        let poly = p.to_polyline(&g).expect("polyline");
        for q in poly.points() {
            assert!(line.nearest(*q).distance <= 1.0, "{q}");
        }
        assert!(poly.length() > 70.0, "{}", poly.length());
        let ends = skeleton_endpoints(&paths, &g, 10);
        assert_eq!(ends.len(), 2);
        // One end points east (into the line), the other west.
        let mut hs: Vec<f64> = ends.iter().map(|e| e.heading_in_world.cos()).collect();
        hs.sort_by(f64::total_cmp);
        assert!(hs[0] < -0.99 && hs[1] > 0.99, "{hs:?}");
    }

    #[test]
    fn a_fork_traces_into_three_paths_meeting_at_a_junction() {
        let g = grid(120, 60);
        let main = Polyline::from_xy(&[(5.0, -30.0), (115.0, -30.0)]).expect("line");
        let branch = Polyline::from_xy(&[(50.0, -30.0), (115.0, -5.0)]).expect("line");
        let skel = skeletonize(&band(g, &[main, branch], 2.0));
        let paths = trace_skeleton(&skel, 4.0);
        assert_eq!(
            paths.len(),
            3,
            "{:?}",
            paths
                .iter()
                .map(|p| (p.start, p.end, p.pixels.len()))
                .collect::<Vec<_>>()
        );
        assert!(
            paths
                .iter()
                .all(|p| p.start == NodeKind::Junction || p.end == NodeKind::Junction)
        );
        assert_eq!(skeleton_endpoints(&paths, &g, 5).len(), 3);
    }

    #[test]
    fn a_line_whose_spurs_are_pruned_keeps_free_ends() {
        // A line with a short spur near each end: once the spurs are dropped, the junctions
        // they left are the line's ends, so it has two end points.
        let g = grid(120, 40);
        let main = Polyline::from_xy(&[(5.0, -20.0), (115.0, -20.0)]).expect("line");
        let spur_a = Polyline::from_xy(&[(12.0, -20.0), (8.0, -26.0)]).expect("line");
        let spur_b = Polyline::from_xy(&[(108.0, -20.0), (112.0, -14.0)]).expect("line");
        let skel = skeletonize(&band(g, &[main, spur_a, spur_b], 1.0));
        let paths = trace_skeleton(&skel, 10.0);
        assert_eq!(paths.len(), 1, "{paths:?}");
        assert_eq!(
            (paths[0].start, paths[0].end),
            (NodeKind::End, NodeKind::End)
        );
        assert_eq!(skeleton_endpoints(&paths, &g, 5).len(), 2);
    }

    #[test]
    fn ring_is_a_loop() {
        let g = grid(40, 40);
        let pts: Vec<Point2> = (0..=64)
            .map(|k| {
                let a = k as f64 / 64.0 * std::f64::consts::TAU;
                Point2::new(20.0 + 12.0 * a.cos(), -20.0 + 12.0 * a.sin())
            })
            .collect();
        let circle = Polyline::new(pts).expect("circle");
        let skel = skeletonize(&band(g, &[circle], 1.5));
        let paths = trace_skeleton(&skel, 3.0);
        assert_eq!(paths.len(), 1);
        assert_eq!(paths[0].start, NodeKind::Loop);
        assert!(paths[0].length_px() > 60.0);
    }

    #[test]
    fn empty_mask_has_no_paths() {
        let m = Raster::new(grid(5, 5), false).expect("raster");
        assert!(trace_skeleton(&skeletonize(&m), 0.0).is_empty());
    }
}
