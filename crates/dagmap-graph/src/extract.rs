//! Topology extraction (DAGMapper, "Topology Extraction", and the DT's uses in "Distance
//! Transform Network"), generic over any [`VertexPredictor`]: initial vertices at the free ends
//! of D's skeleton, Algorithm 1 from them, recovery from what the graph leaves uncovered, then
//! our clean-up chain (dedupe, stitch, attach, through lines, ridge). Also the paper's DT baseline (threshold,
//! binarize, skeletonize), from the same D.
//!
//! Nothing here knows about networks: `dagmap-nn` supplies D and a predictor built on its
//! headers, a test supplies [`crate::GroundTruthPredictor`] or a closure.

use crate::{
    AttachLooseConfig, AttachOptions, DecodeStats, DecoderConfig, DuplicateConfig, EventMaps,
    EventPeakConfig, EventPoint, EvidenceConfig, GraphError, LaneBoundary, LaneGraph, Result,
    RidgeConfig, StitchConfig, ThroughConfig, Vertex, VertexPredictor, VertexState, decode,
    infer_topology,
};
use dagmap_geom::{
    BevGrid, NodeKind, Point2, Raster, SkeletonPath, draw_polyline_with, skeleton_endpoints,
    skeletonize, trace_skeleton,
};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Settings of [`extract_topology`]. Distances in pixels are pixels of D's grid (the input
/// image's) unless named otherwise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ExtractConfig {
    /// D above this counts as "on a lane boundary" when binarizing (D is `8 - d` at H/4, so 6
    /// keeps a band of 2 feature pixels on either side).
    pub dt_threshold: f32,
    /// Skeleton paths shorter than this (pixels) are dropped as spurs.
    pub min_path_px: f64,
    /// Pixels over which a skeleton end point's heading is measured.
    pub endpoint_lookahead_px: usize,
    /// Keep only initial vertices heading along the image's columns (+u, the direction of travel
    /// in crops cut along a drive). Off, both ends of every skeleton path start a trace.
    pub forward_only: bool,
    /// The R of the ablation: trace the DT regions the first pass missed.
    pub recovery: bool,
    /// A DT pixel within this distance of a traced boundary counts as covered.
    pub recovery_radius_px: f64,
    /// Uncovered skeleton paths shorter than this are not traced.
    pub recovery_min_px: f64,
    /// Recovery repeats, on what the graph so far leaves uncovered, up to this many rounds
    /// (ours; the paper describes one pass): a recovery trace that ends early leaves the rest of
    /// its line for the next round.
    pub recovery_rounds: usize,
    /// Recovery also starts at skeleton ends that are junctions (ours): an uncovered branch
    /// often still touches what is left of its parent's band, so its upstream end is a
    /// junction, not a free end, and the paper's rule gives it no initial vertex.
    pub recovery_from_junctions: bool,
    /// With [`Self::recovery_from_junctions`], such a start moves this many pixels along its
    /// path, away from the junction (ours, session 25): where a diverging line leaves the
    /// line already traced, the uncovered skeleton starts in the blob between the two, and
    /// the heading measured there points off both. 0 starts at the junction; 10 (1 m at the
    /// default 10 cm) was chosen on the dev sets (docs/inference.md).
    pub recovery_junction_skip_px: usize,
    /// After recovery, cut the leading and trailing stretches of boundaries that retrace
    /// another (ours: a recovery trace often starts on a traced line and follows it).
    pub dedupe: Option<DuplicateConfig>,
    /// Algorithm 1's settings.
    pub decoder: DecoderConfig,
    /// Join traces that continue one another and drop short stubs, after recovery (ours, not
    /// the paper's: a false Terminate or a recovery trace otherwise cuts one boundary in two).
    pub stitch: Option<StitchConfig>,
    /// Then give loose ends their topology: a trace starting (ending) beside another's interior
    /// forks from (merges into) it (ours: recovery traces a branch from the end of D's skeleton
    /// left uncovered beside its parent).
    pub attach: Option<AttachLooseConfig>,
    /// How the predictor's event maps (if it has them: `dagmap-nn`'s event header) become
    /// event points, which anchor the attachment ([`LaneGraph::attached_at_events`]); `None`
    /// ignores the maps.
    pub events: Option<EventPeakConfig>,
    /// After the attachment, choose at every fork and merge which line goes on through it as
    /// highway paint runs (ours, issue 19: the trace follows whichever line it happens to,
    /// [`LaneGraph::with_through_lines`], docs/inference.md); `None` keeps the traces' choice.
    pub through: Option<ThroughConfig>,
    /// After that, drop boundaries shorter than this (metres) that both fork from a boundary
    /// and merge into one ([`LaneGraph::without_hops`]; session 29); `None` (default) keeps
    /// them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hop_max_m: Option<f64>,
    /// Last, move every vertex across its boundary towards D's ridge (ours: D's level sets
    /// locate a line to a fraction of its H/4 cell). Off by default: it helps a model whose
    /// position header is less precise than its D and hurts one whose header is more precise,
    /// so each model's weight is fitted on its training crops (`dagmap calibrate`,
    /// [`crate::RidgeFit`], docs/inference.md).
    pub ridge: Option<RidgeConfig>,
}

impl Default for ExtractConfig {
    fn default() -> Self {
        Self {
            dt_threshold: 6.0,
            min_path_px: 40.0,
            endpoint_lookahead_px: 12,
            forward_only: true,
            recovery: true,
            recovery_radius_px: 15.0,
            recovery_min_px: 150.0,
            recovery_rounds: 3,
            recovery_from_junctions: true,
            recovery_junction_skip_px: 10,
            dedupe: Some(DuplicateConfig::default()),
            decoder: DecoderConfig {
                max_steps: 400,
                max_boundaries: 200,
                coverage_cell_px: 8.0,
                loop_patience_m: 6.0,
                fork_grace_steps: 4,
                merge_tolerance_m: 1.0,
                one_branch_per_run: false,
            },
            stitch: Some(StitchConfig::default()),
            attach: Some(AttachLooseConfig::default()),
            events: Some(EventPeakConfig::default()),
            through: Some(ThroughConfig::default()),
            hop_max_m: None,
            ridge: None,
        }
    }
}

fn bad(field: &'static str, reason: String) -> GraphError {
    GraphError::Config { field, reason }
}

fn non_negative(field: &'static str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(bad(field, format!("{v} must be a finite number >= 0")))
    }
}

fn positive(field: &'static str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(field, format!("{v} must be a finite number > 0")))
    }
}

impl ExtractConfig {
    /// Refuse settings that would extract garbage or never finish ([`GraphError::Config`] names
    /// the field): distances and thresholds finite and in range, counts at least 1 where zero
    /// would stop the work.
    pub fn validate(&self) -> Result<()> {
        non_negative("dt_threshold", f64::from(self.dt_threshold))?;
        non_negative("min_path_px", self.min_path_px)?;
        non_negative("recovery_radius_px", self.recovery_radius_px)?;
        non_negative("recovery_min_px", self.recovery_min_px)?;
        for (field, n) in [
            ("endpoint_lookahead_px", self.endpoint_lookahead_px),
            ("decoder.max_steps", self.decoder.max_steps),
        ] {
            if n == 0 {
                return Err(bad(field, "must be at least 1".into()));
            }
        }
        positive("decoder.coverage_cell_px", self.decoder.coverage_cell_px)?;
        non_negative("decoder.merge_tolerance_m", self.decoder.merge_tolerance_m)?;
        if let Some(th) = &self.through {
            th.validate()?;
        }
        Ok(())
    }
}

impl EvidenceConfig {
    /// Refuse settings that would loop or cut nothing sensible ([`GraphError::Config`] names the
    /// field): a sample spacing of 0 would never finish, one at or above the gap could step over
    /// it.
    pub fn validate(&self) -> Result<()> {
        positive("evidence.max_gap_m", self.max_gap_m)?;
        positive("evidence.spacing_m", self.spacing_m)?;
        if self.spacing_m >= self.max_gap_m {
            return Err(bad(
                "evidence.spacing_m",
                format!(
                    "{} must be below max_gap_m ({})",
                    self.spacing_m, self.max_gap_m
                ),
            ));
        }
        non_negative("evidence.min_piece_m", self.min_piece_m)?;
        non_negative("evidence.support_radius_m", self.support_radius_m)?;
        non_negative("evidence.paint_band_m", self.paint_band_m)?;
        non_negative("evidence.background_offset_m", self.background_offset_m)?;
        Ok(())
    }
}

/// Seconds spent in each stage of [`extract_topology`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ExtractTimes {
    /// Binarizing and skeletonizing D; initial vertices.
    pub initial_s: f64,
    /// Algorithm 1 from the initial vertices.
    pub decode_s: f64,
    /// Recovery (coverage, skeleton of the rest, more decoding) and the clean-up chain.
    pub recovery_s: f64,
}

/// What [`extract_topology`] returns.
#[derive(Clone, Debug)]
pub struct Extracted {
    /// The lane graph, in the world frame of D's grid.
    pub graph: LaneGraph,
    /// The event maps' peaks the attachment was anchored at (empty without maps).
    pub events: Vec<EventPoint>,
    /// The initial vertices the first pass started from.
    pub initial: Vec<Vertex>,
    /// The initial vertices of every recovery round; empty without recovery.
    pub recovery_starts: Vec<Vertex>,
    /// Decoder statistics of the first pass and, with recovery, of all rounds together.
    pub stats: Vec<DecodeStats>,
    /// Time per stage.
    pub times: ExtractTimes,
}

/// Skeleton paths of `mask`, in the world frame of its grid, longer than `min_px`.
fn skeleton_paths(mask: &Raster<bool>, min_px: f64) -> Vec<SkeletonPath> {
    trace_skeleton(&skeletonize(mask), min_px)
}

/// Make `path`'s junction ends free ends (recovery starts), each moved `skip_px` pixels along
/// the path away from its junction ([`ExtractConfig::recovery_junction_skip_px`]), keeping at
/// least `keep_px` pixels.
fn junction_ends_to_starts(path: &mut SkeletonPath, skip_px: usize, keep_px: usize) {
    let skip = |p: &SkeletonPath| skip_px.min(p.pixels.len().saturating_sub(keep_px));
    if path.start == NodeKind::Junction {
        path.start = NodeKind::End;
        let k = skip(path);
        path.pixels.drain(..k);
    }
    if path.end == NodeKind::Junction {
        path.end = NodeKind::End;
        let k = skip(path);
        path.pixels.truncate(path.pixels.len() - k);
    }
}

/// Initial vertices from skeleton paths: the free ends with the heading into the path
/// ("Distance Transform Network", use 2), forward-heading ones only when
/// [`ExtractConfig::forward_only`], upstream first.
pub fn initial_vertices(
    paths: &[SkeletonPath],
    grid: &BevGrid,
    cfg: &ExtractConfig,
) -> Vec<Vertex> {
    let mut ends = skeleton_endpoints(paths, grid, cfg.endpoint_lookahead_px);
    if cfg.forward_only {
        ends.retain(|e| grid.heading_in_pixel_from_world(e.heading_in_world).cos() > 0.0);
    }
    ends.sort_by_key(|e| (e.pixel.0, e.pixel.1));
    ends.iter()
        .map(|e| Vertex {
            confidence: 1.0,
            ..Vertex::new(e.position_in_world, e.heading_in_world, VertexState::Normal)
        })
        .collect()
}

/// D binarized at `threshold`: the lane-boundary band.
pub fn dt_band(dt: &Raster<f32>, threshold: f32) -> Raster<bool> {
    dt.map(|&v| v > threshold)
}

/// Extract the lane graph from D (on the input image's grid) with a predictor: initial
/// vertices from D's skeleton (or `initial`, the HRAN-like baseline's ground-truth starts),
/// Algorithm 1, recovery rounds from D's uncovered skeleton, then [`LaneGraph::without_duplicate_runs`],
/// [`LaneGraph::stitched`], [`LaneGraph::attached`] and [`LaneGraph::snapped_to_ridge`] (or
/// [`LaneGraph::with_merges_on_target`]) as `cfg` asks; with `event_maps` (and
/// [`ExtractConfig::events`]) the attachment is anchored at their peaks. `new_predictor` makes
/// a fresh predictor for each decoding pass.
pub fn extract_topology<P: VertexPredictor>(
    dt: &Raster<f32>,
    cfg: &ExtractConfig,
    initial: Option<&[Vertex]>,
    event_maps: Option<&EventMaps>,
    mut new_predictor: impl FnMut() -> P,
) -> Result<Extracted> {
    cfg.validate()?;
    let grid = dt.grid();
    let mut times = ExtractTimes::default();
    let t = Instant::now();
    let mask = dt_band(dt, cfg.dt_threshold);
    let starts = match initial {
        Some(v) => v.to_vec(),
        None => initial_vertices(&skeleton_paths(&mask, cfg.min_path_px), grid, cfg),
    };
    times.initial_s = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let first = decode(&mut new_predictor(), grid, &starts, &cfg.decoder)?;
    times.decode_s = t.elapsed().as_secs_f64();
    let mut graph = first.graph;
    let mut stats = vec![first.stats];
    let mut recovery_starts = Vec::new();

    let t = Instant::now();
    if cfg.recovery {
        let mut rest = mask;
        // What the last pass or round drew, to clear from `rest` (earlier ones already are).
        let mut fresh = graph.clone();
        for _ in 0..cfg.recovery_rounds.max(1) {
            for b in fresh.to_boundaries() {
                draw_polyline_with(&mut rest, &b.polyline, cfg.recovery_radius_px, |v| {
                    *v = false
                });
            }
            let mut paths = skeleton_paths(&rest, cfg.recovery_min_px);
            if cfg.recovery_from_junctions {
                for p in &mut paths {
                    junction_ends_to_starts(
                        p,
                        cfg.recovery_junction_skip_px,
                        cfg.endpoint_lookahead_px + 2,
                    );
                }
            }
            let more = initial_vertices(&paths, grid, cfg);
            if more.is_empty() {
                break;
            }
            let next = decode(&mut new_predictor(), grid, &more, &cfg.decoder)?;
            let added = next.graph.num_vertices();
            graph = graph.union(&next.graph)?;
            fresh = next.graph;
            recovery_starts.extend(more);
            // All rounds' statistics in one: [first pass, recovery].
            match stats.get_mut(1) {
                Some(st) => st.merge(&next.stats),
                None => stats.push(next.stats),
            }
            if added == 0 {
                break;
            }
        }
    }
    let events = match (event_maps, &cfg.events) {
        (Some(maps), Some(pc)) => maps.peaks(pc),
        _ => Vec::new(),
    };
    let graph = cleaned(graph, dt, cfg, &events)?;
    times.recovery_s = t.elapsed().as_secs_f64();
    Ok(Extracted {
        graph,
        events,
        initial: starts,
        recovery_starts,
        stats,
        times,
    })
}

/// The clean-up chain after decoding: dedupe, stitch, attach, through lines, then ridge snapping (or merges
/// landed on their targets).
fn cleaned(
    mut graph: LaneGraph,
    dt: &Raster<f32>,
    cfg: &ExtractConfig,
    events: &[EventPoint],
) -> Result<LaneGraph> {
    if let Some(d) = &cfg.dedupe {
        graph = graph.without_duplicate_runs(d)?;
    }
    if let Some(st) = &cfg.stitch {
        graph = graph.stitched(st)?;
    }
    if let Some(at) = &cfg.attach {
        graph = graph.attached_at_events(at, events)?;
    }
    if let Some(th) = &cfg.through {
        graph = graph.with_through_lines(th)?;
    }
    if let Some(m) = cfg.hop_max_m {
        graph = graph.without_hops(m)?;
    }
    // The decoder merges traces ending within `merge_tolerance_m` of another boundary; readers
    // of the output want the end on it (the ridge step lands them itself).
    match &cfg.ridge {
        Some(r) => graph.snapped_to_ridge(dt, r),
        None => graph.with_merges_on_target(),
    }
}

/// The DT baseline ("Baselines", after Bai et al. 2018): binarize D at `dt_threshold`,
/// skeletonize, and turn each skeleton path of at least `min_path_px` into a boundary running
/// along +u of the grid; forks and merges are read from the geometry (a path starting or ending
/// on another's interior within `attach_m`).
pub fn dt_baseline(
    dt: &Raster<f32>,
    dt_threshold: f32,
    min_path_px: f64,
    attach_m: f64,
) -> Result<LaneGraph> {
    let grid = *dt.grid();
    let paths = skeleton_paths(&dt_band(dt, dt_threshold), min_path_px);
    let mut boundaries = Vec::new();
    for p in paths {
        let Ok(mut line) = p.to_polyline(&grid) else {
            continue;
        };
        if p.start == NodeKind::Loop {
            continue;
        }
        let along = |q: Point2| grid.pixel_from_world(q).x;
        if along(line.end()) < along(line.start()) {
            line = line.reversed();
        }
        let line = line
            .simplify(0.5 * grid.metres_per_pixel)
            .map_err(|source| GraphError::Geometry {
                boundary: crate::BoundaryId(boundaries.len() as u32),
                source,
            })?;
        boundaries.push(LaneBoundary::new(boundaries.len() as u32, line));
    }
    infer_topology(&mut boundaries, attach_m);
    LaneGraph::from_boundaries(
        &boundaries,
        &AttachOptions {
            tolerance_m: attach_m,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Prediction, Step, TraceStart};
    use dagmap_geom::{Polyline, draw_polyline_with};

    /// D of two straight lines across a 40 m x 10 m grid at 0.1 m/px: 8 on the lines, falling
    /// by one per pixel.
    fn two_lines() -> Raster<f32> {
        let grid = BevGrid::oriented(Point2::new(20.0, 0.0), 0.0, 40.0, 10.0, 0.1).unwrap();
        let mut dt = Raster::<f32>::new(grid, 0.0).unwrap();
        for y in [-2.0, 2.0] {
            let line = Polyline::from_xy(&[(0.5, y), (39.5, y)]).unwrap();
            draw_polyline_with(&mut dt, &line, 0.15 / 0.1, |v| *v = 8.0);
        }
        dt
    }

    /// Walks straight along +x at 0.5 m a step.
    struct Straight;
    impl VertexPredictor for Straight {
        type Error = std::convert::Infallible;
        fn begin(&mut self, _: &Vertex, _: TraceStart) -> std::result::Result<(), Self::Error> {
            Ok(())
        }
        fn step(&mut self, v: &Vertex) -> std::result::Result<Step, Self::Error> {
            Ok(Step::Vertex(Prediction {
                direction: 0.0,
                position: v.position + dagmap_geom::Vector2::new(0.5, 0.0),
                state: VertexState::Normal,
                confidence: 1.0,
            }))
        }
    }

    #[test]
    fn two_lines_give_two_boundaries_from_their_upstream_ends() {
        let dt = two_lines();
        let cfg = ExtractConfig {
            min_path_px: 16.0,
            ..ExtractConfig::default()
        };
        let out = extract_topology(&dt, &cfg, None, None, || Straight).unwrap();
        assert_eq!(out.initial.len(), 2, "{:?}", out.initial);
        assert!(out.initial.iter().all(|v| v.position.x < 2.0));
        assert_eq!(out.graph.boundary_metas().len(), 2);
        // The DT baseline finds the same two lines, running along +u.
        let base = dt_baseline(&dt, 6.0, 16.0, 1.0).unwrap();
        let lines = base.to_boundaries();
        assert_eq!(lines.len(), 2);
        assert!(
            lines
                .iter()
                .all(|b| b.polyline.end().x > b.polyline.start().x)
        );
    }

    #[test]
    fn junction_ends_move_along_their_path() {
        let path = |start, end, n: usize| SkeletonPath {
            pixels: (0..n).map(|c| (c, 7)).collect(),
            start,
            end,
        };
        let (j, e) = (NodeKind::Junction, NodeKind::End);
        // A junction start moves 10 pixels in; a free end stays.
        let mut p = path(j, e, 50);
        junction_ends_to_starts(&mut p, 10, 14);
        assert_eq!((p.start, p.pixels[0], p.pixels.len()), (e, (10, 7), 40));
        // A junction end moves back along the path.
        let mut p = path(e, j, 50);
        junction_ends_to_starts(&mut p, 10, 14);
        assert_eq!(
            (p.end, p.pixels[p.pixels.len() - 1], p.pixels.len()),
            (e, (39, 7), 40)
        );
        // Both, on a short path: never below `keep` pixels.
        let mut p = path(j, j, 20);
        junction_ends_to_starts(&mut p, 10, 14);
        assert_eq!(p.pixels.len(), 14);
        assert_eq!((p.start, p.end), (e, e));
        // No skip: only the kinds change.
        let mut p = path(j, e, 50);
        junction_ends_to_starts(&mut p, 0, 14);
        assert_eq!((p.start, p.pixels.len()), (e, 50));
    }

    #[test]
    fn bad_settings_are_refused_by_name() {
        let e = ExtractConfig {
            endpoint_lookahead_px: 0,
            ..ExtractConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("endpoint_lookahead_px"), "{e}");
        let e = EvidenceConfig {
            spacing_m: 0.0,
            ..EvidenceConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("evidence.spacing_m"), "{e}");
    }
}
