//! Trained models ready for inference: a model folder (or its files in memory) loaded onto a
//! device, with its calibrated inference settings, and mapping a BEV raster in one call (issue
//! 20: a downstream crate maps a crop in a few lines).
//!
//! ```no_run
//! use dagmap_geom::{Raster, RasterSidecar};
//! use dagmap_nn::{Model, candle_core::Device};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let model = Model::load("models/cpu-roi".as_ref(), &Device::Cpu)?;
//! let side = RasterSidecar::read_for("crop.png".as_ref())?;
//! let bev = Raster::<u8>::read_png("crop.png".as_ref(), side.grid)?;
//! let out = dagmap_nn::in_rayon_pool(|| model.map_raster(&bev, &model.map_config()?, "crop.png"))?;
//! println!("{} boundaries", out.graph.boundary_metas().len());
//! # Ok(()) }
//! ```

use crate::checkpoint::{ModelFiles, load_model_weights};
use crate::config::{Config, NetConfig, NetKind};
use crate::dtnet::{DtNet, dt_net};
use crate::infer::{MapConfig, MapOutput, map_image};
use crate::model::{DagMapperNet, dagmapper};
use crate::{INPUT_MULTIPLE, NnError, Result};
use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use dagmap_geom::{BevGrid, Raster};
use std::path::Path;

/// The file in a model folder holding its calibrated inference settings (a [`MapConfig`] as
/// JSON, only the fields that differ from the defaults), written by `dagmap calibrate --write`.
pub const MODEL_MAP_CONFIG: &str = "map.json";

/// A DAGMapper model loaded for inference.
pub struct Model {
    /// The network, built on its weights as constants.
    pub net: DagMapperNet,
    /// Its configuration (the resolution it was trained at is `train.metres_per_pixel`).
    pub config: Config,
    /// Its files (config, weights, `map.json`), for provenance.
    pub files: ModelFiles,
    /// The device it runs on.
    pub device: Device,
}

/// A separately trained DT-baseline model (`kind = "dt-baseline"`) loaded for inference.
pub struct DtModel {
    /// The network.
    pub net: DtNet,
    /// Its configuration.
    pub config: Config,
    /// Where it came from (a folder, or `embedded:<name>`).
    pub origin: String,
    /// The device it runs on.
    pub device: Device,
}

fn bad(origin: &str, reason: String) -> NnError {
    NnError::Checkpoint {
        path: origin.into(),
        reason,
    }
}

impl Model {
    /// Load a model folder (`config.toml`, `state.json`, `weights.safetensors`, optional
    /// `map.json`). Non-finite weights are refused naming the tensor.
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        Self::from_files(ModelFiles::read_dir(dir)?, device)
    }

    /// Load a model's files already in memory (a folder read, or an embedded model).
    pub fn from_files(files: ModelFiles, device: &Device) -> Result<Self> {
        let config = files.config()?;
        if config.net.kind != NetKind::Dagmapper {
            return Err(bad(
                &files.origin,
                "a DT-baseline model (`kind = \"dt-baseline\"`), which draws no lane graph of its own: give it to `dagmap eval --dt-model`; mapping needs a DAGMapper model such as models/cpu-roi".into(),
            ));
        }
        let net = build_on_constants(&files, &config, device, |c, vb| dagmapper(c, vb))?;
        Ok(Self {
            net,
            config,
            files,
            device: device.clone(),
        })
    }

    /// Where it came from: its folder, or `embedded:<name>`.
    pub fn origin(&self) -> &str {
        &self.files.origin
    }

    /// The model's own inference settings: its [`MODEL_MAP_CONFIG`], or the defaults when it has
    /// none (an uncalibrated model: [`Model::is_calibrated`] says which).
    pub fn map_config(&self) -> Result<MapConfig> {
        match &self.files.map_json {
            Some(text) => parse_map_config(text, &format!("{}/{MODEL_MAP_CONFIG}", self.origin())),
            None => Ok(MapConfig::default()),
        }
    }

    /// Whether the model has its own inference settings ([`MODEL_MAP_CONFIG`]).
    pub fn is_calibrated(&self) -> bool {
        self.files.map_json.is_some()
    }

    /// Map an 8-bit BEV raster (0: no return): averaged to the model's resolution, then
    /// [`map_image`], the observed-road cut ([`crate::observed_road_cut`]) and the paint step
    /// ([`crate::paint_snapped`]), both on `img` itself. Errors name `what` (the input's
    /// name): a raster coarser than the model's resolution, one without road (every pixel 0),
    /// one smaller than the network's minimum.
    /// Call it on a rayon worker ([`crate::in_rayon_pool`]).
    pub fn map_raster(&self, img: &Raster<u8>, cfg: &MapConfig, what: &str) -> Result<MapOutput> {
        let mpp = self.config.train.metres_per_pixel;
        let input = |reason: String| NnError::Input {
            what: what.to_owned(),
            reason,
        };
        if img.grid().metres_per_pixel > mpp * 1.01 {
            return Err(input(format!(
                "{} m/px is coarser than the model's {mpp} m/px",
                img.grid().metres_per_pixel
            )));
        }
        if img.data().iter().all(|&v| v == 0) {
            return Err(input(
                "the raster is empty (every pixel 0): no road to map".into(),
            ));
        }
        let (grid, pixels) = downsample(img, mpp);
        let m = INPUT_MULTIPLE;
        if grid.width < m || grid.height < m {
            return Err(input(format!(
                "{} x {} px at {mpp} m/px is smaller than the network's {m} x {m} minimum",
                grid.width, grid.height
            )));
        }
        let mut out = map_image(&self.net, &pixels, &grid, cfg, None, &self.device)?;
        out.graph = crate::observed_road_cut(&out.graph, img, cfg)?;
        out.graph = crate::paint_snapped(&out.graph, img, cfg)?;
        Ok(out)
    }
}

impl DtModel {
    /// Load a DT-baseline model folder.
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        let files = ModelFiles::read_dir(dir)?;
        let config = files.config()?;
        if config.net.kind != NetKind::DtBaseline {
            return Err(bad(
                &files.origin,
                format!(
                    "not a DT-baseline model (its config has kind {:?}; train one with configs/dt-baseline.toml)",
                    config.net.kind
                ),
            ));
        }
        let net = build_on_constants(&files, &config, device, |c, vb| dt_net(c, vb))?;
        Ok(Self {
            net,
            config,
            origin: files.origin,
            device: device.clone(),
        })
    }

    /// The full-resolution DT of an 8-bit BEV raster, on the raster averaged to the model's
    /// resolution.
    pub fn dt_on_raster(&self, img: &Raster<u8>) -> Result<Raster<f32>> {
        let (grid, pixels) = downsample(img, self.config.train.metres_per_pixel);
        self.net.dt_on_grid(&pixels, &grid, &self.device)
    }
}

/// Inference settings from JSON text (missing fields take their defaults), checked
/// ([`MapConfig::validate`]); `origin` names the file in errors.
pub fn parse_map_config(text: &str, origin: &str) -> Result<MapConfig> {
    let cfg: MapConfig = serde_json::from_str(text).map_err(|e| NnError::MapConfig {
        origin: origin.to_owned(),
        reason: e.to_string(),
    })?;
    cfg.validate().map_err(|e| NnError::MapConfig {
        origin: origin.to_owned(),
        reason: e.to_string(),
    })?;
    Ok(cfg)
}

/// Inference settings from a JSON file (see [`parse_map_config`]).
pub fn read_map_config(path: &Path) -> Result<MapConfig> {
    let text = std::fs::read_to_string(path).map_err(|source| NnError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_map_config(&text, &path.display().to_string())
}

/// An 8-bit BEV image averaged down to `mpp` (by a whole factor): the grid and intensities /
/// 255, as [`map_image`] takes them.
pub fn downsample(img: &Raster<u8>, mpp: f64) -> (BevGrid, Vec<f32>) {
    let g = img.grid();
    let factor = (mpp / g.metres_per_pixel).round().max(1.0) as usize;
    let grid = g.downsampled(factor);
    let mut pixels = vec![0f32; grid.num_cells()];
    // u32: a cell of a very fine raster can average more than 65 535 pixels.
    let mut counts = vec![0u32; grid.num_cells()];
    for r in 0..g.height {
        for col in 0..g.width {
            let k = (r / factor) * grid.width + col / factor;
            pixels[k] += f32::from(img.data()[r * g.width + col]) / 255.0;
            counts[k] += 1;
        }
    }
    for (p, n) in pixels.iter_mut().zip(&counts) {
        *p /= (*n).max(1) as f32;
    }
    (grid, pixels)
}

/// Build a network for `config` with `build`, load the files' weights, and build it again on
/// those weights as constants, for inference.
///
/// Built on the `VarMap`'s variables, every forward pass records its graph for a backward that
/// never comes: each result holds its inputs, so all of a pass's activations live until its
/// output is dropped (`eval` with the DT network peaked at 6.9 GB on two 400 m x 60 m crops). On
/// constants the activations are freed as soon as the next layer has read them
/// (docs/benchmarks.md).
fn build_on_constants<N>(
    files: &ModelFiles,
    config: &Config,
    dev: &Device,
    build: impl Fn(&NetConfig, VarBuilder<'_>) -> candle_core::Result<N>,
) -> Result<N> {
    let vars = VarMap::new();
    build(&config.net, VarBuilder::from_varmap(&vars, DType::F32, dev))?;
    load_model_weights(files, &vars, config, dev)?;
    let constants = vars
        .data()
        .lock()
        .map_err(|_| bad(&files.origin, "the loaded weights' lock is poisoned".into()))?
        .iter()
        .map(|(name, var)| (name.clone(), var.as_tensor().detach()))
        .collect();
    Ok(build(
        &config.net,
        VarBuilder::from_tensors(constants, DType::F32, dev),
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Tensor;
    use dagmap_geom::Point2;

    /// A `map.json` names the extraction's settings at the top level (`ExtractConfig` is
    /// flattened into `MapConfig`): the bundled model's ridge weight and an explicit `null`
    /// land where they belong, and an unknown value is refused by field name.
    #[test]
    fn map_json_fields_reach_the_extraction_settings() {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/cpu-roi/map.json"),
        )
        .unwrap();
        let cfg = parse_map_config(&text, "map.json").unwrap();
        assert_eq!(cfg.extract.ridge.map(|r| r.weight), Some(0.9));
        assert!(cfg.extract.recovery && cfg.evidence.is_some());
        let cfg = parse_map_config(
            r#"{"stitch": null, "recovery_rounds": 1, "end_after": 3}"#,
            "m",
        )
        .unwrap();
        assert_eq!(
            (
                cfg.extract.stitch,
                cfg.extract.recovery_rounds,
                cfg.end_after
            ),
            (None, 1, 3)
        );
        let e = parse_map_config(r#"{"min_path_px": -1}"#, "m.json").unwrap_err();
        assert!(
            e.to_string().contains("m.json") && e.to_string().contains("min_path_px"),
            "{e}"
        );
    }

    /// A cell of a fine raster can average more pixels than a u16 counts (300 x 300 pixels of
    /// 0.5 mm into one 10 cm cell... here 90 000 into one): the mean is still the pixels' mean.
    #[test]
    fn downsample_averages_more_pixels_per_cell_than_a_u16_counts() {
        let g = BevGrid::new(Point2::new(0.0, 0.0), 1e-4, 300, 300).unwrap();
        let img = Raster::from_vec(g, vec![200u8; 300 * 300]).unwrap();
        let (grid, pixels) = downsample(&img, 0.1);
        assert_eq!((grid.width, grid.height), (1, 1));
        // (f32 sums of 90 000 values: a few parts in 10 000 off, not a wrapped count.)
        assert!((pixels[0] - 200.0 / 255.0).abs() < 1e-3, "{}", pixels[0]);
    }

    /// Loaded for inference, a model's weights are constants: a forward pass records no graph,
    /// so its activations are freed as it goes (the bundled models, committed in the repo).
    #[test]
    fn loaded_models_record_no_graph() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
        let dev = Device::Cpu;
        let image = Tensor::zeros((1, 1, 64, 64), DType::F32, &dev).unwrap();
        let model = Model::load(&root.join("cpu-roi"), &dev).unwrap();
        let feats = model.net.features(&image).unwrap();
        assert!(!feats.d.track_op(), "D of a loaded model tracks its graph");
        let dt = DtModel::load(&root.join("dt-baseline/s0"), &dev).unwrap();
        assert!(!dt.net.forward(&image).unwrap().track_op());
    }

    #[test]
    fn downsample_averages_whole_blocks() {
        let grid = BevGrid::new(Point2::new(0.0, 4.0), 1.0, 4, 4).expect("grid");
        let img = Raster::from_vec(grid, (0..16).map(|v| (v * 10) as u8).collect()).expect("r");
        let (g, px) = downsample(&img, 2.0);
        assert_eq!((g.width, g.height), (2, 2));
        // Top-left block: 0, 10, 40, 50 -> 25 / 255.
        assert!((px[0] - 25.0 / 255.0).abs() < 1e-6, "{}", px[0]);
    }
}
