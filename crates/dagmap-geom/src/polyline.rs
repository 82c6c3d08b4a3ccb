use crate::error::{GeomError, Result, positive};
use crate::{Point2, Vector2, heading_of, wrap_angle};
use serde::{Deserialize, Serialize};

/// An open polyline of at least two distinct, finite points, in any one frame.
///
/// Consecutive duplicate points are dropped at construction, so every segment has positive length
/// and [`Polyline::tangent_at`] is always defined.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<[f64; 2]>", into = "Vec<[f64; 2]>")]
pub struct Polyline {
    points: Vec<Point2>,
    /// Arc length at each vertex, computed once at construction (the polyline is immutable), so
    /// `point_at` and `tangent_at` are `O(log n)`.
    cum: Vec<f64>,
}

/// The point of a polyline nearest to a query point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest {
    /// The nearest point on the polyline.
    pub point: Point2,
    /// Euclidean distance from the query to `point`.
    pub distance: f64,
    /// Arc length from the polyline's start to `point`.
    pub arc: f64,
    /// Index of the segment (`points[segment]..points[segment + 1]`) holding `point`.
    pub segment: usize,
}

/// Distance from `p` to the segment `a..b` and the parameter `t` in `[0, 1]` of the nearest point.
#[inline]
pub fn segment_distance(p: Point2, a: Point2, b: Point2) -> (f64, f64) {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((a + ab * t - p).norm(), t)
}

impl Polyline {
    /// Build a polyline, dropping consecutive duplicates.
    ///
    /// Errors: [`GeomError::NonFinite`] for a NaN or infinite coordinate,
    /// [`GeomError::TooFewPoints`] for fewer than two distinct points.
    pub fn new(points: Vec<Point2>) -> Result<Self> {
        let mut clean: Vec<Point2> = Vec::with_capacity(points.len());
        for (index, p) in points.into_iter().enumerate() {
            if !(p.x.is_finite() && p.y.is_finite()) {
                return Err(GeomError::NonFinite {
                    index,
                    x: p.x,
                    y: p.y,
                });
            }
            if clean.last() != Some(&p) {
                clean.push(p);
            }
        }
        if clean.len() < 2 {
            return Err(GeomError::TooFewPoints { count: clean.len() });
        }
        Ok(Self::from_clean(clean))
    }

    /// Build from `(x, y)` pairs.
    pub fn from_xy(xy: &[(f64, f64)]) -> Result<Self> {
        Self::new(xy.iter().map(|&(x, y)| Point2::new(x, y)).collect())
    }

    /// The vertices.
    pub fn points(&self) -> &[Point2] {
        &self.points
    }

    /// Consume into the vertices.
    pub fn into_points(self) -> Vec<Point2> {
        self.points
    }

    /// Number of vertices (at least 2).
    pub fn num_points(&self) -> usize {
        self.points.len()
    }

    /// First vertex.
    pub fn start(&self) -> Point2 {
        self.points[0]
    }

    /// Last vertex.
    pub fn end(&self) -> Point2 {
        self.points[self.points.len() - 1]
    }

    /// Iterate over segments as `(start, end)` pairs.
    pub fn segments(&self) -> impl ExactSizeIterator<Item = (Point2, Point2)> + '_ {
        self.points.windows(2).map(|w| (w[0], w[1]))
    }

    /// Total length.
    pub fn length(&self) -> f64 {
        self.cum[self.cum.len() - 1]
    }

    /// Arc length at each vertex: `[0, |p1 - p0|, ...]`, the last entry is [`Polyline::length`].
    pub fn cumulative_lengths(&self) -> Vec<f64> {
        self.cum.clone()
    }

    /// The same as [`Polyline::cumulative_lengths`], borrowed.
    pub fn arc_lengths(&self) -> &[f64] {
        &self.cum
    }

    /// Wrap points already free of non-finite values and consecutive duplicates.
    fn from_clean(points: Vec<Point2>) -> Self {
        let mut cum = Vec::with_capacity(points.len());
        let mut acc = 0.0;
        cum.push(0.0);
        for w in points.windows(2) {
            acc += (w[1] - w[0]).norm();
            cum.push(acc);
        }
        Self { points, cum }
    }

    /// Locate arc length `s` (clamped to `[0, length]`): segment index and parameter in it.
    fn locate(&self, s: f64, cum: &[f64]) -> (usize, f64) {
        let total = cum[cum.len() - 1];
        let s = s.clamp(0.0, total);
        // First vertex whose arc exceeds s; the segment before it holds s.
        let idx = cum.partition_point(|&c| c <= s);
        let seg = idx.saturating_sub(1).min(self.points.len() - 2);
        let seg_len = cum[seg + 1] - cum[seg];
        let t = if seg_len > 0.0 {
            ((s - cum[seg]) / seg_len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (seg, t)
    }

    /// The point at arc length `s`, clamped to the ends.
    pub fn point_at(&self, s: f64) -> Point2 {
        let cum = &self.cum;
        let (seg, t) = self.locate(s, cum);
        let (a, b) = (self.points[seg], self.points[seg + 1]);
        a + (b - a) * t
    }

    /// The unit tangent at arc length `s` (that of the segment holding `s`).
    pub fn tangent_at(&self, s: f64) -> Vector2 {
        let cum = &self.cum;
        let (seg, _) = self.locate(s, cum);
        (self.points[seg + 1] - self.points[seg]).normalize()
    }

    /// Heading in radians (counter-clockwise from +x) of the tangent at arc length `s`.
    pub fn heading_at(&self, s: f64) -> f64 {
        heading_of(self.tangent_at(s))
    }

    /// Signed turning angle at each interior vertex, in `(-pi, pi]`, positive to the left.
    ///
    /// This is DAGMapper's `theta_i` read as "the turning angle at the previous vertex"
    /// (section "Problem Formulation and DAG Extraction"). Length `num_points() - 2`.
    pub fn turning_angles(&self) -> Vec<f64> {
        self.points
            .windows(3)
            .map(|w| wrap_angle(heading_of(w[2] - w[1]) - heading_of(w[1] - w[0])))
            .collect()
    }

    /// Points every `spacing` of arc length from the start, plus the end point.
    ///
    /// The last gap is in `(0, spacing]`; corners between samples are cut.
    pub fn resample(&self, spacing: f64) -> Result<Self> {
        let spacing = positive("spacing", spacing)?;
        let cum = &self.cum;
        let total = cum[cum.len() - 1];
        let n = (total / spacing).ceil() as usize;
        let mut out = Vec::with_capacity(n + 1);
        let mut seg = 0;
        for k in 0..n {
            let s = k as f64 * spacing;
            while seg + 2 < self.points.len() && cum[seg + 1] <= s {
                seg += 1;
            }
            let seg_len = cum[seg + 1] - cum[seg];
            let t = ((s - cum[seg]) / seg_len).clamp(0.0, 1.0);
            out.push(self.points[seg] + (self.points[seg + 1] - self.points[seg]) * t);
        }
        out.push(self.end());
        Self::new(out)
    }

    /// Insert points so that no two consecutive points are more than `max_spacing` apart.
    ///
    /// The original vertices are kept: each segment is split into the fewest equal parts.
    pub fn densify(&self, max_spacing: f64) -> Result<Self> {
        let max_spacing = positive("max_spacing", max_spacing)?;
        let mut out = Vec::with_capacity(self.points.len());
        for (a, b) in self.segments() {
            let n = ((b - a).norm() / max_spacing).ceil().max(1.0) as usize;
            for k in 0..n {
                out.push(a + (b - a) * (k as f64 / n as f64));
            }
        }
        out.push(self.end());
        Ok(Self::from_clean(out))
    }

    /// The nearest point on the polyline to `p`, with its distance and arc position.
    pub fn nearest(&self, p: Point2) -> Nearest {
        let mut best = Nearest {
            point: self.points[0],
            distance: f64::INFINITY,
            arc: 0.0,
            segment: 0,
        };
        let mut arc0 = 0.0;
        for (i, (a, b)) in self.segments().enumerate() {
            let (d, t) = segment_distance(p, a, b);
            let seg_len = (b - a).norm();
            if d < best.distance {
                best = Nearest {
                    point: a + (b - a) * t,
                    distance: d,
                    arc: arc0 + t * seg_len,
                    segment: i,
                };
            }
            arc0 += seg_len;
        }
        best
    }

    /// The piece between arc lengths `s0 < s1` (clamped), or `None` if it is empty.
    pub fn slice(&self, s0: f64, s1: f64) -> Option<Self> {
        let cum = &self.cum;
        let total = cum[cum.len() - 1];
        let (s0, s1) = (s0.clamp(0.0, total), s1.clamp(0.0, total));
        if s1 <= s0 {
            return None;
        }
        let mut out = vec![self.point_at(s0)];
        for (i, &c) in cum.iter().enumerate() {
            if c > s0 && c < s1 {
                out.push(self.points[i]);
            }
        }
        out.push(self.point_at(s1));
        Self::new(out).ok()
    }

    /// The same points in reverse order.
    pub fn reversed(&self) -> Self {
        let mut points = self.points.clone();
        points.reverse();
        Self::from_clean(points)
    }

    /// Axis-aligned bounding box as `(min, max)`.
    pub fn bounds(&self) -> (Point2, Point2) {
        let mut lo = self.points[0];
        let mut hi = self.points[0];
        for p in &self.points {
            lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        (lo, hi)
    }

    /// Douglas-Peucker simplification: keep the fewest vertices such that every dropped vertex lies
    /// within `epsilon` of the simplified line. End points are always kept.
    pub fn simplify(&self, epsilon: f64) -> Result<Self> {
        let epsilon = positive("epsilon", epsilon)?;
        let n = self.points.len();
        let mut keep = vec![false; n];
        keep[0] = true;
        keep[n - 1] = true;
        // An explicit stack, so a 100k-point line cannot overflow the call stack.
        let mut stack = vec![(0usize, n - 1)];
        while let Some((i, j)) = stack.pop() {
            if j <= i + 1 {
                continue;
            }
            let (a, b) = (self.points[i], self.points[j]);
            let mut worst = (0.0, i);
            for k in i + 1..j {
                let (d, _) = segment_distance(self.points[k], a, b);
                if d > worst.0 {
                    worst = (d, k);
                }
            }
            if worst.0 > epsilon {
                keep[worst.1] = true;
                stack.push((i, worst.1));
                stack.push((worst.1, j));
            }
        }
        let points = self
            .points
            .iter()
            .zip(keep)
            .filter_map(|(p, k)| k.then_some(*p))
            .collect();
        Ok(Self::from_clean(points))
    }

    /// Apply a point transform (for example `world_from_pixel`) to every vertex.
    pub fn map_points(&self, f: impl Fn(Point2) -> Point2) -> Result<Self> {
        Self::new(self.points.iter().map(|&p| f(p)).collect())
    }
}

impl TryFrom<Vec<[f64; 2]>> for Polyline {
    type Error = GeomError;
    fn try_from(v: Vec<[f64; 2]>) -> Result<Self> {
        Self::new(v.into_iter().map(|[x, y]| Point2::new(x, y)).collect())
    }
}

impl From<Polyline> for Vec<[f64; 2]> {
    fn from(p: Polyline) -> Self {
        p.points.into_iter().map(|q| [q.x, q.y]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn l_shape() -> Polyline {
        Polyline::from_xy(&[(0.0, 0.0), (10.0, 0.0), (10.0, 5.0)]).expect("valid")
    }

    #[test]
    fn rejects_bad_input() {
        assert!(matches!(
            Polyline::from_xy(&[(0.0, 0.0)]),
            Err(GeomError::TooFewPoints { count: 1 })
        ));
        assert!(matches!(
            Polyline::from_xy(&[(1.0, 1.0), (1.0, 1.0)]),
            Err(GeomError::TooFewPoints { count: 1 })
        ));
        assert!(matches!(
            Polyline::from_xy(&[(0.0, 0.0), (f64::NAN, 1.0)]),
            Err(GeomError::NonFinite { index: 1, .. })
        ));
        assert!(Polyline::from_xy(&[]).is_err());
        assert!(l_shape().resample(0.0).is_err());
        assert!(l_shape().densify(f64::NAN).is_err());
    }

    #[test]
    fn length_point_at_tangent() {
        let p = l_shape();
        assert_eq!(p.length(), 15.0);
        assert_eq!(p.point_at(12.0), Point2::new(10.0, 2.0));
        assert_eq!(p.point_at(-1.0), Point2::new(0.0, 0.0));
        assert_eq!(p.point_at(99.0), Point2::new(10.0, 5.0));
        assert_eq!(p.tangent_at(3.0), Vector2::new(1.0, 0.0));
        assert_eq!(p.tangent_at(11.0), Vector2::new(0.0, 1.0));
        let turns = p.turning_angles();
        assert_eq!(turns.len(), 1);
        assert!((turns[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn resample_and_densify() {
        let p = l_shape();
        let r = p.resample(4.0).expect("resample");
        assert_eq!(r.num_points(), 5); // 0, 4, 8, 12, 15
        assert_eq!(r.points()[3], Point2::new(10.0, 2.0));
        let d = p.densify(1.0).expect("densify");
        assert_eq!(d.num_points(), 16);
        for (a, b) in d.segments() {
            assert!((b - a).norm() <= 1.0 + 1e-12);
        }
        assert!((d.length() - 15.0).abs() < 1e-9);
    }

    #[test]
    fn nearest_reports_arc_and_segment() {
        let p = l_shape();
        let n = p.nearest(Point2::new(12.0, 3.0));
        assert_eq!(n.point, Point2::new(10.0, 3.0));
        assert_eq!(n.distance, 2.0);
        assert_eq!(n.arc, 13.0);
        assert_eq!(n.segment, 1);
    }

    #[test]
    fn simplify_drops_collinear_points() {
        let p =
            Polyline::from_xy(&[(0.0, 0.0), (1.0, 0.01), (2.0, 0.0), (3.0, 2.0)]).expect("valid");
        let s = p.simplify(0.1).expect("simplify");
        assert_eq!(
            s.points(),
            &[
                Point2::new(0.0, 0.0),
                Point2::new(2.0, 0.0),
                Point2::new(3.0, 2.0)
            ]
        );
    }

    #[test]
    fn slice_keeps_inner_vertices() {
        let p = l_shape();
        let s = p.slice(5.0, 12.0).expect("non-empty");
        assert_eq!(
            s.points(),
            &[
                Point2::new(5.0, 0.0),
                Point2::new(10.0, 0.0),
                Point2::new(10.0, 2.0)
            ]
        );
        assert!(p.slice(4.0, 4.0).is_none());
    }

    #[test]
    fn serde_round_trip_and_validation() {
        let p = l_shape();
        let json = serde_json::to_string(&p).expect("ser");
        assert_eq!(json, "[[0.0,0.0],[10.0,0.0],[10.0,5.0]]");
        let back: Polyline = serde_json::from_str(&json).expect("de");
        assert_eq!(back, p);
        assert!(serde_json::from_str::<Polyline>("[[0.0,0.0]]").is_err());
    }
}
