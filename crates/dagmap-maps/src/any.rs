//! Any map we read, by its name: format detection, one reader for all formats with the
//! georeference each carries, exiD's UTM offsets, and Lanelet2 output placed on the globe
//! (issue 20: map I/O lives here, not in the CLI).

use crate::{
    Av2Map, Av2Options, CommonRoadMap, CommonRoadOptions, GeoFrame, Lanelet2Map, Lanelet2Stats,
    Lanelet2WriteOptions, MapError, Result, read_geojson_any, write_lanelet2,
};
use dagmap_geom::Point2;
use dagmap_graph::{AttachOptions, LaneGraph};
use std::path::Path;

/// Where a graph without a georeference is put on the globe for Lanelet2 output (lat, lon).
pub const DEFAULT_ORIGIN: (f64, f64) = (0.0, 0.0);

/// The map formats dagmap reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum MapFormat {
    /// CommonRoad XML 2020a (`.xml`).
    CommonRoad,
    /// Argoverse 2 map JSON (`log_map_archive_*.json`, or a sensor-log folder).
    Av2,
    /// A GeoJSON lane graph (`.geojson`), local metres or WGS84.
    GeoJson,
    /// Lanelet2 OSM (`.osm`).
    Lanelet2,
}

impl MapFormat {
    /// Tell an input's format from its path: a folder is an Argoverse 2 log, `.xml`
    /// CommonRoad, `.geojson` GeoJSON, other `.json` Argoverse 2, `.osm` Lanelet2.
    pub fn detect(path: &Path) -> Result<Self> {
        if path.is_dir() {
            return Ok(Self::Av2);
        }
        match extension(path).as_deref() {
            Some("xml") => Ok(Self::CommonRoad),
            Some("geojson") => Ok(Self::GeoJson),
            Some("json") => Ok(Self::Av2),
            Some("osm") => Ok(Self::Lanelet2),
            _ => Err(MapError::Format {
                path: path.to_path_buf(),
                reason: "cannot tell the map format from the name (.xml, .json, .geojson, .osm, or an Argoverse 2 log folder); name it".into(),
            }),
        }
    }

    /// Tell an output's format from its path: `.geojson` or `.osm` (the formats we write).
    pub fn for_output(path: &Path) -> Result<Self> {
        if path.is_dir() {
            return Err(MapError::Format {
                path: path.to_path_buf(),
                reason: "is a directory; give the output file's name (`.geojson` or `.osm`)".into(),
            });
        }
        match extension(path).as_deref() {
            Some("geojson") => Ok(Self::GeoJson),
            Some("osm") => Ok(Self::Lanelet2),
            _ => Err(MapError::Format {
                path: path.to_path_buf(),
                reason: "cannot tell the output format from the name (`.geojson` or `.osm`); name it (--to)".into(),
            }),
        }
    }
}

fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
}

/// A lane graph read from a map and, when the source had one, its place on the globe.
#[derive(Clone, Debug)]
pub struct LoadedMap {
    /// The lane-boundary DAG (metres, the map's local frame).
    pub graph: LaneGraph,
    /// The local frame's georeference.
    pub frame: Option<GeoFrame>,
    /// The format it was read as.
    pub format: MapFormat,
}

/// Read any supported map (`format`, or [`MapFormat::detect`]) as a lane graph with its
/// georeference: a CommonRoad file's from its `geoReference` and exiD's `config.yaml` beside it
/// ([`exid_offsets`]), a Lanelet2 file's own, a GeoJSON's (WGS84 files are projected).
pub fn read_any(path: &Path, format: Option<MapFormat>) -> Result<LoadedMap> {
    let format = match format {
        Some(f) => f,
        None => MapFormat::detect(path)?,
    };
    let context = path.display().to_string();
    let (graph, frame) = match format {
        MapFormat::CommonRoad => {
            let map = CommonRoadMap::read(path)?;
            let (g, _) = map.to_lane_graph(&CommonRoadOptions::default(), &context)?;
            let frame = match (&map.geo_reference, exid_offsets(path)?) {
                (Some(proj), Some((x, y))) => GeoFrame::from_proj_utm(proj, x, y),
                _ => None,
            };
            (g, frame)
        }
        MapFormat::Av2 => {
            let map = Av2Map::read_log_or_file(path)?;
            let (g, _) = map.to_lane_graph(&Av2Options::default(), &context)?;
            (g, None)
        }
        MapFormat::GeoJson => read_geojson_any(path, None, &AttachOptions::default())?,
        MapFormat::Lanelet2 => {
            let map = Lanelet2Map::read(path)?;
            let (g, _) = map.to_lane_graph(&crate::AssembleOptions::default(), &context)?;
            (g, Some(map.frame))
        }
    };
    Ok(LoadedMap {
        graph,
        frame,
        format,
    })
}

/// exiD's `config.yaml` beside a CommonRoad file gives the UTM offsets of each map's local
/// frame: `offsets: <map name>: x_offset_lanelets, y_offset_lanelets`. `None` when there is no
/// `config.yaml` or it does not name this map; a `config.yaml` that is not YAML, or whose
/// offsets are not numbers, is an error naming it.
pub fn exid_offsets(xml: &Path) -> Result<Option<(f64, f64)>> {
    let Some(name) = xml.file_stem().and_then(|s| s.to_str()) else {
        return Ok(None);
    };
    let config = xml.with_file_name("config.yaml");
    let text = match std::fs::read_to_string(&config) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(MapError::Io {
                path: config,
                source,
            });
        }
    };
    let bad = |reason: String| MapError::Format {
        path: config.clone(),
        reason,
    };
    let docs =
        yaml_rust2::YamlLoader::load_from_str(&text).map_err(|e| bad(format!("not YAML: {e}")))?;
    let Some(doc) = docs.first() else {
        return Ok(None);
    };
    let entry = &doc["offsets"][name];
    if entry.is_badvalue() {
        return Ok(None);
    }
    let number = |key: &str| -> Result<f64> {
        let v = &entry[key];
        v.as_f64()
            .or_else(|| v.as_i64().map(|i| i as f64))
            .filter(|x| x.is_finite())
            .ok_or_else(|| bad(format!("offsets.{name}.{key} is not a number: {v:?}")))
    };
    Ok(Some((
        number("x_offset_lanelets")?,
        number("y_offset_lanelets")?,
    )))
}

/// Refuse a Lanelet2 origin off the globe our UTM frames cover: latitude -80..84, longitude
/// -180..180, both finite (an origin of 1000, 1000 used to write garbage coordinates).
pub fn check_origin(lat: f64, lon: f64) -> Result<()> {
    if lat.is_finite()
        && lon.is_finite()
        && (-80.0..=84.0).contains(&lat)
        && (-180.0..=180.0).contains(&lon)
    {
        Ok(())
    } else {
        Err(MapError::Origin { lat, lon })
    }
}

/// Write `graph` as Lanelet2, placed on the globe: at `origin` (lat, lon) when given, else
/// with the map's own `frame`, else at [`DEFAULT_ORIGIN`]. Returns the statistics and the
/// latitude / longitude of the local origin (load the file in Lanelet2 with that origin).
pub fn write_lanelet2_placed(
    graph: &LaneGraph,
    frame: Option<GeoFrame>,
    origin: Option<(f64, f64)>,
    options: &Lanelet2WriteOptions,
    path: &Path,
) -> Result<(Lanelet2Stats, (f64, f64))> {
    if let Some((lat, lon)) = origin {
        check_origin(lat, lon)?;
    }
    let frame = match (origin, frame) {
        (Some((lat, lon)), _) => GeoFrame::at(lat, lon),
        (None, Some(f)) => f,
        (None, None) => GeoFrame::at(DEFAULT_ORIGIN.0, DEFAULT_ORIGIN.1),
    };
    let stats = write_lanelet2(graph, &frame, options, path)?;
    Ok((stats, frame.wgs84_from_local(Point2::origin())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exid_offsets_are_read_by_map_name() {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(
            dir.path().join("config.yaml"),
            "locations:\n  1: A\noffsets:\n  DEU_A-1:\n    x_offset_lanelets: -504580\n    y_offset_lanelets: 965.5\n  DEU_B-1:\n    x_offset_lanelets: 12\n",
        )
        .expect("write");
        let xml = dir.path().join("DEU_A-1.xml");
        assert_eq!(exid_offsets(&xml).expect("yaml"), Some((-504580.0, 965.5)));
        assert_eq!(
            exid_offsets(&dir.path().join("other.xml")).expect("yaml"),
            None
        );
        let e = exid_offsets(&dir.path().join("DEU_B-1.xml")).expect_err("missing y");
        assert!(e.to_string().contains("y_offset_lanelets"), "{e}");
        std::fs::write(dir.path().join("config.yaml"), "offsets: [unclosed").expect("write");
        let e = exid_offsets(&xml).expect_err("not yaml");
        assert!(
            e.to_string().contains("config.yaml") && e.to_string().contains("not YAML"),
            "{e}"
        );
    }

    #[test]
    fn formats_are_told_from_names() {
        assert_eq!(
            MapFormat::detect(Path::new("a.XML")).expect("xml"),
            MapFormat::CommonRoad
        );
        assert_eq!(
            MapFormat::detect(Path::new("a.osm")).expect("osm"),
            MapFormat::Lanelet2
        );
        assert!(MapFormat::detect(Path::new("a.txt")).is_err());
        assert_eq!(
            MapFormat::for_output(Path::new("a.geojson")).expect("o"),
            MapFormat::GeoJson
        );
        let e = MapFormat::for_output(Path::new("a.json")).expect_err("json is not an output");
        assert!(e.to_string().contains("--to"), "{e}");
    }
}
