//! `dagmap convert` and `dagmap render-map`: lane maps in the formats we read and write.

use crate::overlay::{FORK_COLOUR, GraphStyle, MERGE_COLOUR, Overlay};
use anyhow::{Context, Result, bail};
use dagmap_graph::{AttachOptions, LaneGraph, Marking};
use dagmap_maps::{Av2Map, Av2Options, CommonRoadMap, CommonRoadOptions};
use std::path::{Path, PathBuf};

/// Map formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// CommonRoad XML 2020a (`.xml`).
    Commonroad,
    /// Argoverse 2 map JSON (`log_map_archive_*.json`, or a sensor-log directory).
    Av2,
    /// GeoJSON lane graph (`.geojson`).
    Geojson,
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
            _ => bail!(
                "{}: cannot tell the format from the name; pass --from",
                path.display()
            ),
        }
    }
}

/// Read any supported map as a lane graph.
pub fn load(path: &Path, from: Option<Format>) -> Result<LaneGraph> {
    let format = match from {
        Some(f) => f,
        None => Format::guess(path)?,
    };
    let context = path.display().to_string();
    let graph = match format {
        Format::Commonroad => {
            let map = CommonRoadMap::read(path)?;
            let (g, stats) = map.to_lane_graph(&CommonRoadOptions::default(), &context)?;
            tracing::info!(lanelets = map.lanelets.len(), ?stats, "read CommonRoad");
            g
        }
        Format::Av2 => {
            let map = Av2Map::read_log_or_file(path)?;
            let (g, stats) = map.to_lane_graph(&Av2Options::default(), &context)?;
            tracing::info!(
                lane_segments = map.lane_segments.len(),
                ?stats,
                "read Argoverse 2 map"
            );
            g
        }
        Format::Geojson => LaneGraph::read_geojson(path, &AttachOptions::default())?,
    };
    tracing::info!(
        boundaries = graph.boundary_metas().len(),
        forks = graph.forks().count(),
        merges = graph.merges().count(),
        "lane graph"
    );
    Ok(graph)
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
}

/// Convert a map.
pub fn convert(args: &ConvertArgs) -> Result<()> {
    let graph = load(&args.input, args.from)?;
    match Format::guess(&args.output) {
        Ok(Format::Geojson) => graph.write_geojson(&args.output)?,
        _ => bail!(
            "{}: can only write GeoJSON (.geojson) so far",
            args.output.display()
        ),
    }
    println!(
        "wrote {} ({} boundaries)",
        args.output.display(),
        graph.boundary_metas().len()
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
    println!(
        "wrote {} ({} x {} px at {} m/px)",
        args.output.display(),
        g.width,
        g.height,
        args.res
    );
    Ok(())
}
