use crate::counts::{Counts, ThresholdCounts};
use crate::error::{MetricsError, Result};
use crate::events::{EventCounts, events_at_radii, match_events};
use crate::index::SegmentIndex;
use crate::report::Report;
use dagmap_geom::{Point2, Polyline, Vector2};
use dagmap_graph::LaneGraph;
use serde::{Deserialize, Serialize};

/// Settings of the metrics. Distances are in pixels of the evaluated raster; the resolution
/// turns them into metres (the graphs are in metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MetricsConfig {
    /// Thresholds `tau` in pixels (paper: 2, 3, 5, 10 px).
    pub thresholds_px: Vec<f64>,
    /// Metres per pixel (paper: 0.05).
    pub metres_per_pixel: f64,
    /// Longest densified piece in pixels (paper: 1 px).
    pub densify_px: f64,
    /// Radius of the topology assignment in pixels (paper: 20 px).
    pub topology_radius_px: f64,
    /// Radius for matching fork and merge events in pixels (ours: 40 px = 2 m at 5 cm/px, since
    /// a fork or merge point is only defined to about a metre along the road).
    pub event_radius_px: f64,
    /// Radii (metres) at which forks and merges are also matched one to one, whatever the
    /// resolution (issue 19: 2, 5 and 10 m).
    pub event_radii_m: Vec<f64>,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self {
            thresholds_px: vec![2.0, 3.0, 5.0, 10.0],
            metres_per_pixel: dagmap_geom::DEFAULT_METRES_PER_PIXEL,
            densify_px: 1.0,
            topology_radius_px: 20.0,
            event_radius_px: 40.0,
            event_radii_m: vec![2.0, 5.0, 10.0],
        }
    }
}

impl MetricsConfig {
    /// Check every setting.
    pub fn validate(&self) -> Result<()> {
        let pos = |what: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(MetricsError::InvalidConfig { what, value: v })
            }
        };
        pos("metres_per_pixel", self.metres_per_pixel)?;
        pos("densify_px", self.densify_px)?;
        pos("topology_radius_px", self.topology_radius_px)?;
        pos("event_radius_px", self.event_radius_px)?;
        if self.thresholds_px.is_empty() {
            return Err(MetricsError::InvalidConfig {
                what: "thresholds_px (empty)",
                value: 0.0,
            });
        }
        for &t in &self.thresholds_px {
            pos("thresholds_px", t)?;
        }
        for &r in &self.event_radii_m {
            pos("event_radii_m", r)?;
        }
        Ok(())
    }
}

/// For every densified piece of `from`: its length, its distance to the nearest line of
/// `to` (infinite beyond `radius`), and the per-line distances within `radius`.
struct Sweep {
    /// Total length of `from`.
    total: f64,
    /// Length within each threshold.
    matched: Vec<f64>,
    /// overlap[i][j]: length of line i of `from` within the topology radius of line j of `to`.
    overlap: Vec<Vec<f64>>,
}

/// Measure every densified piece of `from` against `to`: lengths within each threshold and,
/// when `topo_m` is given, per-line overlaps within that radius.
///
/// Pieces are processed in chunks about two index cells long: the candidate segments of `to`
/// near a chunk are gathered once, then each piece is measured against those few.
fn sweep(
    from: &[&Polyline],
    to: &mut SegmentIndex,
    n_to: usize,
    thresholds_m: &[f64],
    topo_m: Option<f64>,
    piece_m: f64,
    radius_m: f64,
) -> Sweep {
    let mut total = 0.0;
    let mut matched = vec![0.0; thresholds_m.len()];
    let mut overlap = vec![vec![0.0; if topo_m.is_some() { n_to } else { 0 }]; from.len()];
    let mut cands = Vec::new();
    let mut prepared = Vec::new();
    let thresholds2: Vec<f64> = thresholds_m.iter().map(|t| t * t).collect();
    let topo2 = topo_m.map(|r| r * r);
    let mut query_id = 0u32;
    let chunk_m = (to.cell * 2.0).max(piece_m);
    for (li, line) in from.iter().enumerate() {
        for (a, b) in line.segments() {
            let seg_len = (b - a).norm();
            let n = (seg_len / piece_m).ceil().max(1.0) as usize;
            let len = seg_len / n as f64;
            let step = (b - a) / n as f64;
            let per_chunk = ((chunk_m / len).floor() as usize).max(1);
            let mut k0 = 0;
            while k0 < n {
                let k1 = (k0 + per_chunk).min(n);
                let ca = a + step * k0 as f64;
                let cb = a + step * k1 as f64;
                query_id = query_id.wrapping_add(1).max(1);
                to.candidates(ca, cb, radius_m, query_id, &mut cands);
                // Group candidates by line, so per-line minima need no scratch arrays, and
                // precompute what squared point-segment distances need (no sqrt, no division
                // per piece).
                cands.sort_unstable_by_key(|c| c.2);
                prepared.clear();
                prepared.extend(cands.iter().map(|&(s0, s1, l)| {
                    let ab = s1 - s0;
                    let n2 = ab.norm_squared();
                    (s0, ab, if n2 > 0.0 { 1.0 / n2 } else { 0.0 }, l)
                }));
                let d2_of = |mid: Point2, s0: Point2, ab: Vector2, inv: f64| {
                    let ap = mid - s0;
                    let t = (ap.dot(&ab) * inv).clamp(0.0, 1.0);
                    (ap - ab * t).norm_squared()
                };
                for k in k0..k1 {
                    let mid = a + step * (k as f64 + 0.5);
                    let mut best2 = f64::INFINITY;
                    if let Some(r2) = topo2 {
                        let mut line_best2 = f64::INFINITY;
                        for (ci, &(s0, ab, inv, l)) in prepared.iter().enumerate() {
                            let d2 = d2_of(mid, s0, ab, inv);
                            best2 = best2.min(d2);
                            line_best2 = line_best2.min(d2);
                            if prepared.get(ci + 1).is_none_or(|next| next.3 != l) {
                                if line_best2 <= r2 {
                                    overlap[li][l as usize] += len;
                                }
                                line_best2 = f64::INFINITY;
                            }
                        }
                    } else {
                        for &(s0, ab, inv, _) in &prepared {
                            best2 = best2.min(d2_of(mid, s0, ab, inv));
                        }
                    }
                    total += len;
                    for (m, &t2) in matched.iter_mut().zip(&thresholds2) {
                        if best2 <= t2 {
                            *m += len;
                        }
                    }
                }
                k0 = k1;
            }
        }
    }
    Sweep {
        total,
        matched,
        overlap,
    }
}

/// The largest coordinate (metres, either axis) a scored vertex may have: beyond any projected
/// CRS on Earth (UTM northings reach 10 000 km).
pub const MAX_SCORE_COORDINATE_M: f64 = 1e8;
/// The most index segments (one per `radius` of line) scoring may build, about 1.3 GB.
pub const MAX_SCORE_INDEX_SEGMENTS: f64 = 3e7;
/// The most densified pieces (one per `densify_px` of line, both ways) scoring may measure,
/// a few minutes of work.
pub const MAX_SCORE_PIECES: f64 = 2e9;

/// Refuse inputs whose scoring would not fit in memory or time: non-finite or absurd
/// coordinates, or more index segments / pieces than the caps (class 2 of docs/reliability.md).
fn check_work(
    pred: &[&Polyline],
    gt: &[&Polyline],
    radius_m: f64,
    max_t_m: f64,
    piece_m: f64,
) -> Result<()> {
    let mut pieces = 0.0;
    let mut index_segments = 0.0;
    for (set, lines, cell) in [
        ("prediction", pred, max_t_m),
        ("ground truth", gt, radius_m),
    ] {
        let cell = cell.max(1e-6);
        for (line, pl) in lines.iter().enumerate() {
            for (vertex, p) in pl.points().iter().enumerate() {
                if !(p.x.is_finite()
                    && p.y.is_finite()
                    && p.x.abs() <= MAX_SCORE_COORDINATE_M
                    && p.y.abs() <= MAX_SCORE_COORDINATE_M)
                {
                    return Err(MetricsError::Coordinate {
                        set,
                        line,
                        vertex,
                        x: p.x,
                        y: p.y,
                    });
                }
            }
            for (a, b) in pl.segments() {
                let len = (b - a).norm();
                pieces += (len / piece_m).ceil().max(1.0);
                index_segments += (len / cell).ceil().max(1.0);
            }
        }
    }
    for (what, n, max) in [
        ("densified pieces", pieces, MAX_SCORE_PIECES),
        ("index segments", index_segments, MAX_SCORE_INDEX_SEGMENTS),
    ] {
        if n > max {
            return Err(MetricsError::TooMuchWork { what, n, max });
        }
    }
    Ok(())
}

/// Score predicted against ground-truth polylines (no events): precision/recall lengths and
/// topology. Both sets are in metres.
pub fn score_polylines(
    pred: &[&Polyline],
    gt: &[&Polyline],
    config: &MetricsConfig,
) -> Result<Counts> {
    config.validate()?;
    let mpp = config.metres_per_pixel;
    let thresholds_m: Vec<f64> = config.thresholds_px.iter().map(|t| t * mpp).collect();
    let topo_m = config.topology_radius_px * mpp;
    let max_t = thresholds_m.iter().copied().fold(0.0, f64::max);
    let radius = max_t.max(topo_m);
    let piece = config.densify_px * mpp;
    check_work(pred, gt, radius, max_t, piece)?;
    let mut gt_index = SegmentIndex::new(gt, radius);
    let mut pred_index = SegmentIndex::new(pred, max_t);
    let p = sweep(
        pred,
        &mut gt_index,
        gt.len(),
        &thresholds_m,
        Some(topo_m),
        piece,
        radius,
    );
    let r = sweep(
        gt,
        &mut pred_index,
        pred.len(),
        &thresholds_m,
        None,
        piece,
        max_t,
    );
    // Topology: each predicted polyline goes to the GT boundary it overlaps most.
    let mut assigned = vec![0usize; gt.len()];
    let mut unassigned = 0;
    for row in &p.overlap {
        let best = row
            .iter()
            .enumerate()
            .filter(|(_, v)| **v > 0.0)
            .max_by(|a, b| a.1.total_cmp(b.1));
        match best {
            Some((j, _)) => assigned[j] += 1,
            None => unassigned += 1,
        }
    }
    Ok(Counts {
        images: 1,
        pred_length_m: p.total,
        gt_length_m: r.total,
        thresholds: config
            .thresholds_px
            .iter()
            .zip(p.matched.iter().zip(&r.matched))
            .map(|(&t, (&pm, &gm))| ThresholdCounts {
                threshold_px: t,
                pred_matched_m: pm,
                gt_matched_m: gm,
            })
            .collect(),
        gt_boundaries: gt.len(),
        gt_topology_correct: assigned.iter().filter(|&&a| a == 1).count(),
        pred_unassigned: unassigned,
        forks: EventCounts::default(),
        merges: EventCounts::default(),
        events_by_radius: Vec::new(),
    })
}

/// Score one predicted lane graph against its ground truth: lengths, topology and events.
///
/// The polylines are the graphs' boundaries ([`LaneGraph::to_boundaries`]): a forked boundary
/// starts at its fork vertex, so a fork is one polyline per branch, as the paper counts them.
pub fn score_pair(pred: &LaneGraph, gt: &LaneGraph, config: &MetricsConfig) -> Result<Counts> {
    let pred_b = pred.to_boundaries();
    let gt_b = gt.to_boundaries();
    let pl: Vec<&Polyline> = pred_b.iter().map(|b| &b.polyline).collect();
    let gl: Vec<&Polyline> = gt_b.iter().map(|b| &b.polyline).collect();
    let mut counts = score_polylines(&pl, &gl, config)?;
    let r = config.event_radius_px * config.metres_per_pixel;
    let pos = |g: &LaneGraph, it: &mut dyn Iterator<Item = usize>| {
        it.map(|v| g.vertex(v).position).collect::<Vec<_>>()
    };
    counts.forks = match_events(&pos(pred, &mut pred.forks()), &pos(gt, &mut gt.forks()), r);
    counts.merges = match_events(
        &pos(pred, &mut pred.merges()),
        &pos(gt, &mut gt.merges()),
        r,
    );
    counts.events_by_radius = events_at_radii(pred, gt, &config.event_radii_m);
    Ok(counts)
}

/// Pools counts over a test set and reports once.
#[derive(Clone, Debug, Default)]
pub struct Evaluator {
    config: MetricsConfig,
    total: Counts,
    per_image: Vec<Counts>,
}

impl Evaluator {
    /// A new evaluator.
    pub fn new(config: MetricsConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            ..Self::default()
        })
    }

    /// Score one image pair and add it.
    pub fn add(&mut self, pred: &LaneGraph, gt: &LaneGraph) -> Result<&Counts> {
        let c = score_pair(pred, gt, &self.config)?;
        self.total.add(&c)?;
        self.per_image.push(c);
        Ok(&self.per_image[self.per_image.len() - 1])
    }

    /// The pooled counts.
    pub fn counts(&self) -> &Counts {
        &self.total
    }

    /// The counts of each image, in the order added.
    pub fn per_image(&self) -> &[Counts] {
        &self.per_image
    }

    /// The pooled report (the paper's way).
    pub fn report(&self) -> Report {
        Report::from_counts(&self.total, self.config.metres_per_pixel)
    }

    /// Precision, recall and F1 averaged over images instead of pooled (not the paper's way;
    /// for comparison). Images without any predicted (or GT) length are left out of the
    /// precision (or recall) mean.
    pub fn report_per_image_mean(&self) -> Report {
        Report::mean_of(&self.per_image, self.config.metres_per_pixel)
    }
}
