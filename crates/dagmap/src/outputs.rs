//! What several commands write and print alike: maps in (any format, a ground truth placed on a
//! crop), lane graphs and Lanelet2 out, overlays, scores, stage times, and Markdown sections
//! of docs/results.md. Shared by the subcommands; it is no subcommand's internals.

use crate::bundled::Provenance;
use crate::overlay::{FORK_COLOUR, GROUND_TRUTH, GraphStyle, MERGE_COLOUR, Overlay, PREDICTION};
use anyhow::{Context, Result};
use dagmap_geom::{BevGrid, Raster, RasterSidecar, write_atomically};
use dagmap_graph::{Evidence, EvidenceConfig, LaneGraph};
use dagmap_maps::{Lanelet2Stats, Lanelet2WriteOptions, LoadedMap, MapFormat, read_any};
use dagmap_metrics::{Evaluator, EventScores, MetricsConfig, RadiusEventScores, Report};
use dagmap_nn::MapOutput;
use std::path::Path;

/// Read a BEV PNG with its sidecar.
pub fn read_bev(png: &Path) -> Result<Raster<u8>> {
    let side = RasterSidecar::read_for(png)
        .with_context(|| format!("{}: a BEV PNG needs its .json sidecar", png.display()))?;
    Ok(Raster::<u8>::read_png(png, side.grid)?)
}

/// Draw the input, the ground truth (if any) and the prediction with its forks and merges.
pub fn write_overlay(
    img: &Raster<u8>,
    pred: &LaneGraph,
    gt: Option<&LaneGraph>,
    path: &Path,
) -> Result<()> {
    let mut o = Overlay::on_gray(img);
    if let Some(gt) = gt {
        o.draw_graph(gt, GROUND_TRUTH);
    }
    o.draw_graph(
        pred,
        GraphStyle {
            radius_px: 1.5,
            ..PREDICTION
        },
    );
    for v in pred.forks() {
        o.draw_dot(pred.vertex(v).position, 6.0, FORK_COLOUR);
    }
    for v in pred.merges() {
        o.draw_dot(pred.vertex(v).position, 6.0, MERGE_COLOUR);
    }
    o.write_png(path)
}

/// `--road-overlay`: the scan, the road surface, the poses on the crop and the cut graph.
pub fn write_road_picture(
    path: &std::path::Path,
    scan: &Raster<u8>,
    road: &dagmap_cloud::RoadSurface,
    poses_in_world: &[nalgebra::Point3<f64>],
    graph: &LaneGraph,
) -> Result<()> {
    let grid = scan.grid();
    let in_crop: Vec<dagmap_geom::Point2> = poses_in_world
        .iter()
        .map(|p| dagmap_geom::Point2::new(p.x, p.y))
        .filter(|&p| grid.cell_of_pixel(grid.pixel_from_world(p)).is_some())
        .collect();
    write_road_overlay(scan, road, &in_crop, graph, path)
}

/// Draw the rasterized input with the road surface grown from the trajectory: returns on it
/// in cyan, returns off it (lines there are cut) in red, road without returns dark cyan, the
/// trajectory positions white and the prediction magenta.
pub fn write_road_overlay(
    img: &Raster<u8>,
    road: &dagmap_cloud::RoadSurface,
    trajectory_in_world: &[dagmap_geom::Point2],
    pred: &LaneGraph,
    path: &Path,
) -> Result<()> {
    anyhow::ensure!(
        img.grid() == road.grid(),
        "the road surface and the image are on different grids"
    );
    let w = img.width();
    let data = img
        .data()
        .iter()
        .enumerate()
        .map(|(k, &v)| {
            let g = if v == 0 {
                0
            } else {
                (60 + 4 * u32::from(v)).min(255) as u8
            };
            match (road.contains_pixel(k % w, k / w), v > 0) {
                (true, true) => [g / 3, g, g],
                (true, false) => [0, 40, 40],
                (false, true) => [g, g / 4, g / 4],
                (false, false) => [0, 0, 0],
            }
        })
        .collect();
    let mut o = Overlay::on_rgb(Raster::from_vec(*img.grid(), data)?);
    for &p in trajectory_in_world {
        o.draw_dot(p, 3.0, [255, 255, 255]);
    }
    o.draw_graph(
        pred,
        GraphStyle {
            radius_px: 1.5,
            ..PREDICTION
        },
    );
    o.write_png(path)
}

/// Draw the event header's fork map (blue) and merge map (orange) over the dimmed input, the
/// peaks the attachment was anchored at (rings in the same colours), the prediction (thin
/// magenta) and its forks and merges (dots). An error for a model without the header.
pub fn write_events_overlay(img: &Raster<u8>, out: &MapOutput, path: &Path) -> Result<()> {
    let Some(maps) = &out.event_maps else {
        anyhow::bail!(
            "{}: the model has no event header ([net] events): there is no event map to draw",
            path.display()
        );
    };
    let fork = maps.fork.resample_to(img.grid())?;
    let merge = maps.merge.resample_to(img.grid())?;
    let mix = |g: u8, p: f32, c: [u8; 3]| -> [u8; 3] {
        let p = p.clamp(0.0, 1.0);
        let g = f32::from(g / 3);
        let m = |k: usize| (g * (1.0 - p) + f32::from(c[k]) * p) as u8;
        [m(0), m(1), m(2)]
    };
    let data = img
        .data()
        .iter()
        .zip(fork.data().iter().zip(merge.data()))
        .map(|(&g, (&f, &m))| {
            if f >= m {
                mix(g, f, FORK_COLOUR)
            } else {
                mix(g, m, MERGE_COLOUR)
            }
        })
        .collect();
    let mut o = Overlay::on_rgb(Raster::from_vec(*img.grid(), data)?);
    for b in out.graph.to_boundaries() {
        o.draw_line(&b.polyline, PREDICTION);
    }
    for e in &out.events {
        let colour = match e.kind {
            dagmap_graph::EventKind::Fork => FORK_COLOUR,
            dagmap_graph::EventKind::Merge => MERGE_COLOUR,
        };
        o.draw_ring(e.position_in_world, 12.0, colour);
    }
    for v in out.graph.forks() {
        o.draw_dot(out.graph.vertex(v).position, 5.0, FORK_COLOUR);
    }
    for v in out.graph.merges() {
        o.draw_dot(out.graph.vertex(v).position, 5.0, MERGE_COLOUR);
    }
    o.write_png(path)
}

/// Colour of the first pass's initial vertices in the DT overlay.
pub const INITIAL_COLOUR: [u8; 3] = [40, 230, 240];

/// Colour of the recovery pass's initial vertices in the DT overlay.
pub const RECOVERY_COLOUR: [u8; 3] = [255, 120, 20];

/// Draw D over the input with the binarized mask, the initial vertices of both passes, the
/// event header's peaks (fork and merge colours) and the predicted boundaries (thin magenta):
/// where the Topology Extraction started and why.
pub fn write_dt_overlay(
    img: &Raster<u8>,
    out: &MapOutput,
    path: &Path,
    threshold: f32,
) -> Result<()> {
    let dt = if out.dt.grid() == img.grid() {
        out.dt.clone()
    } else {
        out.dt.resample_to(img.grid())?
    };
    let mut o = Overlay::on_dt(img, &dt, threshold)?;
    for b in out.graph.to_boundaries() {
        o.draw_line(&b.polyline, PREDICTION);
    }
    for v in &out.initial {
        o.draw_vertex(v, INITIAL_COLOUR);
    }
    for v in &out.recovery_starts {
        o.draw_vertex(v, RECOVERY_COLOUR);
    }
    // The event header's peaks (a model with `[net] events`): where forks and merges were
    // anchored.
    for e in &out.events {
        let colour = match e.kind {
            dagmap_graph::EventKind::Fork => FORK_COLOUR,
            dagmap_graph::EventKind::Merge => MERGE_COLOUR,
        };
        o.draw_dot(e.position_in_world, 4.0, colour);
    }
    o.write_png(path)
}

/// A score report as JSON, with what made the prediction (`"provenance"`).
pub fn report_json(report: &Report, provenance: &Provenance) -> Result<Vec<u8>> {
    #[derive(serde::Serialize)]
    struct WithProvenance<'a> {
        #[serde(flatten)]
        report: &'a Report,
        provenance: &'a Provenance,
    }
    Ok(serde_json::to_vec_pretty(&WithProvenance {
        report,
        provenance,
    })?)
}

/// The paper's metrics of one prediction at the raster's resolution (the pixel thresholds are
/// pixels of `mpp`).
pub fn score_one(pred: &LaneGraph, gt: &LaneGraph, mpp: f64) -> Result<Report> {
    let mut ev = Evaluator::new(MetricsConfig {
        metres_per_pixel: mpp,
        ..MetricsConfig::default()
    })?;
    ev.add(pred, gt)?;
    Ok(ev.report())
}

/// Write GeoJSON and, when asked, Lanelet2, each naming what made it (`provenance`); returns
/// the Lanelet2 line to print once the outputs are committed.
pub fn write_graph(
    graph: &LaneGraph,
    geojson: &Path,
    lanelet2: Option<&Path>,
    origin: Option<(f64, f64)>,
    provenance: &Provenance,
    evidence: Option<(&Evidence, &EvidenceConfig)>,
) -> Result<Option<String>> {
    graph
        .write_geojson_annotated(geojson, &provenance.json(), evidence)
        .with_context(|| format!("writing {}", geojson.display()))?;
    let Some(path) = lanelet2 else {
        return Ok(None);
    };
    let (stats, at) = dagmap_maps::write_lanelet2_placed(
        graph,
        None,
        origin,
        &Lanelet2WriteOptions {
            generator: provenance.generator_attr(),
            ..Lanelet2WriteOptions::default()
        },
        path,
    )?;
    Ok(Some(lanelet2_written(path, &stats, at)))
}

/// A ground-truth map: a synthetic crop's `gt/*.json` (a lane graph in the crop's pixel frame,
/// placed with `grid`), or any map `dagmap convert` reads (world frame).
pub fn load_gt(path: &Path, grid: &BevGrid) -> Result<LaneGraph> {
    if path.extension().is_some_and(|e| e == "json")
        && let Ok(text) = std::fs::read_to_string(path)
        && let Ok(g) = serde_json::from_str::<LaneGraph>(&text)
    {
        return Ok(g.world_from_grid_pixels(grid)?);
    }
    load(path, None)
}

/// Print the counts and the time per stage.
pub(crate) fn report_times(input: &Path, out: &MapOutput) {
    let t = out.times;
    println!(
        "{}: {} boundaries, {} forks, {} merges in {:.2} s (features {:.2} s, initial vertices {:.2} s, decoding {:.2} s, recovery {:.2} s)",
        input.display(),
        out.graph.boundary_metas().len(),
        out.graph.forks().count(),
        out.graph.merges().count(),
        t.features_s + t.initial_s + t.decode_s + t.recovery_s,
        t.features_s,
        t.initial_s,
        t.decode_s,
        t.recovery_s
    );
    let passes = [
        ("first pass", out.initial.len()),
        ("recovery", out.recovery_starts.len()),
    ];
    for ((name, starts), st) in passes.iter().zip(&out.stats) {
        let mut ends: Vec<String> = st.ends.iter().map(|(k, n)| format!("{k:?} {n}")).collect();
        ends.sort();
        println!(
            "  {name}: {starts} initial vertices ({} skipped), traces ended by {}; {} dropped as too short",
            st.skipped_initial,
            if ends.is_empty() {
                "-".to_string()
            } else {
                ends.join(", ")
            },
            st.dropped_traces
        );
    }
}

/// The line every command prints after writing Lanelet2.
pub fn lanelet2_written(path: &Path, stats: &Lanelet2Stats, (lat, lon): (f64, f64)) -> String {
    format!(
        "wrote {}: {} line strings, {} lanelets, {} nodes; local origin at lat {lat:.9}, lon {lon:.9}",
        path.display(),
        stats.linestrings,
        stats.lanelets,
        stats.nodes
    )
}

/// Read any supported map as a lane graph.
pub fn load(path: &Path, from: Option<MapFormat>) -> Result<LaneGraph> {
    Ok(load_map(path, from)?.graph)
}

/// Read any supported map with its georeference ([`dagmap_maps::read_any`]).
pub fn load_map(path: &Path, from: Option<MapFormat>) -> Result<LoadedMap> {
    let map = read_any(path, from)?;
    tracing::info!(
        format = ?map.format,
        boundaries = map.graph.boundary_metas().len(),
        forks = map.graph.forks().count(),
        merges = map.graph.merges().count(),
        georeferenced = map.frame.is_some(),
        "lane graph"
    );
    Ok(map)
}

/// The topology table: per row the share of GT boundaries with correct topology, and fork and
/// merge event precision / recall, after `labels` columns.
pub fn topology_markdown(labels: &[&str], rows: &[(Vec<String>, &Report)]) -> String {
    let mut md = String::from("|");
    for l in labels {
        md.push_str(&format!(" {l} |"));
    }
    let radii: Vec<f64> = rows
        .first()
        .map(|(_, r)| r.events_by_radius.iter().map(|e| e.radius_m).collect())
        .unwrap_or_default();
    md.push_str(" Topology correct |");
    for kind in ["Forks", "Merges"] {
        for r in &radii {
            md.push_str(&format!(" {kind} P / R, {r} m |"));
        }
    }
    md.push_str(" Split detection (forks / merges, 5 m) |\n|");
    md.push_str(&"---|".repeat(labels.len()));
    md.push_str(&"---:|".repeat(2 + 2 * radii.len()));
    md.push('\n');
    let pct = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.1}", 100.0 * v));
    for (names, r) in rows {
        md.push('|');
        for n in names {
            md.push_str(&format!(" {n} |"));
        }
        md.push_str(&format!(
            " {} ({} of {}) |",
            pct(r.topology.share_correct),
            r.topology.correct,
            r.topology.gt_boundaries,
        ));
        for pick in [
            (|e: &RadiusEventScores| e.forks) as fn(&RadiusEventScores) -> EventScores,
            |e: &RadiusEventScores| e.merges,
        ] {
            for e in &r.events_by_radius {
                let x = pick(e);
                md.push_str(&format!(
                    " {} / {} |",
                    pct(x.rates.precision),
                    pct(x.rates.recall)
                ));
            }
        }
        let five = r.events_by_radius.iter().find(|e| e.radius_m == 5.0);
        md.push_str(&format!(
            " {} / {} |\n",
            pct(five.and_then(|e| e.fork_split_detection)),
            pct(five.and_then(|e| e.merge_split_detection)),
        ));
    }
    md
}

/// Replace the text between `<!-- eval:NAME -->` and `<!-- /eval:NAME -->` in `path` (append
/// the section when the markers are missing; create the file when it is).
pub fn replace_section(path: &Path, name: &str, body: &str) -> Result<()> {
    let (open, close) = (
        format!("<!-- eval:{name} -->"),
        format!("<!-- /eval:{name} -->"),
    );
    let old = read_results(path)?;
    let block = format!("{open}\n{body}\n{close}");
    let new = match (old.find(&open), old.find(&close)) {
        (Some(a), Some(b)) if b > a => format!("{}{block}{}", &old[..a], &old[b + close.len()..]),
        _ => format!("{old}{}{block}\n", if old.is_empty() { "" } else { "\n" }),
    };
    write_atomically(path, |w| std::io::Write::write_all(w, new.as_bytes()))
        .with_context(|| format!("writing {}", path.display()))
}

/// A results file's text (empty when it does not exist yet). A file that exists must be read,
/// never replaced by an empty one: one that is not UTF-8 is an error that leaves it as it was.
pub fn read_results(path: &Path) -> Result<String> {
    match std::fs::read(path) {
        Ok(bytes) => String::from_utf8(bytes).map_err(|e| {
            anyhow::anyhow!(
                "{}: not UTF-8 text (byte {}), so its sections cannot be replaced; it is left as it was",
                path.display(),
                e.utf8_error().valid_up_to()
            )
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(String::new()),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}
