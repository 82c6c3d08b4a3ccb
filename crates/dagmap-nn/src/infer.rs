//! Inference (DAGMapper, "Topology Extraction" and the DT header's three uses): the backbone and
//! DT on the whole image, initial vertices from the DT's skeleton end points, the greedy
//! discovery of Algorithm 1 driven by the learned headers ([`NetPredictor`]), and recovery: new
//! traces from the DT regions the graph does not cover. Also the DT baseline of "Baselines"
//! (threshold, binarize, skeletonize), from the same DT.

use crate::config::StateLabels;
use crate::model::{DagMapperNet, FEATURE_STRIDE, Features, Hidden};
use crate::train::grid_image_tensor;
use crate::{NnError, Result};
use candle_core::{D, Device, Tensor};
use dagmap_geom::{
    BevGrid, NodeKind, Point2, Raster, draw_polyline_with, heading_of, skeleton_endpoints,
    skeletonize, trace_skeleton, wrap_angle,
};
use dagmap_graph::{
    AttachLooseConfig, AttachOptions, DecodeStats, DecoderConfig, DuplicateConfig, Evidence,
    EvidenceConfig, LaneBoundary, LaneGraph, Prediction, RidgeConfig, Step, StitchConfig,
    TraceStart, Vertex, VertexPredictor, VertexState, decode, infer_topology,
};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Settings of [`map_image`]. Distances in pixels are pixels of the input image unless named
/// otherwise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MapConfig {
    /// D above this counts as "on a lane boundary" when binarizing (D is `8 - d` at H/4, so 6
    /// keeps a band of 2 feature pixels on either side).
    pub dt_threshold: f32,
    /// Skeleton paths shorter than this (input pixels) are dropped as spurs.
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
    /// After recovery, cut the leading and trailing stretches of boundaries that retrace
    /// another (ours: a recovery trace often starts on a traced line and follows it).
    pub dedupe: Option<DuplicateConfig>,
    /// The S of the ablation: when off, every vertex is Normal and the headers are fed Normal
    /// (no forks, no merges; traces end at the image border or where the DT ends).
    pub use_state: bool,
    /// A trace ends ([`Step::End`]) after this many consecutive vertices with D below
    /// `end_dt` (it has left every lane boundary).
    pub end_after: usize,
    /// See `end_after`.
    pub end_dt: f32,
    /// A trace ends ([`Step::End`]) rather than turn more than this (radians) in one step,
    /// after its first two: a lane boundary does not bend 20 degrees in a vertex spacing, a
    /// trace that has lost its line does (it hooks before a false Terminate).
    pub max_turn_rad: f64,
    /// The ConvRNNs' memory is cleared every this many steps: training rolls out at most
    /// `TrainConfig::max_steps`, and a ReLU RNN run far past its training horizon can blow up.
    pub memory_steps: usize,
    /// A vertex is Fork when the state header gives Fork at least this probability, even where
    /// Normal is likelier (ours: a header trained on rare events ranks them well but seldom
    /// puts them first; chosen on a dev set, docs/inference.md). `None`: the most likely state.
    pub fork_min_prob: Option<f32>,
    /// The same for Terminate (checked after Fork).
    pub terminate_min_prob: Option<f32>,
    /// Algorithm 1's settings.
    pub decoder: DecoderConfig,
    /// Join traces that continue one another and drop short stubs, after recovery (ours, not
    /// the paper's: a false Terminate or a recovery trace otherwise cuts one boundary in two).
    pub stitch: Option<StitchConfig>,
    /// Then give loose ends their topology: a trace starting (ending) beside another's interior
    /// forks from (merges into) it (ours: recovery traces a branch from the end of D's skeleton
    /// left uncovered beside its parent).
    pub attach: Option<AttachLooseConfig>,
    /// Last, move every vertex across its boundary towards D's ridge (ours: D's level sets
    /// locate a line to a fraction of its H/4 cell). Off by default: it helps a model whose
    /// position header is less precise than its D and hurts one whose header is more precise,
    /// so each model's weight is fitted on its training crops (`dagmap calibrate`,
    /// `dagmap_graph::RidgeFit`, docs/inference.md).
    pub ridge: Option<RidgeConfig>,
    /// "No evidence, no line" (issue 24, docs/inference.md): after everything else, cut every
    /// boundary where it runs more than `max_gap_m` from a LiDAR return of the input
    /// ([`evidence_filtered`]). `None`: keep lines across gaps.
    pub evidence: Option<EvidenceConfig>,
}

impl Default for MapConfig {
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
            dedupe: Some(DuplicateConfig::default()),
            use_state: true,
            end_after: 2,
            end_dt: 2.0,
            memory_steps: 30,
            max_turn_rad: 0.35,
            fork_min_prob: None,
            terminate_min_prob: None,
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
            ridge: None,
            evidence: Some(EvidenceConfig::default()),
        }
    }
}

impl MapConfig {
    /// Refuse settings that would map garbage or never finish: every distance and threshold a
    /// finite number in its range, probabilities in `[0, 1]`, counts at least 1 where zero
    /// would stop the work or loop (the evidence rule's sample spacing above all).
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| NnError::Config { field, reason };
        let non_negative = |field: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("{v} must be a finite number >= 0")))
            }
        };
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("{v} must be a finite number > 0")))
            }
        };
        non_negative("dt_threshold", f64::from(self.dt_threshold))?;
        non_negative("min_path_px", self.min_path_px)?;
        non_negative("recovery_radius_px", self.recovery_radius_px)?;
        non_negative("recovery_min_px", self.recovery_min_px)?;
        non_negative("end_dt", f64::from(self.end_dt))?;
        positive("max_turn_rad", self.max_turn_rad)?;
        for (field, n) in [
            ("endpoint_lookahead_px", self.endpoint_lookahead_px),
            ("memory_steps", self.memory_steps),
            ("end_after", self.end_after),
            ("decoder.max_steps", self.decoder.max_steps),
        ] {
            if n == 0 {
                return Err(bad(field, "must be at least 1".into()));
            }
        }
        for (field, p) in [
            ("fork_min_prob", self.fork_min_prob),
            ("terminate_min_prob", self.terminate_min_prob),
        ] {
            if let Some(p) = p
                && !(0.0..=1.0).contains(&p)
            {
                return Err(bad(field, format!("{p} must be a probability in [0, 1]")));
            }
        }
        positive("decoder.coverage_cell_px", self.decoder.coverage_cell_px)?;
        non_negative("decoder.merge_tolerance_m", self.decoder.merge_tolerance_m)?;
        if let Some(e) = &self.evidence {
            positive("evidence.max_gap_m", e.max_gap_m)?;
            positive("evidence.spacing_m", e.spacing_m)?;
            if e.spacing_m >= e.max_gap_m {
                return Err(bad(
                    "evidence.spacing_m",
                    format!("{} must be below max_gap_m ({})", e.spacing_m, e.max_gap_m),
                ));
            }
            non_negative("evidence.min_piece_m", e.min_piece_m)?;
            non_negative("evidence.support_radius_m", e.support_radius_m)?;
            non_negative("evidence.paint_band_m", e.paint_band_m)?;
            non_negative("evidence.background_offset_m", e.background_offset_m)?;
        }
        Ok(())
    }
}

/// Seconds spent in each stage of [`map_image`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimes {
    /// Backbone and DT header.
    pub features_s: f64,
    /// Upsampling, binarizing and skeletonizing D; initial vertices.
    pub initial_s: f64,
    /// Algorithm 1 from the initial vertices.
    pub decode_s: f64,
    /// Recovery (coverage, skeleton of the rest, second decoding).
    pub recovery_s: f64,
}

/// What [`map_image`] returns.
pub struct MapOutput {
    /// The lane graph in the world frame of the image's grid.
    pub graph: LaneGraph,
    /// D bilinearly upsampled to the input grid.
    pub dt: Raster<f32>,
    /// The initial vertices the first pass started from.
    pub initial: Vec<Vertex>,
    /// The initial vertices of every recovery round (D's skeleton the passes before left
    /// uncovered); empty without recovery.
    pub recovery_starts: Vec<Vertex>,
    /// Decoder statistics of the first pass and, with recovery, of all recovery rounds together.
    pub stats: Vec<DecodeStats>,
    /// Time per stage.
    pub times: StageTimes,
}

/// The network's headers as Algorithm 1's [`VertexPredictor`]: vertices in the world frame of
/// `grid` (the input image's grid), the network in feature pixels.
pub struct NetPredictor<'a> {
    net: &'a DagMapperNet,
    feats: &'a Features,
    grid: BevGrid,
    dt: &'a Raster<f32>,
    hidden: Hidden,
    first_of_branch: bool,
    low: usize,
    steps: usize,
    traced: usize,
    cfg: &'a MapConfig,
}

impl<'a> NetPredictor<'a> {
    /// A predictor over computed features; `dt` is D on `grid` (see [`MapOutput::dt`]).
    pub fn new(
        net: &'a DagMapperNet,
        feats: &'a Features,
        grid: BevGrid,
        dt: &'a Raster<f32>,
        cfg: &'a MapConfig,
    ) -> Self {
        Self {
            net,
            feats,
            grid,
            dt,
            hidden: Hidden::default(),
            first_of_branch: false,
            low: 0,
            steps: 0,
            traced: 0,
            cfg,
        }
    }

    fn feature_px(&self, p_in_world: Point2) -> Result<Tensor> {
        let p = self.grid.pixel_from_world(p_in_world);
        let dev = self.feats.f.device();
        Ok(Tensor::new(
            &[(p.x / FEATURE_STRIDE) as f32, (p.y / FEATURE_STRIDE) as f32],
            dev,
        )?)
    }
}

impl VertexPredictor for NetPredictor<'_> {
    type Error = NnError;

    fn begin(&mut self, _start: &Vertex, why: TraceStart) -> Result<()> {
        self.hidden = Hidden::default();
        // The older labels rolled a forked boundary out from its own first vertex, state
        // Normal; the RoI labels from its fork vertex, state Fork (the parent's state).
        self.first_of_branch =
            why == TraceStart::ForkBranch && self.net.config.state_labels == StateLabels::Vertex;
        self.low = 0;
        self.steps = 0;
        self.traced = 0;
        Ok(())
    }

    fn step(&mut self, parent: &Vertex) -> Result<Step> {
        let use_state = self.cfg.use_state && self.net.config.state;
        let state_in = if !use_state || self.first_of_branch {
            VertexState::Normal
        } else {
            parent.state
        };
        self.first_of_branch = false;
        self.traced += 1;
        self.steps += 1;
        if self.steps > self.cfg.memory_steps.max(1) {
            self.hidden = Hidden::default();
            self.steps = 1;
        }
        let p = self.feature_px(parent.position)?;
        let d: Vec<f32> = self
            .net
            .direction(self.feats, &p, state_in, &mut self.hidden)?
            .to_vec1()?;
        let mut theta_in_pixel = f64::from(d[1]).atan2(f64::from(d[0]));
        // A boundary never reverses: a predicted direction more than 90 degrees from the
        // parent's (for a trace's first vertex, the skeleton's heading into its path) gives way
        // to the parent's. Which way a painted line runs is not visible in it; the first step
        // of a fresh trace is where the headers guess wrong.
        let prior = self.grid.heading_in_pixel_from_world(parent.direction);
        if (theta_in_pixel - prior).cos() < 0.0 {
            theta_in_pixel = prior;
        }
        let (pos, _, logits) = self.net.position_and_state(
            self.feats,
            &p,
            theta_in_pixel,
            state_in,
            &mut self.hidden,
        )?;
        let pos: Vec<f32> = pos.to_vec1()?;
        // The most likely state and its probability (a model without state: Normal, 1), or
        // Fork / Terminate above their thresholds.
        let (mut k, mut best) = (0usize, 1f32);
        if let (true, Some(logits)) = (use_state, &logits) {
            best = f32::MIN;
            let probs: Vec<f32> = candle_nn::ops::softmax(logits, D::Minus1)?.to_vec1()?;
            for (i, &v) in probs.iter().enumerate() {
                if v > best {
                    (k, best) = (i, v);
                }
            }
            if let Some(t) = self.cfg.fork_min_prob
                && probs[1] >= t
            {
                (k, best) = (1, probs[1]);
            } else if let Some(t) = self.cfg.terminate_min_prob
                && probs[2] >= t
            {
                (k, best) = (2, probs[2]);
            }
        }
        let state = match k {
            0 => VertexState::Normal,
            1 => VertexState::Fork,
            _ => VertexState::Terminate,
        };
        let p_in_pixel = Point2::new(
            f64::from(pos[0]) * FEATURE_STRIDE,
            f64::from(pos[1]) * FEATURE_STRIDE,
        );
        let position = self.grid.world_from_pixel(p_in_pixel);
        if self.dt.sample_bilinear(p_in_pixel) < self.cfg.end_dt {
            self.low += 1;
            if self.low >= self.cfg.end_after.max(1) {
                return Ok(Step::End);
            }
        } else {
            self.low = 0;
        }
        let step = position - parent.position;
        let direction = if step.norm() > 1e-9 {
            heading_of(step)
        } else {
            self.grid.heading_in_world_from_pixel(theta_in_pixel)
        };
        if self.traced > 2 && wrap_angle(direction - parent.direction).abs() > self.cfg.max_turn_rad
        {
            return Ok(Step::End);
        }
        Ok(Step::Vertex(Prediction {
            direction,
            position,
            state,
            confidence: best,
        }))
    }
}

/// D (at H/4 on `grid.downsampled(4)`) bilinearly upsampled to `grid`.
fn dt_on_input_grid(feats: &Features, grid: &BevGrid) -> Result<Raster<f32>> {
    let (_, _, h4, w4) = feats.d.dims4()?;
    let coarse = BevGrid {
        width: w4,
        height: h4,
        ..grid.downsampled(FEATURE_STRIDE as usize)
    };
    let d: Vec<f32> = feats.d.flatten_all()?.to_vec1()?;
    let coarse = Raster::from_vec(coarse, d)?;
    Ok(coarse.resample_to(grid)?)
}

/// Skeleton paths of `mask`, in the world frame of its grid, longer than `min_px`.
fn skeleton_paths(mask: &Raster<bool>, min_px: f64) -> Vec<dagmap_geom::SkeletonPath> {
    trace_skeleton(&skeletonize(mask), min_px)
}

/// Initial vertices from the skeleton: the free ends of its paths with the heading into the path
/// ("Distance Transform Network", use 2), forward-heading ones only when asked, upstream first.
fn initial_from_paths(
    paths: &[dagmap_geom::SkeletonPath],
    grid: &BevGrid,
    cfg: &MapConfig,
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

fn binarize(dt: &Raster<f32>, threshold: f32) -> Raster<bool> {
    dt.map(|&v| v > threshold)
}

/// The global stage of [`map_image`]: F and D for `pixels` (`[height, width]` row-major,
/// intensity / 255) on `grid`, and D upsampled to `grid`.
pub fn image_features(
    net: &DagMapperNet,
    pixels: &[f32],
    grid: &BevGrid,
    dev: &Device,
) -> Result<(Features, Raster<f32>)> {
    let image = grid_image_tensor(pixels, grid, dev)?;
    let feats = net.features(&image)?;
    let dt = dt_on_input_grid(&feats, grid)?;
    Ok((feats, dt))
}

/// Map one image: `pixels` (`[height, width]` row-major, intensity / 255) on `grid`.
/// With `initial` the first pass starts from those vertices (the HRAN-like baseline's GT
/// starts) instead of the DT's skeleton end points.
pub fn map_image(
    net: &DagMapperNet,
    pixels: &[f32],
    grid: &BevGrid,
    cfg: &MapConfig,
    initial: Option<&[Vertex]>,
    dev: &Device,
) -> Result<MapOutput> {
    let t = Instant::now();
    let (feats, dt) = image_features(net, pixels, grid, dev)?;
    let features_s = t.elapsed().as_secs_f64();
    let mut out = map_features(net, &feats, dt, grid, cfg, initial)?;
    out.times.features_s = features_s;
    out.graph = evidence_filtered(&out.graph, pixels, grid, cfg)?;
    Ok(out)
}

/// `graph` cut to where the input has returns, by `cfg.evidence` (unchanged when `None`).
/// `pixels` are [`map_image`]'s (intensity / 255 on `grid`; 0 where no return landed).
pub fn evidence_filtered(
    graph: &LaneGraph,
    pixels: &[f32],
    grid: &BevGrid,
    cfg: &MapConfig,
) -> Result<LaneGraph> {
    let Some(ec) = &cfg.evidence else {
        return Ok(graph.clone());
    };
    let img = Raster::from_vec(
        *grid,
        pixels
            .iter()
            .map(|&p| (p * 255.0).round().clamp(0.0, 255.0) as u8)
            .collect(),
    )?;
    Ok(graph.evidence_only(&Evidence::from_intensity(&img), ec)?)
}

/// Everything after the global stage of [`map_image`]: initial vertices, Algorithm 1, recovery.
/// `dt` is D on `grid` from [`image_features`]. Runs on a rayon worker ([`crate::in_rayon_pool`]).
pub fn map_features(
    net: &DagMapperNet,
    feats: &Features,
    dt: Raster<f32>,
    grid: &BevGrid,
    cfg: &MapConfig,
    initial: Option<&[Vertex]>,
) -> Result<MapOutput> {
    // Thousands of small ops per vertex: on a rayon worker they skip the pool's round trip.
    crate::in_rayon_pool(|| map_features_on_worker(net, feats, dt, grid, cfg, initial))
}

fn map_features_on_worker(
    net: &DagMapperNet,
    feats: &Features,
    dt: Raster<f32>,
    grid: &BevGrid,
    cfg: &MapConfig,
    initial: Option<&[Vertex]>,
) -> Result<MapOutput> {
    let mut times = StageTimes::default();
    let t = Instant::now();
    let mask = binarize(&dt, cfg.dt_threshold);
    let starts = match initial {
        Some(v) => v.to_vec(),
        None => initial_from_paths(&skeleton_paths(&mask, cfg.min_path_px), grid, cfg),
    };
    times.initial_s = t.elapsed().as_secs_f64();

    // A header taught the paper's RoI labels says Fork for every step whose RoI holds the
    // fork: one branch per run (docs/inference.md).
    let decoder = DecoderConfig {
        one_branch_per_run: cfg.decoder.one_branch_per_run
            || net.config.state_labels == StateLabels::Roi,
        ..cfg.decoder
    };
    let t = Instant::now();
    let mut predictor = NetPredictor::new(net, feats, *grid, &dt, cfg);
    let first = decode(&mut predictor, grid, &starts, &decoder)?;
    times.decode_s = t.elapsed().as_secs_f64();
    let mut graph = first.graph;
    let mut stats = vec![first.stats];
    let mut recovery_starts = Vec::new();

    if cfg.recovery {
        let t = Instant::now();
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
                    for end in [&mut p.start, &mut p.end] {
                        if *end == NodeKind::Junction {
                            *end = NodeKind::End;
                        }
                    }
                }
            }
            let more = initial_from_paths(&paths, grid, cfg);
            if more.is_empty() {
                break;
            }
            let mut predictor = NetPredictor::new(net, feats, *grid, &dt, cfg);
            let next = decode(&mut predictor, grid, &more, &decoder)?;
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
        times.recovery_s = t.elapsed().as_secs_f64();
    }
    if let Some(d) = &cfg.dedupe {
        graph = graph.without_duplicate_runs(d)?;
    }
    if let Some(st) = &cfg.stitch {
        graph = graph.stitched(st)?;
    }
    if let Some(at) = &cfg.attach {
        graph = graph.attached(at)?;
    }
    // The decoder merges traces ending within `merge_tolerance_m` of another boundary; readers
    // of the output want the end on it (the ridge step lands them itself).
    graph = match &cfg.ridge {
        Some(r) => graph.snapped_to_ridge(&dt, r)?,
        None => graph.with_merges_on_target()?,
    };
    Ok(MapOutput {
        graph,
        dt,
        initial: starts,
        recovery_starts,
        stats,
        times,
    })
}

/// The DT baseline ("Baselines", after Bai et al. 2018): binarize D at `dt_threshold`,
/// skeletonize, and turn each skeleton path of at least `min_path_px` into a boundary running
/// along +u of the grid; forks and merges are read from the geometry (a path starting or ending
/// on another's interior within `attach_m`).
///
/// Ours differs from the paper's in one way: D comes from the DT header of the same trained
/// network (at H/4, upsampled bilinearly), not from a separately trained full-resolution DT
/// network.
pub fn dt_baseline(
    dt: &Raster<f32>,
    dt_threshold: f32,
    min_path_px: f64,
    attach_m: f64,
) -> Result<LaneGraph> {
    let grid = *dt.grid();
    let paths = skeleton_paths(&binarize(dt, dt_threshold), min_path_px);
    let mut boundaries = Vec::new();
    for p in paths {
        let mut line = match p.to_polyline(&grid) {
            Ok(l) => l,
            Err(_) => continue,
        };
        if p.start == NodeKind::Loop {
            continue;
        }
        let along = |q: Point2| grid.pixel_from_world(q).x;
        if along(line.end()) < along(line.start()) {
            line = line.reversed();
        }
        let line = line.simplify(0.5 * grid.metres_per_pixel)?;
        boundaries.push(LaneBoundary::new(boundaries.len() as u32, line));
    }
    infer_topology(&mut boundaries, attach_m);
    Ok(LaneGraph::from_boundaries(
        &boundaries,
        &AttachOptions {
            tolerance_m: attach_m,
        },
    )?)
}
