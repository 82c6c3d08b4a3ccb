//! "No evidence, no line": where a predicted lane graph has LiDAR returns under it, and how much
//! paint (issue 24; docs/inference.md, "Evidence").
//!
//! The paper maps dense, aggregated highway scans, where every pixel has returns. Real surveys
//! have gaps (a single pass, occlusions, the edge of the sensor's range), and a network trained
//! on dense scans continues lines across them. [`Evidence`] is built from the raster the network
//! saw: a pixel with intensity above 0 holds at least one return (the rasterizer writes 0
//! where none landed). From it:
//! - [`LaneGraph::evidence_only`] cuts every boundary where it runs more than
//!   [`EvidenceConfig::max_gap_m`] from the nearest return, and drops what is left shorter than
//!   [`EvidenceConfig::min_piece_m`];
//! - [`Evidence::boundary`] gives each boundary and vertex a figure a reviewer can sort by: the
//!   share of pixels with returns around it (`support`) and the paint contrast (intensity on
//!   the line against beside it).

use crate::{LaneGraph, Result};
use dagmap_geom::{Point2, Polyline, Raster, Vector2, distance_transform};
use serde::{Deserialize, Serialize};

/// Settings of the evidence rule.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EvidenceConfig {
    /// A point of a boundary is supported when a return lies within this distance (metres).
    /// 2 m is the evaluation's own rule for observed road (a 1 m cell with one return, gaps up
    /// to 2 m bridged, `dagmap map --gt` on a sensor log) and the bound issue 24 puts on a
    /// predicted vertex; it cuts a line that crosses more than 4 m of empty raster.
    pub max_gap_m: f64,
    /// Pieces of a cut boundary shorter than this (metres) are dropped.
    pub min_piece_m: f64,
    /// Boundaries are tested every this many metres.
    pub spacing_m: f64,
    /// Radius (metres) around a vertex in which `support` counts pixels with returns.
    pub support_radius_m: f64,
    /// Half-width (metres) of the band on the line in which paint intensity is averaged.
    pub paint_band_m: f64,
    /// Distance (metres) across the line, on both sides, where the background is sampled.
    pub background_offset_m: f64,
}

impl Default for EvidenceConfig {
    fn default() -> Self {
        Self {
            max_gap_m: 2.0,
            min_piece_m: 2.0,
            spacing_m: 0.25,
            support_radius_m: 0.5,
            paint_band_m: 0.1,
            background_offset_m: 0.6,
        }
    }
}

/// What the raster says about where there are returns.
#[derive(Clone, Debug)]
pub struct Evidence {
    /// The BEV intensity (0: no return).
    intensity: Raster<u8>,
    /// Distance (metres) from each pixel to the nearest pixel with a return.
    gap_m: Raster<f32>,
}

/// The evidence figures of one boundary.
#[derive(Clone, Debug, PartialEq)]
pub struct BoundaryEvidence {
    /// Share of the boundary's length within [`EvidenceConfig::max_gap_m`] of a return.
    pub observed_share: f64,
    /// Mean paint contrast along the boundary: the mean intensity on the line minus the mean of
    /// returns beside it, over 255 (in -1..1; painted lines on asphalt are well above 0).
    pub paint_contrast: f64,
    /// Per vertex: the share of pixels with returns within
    /// [`EvidenceConfig::support_radius_m`].
    pub support: Vec<f32>,
    /// Per vertex: the paint contrast at it.
    pub contrast: Vec<f32>,
}

impl Evidence {
    /// Evidence from a BEV intensity raster (a pixel above 0 holds a return).
    pub fn from_intensity(intensity: &Raster<u8>) -> Self {
        let mpp = intensity.grid().metres_per_pixel as f32;
        let seen = intensity.map(|&v| v > 0);
        let gap_m = distance_transform(&seen).map(|&d| d * mpp);
        Self {
            intensity: intensity.clone(),
            gap_m,
        }
    }

    /// The raster the evidence comes from.
    pub fn intensity(&self) -> &Raster<u8> {
        &self.intensity
    }

    /// Distance (metres) from `p_in_world` to the nearest return; infinity outside the raster.
    pub fn gap_at(&self, p_in_world: Point2) -> f64 {
        match self.pixel(p_in_world) {
            Some((c, r)) => f64::from(self.gap_m.data()[r * self.gap_m.width() + c]),
            None => f64::INFINITY,
        }
    }

    /// Whether `p_in_world` is within `config.max_gap_m` of a return.
    pub fn observed(&self, p_in_world: Point2, config: &EvidenceConfig) -> bool {
        self.gap_at(p_in_world) <= config.max_gap_m
    }

    fn pixel(&self, p_in_world: Point2) -> Option<(usize, usize)> {
        let q = self.intensity.grid().pixel_from_world(p_in_world);
        let (w, h) = (
            self.intensity.width() as f64,
            self.intensity.height() as f64,
        );
        (q.x >= 0.0 && q.y >= 0.0 && q.x < w && q.y < h).then(|| (q.x as usize, q.y as usize))
    }

    /// Pixels within `radius_m` of `p_in_world`: (count, with a return, mean intensity of
    /// those with one).
    fn disk(&self, p_in_world: Point2, radius_m: f64) -> (usize, usize, f64) {
        let g = self.intensity.grid();
        let q = g.pixel_from_world(p_in_world);
        let r = (radius_m / g.metres_per_pixel).max(0.5);
        let (w, h) = (
            self.intensity.width() as i64,
            self.intensity.height() as i64,
        );
        let (c0, c1) = ((q.x - r).floor() as i64, (q.x + r).ceil() as i64);
        let (r0, r1) = ((q.y - r).floor() as i64, (q.y + r).ceil() as i64);
        let (mut n, mut hit, mut sum) = (0usize, 0usize, 0.0);
        for row in r0.max(0)..r1.min(h) {
            for col in c0.max(0)..c1.min(w) {
                let (dx, dy) = (col as f64 + 0.5 - q.x, row as f64 + 0.5 - q.y);
                if dx * dx + dy * dy > r * r {
                    continue;
                }
                n += 1;
                let v = self.intensity.data()[row as usize * w as usize + col as usize];
                if v > 0 {
                    hit += 1;
                    sum += f64::from(v);
                }
            }
        }
        (n, hit, if hit > 0 { sum / hit as f64 } else { 0.0 })
    }

    /// Share of pixels with a return within `config.support_radius_m` of `p_in_world`.
    pub fn support_at(&self, p_in_world: Point2, config: &EvidenceConfig) -> f64 {
        let (n, hit, _) = self.disk(p_in_world, config.support_radius_m);
        if n == 0 { 0.0 } else { hit as f64 / n as f64 }
    }

    /// Paint contrast at `p_in_world` across `normal` (unit): mean intensity within
    /// `paint_band_m` minus the mean at `background_offset_m` on both sides, over 255; 0 where
    /// either has no return.
    pub fn contrast_at(&self, p_in_world: Point2, normal: Vector2, config: &EvidenceConfig) -> f64 {
        let (_, on_hits, on) = self.disk(p_in_world, config.paint_band_m);
        let mut side = (0usize, 0.0);
        for s in [-1.0, 1.0] {
            let (_, hits, mean) = self.disk(
                p_in_world + normal * (s * config.background_offset_m),
                config.paint_band_m,
            );
            side.0 += hits;
            side.1 += mean * hits as f64;
        }
        if on_hits == 0 || side.0 == 0 {
            return 0.0;
        }
        (on - side.1 / side.0 as f64) / 255.0
    }

    /// The evidence figures of `line` (world frame).
    pub fn boundary(&self, line: &Polyline, config: &EvidenceConfig) -> BoundaryEvidence {
        let pts = line.points();
        let normal_at = |k: usize| {
            let (a, b) = if k + 1 < pts.len() {
                (pts[k], pts[k + 1])
            } else {
                (pts[k - 1], pts[k])
            };
            let d = b - a;
            let n = d.norm();
            if n > 0.0 {
                Vector2::new(-d.y / n, d.x / n)
            } else {
                Vector2::new(0.0, 1.0)
            }
        };
        let support = pts
            .iter()
            .map(|&p| self.support_at(p, config) as f32)
            .collect();
        let contrast = (0..pts.len())
            .map(|k| self.contrast_at(pts[k], normal_at(k), config) as f32)
            .collect();
        let (mut total, mut seen, mut paint) = (0.0, 0.0, 0.0);
        for (a, b) in line.segments() {
            let len = (b - a).norm();
            let n = (len / config.spacing_m).ceil().max(1.0) as usize;
            let piece = len / n as f64;
            let normal = if len > 0.0 {
                Vector2::new(-(b - a).y / len, (b - a).x / len)
            } else {
                Vector2::new(0.0, 1.0)
            };
            for k in 0..n {
                let p = a + (b - a) * ((k as f64 + 0.5) / n as f64);
                total += piece;
                if self.observed(p, config) {
                    seen += piece;
                }
                paint += piece * self.contrast_at(p, normal, config);
            }
        }
        BoundaryEvidence {
            observed_share: if total > 0.0 { seen / total } else { 0.0 },
            paint_contrast: if total > 0.0 { paint / total } else { 0.0 },
            support,
            contrast,
        }
    }
}

impl LaneGraph {
    /// This graph cut to where there is evidence: every boundary is sampled every
    /// `config.spacing_m` and cut where it runs more than `config.max_gap_m` from the nearest
    /// return; pieces shorter than `config.min_piece_m` are dropped. A fork or merge whose point
    /// lies in a gap is lost with it (its pieces become plain boundaries). Vertices keep their
    /// confidence; no kept vertex lies farther than `config.max_gap_m` from a return. A graph
    /// with evidence everywhere is returned unchanged.
    pub fn evidence_only(&self, evidence: &Evidence, config: &EvidenceConfig) -> Result<LaneGraph> {
        if self.holds_everywhere(|p| evidence.observed(p, config), config.spacing_m) {
            return Ok(self.clone());
        }
        // Cut points are interpolated between samples `spacing_m` apart, and the distance to the
        // nearest return changes by at most that between them: testing against the gap less
        // one spacing keeps every kept point within `max_gap_m`.
        let strict = config.max_gap_m - config.spacing_m;
        self.cut_where(
            |p| evidence.gap_at(p) <= strict,
            config.spacing_m,
            config.min_piece_m,
        )
    }

    /// Whether `keep` holds at every vertex of every boundary and between them, sampled at most
    /// `spacing_m` apart (the test for a graph a cut leaves unchanged).
    fn holds_everywhere(&self, keep: impl Fn(Point2) -> bool, spacing_m: f64) -> bool {
        self.to_boundaries().iter().all(|b| {
            b.polyline.segments().all(|(a, c)| {
                let n = ((c - a).norm() / spacing_m).ceil().max(1.0) as usize;
                (0..=n).all(|k| keep(a + (c - a) * (k as f64 / n as f64)))
            })
        })
    }

    /// This graph cut to where `keep` holds: every boundary is sampled every `spacing_m` and
    /// cut between a kept and a dropped sample; pieces shorter than `min_piece_m` are dropped.
    /// A fork or merge whose point is dropped is lost with it. Vertices keep the confidence of
    /// their nearest original vertex. The evidence rule ([`LaneGraph::evidence_only`]) and the
    /// road-surface cut of a sensor log (`dagmap map`, docs/inference.md) both use it.
    pub fn cut_where(
        &self,
        keep: impl Fn(Point2) -> bool,
        spacing_m: f64,
        min_piece_m: f64,
    ) -> Result<LaneGraph> {
        let mut pieces =
            crate::clip_boundaries_to_observed(&self.to_boundaries(), keep, spacing_m, min_piece_m);
        // The clip samples every `spacing_m`; thin each piece back to its corners (1 cm), so
        // the output keeps the decoder's vertex spacing.
        for b in &mut pieces {
            if let Ok(thin) = b.polyline.simplify(0.01) {
                b.polyline = thin;
            }
        }
        let mut cut = LaneGraph::from_boundaries(
            &pieces,
            &crate::AttachOptions {
                tolerance_m: f64::MAX,
            },
        )?;
        // The clip rebuilds vertices from the polylines; give each its nearest original
        // vertex's confidence (cut points lie on a segment of the original).
        cut.take_confidences_of(self);
        Ok(cut)
    }

    /// Give every vertex the confidence of `original`'s nearest vertex (within a few metres):
    /// for graphs rebuilt from `original`'s boundaries, whose vertices lie on its segments.
    pub(crate) fn take_confidences_of(&mut self, original: &LaneGraph) {
        let original: Vec<(Point2, f32)> = original
            .vertices()
            .iter()
            .map(|v| (v.position, v.confidence))
            .collect();
        let cell = 2.0;
        let mut buckets: std::collections::HashMap<(i64, i64), Vec<usize>> =
            std::collections::HashMap::new();
        let key = |p: Point2| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64);
        for (i, (p, _)) in original.iter().enumerate() {
            buckets.entry(key(*p)).or_default().push(i);
        }
        for id in 0..self.num_vertices() {
            let p = self.vertex(id).position;
            let (kx, ky) = key(p);
            let mut best = (f64::INFINITY, 1.0f32);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for &i in buckets.get(&(kx + dx, ky + dy)).into_iter().flatten() {
                        let d = (original[i].0 - p).norm_squared();
                        if d < best.0 {
                            best = (d, original[i].1);
                        }
                    }
                }
            }
            self.set_confidence(id, best.1);
        }
    }

    /// This graph without *hops*: boundaries shorter than `max_m` that both fork from a
    /// boundary and merge into one, the same or another (ours, session 29). No lane line
    /// leaves one line and ends on another (or back on the same) within tens of metres; on
    /// real roads' crops such a boundary is a trace that wandered across a lane
    /// (`docs/inference.md`). Boundaries that forked from or merged into a dropped one become
    /// loose there. Vertices keep their confidences.
    pub fn without_hops(&self, max_m: f64) -> Result<LaneGraph> {
        let boundaries = self.to_boundaries();
        let dropped: std::collections::HashSet<crate::BoundaryId> = boundaries
            .iter()
            .filter(|b| {
                b.parent.is_some() && b.merges_into.is_some() && b.polyline.length() < max_m
            })
            .map(|b| b.id)
            .collect();
        if dropped.is_empty() {
            return Ok(self.clone());
        }
        let kept: Vec<crate::LaneBoundary> = boundaries
            .into_iter()
            .filter(|b| !dropped.contains(&b.id))
            .map(|mut b| {
                if b.parent.is_some_and(|p| dropped.contains(&p)) {
                    b.parent = None;
                }
                if b.merges_into.is_some_and(|m| dropped.contains(&m)) {
                    b.merges_into = None;
                }
                b
            })
            .collect();
        let mut out = LaneGraph::from_boundaries(
            &kept,
            &crate::AttachOptions {
                tolerance_m: f64::MAX,
            },
        )?;
        out.take_confidences_of(self);
        Ok(out)
    }
}

// The ground truth as evaluated: restricted to the road a scan observed (how `dagmap eval`,
// `dagmap map --gt` and `map --along` cut a crop's ground truth).

/// The 1 m cells of a BEV image holding scanned road: `min_share` of their pixels have a
/// return, or a cell within `bridge` cells does (gaps are bridged). The ground truth is
/// restricted to them (a synthetic crop's GT also holds the lines of road no pass scanned: the
/// far carriageway, distant ramps). Aggregated drives: a tenth, one cell; a single sweep is far
/// sparser.
pub fn observed_cells(
    img: &Raster<u8>,
    min_share: f64,
    bridge: i64,
) -> impl Fn(Point2) -> bool + '_ {
    let g = *img.grid();
    let f = ((1.0 / g.metres_per_pixel).round() as usize).max(1);
    let coarse = g.downsampled(f);
    let mut hits = vec![0u32; coarse.num_cells()];
    for r in 0..g.height {
        for c in 0..g.width {
            if img.data()[r * g.width + c] > 0 {
                hits[(r / f) * coarse.width + c / f] += 1;
            }
        }
    }
    let need = ((f * f) as f64 * min_share).ceil().max(1.0) as u32;
    let (cw, ch) = (coarse.width as i64, coarse.height as i64);
    let hit = |c: i64, r: i64| {
        c >= 0 && r >= 0 && c < cw && r < ch && hits[(r * cw + c) as usize] >= need
    };
    let seen: Vec<bool> = (0..ch * cw)
        .map(|k| {
            let (c, r) = (k % cw, k / cw);
            (-bridge..=bridge).any(|dy| (-bridge..=bridge).any(|dx| hit(c + dx, r + dy)))
        })
        .collect();
    move |p: Point2| {
        coarse
            .cell_of_pixel(coarse.pixel_from_world(p))
            .is_some_and(|(c, r)| seen[r * coarse.width + c])
    }
}

/// Observed pieces of ground truth shorter than this (metres) are dropped: slivers at the edge
/// of the scan.
pub const MIN_GT_PIECE_M: f64 = 20.0;

/// Settings of the observed-road cut of a prediction (ours, issue 24; docs/inference.md,
/// "Observed road"): the lines are kept on the 1 m cells the scan saw, by the rule that cuts
/// the evaluated ground truth of an aggregated scan ([`observed_cells`], [`observed_gt`]).
/// The evidence rule ([`EvidenceConfig`]) asks for a return within 2 m, which a single far
/// return meets; this asks for a scanned cell, which the far carriageway of a drive often is
/// not.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ObservedRoadConfig {
    /// A 1 m cell is observed when at least this share of its pixels holds a return...
    pub min_cell_share: f64,
    /// ... or a cell within this many cells does (gaps are bridged).
    pub bridge_cells: u32,
    /// Pieces shorter than this (metres) are dropped, as the ground truth's are
    /// ([`MIN_GT_PIECE_M`]).
    pub min_piece_m: f64,
    /// Boundaries are tested every this many metres.
    pub spacing_m: f64,
}

impl Default for ObservedRoadConfig {
    /// The rule of an aggregated scan, the evaluation's `--observed dense` ([`observed_gt`]):
    /// a tenth of a cell's pixels, gaps of one cell bridged.
    fn default() -> Self {
        Self {
            min_cell_share: 0.1,
            bridge_cells: 1,
            min_piece_m: MIN_GT_PIECE_M,
            spacing_m: 0.25,
        }
    }
}

impl ObservedRoadConfig {
    /// Refuse a share outside `[0, 1]`, a negative piece length and a spacing that is not a
    /// positive number ([`crate::GraphError::Config`] names the field).
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| crate::GraphError::Config { field, reason };
        if !(0.0..=1.0).contains(&self.min_cell_share) {
            return Err(bad(
                "observed_road.min_cell_share",
                format!("{} must be a share in [0, 1]", self.min_cell_share),
            ));
        }
        if !(self.min_piece_m.is_finite() && self.min_piece_m >= 0.0) {
            return Err(bad(
                "observed_road.min_piece_m",
                format!("{} must be a finite number >= 0", self.min_piece_m),
            ));
        }
        if !(self.spacing_m.is_finite() && self.spacing_m > 0.0) {
            return Err(bad(
                "observed_road.spacing_m",
                format!("{} must be a finite number > 0", self.spacing_m),
            ));
        }
        Ok(())
    }
}

impl LaneGraph {
    /// This graph (world frame) kept on the road `img` observed by `config`'s rule
    /// ([`observed_cells`]): cut where it leaves the observed cells, pieces shorter than
    /// `config.min_piece_m` dropped ([`LaneGraph::cut_where`]). A graph that stays on
    /// observed road and has no piece that short is returned unchanged.
    pub fn observed_road_only(
        &self,
        img: &Raster<u8>,
        config: &ObservedRoadConfig,
    ) -> Result<LaneGraph> {
        config.validate()?;
        let keep = observed_cells(img, config.min_cell_share, i64::from(config.bridge_cells));
        let long_enough = self
            .to_boundaries()
            .iter()
            .all(|b| b.polyline.length() >= config.min_piece_m);
        if long_enough && self.holds_everywhere(&keep, config.spacing_m) {
            return Ok(self.clone());
        }
        self.cut_where(keep, config.spacing_m, config.min_piece_m)
    }
}

/// The ground truth of a synthetic crop as evaluated: world frame, observed road only.
pub fn observed_gt(gt_in_pixels: &LaneGraph, img: &Raster<u8>) -> Result<LaneGraph> {
    observed_gt_with(gt_in_pixels, img, 0.1, 1)
}

/// [`observed_gt`] with the thresholds of [`observed_cells`].
pub fn observed_gt_with(
    gt_in_pixels: &LaneGraph,
    img: &Raster<u8>,
    min_share: f64,
    bridge: i64,
) -> Result<LaneGraph> {
    let world = gt_in_pixels.world_from_grid_pixels(img.grid())?;
    world.observed_only(observed_cells(img, min_share, bridge), 0.5, MIN_GT_PIECE_M)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{AttachOptions, LaneBoundary};
    use dagmap_geom::BevGrid;

    /// A 40 m x 10 m raster at 0.1 m/px with returns everywhere except columns in `gap`.
    fn raster(gap: std::ops::Range<usize>) -> Raster<u8> {
        let grid = BevGrid::new(Point2::new(0.0, 10.0), 0.1, 400, 100).expect("grid");
        let mut r = Raster::new(grid, 20u8).expect("raster");
        for row in 0..100 {
            for col in 0..400 {
                if gap.contains(&col) {
                    r.data_mut()[row * 400 + col] = 0;
                } else if (48..52).contains(&row) {
                    r.data_mut()[row * 400 + col] = 200; // paint at y = 5 m
                }
            }
        }
        r
    }

    fn line(y: f64) -> LaneGraph {
        let pl = Polyline::new(vec![Point2::new(0.5, y), Point2::new(39.5, y)]).expect("line");
        LaneGraph::from_boundaries(&[LaneBoundary::new(0, pl)], &AttachOptions::default())
            .expect("graph")
    }

    #[test]
    fn a_band_without_returns_cuts_the_line() {
        let ev = Evidence::from_intensity(&raster(100..200)); // x in [10, 20) m empty
        let cfg = EvidenceConfig::default();
        let cut = line(5.0).evidence_only(&ev, &cfg).expect("cut");
        let b = cut.to_boundaries();
        assert_eq!(b.len(), 2, "one piece on each side of the gap");
        for piece in &b {
            for p in piece.polyline.points() {
                assert!(ev.gap_at(*p) <= cfg.max_gap_m + 1e-9, "{p}");
                assert!(p.x < 12.01 || p.x > 17.99, "{p} in the gap");
            }
        }
    }

    #[test]
    fn full_evidence_leaves_the_graph_unchanged() {
        let ev = Evidence::from_intensity(&raster(0..0));
        let g = line(5.0);
        assert_eq!(
            g.evidence_only(&ev, &EvidenceConfig::default())
                .expect("cut"),
            g
        );
    }

    #[test]
    fn paint_has_contrast_and_bare_asphalt_none() {
        let ev = Evidence::from_intensity(&raster(0..0));
        let cfg = EvidenceConfig::default();
        let on = ev.boundary(&line(5.0).to_boundaries()[0].polyline, &cfg);
        let off = ev.boundary(&line(8.0).to_boundaries()[0].polyline, &cfg);
        assert!(on.paint_contrast > 0.3, "{}", on.paint_contrast);
        assert!(off.paint_contrast.abs() < 0.05, "{}", off.paint_contrast);
        assert!((on.observed_share - 1.0).abs() < 1e-9);
        assert_eq!(on.support.len(), 2);
        assert!(on.support.iter().all(|&s| s > 0.99));
    }

    /// The raster of [`raster`] with returns everywhere, but in columns `sparse` only on one
    /// pixel in 25 (4% of each 1 m cell, none farther than 0.3 m from a return).
    fn sparse_band(sparse: std::ops::Range<usize>) -> Raster<u8> {
        let mut r = raster(0..0);
        for row in 0..100 {
            for col in sparse.clone() {
                if row % 5 != 0 || col % 5 != 0 {
                    r.data_mut()[row * 400 + col] = 0;
                }
            }
        }
        r
    }

    #[test]
    fn a_sparsely_scanned_band_cuts_the_line_by_the_ground_truths_rule_not_the_gap_rule() {
        let img = sparse_band(100..200); // x in [10, 20) m
        let whole = line(5.0);
        let ev = Evidence::from_intensity(&img);
        let by_gap = whole
            .evidence_only(&ev, &EvidenceConfig::default())
            .expect("gap rule");
        assert_eq!(
            by_gap, whole,
            "a return within 0.3 m everywhere: the gap rule keeps it"
        );
        let cut = whole
            .observed_road_only(
                &img,
                &ObservedRoadConfig {
                    min_piece_m: 5.0,
                    ..ObservedRoadConfig::default()
                },
            )
            .expect("cut");
        let pieces = cut.to_boundaries();
        assert_eq!(pieces.len(), 2, "one piece on each side of the band");
        for piece in &pieces {
            for p in piece.polyline.points() {
                // The cells at x in [10, 11) and [19, 20) are bridged by their neighbours.
                assert!(p.x < 11.3 || p.x > 18.7, "{p} in the band");
            }
        }
        // The ground truth (in pixels) is cut the same way; both pieces are under its 20 m.
        let in_pixels = Polyline::new(vec![
            img.grid().pixel_from_world(Point2::new(0.5, 5.0)),
            img.grid().pixel_from_world(Point2::new(39.5, 5.0)),
        ])
        .expect("line");
        let gt = LaneGraph::from_boundaries(
            &[LaneBoundary::new(0, in_pixels)],
            &AttachOptions::default(),
        )
        .expect("graph");
        let gt_cut = observed_gt_with(&gt, &img, 0.1, 1)
            .expect("gt")
            .to_boundaries();
        let ours = whole
            .observed_road_only(&img, &ObservedRoadConfig::default())
            .expect("cut")
            .to_boundaries();
        assert_eq!(
            gt_cut.len(),
            1,
            "the 10.5 m piece is under 20 m, the other is not"
        );
        assert_eq!(ours.len(), 1);
        let (a, b) = (gt_cut[0].polyline.length(), ours[0].polyline.length());
        assert!((a - b).abs() < 0.5, "ground truth {a} m, prediction {b} m");
        let sparse = ObservedRoadConfig {
            min_cell_share: 0.0,
            bridge_cells: 2,
            ..ObservedRoadConfig::default()
        };
        let kept = whole.observed_road_only(&img, &sparse).expect("sparse");
        assert_eq!(kept, whole, "one return a cell: the band counts as scanned");
    }

    #[test]
    fn observed_road_keeps_a_scanned_graph_and_drops_pieces_under_the_minimum() {
        let img = raster(0..0);
        let whole = line(5.0);
        let cfg = ObservedRoadConfig::default();
        assert_eq!(whole.observed_road_only(&img, &cfg).expect("kept"), whole);
        let short = LaneGraph::from_boundaries(
            &[LaneBoundary::new(
                0,
                Polyline::new(vec![Point2::new(1.0, 5.0), Point2::new(11.0, 5.0)]).expect("line"),
            )],
            &AttachOptions::default(),
        )
        .expect("graph");
        assert_eq!(
            short
                .observed_road_only(&img, &cfg)
                .expect("dropped")
                .to_boundaries()
                .len(),
            0,
            "10 m is under the ground truth's 20 m"
        );
        let bad = ObservedRoadConfig {
            min_cell_share: 1.5,
            ..cfg
        };
        assert!(whole.observed_road_only(&img, &bad).is_err());
    }
}
