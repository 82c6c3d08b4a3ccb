//! Inference (DAGMapper, "Topology Extraction" and the DT header's uses): the backbone and DT
//! on the whole image ([`image_features`]), then `dagmap_graph::extract_topology` driven by the
//! learned headers ([`NetPredictor`]), then the evidence rule ([`evidence_filtered`]). The
//! extraction itself (initial vertices, recovery, clean-up) and the DT baseline live in
//! `dagmap-graph`: this module only owns what touches a tensor.

use crate::config::StateLabels;
use crate::model::{DagMapperNet, FEATURE_STRIDE, Features, Hidden};
use crate::train::grid_image_tensor;
use crate::{NnError, Result};
use candle_core::{D, Device, Tensor};
use dagmap_cloud::RoadSurfaceConfig;
use dagmap_geom::{BevGrid, Point2, Raster, Vector2, heading_of, wrap_angle};
use dagmap_graph::{
    DecodeStats, EventMaps, EventPoint, Evidence, EvidenceConfig, ExtractConfig, GraphError,
    LaneGraph, ObservedRoadConfig, PaintSnapConfig, Prediction, Step, TraceStart, Vertex,
    VertexPredictor, VertexState, extract_topology,
};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Settings of [`map_image`]: the topology extraction's ([`ExtractConfig`], flattened: a
/// `map.json` names its fields at the top level), the learned predictor's, and the evidence
/// rule's. Distances in pixels are pixels of the input image unless named otherwise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MapConfig {
    /// Initial vertices, recovery and the clean-up chain around Algorithm 1
    /// (`dagmap_graph::extract_topology`).
    #[serde(flatten)]
    pub extract: ExtractConfig,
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
    /// Where the position header's vertex would turn more than `max_turn_rad` but D holds a
    /// line straight ahead, the trace goes on there instead of ending (ours, session 22): up
    /// to this many such vertices in a row, each at D's maximum across the parent's heading
    /// one step on (within the turn limit), where D is at least `coast_min_dt`. On faint
    /// lines far from the sensor the position header wavers while D still sees the line.
    /// 0: every such turn ends the trace.
    pub coast_steps: usize,
    /// See `coast_steps` (D is `8 - distance` in feature pixels: 6 is within 0.8 m).
    pub coast_min_dt: f32,
    /// With the event header: no vertex goes on so where its maps reach this probability
    /// within a lane's width (3.5 m) from 5 m behind the parent to 10 m ahead of it. There
    /// the wavering is a fork or merge, which the attachment handles better than a trace
    /// running on across it.
    pub coast_max_event: f32,
    /// The ConvRNNs' memory is cleared every this many steps: training rolls out at most
    /// `TrainConfig::max_steps`, and a ReLU RNN run far past its training horizon can blow up.
    pub memory_steps: usize,
    /// A vertex is Fork when the state header gives Fork at least this probability, even where
    /// Normal is likelier (ours: a header trained on rare events ranks them well but seldom
    /// puts them first; chosen on a dev set, docs/inference.md). `None`: the most likely state.
    pub fork_min_prob: Option<f32>,
    /// The same for Terminate (checked after Fork).
    pub terminate_min_prob: Option<f32>,
    /// The most likely state counts only when it is Normal or has at least this probability;
    /// a weaker Fork or Terminate is read as Normal (ours: a header that reads the event maps
    /// gives events a share of the probability near every event, on the through line too;
    /// chosen on a dev set, docs/inference.md). Applied before `fork_min_prob` and
    /// `terminate_min_prob`. `None`: the most likely state, however likely.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub event_min_prob: Option<f32>,
    /// "No evidence, no line" (issue 24, docs/inference.md): after everything else, cut every
    /// boundary where it runs more than `max_gap_m` from a LiDAR return of the input
    /// ([`evidence_filtered`]). `None`: keep lines across gaps.
    pub evidence: Option<EvidenceConfig>,
    /// After the evidence rule: every boundary kept on the 1 m cells of the input the scan
    /// observed, by the rule that cuts the evaluated ground truth (ours, issue 24,
    /// docs/inference.md "Observed road"; [`observed_road_cut`]). `dagmap map` turns it off
    /// for a sensor log and a drive, where it cost recall. `None`: no cut.
    pub observed_road: Option<ObservedRoadConfig>,
    /// After the observed-road cut: every vertex moved onto the middle of the painted stripe it
    /// traces, on the input at its own resolution ([`dagmap_graph::PaintSnapConfig`], ours,
    /// docs/inference.md; [`crate::Model::map_raster`]). `None`: no move.
    pub paint: Option<PaintSnapConfig>,
    /// Where the input has elevation and a trajectory (a sensor log, a LAS/LAZ drive), the
    /// mapped lines are cut to the road surface grown from the trajectory, after the evidence
    /// rule ([`dagmap_cloud::RoadSurface`], [`crate::cut_to_road`], issue 24, docs/inference.md
    /// "Road surface"). Never applies to a BEV PNG. `None`: no cut.
    pub road_surface: Option<RoadSurfaceConfig>,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            extract: ExtractConfig::default(),
            use_state: true,
            end_after: 2,
            end_dt: 2.0,
            memory_steps: 30,
            max_turn_rad: 0.35,
            coast_steps: 1,
            coast_min_dt: 6.0,
            coast_max_event: 0.3,
            fork_min_prob: None,
            terminate_min_prob: None,
            event_min_prob: None,
            evidence: Some(EvidenceConfig::default()),
            observed_road: Some(ObservedRoadConfig::default()),
            paint: Some(PaintSnapConfig::default()),
            road_surface: Some(RoadSurfaceConfig::default()),
        }
    }
}

/// A setting out of range, as [`NnError::Config`] names it.
fn setting_error(e: GraphError) -> NnError {
    match e {
        GraphError::Config { field, reason } => NnError::Config { field, reason },
        other => other.into(),
    }
}

impl MapConfig {
    /// Refuse settings that would map garbage or never finish: every distance and threshold a
    /// finite number in its range, probabilities in `[0, 1]`, counts at least 1 where zero
    /// would stop the work or loop (the evidence rule's sample spacing above all).
    pub fn validate(&self) -> Result<()> {
        self.extract.validate().map_err(setting_error)?;
        let bad = |field: &'static str, reason: String| NnError::Config { field, reason };
        if !(self.end_dt.is_finite() && self.end_dt >= 0.0) {
            return Err(bad(
                "end_dt",
                format!("{} must be a finite number >= 0", self.end_dt),
            ));
        }
        if !(self.coast_min_dt.is_finite() && self.coast_min_dt >= 0.0) {
            return Err(bad(
                "coast_min_dt",
                format!("{} must be a finite number >= 0", self.coast_min_dt),
            ));
        }
        if !(self.max_turn_rad.is_finite() && self.max_turn_rad > 0.0) {
            return Err(bad(
                "max_turn_rad",
                format!("{} must be a finite number > 0", self.max_turn_rad),
            ));
        }
        for (field, n) in [
            ("memory_steps", self.memory_steps),
            ("end_after", self.end_after),
        ] {
            if n == 0 {
                return Err(bad(field, "must be at least 1".into()));
            }
        }
        for (field, p) in [
            ("fork_min_prob", self.fork_min_prob),
            ("terminate_min_prob", self.terminate_min_prob),
            ("event_min_prob", self.event_min_prob),
        ] {
            if let Some(p) = p
                && !(0.0..=1.0).contains(&p)
            {
                return Err(bad(field, format!("{p} must be a probability in [0, 1]")));
            }
        }
        if let Some(p) = &self.paint {
            p.validate().map_err(setting_error)?;
        }
        if let Some(e) = &self.evidence {
            e.validate().map_err(setting_error)?;
        }
        if let Some(o) = &self.observed_road {
            o.validate().map_err(setting_error)?;
        }
        if let Some(r) = &self.road_surface {
            r.validate()?;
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
#[derive(Clone, Debug)]
pub struct MapOutput {
    /// The lane graph in the world frame of the image's grid.
    pub graph: LaneGraph,
    /// D bilinearly upsampled to the input grid.
    pub dt: Raster<f32>,
    /// With the event header: its fork and merge maps (H/4), and the peaks the attachment
    /// was anchored at.
    pub event_maps: Option<EventMaps>,
    /// The event maps' peaks (empty without the header or with `events` off in the settings).
    pub events: Vec<EventPoint>,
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
    coasted: usize,
    events: Option<&'a EventMaps>,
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
            coasted: 0,
            events: None,
            cfg,
        }
    }

    /// The event header's maps, which stop a trace going on across a fork or merge
    /// ([`MapConfig::coast_max_event`]).
    pub fn with_event_maps(mut self, maps: Option<&'a EventMaps>) -> Self {
        self.events = maps;
        self
    }

    /// The three headers from `parent` (Algorithm 1's step, fed `state_in`), advancing
    /// `hidden`: the position in input pixels, the RoI's direction in pixels, the state and
    /// its probability.
    fn headers(
        &self,
        parent: &Vertex,
        state_in: VertexState,
        use_state: bool,
        hidden: &mut Hidden,
    ) -> Result<(Point2, f64, VertexState, f32)> {
        let p = self.feature_px(parent.position)?;
        let d: Vec<f32> = self
            .net
            .direction(self.feats, &p, state_in, hidden)?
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
        let (pos, _, logits) =
            self.net
                .position_and_state(self.feats, &p, theta_in_pixel, state_in, hidden)?;
        let pos: Vec<f32> = pos.to_vec1()?;
        // The most likely state and its probability (a model without state: Normal, 1), or
        // Fork / Terminate above their thresholds.
        let (k, best) = match (use_state, &logits) {
            (true, Some(logits)) => {
                let probs: Vec<f32> = candle_nn::ops::softmax(logits, D::Minus1)?.to_vec1()?;
                chosen_state(&probs, self.cfg)
            }
            _ => (0, 1.0),
        };
        let state = match k {
            0 => VertexState::Normal,
            1 => VertexState::Fork,
            _ => VertexState::Terminate,
        };
        let p_in_pixel = Point2::new(
            f64::from(pos[0]) * FEATURE_STRIDE,
            f64::from(pos[1]) * FEATURE_STRIDE,
        );
        Ok((p_in_pixel, theta_in_pixel, state, best))
    }

    /// Where a trace goes on instead of turning too sharply ([`MapConfig::coast_steps`]):
    /// [`coast_vertex`], unless the event maps see a fork or merge around `parent`.
    fn coast(&self, parent: &Vertex, step_m: f64) -> Option<Point2> {
        let along = Vector2::new(parent.direction.cos(), parent.direction.sin());
        if let Some(maps) = self.events
            && maps.max_in_box(parent.position - along * 5.0, parent.direction, 15.0, 3.5)
                >= self.cfg.coast_max_event
        {
            return None;
        }
        coast_vertex(self.dt, parent, step_m, self.cfg)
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
        self.coasted = 0;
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
        let mut hidden = std::mem::take(&mut self.hidden);
        let heads = self.headers(parent, state_in, use_state, &mut hidden);
        self.hidden = hidden;
        let (p_in_pixel, theta_in_pixel, state, best) = heads?;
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
            let step_m = step.norm().clamp(1.0, 2.5);
            if self.coasted < self.cfg.coast_steps
                && let Some(q) = self.coast(parent, step_m)
            {
                let on = Vertex {
                    confidence: best,
                    ..Vertex::new(q, heading_of(q - parent.position), VertexState::Normal)
                };
                // Only if the headers pick the line up again from there: a look one step
                // ahead on a copy of the memory (the next step computes the same).
                let mut hidden = self.hidden.clone();
                let (next_px, _, _, _) = self.headers(&on, on.state, use_state, &mut hidden)?;
                let next = self.grid.world_from_pixel(next_px);
                if self.dt.sample_bilinear(next_px) >= self.cfg.end_dt
                    && (next - q).norm() > 1e-9
                    && wrap_angle(heading_of(next - q) - on.direction).abs()
                        <= self.cfg.max_turn_rad
                {
                    self.coasted += 1;
                    self.low = 0;
                    return Ok(Step::Vertex(Prediction {
                        direction: on.direction,
                        position: q,
                        state: VertexState::Normal,
                        confidence: best,
                    }));
                }
            }
            return Ok(Step::End);
        }
        self.coasted = 0;
        Ok(Step::Vertex(Prediction {
            direction,
            position,
            state,
            confidence: best,
        }))
    }
}

/// The vertex one step of `step_m` on along `parent`'s heading, moved across it to the
/// maximum of `dt` (D on the input grid) within the turn limit (`cfg.max_turn_rad`), when that
/// maximum is at least `cfg.coast_min_dt`; `None` otherwise ([`MapConfig::coast_steps`]).
fn coast_vertex(dt: &Raster<f32>, parent: &Vertex, step_m: f64, cfg: &MapConfig) -> Option<Point2> {
    let along = Vector2::new(parent.direction.cos(), parent.direction.sin());
    let across = Vector2::new(-along.y, along.x);
    let ahead = parent.position + along * step_m;
    let half_m = step_m * cfg.max_turn_rad.min(1.0).tan();
    let n = (half_m / 0.05).ceil().max(1.0) as i32;
    let (d, q) = (-n..=n)
        .map(|i| {
            let q = ahead + across * (half_m * f64::from(i) / f64::from(n));
            (dt.sample_bilinear(dt.grid().pixel_from_world(q)), q)
        })
        .max_by(|a, b| a.0.total_cmp(&b.0))?;
    if d < cfg.coast_min_dt {
        return None;
    }
    // A second line within 1.5 m across (two lines converging or parting): not one line to
    // follow. Its ridge is a local maximum of D at least `coast_min_dt`, 0.6 m or more from q.
    let profile: Vec<(f32, f64)> = (-30..=30)
        .map(|i| {
            let off = 0.05 * f64::from(i);
            let p = q + across * off;
            (dt.sample_bilinear(dt.grid().pixel_from_world(p)), off)
        })
        .collect();
    let second = profile.windows(3).any(|w| {
        w[1].0 >= cfg.coast_min_dt && w[1].0 >= w[0].0 && w[1].0 > w[2].0 && w[1].1.abs() >= 0.6
    });
    (!second).then_some(q)
}

/// The H/4 grid of `feats` under the input's `grid`.
fn feature_grid(feats: &Features, grid: &BevGrid) -> Result<BevGrid> {
    let (_, _, h4, w4) = feats.d.dims4()?;
    Ok(BevGrid {
        width: w4,
        height: h4,
        ..grid.downsampled(FEATURE_STRIDE as usize)
    })
}

/// The event header's fork and merge maps on the H/4 grid under `grid`; `None` for a network
/// without the header.
pub fn event_maps(feats: &Features, grid: &BevGrid) -> Result<Option<EventMaps>> {
    let Some(e) = &feats.events else {
        return Ok(None);
    };
    let coarse = feature_grid(feats, grid)?;
    let channel = |t: &Tensor, c: usize| -> Result<Raster<f32>> {
        let v: Vec<f32> = t.narrow(1, c, 1)?.flatten_all()?.to_vec1()?;
        Ok(Raster::from_vec(coarse, v)?)
    };
    let mut maps = EventMaps::new(channel(e, 0)?, channel(e, 1)?);
    if let Some(all) = &feats.events_by_head {
        let k = all.dims4()?.1 / 2;
        maps.by_head = (0..k)
            .map(|h| Ok((channel(all, 2 * h)?, channel(all, 2 * h + 1)?)))
            .collect::<Result<_>>()?;
    }
    Ok(Some(maps))
}

/// D (at H/4 on `grid.downsampled(4)`) bilinearly upsampled to `grid`.
fn dt_on_input_grid(feats: &Features, grid: &BevGrid) -> Result<Raster<f32>> {
    let coarse = feature_grid(feats, grid)?;
    let d: Vec<f32> = feats.d.flatten_all()?.to_vec1()?;
    let coarse = Raster::from_vec(coarse, d)?;
    Ok(coarse.resample_to(grid)?)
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

/// `graph` with its vertices on the painted stripes of `img`, the input at its own
/// resolution (before [`map_image`]'s averaging), by `cfg.paint` (unchanged when `None`;
/// [`dagmap_graph::LaneGraph::snapped_to_paint`]).
pub fn paint_snapped(graph: &LaneGraph, img: &Raster<u8>, cfg: &MapConfig) -> Result<LaneGraph> {
    match &cfg.paint {
        Some(p) => Ok(graph.snapped_to_paint(img, p)?),
        None => Ok(graph.clone()),
    }
}

/// `graph` (world frame) kept on the road `img` observed, by `cfg.observed_road` (unchanged
/// when `None`; [`dagmap_graph::LaneGraph::observed_road_only`]). `img` is the input at its
/// own resolution, as the evaluation cuts the ground truth on it.
pub fn observed_road_cut(
    graph: &LaneGraph,
    img: &Raster<u8>,
    cfg: &MapConfig,
) -> Result<LaneGraph> {
    match &cfg.observed_road {
        Some(o) => Ok(graph.observed_road_only(img, o)?),
        None => Ok(graph.clone()),
    }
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
    if dt.grid() != grid {
        return Err(NnError::Input {
            what: "map_features".into(),
            reason: "D is not on the input grid".into(),
        });
    }
    // A header taught the paper's RoI labels says Fork for every step whose RoI holds the
    // fork: one branch per run (docs/inference.md).
    let mut extract = cfg.extract.clone();
    extract.decoder.one_branch_per_run |= net.config.state_labels == StateLabels::Roi;
    let maps = event_maps(feats, grid)?;
    let out = extract_topology(&dt, &extract, initial, maps.as_ref(), || {
        NetPredictor::new(net, feats, *grid, &dt, cfg).with_event_maps(maps.as_ref())
    })?;
    Ok(MapOutput {
        graph: out.graph,
        events: out.events,
        event_maps: maps,
        initial: out.initial,
        recovery_starts: out.recovery_starts,
        stats: out.stats,
        times: StageTimes {
            features_s: 0.0,
            initial_s: out.times.initial_s,
            decode_s: out.times.decode_s,
            recovery_s: out.times.recovery_s,
        },
        dt,
    })
}

/// The state a step takes from the state header's probabilities `[Normal, Fork, Terminate]`
/// and its probability: the most likely one, read as Normal when it is an event weaker than
/// `cfg.event_min_prob`; then Fork at `cfg.fork_min_prob` or more, else Terminate at
/// `cfg.terminate_min_prob` or more, however likely Normal is.
fn chosen_state(probs: &[f32], cfg: &MapConfig) -> (usize, f32) {
    let (mut k, mut best) = (0usize, f32::MIN);
    for (i, &v) in probs.iter().enumerate() {
        if v > best {
            (k, best) = (i, v);
        }
    }
    if let Some(m) = cfg.event_min_prob
        && k != 0
        && best < m
    {
        (k, best) = (0, probs[0]);
    }
    if let Some(t) = cfg.fork_min_prob
        && probs[1] >= t
    {
        (k, best) = (1, probs[1]);
    } else if let Some(t) = cfg.terminate_min_prob
        && probs[2] >= t
    {
        (k, best) = (2, probs[2]);
    }
    (k, best)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// D of one line along y = 0.3 m (8 on it, falling by one per 10 cm pixel), 40 m x 10 m.
    fn line_dt() -> Raster<f32> {
        let grid = BevGrid::oriented(Point2::new(20.0, 0.0), 0.0, 40.0, 10.0, 0.1).unwrap();
        let mut dt = Raster::<f32>::new(grid, 0.0).unwrap();
        for row in 0..dt.height() {
            for col in 0..dt.width() {
                let p = grid.world_from_pixel_centre(col, row);
                *dt.get_mut(col, row).unwrap() = (8.0 - 10.0 * (p.y - 0.3).abs() as f32).max(0.0);
            }
        }
        dt
    }

    #[test]
    fn a_coasting_vertex_lands_on_d_ahead_within_the_turn_limit() {
        let dt = line_dt();
        let cfg = MapConfig::default();
        // Heading along the line from just beside it: one step on, on the line.
        let parent = Vertex::new(Point2::new(10.0, 0.1), 0.0, VertexState::Normal);
        let q = coast_vertex(&dt, &parent, 1.6, &cfg).expect("D holds a line ahead");
        assert!(
            (q.x - 11.6).abs() < 1e-9 && (q.y - 0.3).abs() < 0.06,
            "{q:?}"
        );
        // The line lies farther across than the turn limit allows (1.6 m * tan 0.35 = 0.58 m):
        // the best point within it is off the line, below `coast_min_dt`.
        let far = Vertex::new(Point2::new(10.0, -1.5), 0.0, VertexState::Normal);
        assert_eq!(coast_vertex(&dt, &far, 1.6, &cfg), None);
        // Nothing ahead where D is low.
        let off = Vertex::new(Point2::new(10.0, 4.0), 0.0, VertexState::Normal);
        assert_eq!(coast_vertex(&dt, &off, 1.6, &cfg), None);
    }

    /// `probs` under the three settings (`None` where absent) give state `k` at `p`.
    fn check(probs: [f32; 3], settings: [Option<f32>; 3], (k, p): (usize, f32)) {
        let [event_min_prob, fork_min_prob, terminate_min_prob] = settings;
        let cfg = MapConfig {
            event_min_prob,
            fork_min_prob,
            terminate_min_prob,
            ..MapConfig::default()
        };
        assert_eq!(chosen_state(&probs, &cfg), (k, p), "{probs:?} {settings:?}");
    }

    #[test]
    fn the_state_of_a_step() {
        // The most likely, by default.
        check([0.5, 0.3, 0.2], [None; 3], (0, 0.5));
        check([0.3, 0.45, 0.25], [None; 3], (1, 0.45));
        check([0.3, 0.25, 0.45], [None; 3], (2, 0.45));
        // A weak event is read as Normal; a strong one stays.
        check([0.3, 0.45, 0.25], [Some(0.5), None, None], (0, 0.3));
        check([0.3, 0.25, 0.45], [Some(0.5), None, None], (0, 0.3));
        check([0.2, 0.7, 0.1], [Some(0.5), None, None], (1, 0.7));
        // A likelier Normal is never changed by it.
        check([0.6, 0.3, 0.1], [Some(0.9), None, None], (0, 0.6));
        // Fork (then Terminate) from its threshold on, however likely Normal is, after it.
        check([0.7, 0.2, 0.1], [None, Some(0.15), None], (1, 0.2));
        check([0.7, 0.1, 0.2], [None, Some(0.15), Some(0.15)], (2, 0.2));
        check([0.3, 0.45, 0.25], [Some(0.5), Some(0.4), None], (1, 0.45));
    }
}
