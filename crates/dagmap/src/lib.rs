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
//! - `dagmap calibrate`: a model's inference settings fitted on its training crops ([`calibrate`]).

pub mod ablation;
pub mod along;
pub mod bundled;
pub mod calibrate;
pub mod demo;
pub mod device;
pub mod eval;
pub mod map;
pub mod maps;
pub mod overlay;
pub mod rasterize;
pub mod score;
pub mod synth;
pub mod train;

pub use dagmap_cloud as cloud;
pub use dagmap_geom as geom;
pub use dagmap_graph as graph;
pub use dagmap_maps as maps_io;
pub use dagmap_metrics as metrics;
pub use dagmap_synth as synth_lib;
