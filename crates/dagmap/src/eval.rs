//! `dagmap eval`: the paper's evaluation ("Experimental Evaluation") on a synthetic dataset:
//! ours, the ablation without recovery, the DT baseline and the HRAN-like baseline, scored
//! with the same metrics on the same crops; a Markdown section for docs/results.md.

use crate::datasets::{CropSet, read_crop, select_crops};
use crate::models::{DtModel, Model, downsample, load_dt_model, load_model};
use crate::outputs::{read_results, replace_section, topology_markdown, write_overlay};
use anyhow::{Context, Result, bail};
use dagmap_geom::{BevGrid, Raster, heading_of, write_atomically};
use dagmap_graph::{EventMaps, EventPoint, ExtractConfig, dt_baseline};
use dagmap_graph::{LaneGraph, Vertex, VertexState};
use dagmap_metrics::{
    Counts, Evaluator, EventsByOrigin, MetricsConfig, Report, StateSignal, events_by_origin,
    steep_counts, table1_markdown,
};
use dagmap_nn::candle_core::Device;
use dagmap_nn::{MapConfig, image_features, map_features, observed_road_cut, paint_snapped};
use dagmap_synth::{Manifest, ManifestCrop};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Flags of `dagmap eval`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The model (a checkpoint directory).
    #[arg(long)]
    pub model: PathBuf,
    /// The crops to score.
    #[command(flatten)]
    pub set: CropSet,
    /// Write every report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write (or replace) a section of this Markdown file, between `<!-- eval:NAME -->` and
    /// `<!-- /eval:NAME -->` markers (appended when missing).
    #[arg(long)]
    pub results: Option<PathBuf>,
    /// The section's name (see `--results`).
    #[arg(long, default_value = "synthetic-test")]
    pub section: String,
    /// Write one overlay PNG per crop here (ours in magenta over the ground truth in green).
    #[arg(long)]
    pub overlays: Option<PathBuf>,
    /// Inference settings as JSON (`MapConfig`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Cross-validation as the paper: models trained on splits 1, 2, ... (`--model` is split
    /// 0's). Each model is scored on its own split's `--part`, and the tables give the mean over
    /// the splits (rates averaged, topology and event counts summed).
    #[arg(long, num_args = 1..)]
    pub cv: Vec<PathBuf>,
    /// A separately trained DT-baseline model (`configs/dt-baseline.toml`, the paper's DT
    /// baseline at full resolution): adds its row to the tables, and a second row of the same
    /// lines moved onto the paint by our paint step. With `--cv`, one per split, in split
    /// order (`--model`'s split first).
    #[arg(long, num_args = 1..)]
    pub dt_model: Vec<PathBuf>,
    /// Write every crop's evaluated ground truth and every method's prediction as GeoJSON here
    /// (`<crop>_gt.geojson`, `<crop>_dt.geojson`, `<crop>_hran.geojson`, `<crop>_ours_no_r.geojson`,
    /// `<crop>_ours.geojson`, and with `--dt-model` `<crop>_dtnet.geojson` and
    /// `<crop>_dtnet_paint.geojson`; world frame, metres), and for a model with the event
    /// header its map peaks as
    /// `<crop>_event_peaks.json` (kind, world position, probability).
    #[arg(long)]
    pub predictions: Option<PathBuf>,
}

impl CropSet {
    /// The crops of `manifest` (read from `self.data`) that these flags select
    /// ([`select_crops`]).
    pub fn select<'a>(&self, manifest: &'a Manifest) -> Result<Vec<&'a ManifestCrop>> {
        select_crops(manifest, &self.data, self.split, &self.part, self.limit)
    }
}

/// The methods compared, in table order (then [`DT_NET`] with `--dt-model`).
const METHODS: [&str; 4] = [
    "DT baseline (our DT header)",
    "HRAN-like (GT starts, no state)",
    "Ours without recovery (R off)",
    "Ours",
];

/// Our two rows in [`METHODS`], the ones the paint step applies to.
const OURS_NO_R: usize = 2;
/// See [`OURS_NO_R`].
const OURS: usize = 3;

/// The row of a separately trained DT-baseline model (`--dt-model`), after [`METHODS`].
const DT_NET_ROW: usize = METHODS.len();
/// See [`DT_NET_ROW`].
const DT_NET: &str = "DT baseline (separately trained, full resolution)";

/// The same DT network's lines moved onto the paint by our paint step (`MapConfig::paint`),
/// as ours are: how much of ours' lead at 2 and 3 px is that step's (session 30).
const DT_NET_PAINT: &str = "DT baseline (separately trained), with our paint step";

/// File tags of the predictions (`--predictions`), in table order.
const TAGS: [&str; 6] = ["dt", "hran", "ours_no_r", "ours", "dtnet", "dtnet_paint"];

#[derive(Serialize)]
struct Output {
    model: String,
    /// Each model's content hash (`ModelFiles::sha256`), in `model`'s order.
    model_sha256: Vec<String>,
    data: String,
    split: usize,
    part: String,
    crops: usize,
    reports: Vec<(String, Report)>,
    seconds_per_crop: f64,
    /// Ours' forks and merges by what placed them, matched within 5 m.
    events_by_origin: EventsByOrigin,
    /// Per method, in `reports`' order, recall counts on the ground truth running more than
    /// [`STEEP_DEG`] off the crops' columns, pooled over every crop (`gt_length_m` and each
    /// threshold's `gt_matched_m`; [`dagmap_metrics::steep_counts`]).
    steep: Vec<(String, Counts)>,
}

/// The angle to the crop's columns beyond which a stretch of ground truth is steep (a ramp
/// leaving at a right angle, a loop): its recall is reported on its own.
const STEEP_DEG: f64 = 30.0;

/// `cfg` for crops whose ground truth is cut by `rule`: the observed-road cut
/// ([`MapConfig::observed_road`]) is the dense rule's, and off for sparse crops, as on a
/// sensor log (docs/inference.md, "Observed road").
pub(crate) fn observed_config(
    mut cfg: MapConfig,
    rule: crate::datasets::ObservedRule,
) -> MapConfig {
    if rule == crate::datasets::ObservedRule::Sparse {
        cfg.observed_road = None;
    }
    cfg
}

/// The HRAN-like baseline's starts: the first vertex of every GT boundary, heading along it.
fn gt_starts(gt: &LaneGraph) -> Vec<Vertex> {
    gt.to_boundaries()
        .iter()
        .filter_map(|b| {
            let p = b.polyline.points();
            (p.len() >= 2).then(|| Vertex::new(p[0], heading_of(p[1] - p[0]), VertexState::Normal))
        })
        .collect()
}

/// Check the flags and the outputs before any work: the DT-baseline models, one per split.
fn check_args(args: &Args, dev: &Device) -> Result<Vec<DtModel>> {
    // Outputs first: a results file that cannot be updated fails now, not after the evaluation.
    crate::check_outputs([args.json.as_deref(), args.results.as_deref()])?;
    if let Some(path) = &args.results {
        read_results(path)?;
    }
    if !args.cv.is_empty() && args.set.split != 0 {
        bail!(
            "--cv scores --model on split 0 and the --cv models on splits 1, 2, ...: drop --split"
        );
    }
    let splits = 1 + args.cv.len();
    if !args.dt_model.is_empty() && args.dt_model.len() != splits {
        bail!(
            "{} --dt-model for {splits} split(s): give one DT-baseline model per split, in split order",
            args.dt_model.len()
        );
    }
    for dir in [&args.overlays, &args.predictions].into_iter().flatten() {
        if dir.exists() && !dir.is_dir() {
            bail!("{}: exists and is not a folder", dir.display());
        }
    }
    args.dt_model
        .iter()
        .map(|p| load_dt_model(p, dev))
        .collect::<Result<_>>()
}

/// Every split's scores, the crops scored, the mean seconds per crop, and the state signal.
struct Scores {
    per_split: Vec<Vec<(String, Report)>>,
    crops: usize,
    secs_per_crop: f64,
    signal: StateSignal,
    /// The event header's maps read in the same steps' RoIs (`None` without the header).
    event_signal: Option<StateSignal>,
    /// Ours' forks and merges by what placed them, matched within 5 m.
    origins: EventsByOrigin,
    /// Per method, recall counts on the steep ground truth ([`STEEP_DEG`]), every split pooled.
    steep: Vec<(String, Counts)>,
}

/// Score each (split, model) of `models` on its split's crops.
fn score_splits(
    args: &Args,
    models: &[(usize, &PathBuf)],
    dt_models: &[DtModel],
    manifest: &Manifest,
    dev: &Device,
) -> Result<Scores> {
    let mut out = Scores {
        per_split: Vec::new(),
        crops: 0,
        secs_per_crop: 0.0,
        signal: StateSignal::default(),
        event_signal: None,
        origins: EventsByOrigin::default(),
        steep: Vec::new(),
    };
    let mut secs_total = 0.0;
    for (k, (split, path)) in models.iter().enumerate() {
        let model = load_model(path, dev)?;
        if let Some(note) = data_note(&model.config, &args.set.data, manifest) {
            eprintln!("{}: {note}", path.display());
        }
        let base = observed_config(
            crate::models::model_map_config(args.config.as_deref(), &model)?,
            args.set.observed,
        );
        let crops = select_crops(
            manifest,
            &args.set.data,
            *split,
            &args.set.part,
            args.set.limit,
        )?;
        let scored = score_crops(args, &model, dt_models.get(k), &crops, &base, dev)?;
        let (reports, secs) = (scored.reports, scored.secs_per_crop);
        out.signal.merge(&scored.signal);
        if let Some(e) = scored.event_signal {
            out.event_signal.get_or_insert_default().merge(&e);
        }
        out.origins.add(&scored.origins);
        if out.steep.is_empty() {
            out.steep = reports
                .iter()
                .map(|(m, _)| (m.clone(), Counts::default()))
                .collect();
        }
        for ((_, acc), c) in out.steep.iter_mut().zip(&scored.steep) {
            acc.add(c)?;
        }
        out.crops += crops.len();
        secs_total += secs * crops.len() as f64;
        out.per_split.push(reports);
    }
    out.secs_per_crop = secs_total / out.crops as f64;
    Ok(out)
}

/// One split's reports as they are, several splits' as their means.
fn mean_over_splits(per_split: &[Vec<(String, Report)>]) -> Result<Vec<(String, Report)>> {
    if per_split.len() == 1 {
        return Ok(per_split[0].clone());
    }
    (0..per_split[0].len())
        .map(|k| {
            let sets: Vec<Report> = per_split.iter().map(|r| r[k].1.clone()).collect();
            let mean = Report::mean_over_sets(&sets).context("splits with other thresholds")?;
            Ok((per_split[0][k].0.clone(), mean))
        })
        .collect()
}

/// The per-split F1 lines under a cross-validation table.
fn per_split_markdown(reports: &[(String, Report)], per_split: &[Vec<(String, Report)>]) -> String {
    let mut md = format!(
        "\nMeans over {} splits; F1 at 2 / 3 px per split:\n\n",
        per_split.len()
    );
    for (k, (m, _)) in reports.iter().enumerate() {
        let f = |r: &Report, px: f64| {
            r.at(px)
                .and_then(|t| t.f1)
                .map_or("-".to_string(), |v| format!("{:.1}", 100.0 * v))
        };
        let cells: Vec<String> = per_split
            .iter()
            .enumerate()
            .map(|(s, r)| format!("split {s}: {} / {}", f(&r[k].1, 2.0), f(&r[k].1, 3.0)))
            .collect();
        md.push_str(&format!("- {m}: {}\n", cells.join("; ")));
    }
    md
}

/// `--json`: the reports with what made them.
fn write_json(
    path: &Path,
    args: &Args,
    models: &[(usize, &PathBuf)],
    reports: &[(String, Report)],
    scores: &Scores,
) -> Result<()> {
    let out = Output {
        model: models
            .iter()
            .map(|(_, m)| m.display().to_string())
            .collect::<Vec<_>>()
            .join(" "),
        model_sha256: models
            .iter()
            .map(|(_, m)| dagmap_nn::ModelFiles::read_dir(m).map(|f| f.sha256()))
            .collect::<std::result::Result<_, _>>()?,
        data: args.set.data.display().to_string(),
        split: args.set.split,
        part: args.set.part.clone(),
        crops: scores.crops,
        reports: reports.to_vec(),
        seconds_per_crop: scores.secs_per_crop,
        events_by_origin: scores.origins.clone(),
        steep: scores.steep.clone(),
    };
    let json = serde_json::to_vec_pretty(&out)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_atomically(path, |w| std::io::Write::write_all(w, &json))
        .with_context(|| format!("writing {}", path.display()))
}

/// Evaluate; returns the reports in table order (DT baseline, HRAN-like, ours without recovery, ours).
pub fn run(args: &Args) -> Result<Vec<(String, Report)>> {
    let dev = Device::Cpu;
    let dt_models = check_args(args, &dev)?;
    let manifest = Manifest::read(&args.set.data)?;
    if let Some(dir) = &args.overlays {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let models: Vec<(usize, &PathBuf)> = std::iter::once((args.set.split, &args.model))
        .chain(args.cv.iter().enumerate().map(|(i, m)| (i + 1, m)))
        .collect();
    let scores = score_splits(args, &models, &dt_models, &manifest, &dev)?;
    let reports = mean_over_splits(&scores.per_split)?;
    let mut md = section_markdown(args, &reports, scores.crops, scores.secs_per_crop);
    md.push_str(&state_signal_markdown(
        "State header",
        "of Fork or Terminate",
        &scores.signal,
    ));
    if let Some(e) = &scores.event_signal {
        md.push_str(&state_signal_markdown(
            "Event header, its larger map value in each step's RoI",
            "of an event",
            e,
        ));
    }
    md.push_str(&format!(
        "\nOurs' events by origin (`docs/inference.md`), matched of predicted within {} m: {}.\n",
        EventsByOrigin::RADIUS_M,
        scores.origins.counts()
    ));
    md.push_str(&steep_markdown(&scores.steep));
    if scores.per_split.len() > 1 {
        md.push_str(&per_split_markdown(&reports, &scores.per_split));
    }
    println!("{md}");
    if let Some(path) = &args.json {
        write_json(path, args, &models, &reports, &scores)?;
    }
    if let Some(path) = &args.results {
        replace_section(path, &args.section, &md)?;
        println!("wrote section {:?} of {}", args.section, path.display());
    }
    Ok(reports)
}

/// What [`score_crops`] returns.
struct Scored {
    /// The reports in table order.
    reports: Vec<(String, Report)>,
    /// Seconds per crop for all methods.
    secs_per_crop: f64,
    /// The state signal of "Ours".
    signal: StateSignal,
    /// The same steps scored by the event header's maps (`None` without the header).
    event_signal: Option<StateSignal>,
    /// Ours' forks and merges by what placed them, matched within [`EventsByOrigin::RADIUS_M`].
    origins: EventsByOrigin,
    /// Per method, in table order: recall counts on the steep ground truth ([`STEEP_DEG`]).
    steep: Vec<Counts>,
}

/// Ours' event maps and their peaks (a model with the event header).
type OursEvents = (EventMaps, Vec<EventPoint>);

/// Every method's prediction for one crop, in table order, the evidence rule applied.
fn crop_predictions(
    model: &Model,
    dt_model: Option<&DtModel>,
    img: &Raster<u8>,
    gt: &LaneGraph,
    base: &MapConfig,
    dev: &Device,
) -> Result<(Vec<LaneGraph>, Option<OursEvents>)> {
    let (mut preds, maps) = predict_all(model, img, gt, base, dev)?;
    if let Some(m) = dt_model {
        let (grid, pixels) = downsample(img, m.config.train.metres_per_pixel);
        let dt = m.net.dt_on_grid(&pixels, &grid, dev)?;
        preds.push(dt_baseline(
            &dt,
            base.extract.dt_threshold,
            base.extract.min_path_px,
            1.0,
        )?);
    }
    // The evidence rule and the observed-road cut, for every method alike.
    let mut preds = on_evidence(&preds, img, base)?;
    // Then ours, with and without recovery, onto the paint of the full-resolution crop, as
    // `dagmap map` does; the baselines stay as they are.
    for k in [OURS_NO_R, OURS] {
        preds[k] = paint_snapped(&preds[k], img, base)?;
    }
    // And the DT network's row once more, with the same paint step (its own row stays as it
    // is, the paper's baseline).
    if dt_model.is_some() {
        let dt_painted = paint_snapped(&preds[DT_NET_ROW], img, base)?;
        preds.push(dt_painted);
    }
    Ok((preds, maps))
}

/// `graphs` (decoded on one crop, `img`) after the steps `dagmap map` applies before the
/// paint step: the evidence rule when `cfg.evidence` is on, then the observed-road cut of
/// dense crops (`cfg` says: [`observed_config`]). `dagmap eval` applies them to every method,
/// `dagmap ablation` to every row; the crop's evidence is computed once for all.
pub(crate) fn on_evidence(
    graphs: &[LaneGraph],
    img: &Raster<u8>,
    cfg: &MapConfig,
) -> Result<Vec<LaneGraph>> {
    let evidence = cfg
        .evidence
        .as_ref()
        .map(|ec| (dagmap_graph::Evidence::from_intensity(img), ec));
    graphs
        .iter()
        .map(|g| {
            let kept = match &evidence {
                Some((e, ec)) => g.evidence_only(e, ec)?,
                None => g.clone(),
            };
            Ok(observed_road_cut(&kept, img, cfg)?)
        })
        .collect()
}

/// `--predictions`: one crop's ground truth and predictions as GeoJSON. The first four come
/// from `model`'s network and carry `made_by`; the DT network's row is another model. With
/// the event header, `<crop>_event_peaks.json` lists Ours' event map peaks (kind, world
/// position, probability), the points the attachment was anchored at.
fn write_predictions(
    dir: &Path,
    id: &str,
    gt: &LaneGraph,
    preds: &[LaneGraph],
    peaks: Option<&[EventPoint]>,
    made_by: &serde_json::Map<String, serde_json::Value>,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    gt.write_geojson(&dir.join(format!("{id}_gt.geojson")))?;
    for (k, (tag, p)) in TAGS.iter().zip(preds).enumerate() {
        let path = dir.join(format!("{id}_{tag}.geojson"));
        if k < 4 {
            p.write_geojson_with(&path, made_by)?;
        } else {
            p.write_geojson(&path)?;
        }
    }
    if let Some(peaks) = peaks {
        let path = dir.join(format!("{id}_event_peaks.json"));
        let json = serde_json::to_vec_pretty(peaks)?;
        write_atomically(&path, |w| std::io::Write::write_all(w, &json))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Score `model` (and `dt_model`'s row) on `crops`; the reports in table order, the seconds
/// per crop and the state signal of "Ours". Writes the per-crop overlays and predictions
/// `args` asks for.
fn score_crops(
    args: &Args,
    model: &Model,
    dt_model: Option<&DtModel>,
    crops: &[&ManifestCrop],
    base: &MapConfig,
    dev: &Device,
) -> Result<Scored> {
    let mut methods: Vec<&str> = METHODS.to_vec();
    let mut signal = StateSignal::default();
    let mut event_signal: Option<StateSignal> = None;
    let mut origins = EventsByOrigin::default();
    if dt_model.is_some() {
        methods.push(DT_NET);
        methods.push(DT_NET_PAINT);
    }
    let metrics = MetricsConfig {
        metres_per_pixel: crops[0].grid.metres_per_pixel,
        ..MetricsConfig::default()
    };
    let mut evs: Vec<Evaluator> = methods
        .iter()
        .map(|_| Evaluator::new(metrics.clone()))
        .collect::<std::result::Result<_, _>>()?;
    let mut steep = vec![Counts::default(); methods.len()];
    let bar = crate::progress_bar(crops.len(), "crops");
    // Hashed once, when predictions are written: the provenance in every prediction file.
    let made_by = args
        .predictions
        .as_ref()
        .map(|_| crate::models::provenance(model).json())
        .unwrap_or_default();
    let t0 = std::time::Instant::now();
    for c in crops {
        bar.set_message(c.id.clone());
        let (img, gt) = read_crop(&args.set.data, c, args.set.observed)?;
        let (preds, maps) = crop_predictions(model, dt_model, &img, &gt, base, dev)?;
        for (ev, p) in evs.iter_mut().zip(&preds) {
            ev.add(p, &gt)?;
        }
        let steep_here = steep_counts(&preds, &gt, c.grid.yaw, STEEP_DEG, &metrics)?;
        for (acc, sc) in steep.iter_mut().zip(&steep_here) {
            acc.add(sc)?;
        }
        let ours = &preds[OURS];
        signal.add(ours, &gt);
        origins.add(&events_by_origin(ours, &gt, EventsByOrigin::RADIUS_M));
        if let Some((maps, _)) = &maps {
            event_signal
                .get_or_insert_default()
                .add_scored(ours, &gt, |v| {
                    f64::from(roi_event_probability(maps, ours, v))
                });
        }
        if let Some(dir) = &args.predictions {
            let peaks = maps.as_ref().map(|(_, peaks)| peaks.as_slice());
            write_predictions(dir, &c.id, &gt, &preds, peaks, &made_by)?;
        }
        if let Some(dir) = &args.overlays {
            write_overlay(&img, ours, Some(&gt), &dir.join(format!("{}.png", c.id)))?;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64() / crops.len() as f64;
    let reports = methods
        .iter()
        .zip(&evs)
        .map(|(m, e)| (m.to_string(), e.report()))
        .collect();
    Ok(Scored {
        reports,
        secs_per_crop: secs,
        signal,
        event_signal,
        origins,
        steep,
    })
}

/// The line under the tables: each method's recall at 3 and 10 px on the ground truth
/// running more than [`STEEP_DEG`] off the crops' columns.
fn steep_markdown(steep: &[(String, Counts)]) -> String {
    let Some((_, first)) = steep.first() else {
        return String::new();
    };
    let total = first.gt_length_m;
    if total <= 0.0 {
        return format!(
            "\nNo ground truth runs more than {STEEP_DEG} degrees off the crops' columns.\n"
        );
    }
    let at = |c: &Counts, px: f64| {
        c.thresholds
            .iter()
            .find(|t| t.threshold_px == px)
            .map_or("-".to_string(), |t| {
                format!("{:.1}", 100.0 * t.gt_matched_m / c.gt_length_m)
            })
    };
    let rows: Vec<String> = steep
        .iter()
        .map(|(m, c)| format!("{m} {} / {}", at(c, 3.0), at(c, 10.0)))
        .collect();
    format!(
        "\nGround truth running more than {STEEP_DEG} degrees off the crops' columns ({total:.0} m; `dagmap_metrics::steep_counts`), recall at 3 / 10 px: {}.\n",
        rows.join("; ")
    )
}

/// What to tell the user about the data a model was trained on against the dataset it is
/// evaluated on: nothing when the model was trained on another dataset (a held-out set) or on
/// this one with the same content hash; a warning when the names agree and the content does
/// not (its "test" areas may not be the ones held out), or when the model records nothing.
pub fn data_note(config: &dagmap_nn::Config, data: &Path, manifest: &Manifest) -> Option<String> {
    let name = crate::datasets::dataset_name(data);
    let Some(first) = &config.train.trained_on else {
        return Some(format!(
            "the model records no training data (trained before dagmap recorded it), so whether {name} is held out cannot be checked"
        ));
    };
    let records = std::iter::once(first).chain(&config.train.also_trained_on);
    let clash = records
        .into_iter()
        .find(|t| t.data == name && t.content_sha256 != manifest.content_sha256)?;
    Some(format!(
        "warning: the model was trained on a {} with content sha256 {} ({}); this {name} hashes {} ({}): it is another dataset of the same name, and its test part need not be held out",
        clash.data,
        short(&clash.content_sha256),
        clash.simulator,
        short(&manifest.content_sha256),
        if manifest.simulator.is_empty() {
            "an older simulator"
        } else {
            &manifest.simulator
        },
    ))
}

fn short(hash: &str) -> &str {
    if hash.is_empty() {
        "(none)"
    } else {
        &hash[..hash.len().min(12)]
    }
}

/// The event maps' largest value in vertex `v`'s step RoI: the box [`StateSignal`] ranks,
/// from its parent along its direction (from `v` itself for a first vertex).
fn roi_event_probability(maps: &EventMaps, graph: &LaneGraph, v: usize) -> f32 {
    let x = graph.vertex(v);
    let from = graph
        .parent(v)
        .map_or(x.position, |p| graph.vertex(p).position);
    maps.max_in_box(
        from,
        x.direction,
        StateSignal::ROI_AHEAD_M,
        StateSignal::ROI_ACROSS_M,
    )
}

/// A line on what one of Ours' signals (`what`: the state header, or the event header read in
/// the same RoIs; `of`: what its probability is of) says about the ground truth's events
/// ([`StateSignal`]).
fn state_signal_markdown(what: &str, of: &str, s: &StateSignal) -> String {
    let f = |m: Option<f64>| m.map_or("-".to_string(), |v| format!("{v:.3}"));
    format!(
        "\n{what} (Ours): mean probability {of} at the decoded vertices \
         within {} m of a ground-truth fork or merge {} ({} vertices), more than {} m from every \
         one {} ({} vertices); ratio {}; AUROC {} for \"this step's RoI ({} m ahead, {} m \
         wide) holds a ground-truth event\" ({} such steps of {}).\n",
        StateSignal::NEAR_M,
        f(s.near_mean()),
        s.near_vertices,
        StateSignal::FAR_M,
        f(s.far_mean()),
        s.far_vertices,
        match (s.near_mean(), s.far_mean()) {
            (Some(n), Some(fm)) if fm > 0.0 => format!("{:.1}x", n / fm),
            _ => "-".into(),
        },
        f(s.auroc()),
        StateSignal::ROI_AHEAD_M,
        StateSignal::ROI_ACROSS_M,
        s.roi_steps().0,
        s.roi_steps().0 + s.roi_steps().1,
    )
}

/// The four methods' predictions on one crop that share the model's forward pass, in
/// [`METHODS`] order.
fn predict_all(
    model: &Model,
    img: &Raster<u8>,
    gt: &LaneGraph,
    base: &MapConfig,
    dev: &Device,
) -> Result<(Vec<LaneGraph>, Option<OursEvents>)> {
    let (grid, pixels): (BevGrid, Vec<f32>) = downsample(img, model.config.train.metres_per_pixel);
    let (feats, dt) = image_features(&model.net, &pixels, &grid, dev)?;
    let dt_graph = dt_baseline(
        &dt,
        base.extract.dt_threshold,
        base.extract.min_path_px,
        1.0,
    )?;
    let no_recovery = ExtractConfig {
        recovery: false,
        ..base.extract.clone()
    };
    let hran_cfg = MapConfig {
        use_state: false,
        extract: no_recovery.clone(),
        ..base.clone()
    };
    let no_r = MapConfig {
        extract: no_recovery,
        ..base.clone()
    };
    let starts = gt_starts(gt);
    let decode = |cfg: &MapConfig, starts: Option<&[Vertex]>| {
        map_features(&model.net, &feats, dt.clone(), &grid, cfg, starts)
    };
    // The three decodings are independent: side by side, they keep both threads busy, where
    // each alone is a chain of small ops that barely splits (docs/benchmarks.md).
    let (hran, (ours_no_r, ours)) = rayon::join(
        || decode(&hran_cfg, Some(&starts)),
        || rayon::join(|| decode(&no_r, None), || decode(base, None)),
    );
    let ours = ours?;
    Ok((
        vec![dt_graph, hran?.graph, ours_no_r?.graph, ours.graph],
        ours.event_maps.map(|maps| (maps, ours.events)),
    ))
}

fn section_markdown(args: &Args, reports: &[(String, Report)], crops: usize, secs: f64) -> String {
    let rows: Vec<(&str, &Report)> = reports.iter().map(|(m, r)| (m.as_str(), r)).collect();
    let mut md = format!(
        "Command: `dagmap eval --model {} --data {} --split {} --part {}{}{}` ({crops} crops, {secs:.1} s per crop for all {} methods on this machine; synthetic data)\n\n",
        args.model.display(),
        args.set.data.display(),
        args.set.split,
        args.set.part,
        [
            (args.set.limit > 0).then(|| format!(" --limit {}", args.set.limit)),
            (args.set.observed == crate::datasets::ObservedRule::Sparse)
                .then(|| " --observed sparse".to_string()),
        ]
        .into_iter()
        .flatten()
        .collect::<String>(),
        args.dt_model
            .iter()
            .enumerate()
            .map(|(i, m)| format!(
                "{}{}",
                if i == 0 { " --dt-model " } else { " " },
                m.display()
            ))
            .collect::<String>()
            + &args
                .cv
                .iter()
                .enumerate()
                .map(|(i, m)| format!("{}{}", if i == 0 { " --cv " } else { " " }, m.display()))
                .collect::<String>(),
        reports.len()
    );
    md.push_str(&table1_markdown(&rows));
    md.push_str("\n\n");
    let rows: Vec<(Vec<String>, &Report)> =
        reports.iter().map(|(m, r)| (vec![m.clone()], r)).collect();
    md.push_str(&topology_markdown(&["Method"], &rows));
    md
}
