//! `dagmap convert` and `dagmap render-map`: lane maps in the formats we read and write.

use crate::overlay::{FORK_COLOUR, GraphStyle, MERGE_COLOUR, Overlay};
use anyhow::{Context, Result, bail};
use dagmap_graph::{AttachOptions, LaneGraph, Marking};
use dagmap_maps::{
    Av2Map, Av2Options, CommonRoadMap, CommonRoadOptions, GeoFrame, Lanelet2Map,
    Lanelet2WriteOptions, read_geojson_any, write_lanelet2, write_wgs84_geojson,
};
use std::path::{Path, PathBuf};

/// Where a graph without a georeference is put on the globe for Lanelet2 output (lat, lon).
pub const DEFAULT_ORIGIN: (f64, f64) = (0.0, 0.0);

/// A lane graph and, when the source had one, its place on the globe.
pub struct LoadedMap {
    /// The lane-boundary DAG (metres, the map's local frame).
    pub graph: LaneGraph,
    /// The local frame's georeference.
    pub frame: Option<GeoFrame>,
}

/// exiD's `config.yaml` beside a CommonRoad file gives the UTM offsets of each map's local
/// frame (`x_offset_lanelets`, `y_offset_lanelets` under the map's name). A minimal reader for
/// that one layout.
pub fn exid_offsets(xml: &Path) -> Option<(f64, f64)> {
    let name = xml.file_stem()?.to_str()?;
    let text = std::fs::read_to_string(xml.with_file_name("config.yaml")).ok()?;
    let mut in_offsets = false;
    let mut in_map = false;
    let (mut x, mut y) = (None, None);
    for line in text.lines() {
        let indent = line.len() - line.trim_start().len();
        let t = line.trim();
        if indent == 0 {
            in_offsets = t.starts_with("offsets:");
            in_map = false;
            continue;
        }
        if !in_offsets {
            continue;
        }
        if indent <= 2 && t.ends_with(':') {
            in_map = t.trim_end_matches(':').trim() == name;
            continue;
        }
        if in_map {
            let mut kv = t.splitn(2, ':');
            let (k, v) = (kv.next()?.trim(), kv.next().map(str::trim).unwrap_or(""));
            match k {
                "x_offset_lanelets" => x = v.parse().ok(),
                "y_offset_lanelets" => y = v.parse().ok(),
                _ => {}
            }
        }
    }
    Some((x?, y?))
}

/// Map formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// CommonRoad XML 2020a (`.xml`).
    Commonroad,
    /// Argoverse 2 map JSON (`log_map_archive_*.json`, or a sensor-log directory).
    Av2,
    /// GeoJSON lane graph (`.geojson`).
    Geojson,
    /// Lanelet2 OSM (`.osm`).
    Lanelet2,
}

impl Format {
    /// Guess from a path: a directory is an Argoverse 2 log, `.xml` CommonRoad, `.geojson`
    /// GeoJSON, other `.json` Argoverse 2.
    pub fn guess(path: &Path) -> Result<Self> {
        if path.is_dir() {
            return Ok(Format::Av2);
        }
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("xml") => Ok(Format::Commonroad),
            Some("geojson") => Ok(Format::Geojson),
            Some("json") => Ok(Format::Av2),
            Some("osm") => Ok(Format::Lanelet2),
            _ => bail!(
                "{}: cannot tell the format from the name; pass --from",
                path.display()
            ),
        }
    }
}

impl Format {
    /// Guess an output's format from its name: `.geojson` or `.osm`.
    pub fn guess_output(path: &Path) -> Result<Self> {
        if path.is_dir() {
            bail!(
                "{}: is a directory; give the output file's name (`.geojson` or `.osm`)",
                path.display()
            );
        }
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("geojson") => Ok(Format::Geojson),
            Some("osm") => Ok(Format::Lanelet2),
            _ => bail!(
                "{}: cannot tell the output format from the name (`.geojson` or `.osm`); pass --to",
                path.display()
            ),
        }
    }
}

/// Read any supported map as a lane graph.
pub fn load(path: &Path, from: Option<Format>) -> Result<LaneGraph> {
    Ok(load_map(path, from)?.graph)
}

/// Read any supported map with its georeference.
pub fn load_map(path: &Path, from: Option<Format>) -> Result<LoadedMap> {
    let format = match from {
        Some(f) => f,
        None => Format::guess(path)?,
    };
    let context = path.display().to_string();
    let (graph, frame) = match format {
        Format::Commonroad => {
            let map = CommonRoadMap::read(path)?;
            let (g, stats) = map.to_lane_graph(&CommonRoadOptions::default(), &context)?;
            tracing::info!(lanelets = map.lanelets.len(), ?stats, "read CommonRoad");
            let frame = match (&map.geo_reference, exid_offsets(path)) {
                (Some(proj), Some((x, y))) => GeoFrame::from_proj_utm(proj, x, y),
                _ => None,
            };
            (g, frame)
        }
        Format::Av2 => {
            let map = Av2Map::read_log_or_file(path)?;
            let (g, stats) = map.to_lane_graph(&Av2Options::default(), &context)?;
            tracing::info!(
                lane_segments = map.lane_segments.len(),
                ?stats,
                "read Argoverse 2 map"
            );
            (g, None)
        }
        Format::Geojson => read_geojson_any(path, None, &AttachOptions::default())?,
        Format::Lanelet2 => {
            let map = Lanelet2Map::read(path)?;
            let (g, stats) =
                map.to_lane_graph(&dagmap_maps::AssembleOptions::default(), &context)?;
            tracing::info!(lanelets = map.lanelets.len(), ?stats, "read Lanelet2");
            (g, Some(map.frame))
        }
    };
    tracing::info!(
        boundaries = graph.boundary_metas().len(),
        forks = graph.forks().count(),
        merges = graph.merges().count(),
        georeferenced = frame.is_some(),
        "lane graph"
    );
    Ok(LoadedMap { graph, frame })
}

/// Flags of `dagmap convert`.
#[derive(Debug, Clone, clap::Args)]
pub struct ConvertArgs {
    /// Input map.
    pub input: PathBuf,
    /// Output file.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Input format (default: from the name).
    #[arg(long, value_enum)]
    pub from: Option<Format>,
    /// Output format (default: from the name: `.geojson` or `.osm`).
    #[arg(long, value_enum)]
    pub to: Option<Format>,
    /// For maps without a georeference: the latitude,longitude to place the local origin at in
    /// Lanelet2 output (load the file in Lanelet2 with the same origin).
    #[arg(long, value_delimiter = ',', num_args = 1)]
    pub origin: Option<Vec<f64>>,
    /// Write GeoJSON in the local metric frame even when the map is georeferenced (default:
    /// WGS84 longitude/latitude, RFC 7946, whenever the source has a georeference).
    #[arg(long)]
    pub local: bool,
}

/// Convert a map.
pub fn convert(args: &ConvertArgs) -> Result<()> {
    crate::check_outputs([Some(args.output.as_path())])?;
    let to = match args.to {
        Some(f) => f,
        None => Format::guess_output(&args.output)?,
    };
    let map = load_map(&args.input, args.from)?;
    match to {
        Format::Geojson => match (map.frame, args.local) {
            (Some(frame), false) => {
                write_wgs84_geojson(&map.graph, &frame, &args.output)?;
                crate::say(
                    &args.output,
                    &format!(
                        "wrote {} in WGS84 ({} boundaries)",
                        args.output.display(),
                        map.graph.boundary_metas().len()
                    ),
                );
                return Ok(());
            }
            _ => map.graph.write_geojson(&args.output)?,
        },
        Format::Lanelet2 => {
            let frame = match (map.frame, args.origin.as_deref()) {
                (_, Some([lat, lon])) => GeoFrame::at(*lat, *lon),
                (_, Some(other)) => bail!("--origin takes lat,lon; got {other:?}"),
                (Some(f), None) => f,
                (None, None) => {
                    tracing::warn!(
                        "{} has no georeference: placing its origin at lat/lon {:?} (use --origin)",
                        args.input.display(),
                        DEFAULT_ORIGIN
                    );
                    GeoFrame::at(DEFAULT_ORIGIN.0, DEFAULT_ORIGIN.1)
                }
            };
            let stats = write_lanelet2(
                &map.graph,
                &frame,
                &Lanelet2WriteOptions::default(),
                &args.output,
            )?;
            let (lat, lon) = frame.wgs84_from_local(dagmap_geom::Point2::origin());
            crate::say(
                &args.output,
                &format!(
                    "wrote {}: {} line strings, {} lanelets, {} nodes; local origin at lat {lat:.9}, lon {lon:.9}",
                    args.output.display(),
                    stats.linestrings,
                    stats.lanelets,
                    stats.nodes
                ),
            );
            return Ok(());
        }
        other => bail!(
            "{}: dagmap writes maps as GeoJSON or Lanelet2 only, not {other:?}: pass --to geojson or --to lanelet2",
            args.output.display()
        ),
    }
    crate::say(
        &args.output,
        &format!(
            "wrote {} ({} boundaries)",
            args.output.display(),
            map.graph.boundary_metas().len()
        ),
    );
    Ok(())
}

/// Flags of `dagmap render-map`.
#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    /// Input map.
    pub input: PathBuf,
    /// Output PNG.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Input format (default: from the name).
    #[arg(long, value_enum)]
    pub from: Option<Format>,
    /// Metres per pixel.
    #[arg(long, default_value_t = 0.1)]
    pub res: f64,
}

/// Colour of a marking in renders.
pub fn marking_colour(m: Marking) -> [u8; 3] {
    match m {
        Marking::Solid => [245, 245, 245],
        Marking::Dashed => [250, 210, 60],
        Marking::None => [110, 110, 120],
        Marking::Unknown => [90, 160, 230],
    }
}

/// Draw a map: boundaries coloured by marking (solid white, dashed yellow, unmarked grey,
/// unknown blue), forks blue dots, merges orange dots.
pub fn render(args: &RenderArgs) -> Result<()> {
    crate::check_outputs([Some(args.output.as_path())])?;
    let graph = load(&args.input, args.from)?;
    let mut o = Overlay::covering(&[&graph], args.res, 5.0).context("canvas")?;
    let radius = (0.15 / args.res).max(1.0);
    for b in graph.to_boundaries() {
        o.draw_line(
            &b.polyline,
            GraphStyle {
                colour: marking_colour(b.marking),
                radius_px: radius,
            },
        );
    }
    let dot = (1.0 / args.res).max(3.0);
    for v in graph.forks() {
        o.draw_dot(graph.vertex(v).position, dot, FORK_COLOUR);
    }
    for v in graph.merges() {
        o.draw_dot(graph.vertex(v).position, dot, MERGE_COLOUR);
    }
    o.write_png(&args.output)?;
    let g = o.grid();
    crate::say(
        &args.output,
        &format!(
            "wrote {} ({} x {} px at {} m/px)",
            args.output.display(),
            g.width,
            g.height,
            args.res
        ),
    );
    Ok(())
}
