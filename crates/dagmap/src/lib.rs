//! # dagmap
//!
//! The driver: it wires the library crates into the `dagmap` command-line tool.
//!
//! This crate owns command-line flags, run directories and the user-facing output (progress,
//! tables, pictures). The algorithms live below it:
//! `dagmap-geom` (geometry, rasters, distance transforms, skeletons), `dagmap-graph` (the lane
//! DAG and Algorithm 1) and `dagmap-metrics` (precision/recall/topology). Nothing here is needed
//! to use those crates from your own code.
//!
//! Subcommands (each a module with an `Args` struct and a `run` function):
//! - `dagmap score`: the paper's metrics between two GeoJSON lane graphs ([`score`]);
//! - `dagmap convert`, `dagmap render-map`: lane maps in and out ([`maps`]);
//! - `dagmap rasterize`: a LAS/LAZ cloud to the BEV intensity image ([`rasterize`]);
//! - `dagmap synth`, `dagmap train`: datasets and training ([`synth`], [`train`]);
//! - `dagmap map`, `dagmap demo`: inference on one input ([`map`], [`demo`]);
//! - `dagmap eval`, `dagmap ablation`: the paper's Tables 1 and 2 ([`eval`], [`ablation`]);
//! - `dagmap calibrate`: a model's inference settings fitted on its training crops ([`calibrate`]);
//! - `dagmap ensemble`: event headers trained on one tracer joined into one model ([`ensemble`]);
//! - `dagmap tile`: one cloud cut into a survey's square LAZ tiles ([`tile`]);
//! - `dagmap plan`, `map-crop`, `map-region`, `merge`: a survey planned into crops, mapped
//!   crop by crop (on a batch scheduler or locally) and joined ([`plan`], [`map_crop`],
//!   [`map_region`], [`merge`]).
//!
//! Shared modules, which no subcommand owns: [`models`] (model choice, loading, settings,
//! provenance), [`outputs`] (maps in; graphs, Lanelet2, overlays, scores and results sections
//! out), [`datasets`] (crops of a synthetic dataset), [`region`] (the region folder the survey
//! commands share), [`bundled`] (the embedded model),
//! [`overlay`] (drawing), [`device`]. Subcommands import those and the library crates, never
//! each other (`train` calibrates through [`models::calibrate`], as `calibrate` does).

pub mod ablation;
pub mod bundled;
pub mod calibrate;
pub mod datasets;
pub mod demo;
pub mod device;
pub mod ensemble;
pub mod eval;
pub mod map;
pub mod map_crop;
pub mod map_region;
pub mod maps;
pub mod merge;
pub mod models;
pub mod outputs;
pub mod overlay;
pub mod plan;
pub mod rasterize;
pub mod region;
pub mod score;
pub mod synth;
pub mod tile;
pub mod train;

pub use dagmap_cloud as cloud;
pub use dagmap_geom as geom;
pub use dagmap_graph as graph;
pub use dagmap_maps as maps_io;
pub use dagmap_metrics as metrics;
pub use dagmap_nn as nn;
pub use dagmap_synth as synth_lib;

/// Print a status line about `output`: to stdout, or to stderr when `output` is `-` (then
/// stdout carries the data itself). A closed stream is not an error worth a panic.
pub fn say(output: &std::path::Path, line: &str) {
    use std::io::Write;
    if output.as_os_str() == dagmap_geom::STDOUT_PATH {
        let _ = writeln!(std::io::stderr(), "{line}");
    } else {
        let _ = writeln!(std::io::stdout(), "{line}");
    }
}

/// Check every output a command will write before it starts
/// ([`dagmap_geom::check_output_path`]): the error names the path.
///
/// ```
/// let dir = tempfile::tempdir()?;
/// let fresh = dir.path().join("map.geojson");
/// assert!(dagmap::check_outputs([Some(fresh.as_path()), None]).is_ok());
/// // A folder is not a file to replace: refused, naming it.
/// let e = dagmap::check_outputs([Some(dir.path())]).unwrap_err();
/// assert!(e.to_string().contains(&dir.path().display().to_string()));
/// # Ok::<(), std::io::Error>(())
/// ```
pub fn check_outputs<'a>(
    paths: impl IntoIterator<Item = Option<&'a std::path::Path>>,
) -> anyhow::Result<()> {
    for path in paths.into_iter().flatten() {
        dagmap_geom::check_output_path(path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    Ok(())
}

/// A progress bar over `len` items named `unit` ("crops", "areas"), with an ETA and a message.
pub fn progress_bar(len: usize, unit: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{spinner}} {{bar:40}} {{pos}}/{{len}} {unit} ({{eta}}) {{msg}}"
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}
