//! GeoJSON in WGS84 (RFC 7946) for georeferenced lane graphs, and reading GeoJSON in either
//! frame.

use crate::error::{MapError, Result};
use crate::geo::GeoFrame;
use dagmap_geom::{Point2, write_atomically};
use dagmap_graph::{AttachOptions, LaneGraph};
use geojson::{FeatureCollection, GeometryValue, JsonObject, JsonValue, Position};
use std::path::Path;

fn map_positions(fc: &mut FeatureCollection, f: &dyn Fn(&Position) -> Position) {
    for feat in &mut fc.features {
        if let Some(g) = feat.geometry.as_mut() {
            match &mut g.value {
                GeometryValue::Point { coordinates } => *coordinates = f(coordinates),
                GeometryValue::LineString { coordinates }
                | GeometryValue::MultiPoint { coordinates } => {
                    for c in coordinates.iter_mut() {
                        *c = f(c);
                    }
                }
                _ => {}
            }
        }
    }
}

fn frame_member(fc: &FeatureCollection) -> Option<&JsonObject> {
    fc.foreign_members.as_ref()?.get("dagmap")?.as_object()
}

/// The graph as RFC 7946 GeoJSON: longitude/latitude on WGS84. The collection's foreign member
/// `dagmap` says `"frame": "wgs84"` and carries the local frame (`utm_zone`, `north`,
/// `origin_easting`, `origin_northing`) so the metric coordinates can be recovered exactly.
pub fn to_wgs84_geojson(graph: &LaneGraph, frame: &GeoFrame) -> FeatureCollection {
    let mut fc = graph.to_geojson();
    map_positions(&mut fc, &|p: &Position| {
        let s = p.as_slice();
        let (lat, lon) = frame.wgs84_from_local(Point2::new(s[0], s[1]));
        Position::from([lon, lat])
    });
    let mut m = JsonObject::new();
    m.insert("frame".into(), "wgs84".into());
    m.insert("utm_zone".into(), frame.zone.into());
    m.insert("north".into(), frame.north.into());
    m.insert("origin_easting".into(), frame.origin_easting.into());
    m.insert("origin_northing".into(), frame.origin_northing.into());
    let mut fm = JsonObject::new();
    fm.insert("dagmap".into(), m.into());
    fc.foreign_members = Some(fm);
    fc
}

/// Write [`to_wgs84_geojson`] atomically.
pub fn write_wgs84_geojson(graph: &LaneGraph, frame: &GeoFrame, path: &Path) -> Result<()> {
    let fc = to_wgs84_geojson(graph, frame);
    write_atomically(path, |w| {
        serde_json::to_writer_pretty(&mut *w, &fc).map_err(std::io::Error::other)
    })
    .map_err(|source| MapError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Read a GeoJSON lane graph in either frame.
///
/// A collection flagged `"dagmap": {"frame": "local_metric"}`, or with coordinates outside
/// longitude/latitude ranges, is taken as metres. Anything else
/// is RFC 7946 longitude/latitude and is projected: with the frame recorded in the file (our
/// WGS84 export), else with `frame` if given (so two files share one frame), else with a frame
/// whose origin is the first coordinate. Returns the frame used, `None` for local files.
pub fn read_geojson_any(
    path: &Path,
    frame: Option<GeoFrame>,
    options: &AttachOptions,
) -> Result<(LaneGraph, Option<GeoFrame>)> {
    let context = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| MapError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let value: JsonValue = serde_json::from_str(&text).map_err(|source| MapError::Json {
        context: context.clone(),
        line: source.line(),
        column: source.column(),
        source,
    })?;
    let mut fc: FeatureCollection =
        serde_json::from_value(value).map_err(|e| MapError::Element {
            context: context.clone(),
            element: "root".into(),
            line: 0,
            reason: format!("not a GeoJSON FeatureCollection: {e}"),
        })?;
    let member = frame_member(&fc).cloned();
    let bad = |element: &str, reason: String| MapError::Element {
        context: context.clone(),
        element: element.into(),
        line: 0,
        reason,
    };
    let declared = match member.as_ref().and_then(|m| m.get("frame")) {
        None => None,
        Some(JsonValue::String(f)) if f == "local_metric" || f == "wgs84" => Some(f.clone()),
        Some(other) => {
            return Err(bad(
                "dagmap.frame",
                format!(
                    "unknown frame {other}: \"local_metric\" (metres) or \"wgs84\" (longitude/latitude)"
                ),
            ));
        }
    };
    let flagged_local = declared.as_deref() == Some("local_metric");
    // Per LineString: whether every coordinate is within longitude/latitude ranges, and its
    // bounding box's larger side.
    let lines: Vec<(usize, bool, f64)> = fc
        .features
        .iter()
        .enumerate()
        .filter_map(|(k, f)| match f.geometry.as_ref().map(|g| &g.value) {
            Some(GeometryValue::LineString { coordinates }) => {
                let pts: Vec<&[f64]> = coordinates
                    .iter()
                    .map(|p| p.as_slice())
                    .filter(|p| p.len() >= 2)
                    .collect();
                let in_range = pts
                    .iter()
                    .all(|p| p[0].abs() <= 180.0 && p[1].abs() <= 90.0);
                let side = |i: usize| {
                    let lo = pts.iter().map(|p| p[i]).fold(f64::INFINITY, f64::min);
                    let hi = pts.iter().map(|p| p[i]).fold(f64::NEG_INFINITY, f64::max);
                    hi - lo
                };
                Some((k, in_range, side(0).max(side(1))))
            }
            _ => None,
        })
        .collect();
    // Coordinates outside longitude/latitude ranges cannot be RFC 7946: metres without the flag.
    let out_of_range = lines.iter().any(|&(_, in_range, _)| !in_range);
    if declared.as_deref() == Some("wgs84")
        && let Some(&(k, _, _)) = lines.iter().find(|&&(_, in_range, _)| !in_range)
    {
        return Err(bad(
            &format!("feature {k}"),
            "the file declares WGS84 but this line has coordinates outside longitude/latitude ranges".into(),
        ));
    }
    if declared.is_none() && out_of_range {
        // Read as metres: a line that spans less than 1 cm, inside longitude/latitude ranges,
        // beside lines of metres is a line of degrees (a 1 km line in lon/lat), not a boundary.
        let widest = lines.iter().map(|l| l.2).fold(0.0, f64::max);
        if let Some(&(k, _, _)) = lines
            .iter()
            .find(|&&(_, in_range, side)| in_range && side < 0.01 && side > 0.0)
            .filter(|_| widest > 1.0)
        {
            return Err(bad(
                &format!("feature {k}"),
                "this line looks like longitude/latitude while others are metres: a file holds one frame (flag it with \"dagmap\": {\"frame\": ...})".into(),
            ));
        }
    }
    let is_local = flagged_local || out_of_range;
    let used = if is_local {
        None
    } else {
        let recorded = member.as_ref().and_then(|m| {
            Some(GeoFrame {
                zone: u8::try_from(m.get("utm_zone")?.as_u64()?).ok()?,
                north: m.get("north")?.as_bool()?,
                origin_easting: m.get("origin_easting")?.as_f64()?,
                origin_northing: m.get("origin_northing")?.as_f64()?,
            })
        });
        let first = fc
            .features
            .iter()
            .find_map(|f| match &f.geometry.as_ref()?.value {
                GeometryValue::LineString { coordinates } => coordinates.first().cloned(),
                GeometryValue::Point { coordinates } => Some(coordinates.clone()),
                _ => None,
            });
        let f = recorded
            .or(frame)
            .or_else(|| first.map(|p| GeoFrame::at(p.as_slice()[1], p.as_slice()[0])));
        if let Some(f) = f {
            map_positions(&mut fc, &|p: &Position| {
                let s = p.as_slice();
                let q = f.local_from_wgs84(s[1], s[0]);
                Position::from([q.x, q.y])
            });
        }
        f
    };
    let graph = LaneGraph::from_geojson(&fc, &context, options)
        .map_err(|source| MapError::Graph { context, source })?;
    Ok((graph, used))
}
