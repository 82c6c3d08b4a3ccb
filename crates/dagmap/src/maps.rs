//! `dagmap convert` and `dagmap render-map`: lane maps in the formats we read and write.

use crate::overlay::{FORK_COLOUR, GraphStyle, MERGE_COLOUR, Overlay};
use anyhow::{Context, Result, bail};
use dagmap_graph::Marking;
use dagmap_maps::{Lanelet2WriteOptions, MapFormat, write_lanelet2_placed, write_wgs84_geojson};
use std::path::PathBuf;

pub use dagmap_maps::{DEFAULT_ORIGIN, LoadedMap};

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
    /// The library's format.
    pub fn library(self) -> MapFormat {
        match self {
            Format::Commonroad => MapFormat::CommonRoad,
            Format::Av2 => MapFormat::Av2,
            Format::Geojson => MapFormat::GeoJson,
            Format::Lanelet2 => MapFormat::Lanelet2,
        }
    }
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
    if let Some([lat, lon]) = args.origin.as_deref() {
        dagmap_maps::check_origin(*lat, *lon).context("--origin")?;
    }
    let to = match args.to {
        Some(f) => f.library(),
        None => MapFormat::for_output(&args.output)?,
    };
    let map = crate::outputs::load_map(&args.input, args.from.map(Format::library))?;
    match to {
        MapFormat::GeoJson => match (map.frame, args.local) {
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
        MapFormat::Lanelet2 => {
            let origin = match args.origin.as_deref() {
                Some([lat, lon]) => Some((*lat, *lon)),
                Some(other) => bail!("--origin takes lat,lon; got {other:?}"),
                None => None,
            };
            if origin.is_none() && map.frame.is_none() {
                tracing::warn!(
                    "{} has no georeference: placing its origin at lat/lon {:?} (use --origin)",
                    args.input.display(),
                    DEFAULT_ORIGIN
                );
            }
            let (stats, at) = write_lanelet2_placed(
                &map.graph,
                map.frame,
                origin,
                &Lanelet2WriteOptions::default(),
                &args.output,
            )?;
            crate::say(
                &args.output,
                &crate::outputs::lanelet2_written(&args.output, &stats, at),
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
    let graph = crate::outputs::load(&args.input, args.from.map(Format::library))?;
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
