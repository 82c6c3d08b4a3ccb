//! `dagmap calibrate`: fit a model's inference settings on crops with ground truth (ours, not
//! the paper's). Today one setting: how far towards D's ridge each decoded vertex moves
//! ([`RidgeConfig::weight`], the one that puts the most decoded vertices within the metric's
//! 2 and 3 px of the ground truth: [`RidgeFit`]). Run it on the crops the
//! model was trained on, so that no dev or test crop chooses it; `--write` stores the result
//! in the model's folder as `map.json`, which `map`, `eval`, `ablation` and `demo` read when
//! no `--config` is given.

use crate::datasets::{CropSet, read_crop};
use crate::models::{MODEL_MAP_CONFIG, downsample, load_model, read_map_config};
use anyhow::{Context, Result};
use dagmap_geom::write_atomically;
use dagmap_graph::{RidgeConfig, RidgeFit};
use dagmap_nn::candle_core::Device;
use dagmap_nn::{MapConfig, image_features, map_features};
use dagmap_synth::Manifest;
use serde::Serialize;
use std::path::PathBuf;

/// Flags of `dagmap calibrate`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The model (a checkpoint directory).
    #[arg(long)]
    pub model: PathBuf,
    /// A dataset written by `dagmap synth`: the one the model was trained on.
    #[arg(long)]
    pub data: PathBuf,
    /// The model's split.
    #[arg(long, default_value_t = 0)]
    pub split: usize,
    /// Which part of the split to fit on: `train` (the default: the crops the model was
    /// trained on, so that no dev or test crop chooses its settings), `val`, `test` or `all`.
    #[arg(long, default_value = "train")]
    pub part: String,
    /// At most this many crops (0: all).
    #[arg(long, default_value_t = 0)]
    pub limit: usize,
    /// Inference settings as JSON (`MapConfig`) for the decoding the fit starts from; its
    /// `ridge` (or the defaults) gives the ridge's other settings. Default: the defaults,
    /// whatever the model's `map.json` says.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write the fitted settings to the model's `map.json` (atomically).
    #[arg(long)]
    pub write: bool,
}

/// What `dagmap calibrate --write` stores: the settings that differ from `MapConfig`'s
/// defaults, and how they were found.
#[derive(Debug, Serialize)]
struct Stored {
    ridge: RidgeConfig,
    calibration: Summary,
}

/// The fit's evidence.
#[derive(Debug, Serialize)]
struct Summary {
    data: String,
    split: usize,
    part: String,
    crops: usize,
    vertices: usize,
    weight: f64,
    median_error_m: [f64; 3],
    share_within_2_3_px: [[f64; 2]; 3],
}

/// Run `dagmap calibrate`.
pub fn run(args: &Args) -> Result<()> {
    let dev = Device::Cpu;
    let model = load_model(&args.model, &dev)?;
    let set = CropSet {
        data: args.data.clone(),
        split: args.split,
        part: args.part.clone(),
        limit: args.limit,
    };
    let manifest = Manifest::read(&set.data)?;
    let crops = set.select(&manifest)?;
    let mut cfg: MapConfig = read_map_config(args.config.as_deref())?;
    let ridge = cfg.ridge.take().unwrap_or_default();
    let mut fit = RidgeFit::default();
    let bar = indicatif::ProgressBar::new(crops.len() as u64);
    for c in &crops {
        bar.set_message(c.id.clone());
        let (img, gt) = read_crop(&set.data, c)?;
        let (grid, pixels) = downsample(&img, model.config.train.metres_per_pixel);
        let (feats, dt) = image_features(&model.net, &pixels, &grid, &dev)?;
        let out = map_features(&model.net, &feats, dt, &grid, &cfg, None)?;
        fit.add(&out.graph, &out.dt, &gt, &ridge);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let mpp = crops[0].grid.metres_per_pixel;
    let tols = [2.0 * mpp, 3.0 * mpp];
    let weight = fit
        .best_weight(&tols)
        .context("no decoded vertex near the ground truth had a ridge to move to")?;
    let ws = [0.0, weight, 1.0];
    let summary = Summary {
        data: set.data.display().to_string(),
        split: set.split,
        part: set.part.clone(),
        crops: crops.len(),
        vertices: fit.offsets.len(),
        weight: (weight * 1000.0).round() / 1000.0,
        median_error_m: ws.map(|w| fit.median_error(w).unwrap_or(f64::NAN)),
        share_within_2_3_px: ws.map(|w| tols.map(|t| fit.share_within(w, t).unwrap_or(f64::NAN))),
    };
    println!(
        "{}: ridge weight {:.3} from {} vertices on {} crops ({} split {} part {})",
        args.model.display(),
        summary.weight,
        summary.vertices,
        summary.crops,
        summary.data,
        summary.split,
        summary.part
    );
    for (k, label) in ["stay (0)", "fitted", "on the ridge (1)"]
        .iter()
        .enumerate()
    {
        println!(
            "  {label:>16}: median lateral error {:.1} cm, {:.1}% / {:.1}% within 2 / 3 px",
            100.0 * summary.median_error_m[k],
            100.0 * summary.share_within_2_3_px[k][0],
            100.0 * summary.share_within_2_3_px[k][1]
        );
    }
    if args.write {
        let path = args.model.join(MODEL_MAP_CONFIG);
        let stored = Stored {
            ridge: RidgeConfig {
                weight: summary.weight,
                ..ridge
            },
            calibration: summary,
        };
        let json = serde_json::to_vec_pretty(&stored)?;
        write_atomically(&path, |w| std::io::Write::write_all(w, &json))
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
