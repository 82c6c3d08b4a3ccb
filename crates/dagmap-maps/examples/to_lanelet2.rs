//! Convert any lane map dagmap reads to Lanelet2 OSM, from your own crate (issue 20):
//!
//!     cargo run --release -p dagmap-maps --example to_lanelet2 -- map.geojson map.osm
//!
//! The input's format is detected (GeoJSON, CommonRoad XML, Argoverse 2 map JSON, Lanelet2);
//! a georeferenced map keeps its place, one in a local frame is placed at dagmap's default origin.

use dagmap_maps::{Lanelet2WriteOptions, read_any, write_lanelet2_placed};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    let [input, out] = args.as_slice() else {
        return Err("usage: to_lanelet2 MAP OUT.osm".into());
    };
    let map = read_any(input, None)?;
    let options = Lanelet2WriteOptions::default();
    let (stats, (lat, lon)) = write_lanelet2_placed(&map.graph, map.frame, None, &options, out)?;
    println!(
        "{}: {} lanelets, {} line strings, origin {lat:.6}, {lon:.6}",
        out.display(),
        stats.lanelets,
        stats.linestrings
    );
    Ok(())
}
