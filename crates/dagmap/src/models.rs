//! Model choice and loading for every command that maps: `--model`, `$DAGMAP_MODEL` or the
//! embedded default, a model's inference settings (`map.json` or `--config`), and provenance.
//! Shared by the subcommands; it is no subcommand's internals.

use crate::bundled::{ModelChoice, Provenance};
use crate::datasets::{CropSet, read_crop};
use anyhow::{Context, Result};
use dagmap_geom::Raster;
use dagmap_geom::write_atomically;
use dagmap_graph::{RidgeConfig, RidgeFit};
use dagmap_nn::candle_core::Device;
pub use dagmap_nn::{DtModel, MODEL_MAP_CONFIG, Model, downsample};
use dagmap_nn::{MapConfig, MapOutput, ModelFiles};
use dagmap_nn::{image_features, map_features};
use dagmap_synth::Manifest;
use serde::Serialize;
use std::path::Path;

/// What made outputs of a model (the tool's version, the model's name and hash).
pub fn provenance(model: &Model) -> Provenance {
    Provenance::of(&model.files)
}

/// Load a model folder for inference.
pub fn load_model(dir: &Path, dev: &Device) -> Result<Model> {
    Ok(Model::load(dir, dev)?)
}

/// Load the model `--model` names, else `$DAGMAP_MODEL`'s, else the embedded default.
pub fn load_chosen_model(flag: Option<&Path>, dev: &Device) -> Result<Model> {
    match ModelChoice::resolve(flag) {
        ModelChoice::Flag(dir) => load_model(&dir, dev),
        choice => load_model_files(choice.files()?, dev),
    }
}

/// Load a model's files (a folder read into memory, or the embedded model) for inference.
pub fn load_model_files(files: ModelFiles, dev: &Device) -> Result<Model> {
    Ok(Model::from_files(files, dev)?)
}

/// Load a DT-baseline model folder.
pub fn load_dt_model(dir: &Path, dev: &Device) -> Result<DtModel> {
    Ok(DtModel::load(dir, dev)?)
}

/// Map an 8-bit BEV image with `model` ([`Model::map_raster`]); errors name `what`.
pub fn map_raster(
    model: &Model,
    img: &Raster<u8>,
    cfg: &MapConfig,
    what: &Path,
) -> Result<MapOutput> {
    Ok(model.map_raster(img, cfg, &what.display().to_string())?)
}

/// The inference settings for `model`: `--config`'s file when given, else the model's
/// [`MODEL_MAP_CONFIG`] when it has one, else the defaults (said on stderr: an uncalibrated
/// model maps with the default ridge setting).
pub fn model_map_config(config: Option<&Path>, model: &Model) -> Result<MapConfig> {
    match (config, model.is_calibrated()) {
        (Some(p), _) => read_map_config(Some(p)),
        (None, true) => Ok(model.map_config()?),
        (None, false) => {
            eprintln!(
                "note: {} has no {MODEL_MAP_CONFIG} (not calibrated): mapping with the default inference settings",
                model.files.origin
            );
            Ok(MapConfig::default())
        }
    }
}

/// Inference settings from a JSON file (missing fields take their defaults), or the defaults.
pub fn read_map_config(path: Option<&Path>) -> Result<MapConfig> {
    match path {
        None => Ok(MapConfig::default()),
        Some(p) => Ok(dagmap_nn::read_map_config(p)?),
    }
}

/// What `dagmap calibrate --write` stores: the settings that differ from `MapConfig`'s
/// defaults, and how they were found. Other keys of a `map.json` already there (the event
/// settings) are kept.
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

/// Fit a model's ridge weight on `set`'s crops (`dagmap calibrate`, and `dagmap train` at its
/// end), print the fit, and with `write` store it in the model folder's `map.json`. `config`
/// gives the decoding the fit starts from (default: the defaults, whatever `map.json` says).
pub fn calibrate(
    model_dir: &Path,
    set: &CropSet,
    config: Option<&Path>,
    write: bool,
) -> Result<()> {
    let dev = Device::Cpu;
    let model = load_model(model_dir, &dev)?;
    let manifest = Manifest::read(&set.data)?;
    let crops = set.select(&manifest)?;
    let mut cfg: MapConfig = read_map_config(config)?;
    let ridge = cfg.extract.ridge.take().unwrap_or_default();
    let mut fit = RidgeFit::default();
    let bar = indicatif::ProgressBar::new(crops.len() as u64);
    for c in &crops {
        bar.set_message(c.id.clone());
        let (img, gt) = read_crop(&set.data, c, set.observed)?;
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
        model_dir.display(),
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
    if write {
        let path = model_dir.join(MODEL_MAP_CONFIG);
        let stored = Stored {
            ridge: RidgeConfig {
                weight: summary.weight,
                ..ridge
            },
            calibration: summary,
        };
        store_calibration(&path, &stored)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// Write `stored` into the `map.json` at `path` (atomically), keeping the other keys of one
/// already there (the event settings).
fn store_calibration(path: &Path, stored: &Stored) -> Result<()> {
    let mut merged = match std::fs::read(path) {
        Ok(bytes) => serde_json::from_slice::<serde_json::Value>(&bytes)
            .with_context(|| format!("reading {}", path.display()))?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => serde_json::json!({}),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let serde_json::Value::Object(fields) = &mut merged else {
        anyhow::bail!("{}: not a JSON object", path.display());
    };
    if let serde_json::Value::Object(new) = serde_json::to_value(stored)? {
        fields.extend(new);
    }
    let json = serde_json::to_vec_pretty(&merged)?;
    write_atomically(path, |w| std::io::Write::write_all(w, &json))
        .with_context(|| format!("writing {}", path.display()))
}
