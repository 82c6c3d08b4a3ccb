//! Map one BEV crop with a trained model, from your own crate, in a few lines (issue 20):
//!
//!     cargo run --release -p dagmap-nn --example map_crop -- models/cpu-roi crop.png out.geojson
//!
//! `crop.png` is an 8-bit lowest-return intensity image with its `crop.png.json` sidecar, as
//! `dagmap rasterize` or `dagmap synth` write them.

use dagmap_geom::{Raster, RasterSidecar};
use dagmap_nn::{Model, candle_core::Device, in_rayon_pool};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args_os().skip(1).map(PathBuf::from);
    let (Some(model_dir), Some(png), Some(out)) = (args.next(), args.next(), args.next()) else {
        return Err("usage: map_crop MODEL_DIR CROP.png OUT.geojson".into());
    };
    let model = Model::load(&model_dir, &Device::Cpu)?;
    let grid = RasterSidecar::read_for(&png)?.grid;
    let bev = Raster::<u8>::read_png(&png, grid)?;
    let cfg = model.map_config()?;
    let mapped = in_rayon_pool(|| model.map_raster(&bev, &cfg, &png.display().to_string()))?;
    mapped.graph.write_geojson(&out)?;
    println!(
        "{}: {} boundaries, {} forks, {} merges -> {}",
        png.display(),
        mapped.graph.boundary_metas().len(),
        mapped.graph.forks().count(),
        mapped.graph.merges().count(),
        out.display()
    );
    Ok(())
}
