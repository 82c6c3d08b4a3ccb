//! A uniform-grid index of short segments for radius queries.

use dagmap_geom::{Point2, Polyline, segment_distance};

/// Segments of a set of polylines, cut to at most one cell long, bucketed in a dense grid of
/// cells (compressed rows), so a radius query touches the 3 x 3 cells around the query point.
pub(crate) struct SegmentIndex {
    /// Cell size: the largest radius queries may use.
    pub(crate) cell: f64,
    origin: Point2,
    nx: usize,
    ny: usize,
    starts: Vec<u32>,
    items: Vec<u32>,
    segs: Vec<(Point2, Point2, u32)>,
    /// Per segment: the last candidate query that returned it (deduplication).
    stamp: Vec<u32>,
}

/// Segments `a..b` and `c..d` properly cross or touch.
fn segments_intersect(a: Point2, b: Point2, c: Point2, d: Point2) -> bool {
    let orient = |p: Point2, q: Point2, r: Point2| (q - p).perp(&(r - p));
    let (d1, d2) = (orient(c, d, a), orient(c, d, b));
    let (d3, d4) = (orient(a, b, c), orient(a, b, d));
    d1 * d2 <= 0.0 && d3 * d4 <= 0.0 && !(d1 == 0.0 && d2 == 0.0 && d3 == 0.0 && d4 == 0.0)
}

/// Distance between segments `a..b` and `c..d`.
pub(crate) fn segment_segment_distance(a: Point2, b: Point2, c: Point2, d: Point2) -> f64 {
    if segments_intersect(a, b, c, d) {
        return 0.0;
    }
    segment_distance(a, c, d)
        .0
        .min(segment_distance(b, c, d).0)
        .min(segment_distance(c, a, b).0)
        .min(segment_distance(d, a, b).0)
}

const MAX_CELLS: usize = 1 << 24;

impl SegmentIndex {
    /// Index `lines`, for queries with radius up to `radius`.
    pub(crate) fn new(lines: &[&Polyline], radius: f64) -> Self {
        let mut cell = radius.max(1e-6);
        let mut segs = Vec::new();
        let (mut lo, mut hi) = (
            Point2::new(f64::MAX, f64::MAX),
            Point2::new(f64::MIN, f64::MIN),
        );
        for (li, line) in lines.iter().enumerate() {
            let (a, b) = line.bounds();
            lo = Point2::new(lo.x.min(a.x), lo.y.min(a.y));
            hi = Point2::new(hi.x.max(b.x), hi.y.max(b.y));
            for (p, q) in line.segments() {
                let n = ((q - p).norm() / cell).ceil().max(1.0) as usize;
                for k in 0..n {
                    let a = p + (q - p) * (k as f64 / n as f64);
                    let b = p + (q - p) * ((k + 1) as f64 / n as f64);
                    segs.push((a, b, li as u32));
                }
            }
        }
        if segs.is_empty() {
            return Self {
                origin: Point2::origin(),
                cell,
                nx: 0,
                ny: 0,
                starts: vec![0],
                items: Vec::new(),
                segs,
                stamp: Vec::new(),
            };
        }
        // Keep the grid bounded for continent-sized inputs.
        let span = (hi - lo).abs();
        while ((span.x / cell) as usize + 1).saturating_mul((span.y / cell) as usize + 1)
            > MAX_CELLS
        {
            cell *= 2.0;
        }
        let nx = (span.x / cell) as usize + 1;
        let ny = (span.y / cell) as usize + 1;
        let stamp = vec![0; segs.len()];
        let mut index = Self {
            origin: lo,
            cell,
            nx,
            ny,
            starts: vec![0; nx * ny + 1],
            items: Vec::new(),
            segs,
            stamp,
        };
        let cells_of = |ix: &Self, a: Point2, b: Point2| {
            let (x0, y0) = ix.cell_xy(Point2::new(a.x.min(b.x), a.y.min(b.y)));
            let (x1, y1) = ix.cell_xy(Point2::new(a.x.max(b.x), a.y.max(b.y)));
            (x0, y0, x1, y1)
        };
        for s in 0..index.segs.len() {
            let (a, b, _) = index.segs[s];
            let (x0, y0, x1, y1) = cells_of(&index, a, b);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    index.starts[y * nx + x + 1] += 1;
                }
            }
        }
        for i in 1..index.starts.len() {
            index.starts[i] += index.starts[i - 1];
        }
        let mut fill = index.starts.clone();
        index.items = vec![0; index.starts[nx * ny] as usize];
        for s in 0..index.segs.len() {
            let (a, b, _) = index.segs[s];
            let (x0, y0, x1, y1) = cells_of(&index, a, b);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let c = y * nx + x;
                    index.items[fill[c] as usize] = s as u32;
                    fill[c] += 1;
                }
            }
        }
        index
    }

    fn cell_xy(&self, p: Point2) -> (usize, usize) {
        let x = ((p.x - self.origin.x) / self.cell)
            .floor()
            .clamp(0.0, (self.nx - 1) as f64) as usize;
        let y = ((p.y - self.origin.y) / self.cell)
            .floor()
            .clamp(0.0, (self.ny - 1) as f64) as usize;
        (x, y)
    }

    /// The indexed segments within `radius` of the segment `a..b`, each once, as
    /// `(start, end, line)` in `out` (cleared first). `a..b` should be at most a cell long.
    pub(crate) fn candidates(
        &mut self,
        a: Point2,
        b: Point2,
        radius: f64,
        query_id: u32,
        out: &mut Vec<(Point2, Point2, u32)>,
    ) {
        out.clear();
        if self.nx == 0 {
            return;
        }
        let r = radius.min(self.cell);
        // Truncation is floor for the non-negative values here (and avoids a libm call on
        // baseline x86-64).
        let cell_range = |lo: f64, hi: f64, origin: f64, n: usize| {
            let i0 = ((lo - r - origin) / self.cell).max(0.0) as usize;
            let i1 = (((hi + r - origin) / self.cell).max(0.0) as usize).min(n - 1);
            (i0.min(n - 1), i1)
        };
        let (lo, hi) = (
            Point2::new(a.x.min(b.x) - r, a.y.min(b.y) - r),
            Point2::new(a.x.max(b.x) + r, a.y.max(b.y) + r),
        );
        let (x0, x1) = cell_range(a.x.min(b.x), a.x.max(b.x), self.origin.x, self.nx);
        let (y0, y1) = cell_range(a.y.min(b.y), a.y.max(b.y), self.origin.y, self.ny);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let c = y * self.nx + x;
                for &s in &self.items[self.starts[c] as usize..self.starts[c + 1] as usize] {
                    if self.stamp[s as usize] == query_id {
                        continue;
                    }
                    self.stamp[s as usize] = query_id;
                    let seg = self.segs[s as usize];
                    // Cheap reject by boxes, then the exact segment-segment distance.
                    let outside = seg.0.x.max(seg.1.x) < lo.x
                        || seg.0.x.min(seg.1.x) > hi.x
                        || seg.0.y.max(seg.1.y) < lo.y
                        || seg.0.y.min(seg.1.y) > hi.y;
                    if !outside && segment_segment_distance(a, b, seg.0, seg.1) <= r {
                        out.push(seg);
                    }
                }
            }
        }
    }

    #[cfg(test)]
    pub(crate) fn query(&self, p: Point2, radius: f64, mut visit: impl FnMut(u32, f64)) {
        if self.nx == 0 {
            return;
        }
        let fx = (p.x - self.origin.x) / self.cell;
        let fy = (p.y - self.origin.y) / self.cell;
        let (cx, cy) = (fx.floor() as i64, fy.floor() as i64);
        for y in (cy - 1).max(0)..=(cy + 1).min(self.ny as i64 - 1) {
            for x in (cx - 1).max(0)..=(cx + 1).min(self.nx as i64 - 1) {
                let c = y as usize * self.nx + x as usize;
                for &s in &self.items[self.starts[c] as usize..self.starts[c + 1] as usize] {
                    let (a, b, line) = self.segs[s as usize];
                    let (d, _) = segment_distance(p, a, b);
                    if d <= radius {
                        visit(line, d);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_matches_brute_force() {
        let a = Polyline::from_xy(&[(0.0, 0.0), (30.0, 4.0), (31.0, 20.0)]).expect("line");
        let b = Polyline::from_xy(&[(-5.0, 10.0), (40.0, 10.0)]).expect("line");
        let mut idx = SegmentIndex::new(&[&a, &b], 2.0);
        for k in 0..500 {
            let p = Point2::new(
                (k * 37 % 450) as f64 / 10.0 - 5.0,
                (k * 53 % 250) as f64 / 10.0 - 2.0,
            );
            let mut best = [f64::INFINITY; 2];
            idx.query(p, 2.0, |l, d| best[l as usize] = best[l as usize].min(d));
            // The candidate path agrees with the point query.
            let mut cands = Vec::new();
            idx.candidates(
                p,
                p + dagmap_geom::Vector2::new(0.3, 0.1),
                2.0,
                k as u32 + 1,
                &mut cands,
            );
            let mut via = [f64::INFINITY; 2];
            for (s0, s1, l) in &cands {
                via[*l as usize] = via[*l as usize].min(segment_distance(p, *s0, *s1).0);
            }
            for l in 0..2 {
                if best[l].is_finite() {
                    assert!(
                        (via[l] - best[l]).abs() < 1e-12,
                        "candidates missed line {l} at {p}"
                    );
                }
            }
            for (l, line) in [&a, &b].iter().enumerate() {
                let truth = line.nearest(p).distance;
                if truth <= 2.0 {
                    assert!(
                        (best[l] - truth).abs() < 1e-9,
                        "{p} {l}: {} vs {truth}",
                        best[l]
                    );
                } else {
                    assert!(best[l].is_infinite());
                }
            }
        }
    }
}
