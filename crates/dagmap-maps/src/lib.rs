//! # dagmap-maps
//!
//! Lane maps in and out of dagmap. Readers turn real lane maps into the ground-truth
//! lane-boundary DAG ([`dagmap_graph::LaneGraph`]):
//! - CommonRoad XML 2020a lanelet networks ([`CommonRoadMap`]);
//! - Argoverse 2 map JSON ([`Av2Map`]).
//!
//! [`read_any`] reads any of them (and GeoJSON, Lanelet2) by its name with its georeference
//! ([`MapFormat::detect`], exiD's offsets from its `config.yaml`), and
//! [`write_lanelet2_placed`] writes Lanelet2 at a given or the map's own origin.
//!
//! All of them produce *pieces* (one per lanelet side), and [`assemble`] turns pieces into
//! maximal boundaries: shared bounds merged, pieces chained along the road, forks and merges
//! found where boundaries split and join.
//!
//! This crate owns XML and JSON map parsing and nothing else; `dagmap-graph` stays free of
//! parsers (see ARCHITECTURE.md for why this is a crate of its own).
//!
//! ```
//! use dagmap_maps::{Lanelet2WriteOptions, MapFormat, read_any, write_lanelet2_placed};
//! let a9 = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
//!     .join("../../tests/fixtures/commonroad/DEU_A9-3_1_T-1.xml");
//! let map = read_any(&a9, None)?;
//! assert_eq!(map.format, MapFormat::CommonRoad);
//! let dir = tempfile::tempdir()?;
//! let osm = dir.path().join("a9.osm");
//! let (stats, _origin) =
//!     write_lanelet2_placed(&map.graph, map.frame, None, &Lanelet2WriteOptions::default(), &osm)?;
//! assert!(stats.lanelets > 0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod any;
mod assemble;
mod av2;
mod commonroad;
mod error;
mod geo;
mod geojson_geo;
mod lanelet2;

pub use any::{
    DEFAULT_ORIGIN, LoadedMap, MapFormat, check_origin, exid_offsets, read_any,
    write_lanelet2_placed,
};
pub use assemble::{
    AssembleOptions, AssembleStats, JUNCTION_ALLOWANCE_M, Piece, assemble, overlapping_boundaries,
};
pub use av2::{Av2Map, Av2Options, LaneSegment, av2_marking};
pub use commonroad::{
    CommonRoadMap, CommonRoadOptions, Lanelet, MissingMarking, commonroad_marking,
};
pub use error::{MapError, Result};
pub use geo::{GeoFrame, utm_from_wgs84, utm_zone, wgs84_from_utm};
pub use geojson_geo::{read_geojson_any, to_wgs84_geojson, write_wgs84_geojson};
pub use lanelet2::{
    Lanelet2Lanelet, Lanelet2Map, Lanelet2Stats, Lanelet2WriteOptions, lanelet2_marking,
    to_lanelet2, write_lanelet2,
};

/// Largest coordinate magnitude (metres) a map may use: 10 000 km, beyond any projected frame
/// on Earth. Larger values are refused as corrupt.
pub const MAX_COORDINATE_M: f64 = 1.0e7;
