//! Model choice and loading for every command that maps: `--model`, `$DAGMAP_MODEL` or the
//! embedded default, a model's inference settings (`map.json` or `--config`), and provenance.
//! Shared by the subcommands; it is no subcommand's internals.

use crate::bundled::{ModelChoice, Provenance};
use anyhow::Result;
use dagmap_geom::Raster;
use dagmap_nn::candle_core::Device;
pub use dagmap_nn::{DtModel, MODEL_MAP_CONFIG, Model, downsample};
use dagmap_nn::{MapConfig, MapOutput, ModelFiles};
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
