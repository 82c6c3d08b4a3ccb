//! Argoverse 2 map JSON (`log_map_archive_*.json`): lane segments with their boundaries.

use crate::assemble::{AssembleOptions, AssembleStats, Piece, assemble};
use crate::error::{MapError, Result, read_text};
use dagmap_geom::{Point2, Polyline};
use dagmap_graph::{LaneGraph, Marking};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// One Argoverse 2 lane segment.
#[derive(Clone, Debug, PartialEq)]
pub struct LaneSegment {
    /// Its id.
    pub id: i64,
    /// Whether it lies in an intersection.
    pub is_intersection: bool,
    /// `VEHICLE`, `BIKE`, `BUS`.
    pub lane_type: String,
    /// Left boundary in the driving direction (city frame, metres).
    pub left: Polyline,
    /// Right boundary.
    pub right: Polyline,
    /// Raw mark types (`DASHED_WHITE`, `DOUBLE_SOLID_YELLOW`, `NONE`, ...), left then right.
    pub mark_types: [String; 2],
    /// Successor ids.
    pub successors: Vec<i64>,
    /// Predecessor ids.
    pub predecessors: Vec<i64>,
}

/// A parsed Argoverse 2 map.
#[derive(Clone, Debug, PartialEq)]
pub struct Av2Map {
    /// Lane segments in id order.
    pub lane_segments: Vec<LaneSegment>,
}

/// Settings of [`Av2Map::to_lane_graph`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Av2Options {
    /// Leave out lane segments inside intersections (their boundaries are virtual and cross).
    pub drop_intersections: bool,
    /// How pieces become boundaries.
    pub assemble: AssembleOptions,
}

impl Default for Av2Options {
    fn default() -> Self {
        Self {
            drop_intersections: true,
            assemble: AssembleOptions::default(),
        }
    }
}

/// Argoverse 2 mark type to ours.
pub fn av2_marking(s: &str) -> Marking {
    if s == "NONE" {
        Marking::None
    } else if s.starts_with("DASH") || s.contains("DASHED") {
        // DASHED_WHITE, DASHED_YELLOW, DOUBLE_DASH_*, SOLID_DASH_* / DASH_SOLID_*: broken paint.
        if s.starts_with("SOLID") || s.starts_with("DOUBLE_SOLID") {
            Marking::Solid
        } else {
            Marking::Dashed
        }
    } else if s.contains("SOLID") {
        Marking::Solid
    } else {
        Marking::Unknown
    }
}

#[derive(Deserialize)]
struct RawMap {
    lane_segments: HashMap<String, RawSegment>,
}

#[derive(Deserialize)]
struct RawPoint {
    x: f64,
    y: f64,
}

#[derive(Deserialize)]
struct RawSegment {
    id: i64,
    #[serde(default)]
    is_intersection: bool,
    #[serde(default)]
    lane_type: String,
    left_lane_boundary: Vec<RawPoint>,
    right_lane_boundary: Vec<RawPoint>,
    #[serde(default)]
    left_lane_mark_type: String,
    #[serde(default)]
    right_lane_mark_type: String,
    #[serde(default)]
    successors: Vec<i64>,
    #[serde(default)]
    predecessors: Vec<i64>,
}

impl Av2Map {
    /// Read a map JSON file.
    pub fn read(path: &Path) -> Result<Self> {
        Self::parse(&read_text(path)?, &path.display().to_string())
    }

    /// Find and read `map/log_map_archive_*.json` of a sensor-log directory, or read the file.
    pub fn read_log_or_file(path: &Path) -> Result<Self> {
        if path.is_dir() {
            let map_dir = if path.join("map").is_dir() {
                path.join("map")
            } else {
                path.to_path_buf()
            };
            let entries = std::fs::read_dir(&map_dir).map_err(|source| MapError::Io {
                path: map_dir.clone(),
                source,
            })?;
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.starts_with("log_map_archive_") && name.ends_with(".json") {
                    return Self::read(&e.path());
                }
            }
            return Err(MapError::Io {
                path: map_dir,
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "no log_map_archive_*.json here",
                ),
            });
        }
        Self::read(path)
    }

    /// Parse map JSON text; `context` (a file name) prefixes errors.
    pub fn parse(text: &str, context: &str) -> Result<Self> {
        let raw: RawMap = serde_json::from_str(text).map_err(|source| MapError::Json {
            context: context.to_owned(),
            line: source.line(),
            column: source.column(),
            source,
        })?;
        let mut lane_segments = Vec::with_capacity(raw.lane_segments.len());
        for (key, s) in raw.lane_segments {
            let element = format!("lane segment {key}");
            let line = |pts: &[RawPoint], side: &str| -> Result<Polyline> {
                for (k, p) in pts.iter().enumerate() {
                    if !(p.x.is_finite()
                        && p.y.is_finite()
                        && p.x.abs() <= crate::MAX_COORDINATE_M
                        && p.y.abs() <= crate::MAX_COORDINATE_M)
                    {
                        return Err(MapError::Element {
                            context: context.to_owned(),
                            element: element.clone(),
                            line: 0,
                            reason: format!(
                                "{side} point {k} is not finite or beyond {} m",
                                crate::MAX_COORDINATE_M
                            ),
                        });
                    }
                }
                Polyline::new(pts.iter().map(|p| Point2::new(p.x, p.y)).collect()).map_err(|e| {
                    MapError::Element {
                        context: context.to_owned(),
                        element: element.clone(),
                        line: 0,
                        reason: format!("{side}: {e}"),
                    }
                })
            };
            lane_segments.push(LaneSegment {
                id: s.id,
                is_intersection: s.is_intersection,
                lane_type: s.lane_type,
                left: line(&s.left_lane_boundary, "left_lane_boundary")?,
                right: line(&s.right_lane_boundary, "right_lane_boundary")?,
                mark_types: [s.left_lane_mark_type, s.right_lane_mark_type],
                successors: s.successors,
                predecessors: s.predecessors,
            });
        }
        lane_segments.sort_by_key(|s| s.id);
        Ok(Self { lane_segments })
    }

    /// The lane-boundary DAG of the map (see [`assemble`]). References to segments outside the
    /// map are normal in Argoverse 2 (maps are cropped per log) and ignored.
    pub fn to_lane_graph(
        &self,
        options: &Av2Options,
        context: &str,
    ) -> Result<(LaneGraph, AssembleStats)> {
        let mut pieces = Vec::new();
        for s in &self.lane_segments {
            if options.drop_intersections && s.is_intersection {
                continue;
            }
            pieces.push(Piece {
                line: s.left.clone(),
                marking: av2_marking(&s.mark_types[0]),
                source: format!("lane segment {} left", s.id),
            });
            pieces.push(Piece {
                line: s.right.clone(),
                marking: av2_marking(&s.mark_types[1]),
                source: format!("lane segment {} right", s.id),
            });
        }
        assemble(pieces, &options.assemble).map_err(|source| MapError::Graph {
            context: context.to_owned(),
            source,
        })
    }
}
