//! Fork and merge points read off a dense event map (ours, not the paper's; issue 19: the
//! event heatmap header of `dagmap-nn`, after RNGDet++'s junction map). The map is a
//! probability per pixel that a fork (or a merge) point lies within a couple of metres; its
//! peaks are where the clean-up's attachment ([`crate::LaneGraph::attached_at_events`]) puts
//! the Fork and Terminate vertices of loose branches, instead of where the decoded branch
//! happens to start (tens of metres downstream of the true fork: the two lines run side by
//! side, closer than a feature pixel, before they part).

use dagmap_geom::{Point2, Raster};
use serde::{Deserialize, Serialize};

/// Which event a peak marks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventKind {
    /// A boundary leaves another (its first vertex is a Fork vertex on the parent).
    Fork,
    /// A boundary ends on another (its last vertex, Terminate, lies on the target).
    Merge,
}

/// A dense event map pair on one grid: per pixel, the probability that a fork (a merge)
/// point lies within a couple of metres.
#[derive(Clone, Debug)]
pub struct EventMaps {
    /// Fork probabilities.
    pub fork: Raster<f32>,
    /// Merge probabilities.
    pub merge: Raster<f32>,
    /// With several event headers (an ensemble), each header's own pair, the first header's
    /// first; `fork` and `merge` are then their pixelwise maximum. Empty for one header.
    pub by_head: Vec<(Raster<f32>, Raster<f32>)>,
}

impl EventMaps {
    /// One header's pair.
    pub fn new(fork: Raster<f32>, merge: Raster<f32>) -> Self {
        Self {
            fork,
            merge,
            by_head: Vec::new(),
        }
    }

    /// Both maps' peaks, forks first. With several headers and
    /// [`EventPeakConfig::priority_m`], each kind's peaks are the first header's, then each
    /// later header's that lie at least `priority_m` from every peak already kept
    /// ([`priority_union`]); otherwise the peaks of the maximum.
    pub fn peaks(&self, cfg: &EventPeakConfig) -> Vec<EventPoint> {
        match cfg.priority_m {
            Some(r) if !self.by_head.is_empty() => {
                let per_kind = |kind: EventKind| {
                    let lists: Vec<Vec<EventPoint>> = self
                        .by_head
                        .iter()
                        .map(|(f, m)| {
                            let map = if kind == EventKind::Fork { f } else { m };
                            event_peaks(map, kind, cfg)
                        })
                        .collect();
                    priority_union(&lists, r)
                };
                let mut out = per_kind(EventKind::Fork);
                out.extend(per_kind(EventKind::Merge));
                out
            }
            _ => {
                let mut out = event_peaks(&self.fork, EventKind::Fork, cfg);
                out.extend(event_peaks(&self.merge, EventKind::Merge, cfg));
                out
            }
        }
    }

    /// The largest fork or merge probability over the pixels whose centres lie in the box
    /// `ahead_m` long and `across_m` wide that starts at `from_in_world` and runs along
    /// `heading_in_world` (radians): what the maps say about one decoding step's RoI. 0 when
    /// no pixel centre falls inside.
    pub fn max_in_box(
        &self,
        from_in_world: Point2,
        heading_in_world: f64,
        ahead_m: f64,
        across_m: f64,
    ) -> f32 {
        let (c, s) = (heading_in_world.cos(), heading_in_world.sin());
        let (along, side) = (
            dagmap_geom::Vector2::new(c, s),
            dagmap_geom::Vector2::new(-s, c),
        );
        let half = across_m / 2.0;
        let corners = [(0.0, -half), (0.0, half), (ahead_m, -half), (ahead_m, half)]
            .map(|(a, b)| from_in_world + along * a + side * b);
        let mut best = 0.0f32;
        for map in [&self.fork, &self.merge] {
            let grid = map.grid();
            let px = corners.map(|p| grid.pixel_from_world(p));
            let lo = |f: fn(&Point2) -> f64| px.iter().map(f).fold(f64::INFINITY, f64::min);
            let hi = |f: fn(&Point2) -> f64| px.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
            let (c0, c1) = (lo(|p| p.x).floor().max(0.0), hi(|p| p.x).ceil());
            let (r0, r1) = (lo(|p| p.y).floor().max(0.0), hi(|p| p.y).ceil());
            let c1 = c1.min(map.width() as f64) as usize;
            let r1 = r1.min(map.height() as f64) as usize;
            for row in r0 as usize..r1 {
                for col in c0 as usize..c1 {
                    let v = grid.world_from_pixel_centre(col, row) - from_in_world;
                    let (a, b) = (v.dot(&along), v.dot(&side));
                    if (0.0..ahead_m).contains(&a) && b.abs() <= half {
                        let p = map.data()[row * map.width() + col];
                        if p > best {
                            best = p;
                        }
                    }
                }
            }
        }
        best
    }
}

/// One peak of an event map.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventPoint {
    /// Fork or merge.
    pub kind: EventKind,
    /// World position (metres): the probability-weighted centre of the peak's 3 x 3 pixels.
    pub position_in_world: Point2,
    /// The map's value at the peak pixel.
    pub probability: f32,
}

/// How peaks are read off an event map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EventPeakConfig {
    /// A peak needs at least this probability.
    pub min_probability: f32,
    /// Of two peaks of one kind closer than this (metres), only the more probable is kept.
    pub suppress_m: f64,
    /// With several event headers: keep the first header's peaks, and a later header's only
    /// farther than this (metres) from every peak already kept, whatever their probabilities
    /// (ours, session 29). `None` (default): the peaks of the headers' pixelwise maximum.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub priority_m: Option<f64>,
}

impl Default for EventPeakConfig {
    fn default() -> Self {
        Self {
            min_probability: 0.5,
            suppress_m: 6.0,
            priority_m: None,
        }
    }
}

/// Peak lists of one kind, one per event header in order of priority, joined: every peak of
/// the first list, then each later list's peaks that lie at least `radius_m` from every peak
/// kept from the lists before it (a list's own peaks are not compared: its suppression
/// already ran). A later header adds events only where the earlier ones saw none.
pub fn priority_union(lists: &[Vec<EventPoint>], radius_m: f64) -> Vec<EventPoint> {
    let mut kept: Vec<EventPoint> = Vec::new();
    for list in lists {
        let before = kept.len();
        for p in list {
            if kept[..before]
                .iter()
                .all(|k| (k.position_in_world - p.position_in_world).norm() >= radius_m)
            {
                kept.push(*p);
            }
        }
    }
    kept
}

/// The peaks of `map` (probabilities on its grid), most probable first: pixels at least
/// `cfg.min_probability` that no 8-neighbour exceeds, thinned so that no two kept peaks lie
/// within `cfg.suppress_m` of each other.
pub fn event_peaks(map: &Raster<f32>, kind: EventKind, cfg: &EventPeakConfig) -> Vec<EventPoint> {
    let (w, h) = (map.width(), map.height());
    let at = |c: isize, r: isize| -> f32 {
        if c < 0 || r < 0 || c >= w as isize || r >= h as isize {
            return 0.0;
        }
        map.data()[r as usize * w + c as usize]
    };
    let mut candidates: Vec<(f32, Point2)> = Vec::new();
    for r in 0..h as isize {
        for c in 0..w as isize {
            let v = at(c, r);
            // NaN fails the comparison: never a peak.
            if v.is_nan() || v < cfg.min_probability {
                continue;
            }
            let mut is_max = true;
            let (mut sum, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
            for dr in -1..=1 {
                for dc in -1..=1 {
                    let n = at(c + dc, r + dr);
                    // Ties go to the first pixel in row-major order.
                    let earlier = dr < 0 || (dr == 0 && dc < 0);
                    if (dr, dc) != (0, 0) && (n > v || (n == v && earlier)) {
                        is_max = false;
                    }
                    let n = f64::from(n.max(0.0));
                    sum += n;
                    sx += n * (c + dc) as f64;
                    sy += n * (r + dr) as f64;
                }
            }
            if is_max && sum > 0.0 {
                let centre = Point2::new(sx / sum + 0.5, sy / sum + 0.5);
                candidates.push((v, map.grid().world_from_pixel(centre)));
            }
        }
    }
    candidates.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut kept: Vec<EventPoint> = Vec::new();
    for (p, at) in candidates {
        if kept
            .iter()
            .all(|k| (k.position_in_world - at).norm() >= cfg.suppress_m)
        {
            kept.push(EventPoint {
                kind,
                position_in_world: at,
                probability: p,
            });
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;
    use dagmap_geom::BevGrid;

    fn map_with(peaks: &[(usize, usize, f32)]) -> Raster<f32> {
        let grid = BevGrid::new(Point2::new(0.0, 0.0), 0.4, 100, 40).unwrap();
        let mut m = Raster::new(grid, 0.0f32).unwrap();
        for &(c, r, p) in peaks {
            for dr in -2i32..=2 {
                for dc in -2i32..=2 {
                    let v = p * (1.0 - 0.15 * (dr.abs() + dc.abs()) as f32);
                    let px = m
                        .get_mut((c as i32 + dc) as usize, (r as i32 + dr) as usize)
                        .unwrap();
                    *px = px.max(v);
                }
            }
        }
        m
    }

    #[test]
    fn one_point_per_blob_at_its_centre() {
        let m = map_with(&[(20, 10, 0.9), (70, 30, 0.7)]);
        let got = event_peaks(&m, EventKind::Fork, &EventPeakConfig::default());
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].probability, 0.9);
        let expect = m.grid().world_from_pixel_centre(20, 10);
        assert!((got[0].position_in_world - expect).norm() < 1e-9);
        assert_eq!(got[1].kind, EventKind::Fork);
    }

    #[test]
    fn weak_and_nearby_peaks_are_dropped() {
        // 3 pixels (1.2 m) apart: one event; a third blob below the threshold.
        let m = map_with(&[(20, 10, 0.9), (23, 10, 0.8), (70, 30, 0.3)]);
        let got = event_peaks(&m, EventKind::Merge, &EventPeakConfig::default());
        assert_eq!(got.len(), 1, "{got:?}");
        assert_eq!(got[0].probability, 0.9);
        let none = event_peaks(
            &m,
            EventKind::Merge,
            &EventPeakConfig {
                min_probability: 0.95,
                ..EventPeakConfig::default()
            },
        );
        assert!(none.is_empty());
    }

    #[test]
    fn the_box_sees_only_the_pixels_inside_it() {
        // A fork blob at pixel (20, 10), nothing on the merge map.
        let fork = map_with(&[(20, 10, 0.9)]);
        let merge = Raster::new(*fork.grid(), 0.0f32).unwrap();
        let maps = EventMaps::new(fork, merge);
        let at = maps.fork.grid().world_from_pixel_centre(20, 10);
        let u = maps.fork.grid().u_axis_in_world();
        let heading = u.y.atan2(u.x);
        // Starting 2 m before the peak and looking along +u: the peak is inside.
        let got = maps.max_in_box(at - u * 2.0, heading, 6.4, 4.8);
        assert!((got - 0.9).abs() < 1e-6, "{got}");
        // Looking the other way from there: only the blob's tail, which ends 0.8 m after.
        let back = maps.max_in_box(at - u * 2.0, heading + std::f64::consts::PI, 6.4, 4.8);
        assert_eq!(back, 0.0);
        // 4 m to the side, the box 4.8 m wide misses the 5-pixel blob.
        let side = dagmap_geom::Vector2::new(-u.y, u.x);
        assert_eq!(maps.max_in_box(at + side * 4.0, heading, 6.4, 4.8), 0.0);
    }

    #[test]
    fn a_flat_plateau_gives_one_peak() {
        let grid = BevGrid::new(Point2::new(0.0, 0.0), 0.4, 10, 10).unwrap();
        let m = Raster::new(grid, 0.8f32).unwrap();
        let got = event_peaks(&m, EventKind::Fork, &EventPeakConfig::default());
        assert_eq!(got.len(), 1);
    }

    #[test]
    fn a_later_header_adds_peaks_only_where_the_first_has_none() {
        let p = |x: f64, prob: f32| EventPoint {
            kind: EventKind::Fork,
            position_in_world: Point2::new(x, 0.0),
            probability: prob,
        };
        // The first header's peak at 0 m; the second's, stronger, 8 m on (the same fork seen
        // where the lines part) and at 40 m (a fork the first missed).
        let got = priority_union(&[vec![p(0.0, 0.6)], vec![p(8.0, 0.9), p(40.0, 0.8)]], 10.0);
        let xs: Vec<f64> = got.iter().map(|e| e.position_in_world.x).collect();
        assert_eq!(xs, vec![0.0, 40.0]);
        // A smaller radius keeps both of the second's.
        assert_eq!(
            priority_union(&[vec![p(0.0, 0.6)], vec![p(8.0, 0.9), p(40.0, 0.8)]], 5.0).len(),
            3
        );
        // Within one list nothing is dropped (its own suppression already ran).
        assert_eq!(
            priority_union(&[vec![p(0.0, 0.6), p(1.0, 0.5)]], 10.0).len(),
            2
        );
    }

    #[test]
    fn peaks_of_an_ensemble_follow_priority_or_the_maximum() {
        // Header 1 sees a fork at pixel 20; header 2 sees it at 40 (8 m on), stronger.
        let a = map_with(&[(20, 10, 0.6)]);
        let b = map_with(&[(40, 10, 0.9)]);
        let zero = Raster::new(*a.grid(), 0.0f32).unwrap();
        let max: Vec<f32> = a
            .data()
            .iter()
            .zip(b.data())
            .map(|(x, y)| x.max(*y))
            .collect();
        let maps = EventMaps {
            fork: Raster::from_vec(*a.grid(), max).unwrap(),
            merge: zero.clone(),
            by_head: vec![(a.clone(), zero.clone()), (b, zero)],
        };
        let cfg = EventPeakConfig::default();
        assert_eq!(maps.peaks(&cfg).len(), 2, "the maximum keeps both");
        let pri = EventPeakConfig {
            priority_m: Some(10.0),
            ..cfg
        };
        let got = maps.peaks(&pri);
        assert_eq!(got.len(), 1, "{got:?}");
        let expect = a.grid().world_from_pixel_centre(20, 10);
        assert!((got[0].position_in_world - expect).norm() < 1e-9);
    }
}
