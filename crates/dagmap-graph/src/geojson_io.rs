//! GeoJSON FeatureCollection export and import of lane graphs.

use crate::error::{GraphError, Result};
use crate::{AttachOptions, BoundaryId, EventOrigin, LaneBoundary, LaneGraph, Marking};
use dagmap_geom::{Point2, Polyline, write_atomically};
use geojson::{Feature, FeatureCollection, Geometry, GeometryValue, JsonObject, JsonValue};
use std::path::Path;

/// `properties.kind` of a lane-boundary LineString feature.
pub const KIND_BOUNDARY: &str = "lane_boundary";
/// `properties.kind` of a fork event Point feature.
pub const KIND_FORK: &str = "fork";
/// `properties.kind` of a merge event Point feature.
pub const KIND_MERGE: &str = "merge";

impl LaneGraph {
    /// Export as a GeoJSON FeatureCollection in the graph's local metric frame.
    ///
    /// One LineString per boundary with properties `kind` (`lane_boundary`), `id`, `parent`,
    /// `merges_into`, `marking`, per point `states` and `confidence`, `fork_origin` and
    /// `merge_origin` where known ([`crate::EventOrigin`], read back), and per segment
    /// `segment_markings` where the marking varies along the boundary; one Point per fork and
    /// merge vertex (`kind` `fork` / `merge`, `boundary`, `vertex`, `confidence`, and `origin`
    /// where one is known: `state_header`, `event_map` or `geometry`, [`crate::EventOrigin`]).
    /// Zero-length boundaries are left out. The collection
    /// carries a foreign member `"dagmap": {"frame": "local_metric", "units": "m"}`: coordinates
    /// are metres in a local frame, not RFC 7946 longitude/latitude.
    pub fn to_geojson(&self) -> FeatureCollection {
        let mut features = Vec::new();
        for (ids, m) in self.boundary_paths().into_iter().zip(self.boundary_metas()) {
            // Zero-length boundaries carry no geometry (as in `to_boundaries`).
            if Polyline::new(ids.iter().map(|&v| self.vertex(v).position).collect()).is_err() {
                continue;
            }
            let mut props = JsonObject::new();
            props.insert("kind".into(), KIND_BOUNDARY.into());
            props.insert("id".into(), m.id.0.into());
            props.insert("parent".into(), m.parent.map(|p| p.0).into());
            props.insert("merges_into".into(), m.merges_into.map(|p| p.0).into());
            props.insert("marking".into(), m.marking.name().into());
            let states: Vec<JsonValue> = ids
                .iter()
                .map(|&v| self.vertex(v).state.name().into())
                .collect();
            let conf: Vec<JsonValue> = ids
                .iter()
                .map(|&v| JsonValue::from(f64::from(self.vertex(v).confidence)))
                .collect();
            props.insert("states".into(), states.into());
            let per_segment: Vec<JsonValue> = ids
                .iter()
                .skip(1)
                .map(|&v| self.vertex(v).marking.name().into())
                .collect();
            if ids
                .iter()
                .skip(1)
                .any(|&v| self.vertex(v).marking != m.marking)
            {
                props.insert("segment_markings".into(), per_segment.into());
            }
            props.insert("confidence".into(), conf.into());
            // What placed the fork it starts at and the merge it ends at, where known.
            let (fork, merge) = self.link_origins(&ids, m);
            for (key, origin) in [("fork_origin", fork), ("merge_origin", merge)] {
                if origin != EventOrigin::Given {
                    props.insert(key.into(), origin.name().into());
                }
            }
            features.push(Feature {
                bbox: None,
                geometry: Some(Geometry::new_line_string(ids.iter().map(|&v| {
                    let p = self.vertex(v).position;
                    [p.x, p.y]
                }))),
                id: None,
                properties: Some(props),
                foreign_members: None,
            });
        }
        for (v, kind) in self
            .forks()
            .map(|v| (v, KIND_FORK))
            .chain(self.merges().map(|v| (v, KIND_MERGE)))
        {
            let vx = self.vertex(v);
            let mut props = JsonObject::new();
            props.insert("kind".into(), kind.into());
            props.insert("boundary".into(), self.boundary_of(v).id.0.into());
            props.insert("vertex".into(), v.into());
            props.insert("confidence".into(), f64::from(vx.confidence).into());
            if vx.origin != EventOrigin::Given {
                props.insert("origin".into(), vx.origin.name().into());
            }
            features.push(Feature {
                bbox: None,
                geometry: Some(Geometry::new_point([vx.position.x, vx.position.y])),
                id: None,
                properties: Some(props),
                foreign_members: None,
            });
        }
        let mut fc = FeatureCollection::new(features);
        let mut dagmap = JsonObject::new();
        dagmap.insert("frame".into(), "local_metric".into());
        dagmap.insert("units".into(), "m".into());
        let mut fm = JsonObject::new();
        fm.insert("dagmap".into(), dagmap.into());
        fc.foreign_members = Some(fm);
        fc
    }

    /// Import lane boundaries from a GeoJSON FeatureCollection.
    ///
    /// Takes every LineString feature whose `kind` is `lane_boundary` or absent; skips `fork` and
    /// `merge` Points (they are derived). `id` defaults to the feature's index; `parent`,
    /// `merges_into` and `marking` are optional. `context` (a file name) prefixes errors, which
    /// also name the feature index.
    pub fn from_geojson(
        fc: &FeatureCollection,
        context: &str,
        options: &AttachOptions,
    ) -> Result<Self> {
        let boundaries = boundaries_from_geojson(fc, context)?;
        LaneGraph::from_boundaries(&boundaries, options).map_err(|e| match e {
            GraphError::Geometry { .. } | GraphError::Json { .. } | GraphError::GeoJson { .. } => e,
            other => GraphError::GeoJson {
                context: context.to_owned(),
                reason: other.to_string(),
            },
        })
    }

    /// Parse GeoJSON text (see [`LaneGraph::from_geojson`]).
    pub fn from_geojson_str(text: &str, context: &str, options: &AttachOptions) -> Result<Self> {
        let value: JsonValue = serde_json::from_str(text).map_err(|source| GraphError::Json {
            context: context.to_owned(),
            line: source.line(),
            column: source.column(),
            source,
        })?;
        let fc = match serde_json::from_value::<geojson::GeoJson>(value) {
            Ok(geojson::GeoJson::FeatureCollection(fc)) => fc,
            Ok(_) => {
                return Err(GraphError::GeoJson {
                    context: context.to_owned(),
                    reason: "expected a FeatureCollection".into(),
                });
            }
            Err(e) => {
                return Err(GraphError::GeoJson {
                    context: context.to_owned(),
                    reason: e.to_string(),
                });
            }
        };
        Self::from_geojson(&fc, context, options)
    }

    /// Read a GeoJSON file.
    pub fn read_geojson(path: &Path, options: &AttachOptions) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| GraphError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_geojson_str(&text, &path.display().to_string(), options)
    }

    /// Write a GeoJSON file atomically (temporary file, then rename).
    pub fn write_geojson(&self, path: &Path) -> Result<()> {
        self.write_geojson_with(path, &JsonObject::new())
    }

    /// [`LaneGraph::write_geojson`] with more keys in the collection's `"dagmap"` member, such
    /// as the provenance of a prediction (the tool's version, the model's name and hash).
    pub fn write_geojson_with(&self, path: &Path, extra: &JsonObject) -> Result<()> {
        self.write_geojson_annotated(path, extra, None)
    }

    /// [`LaneGraph::write_geojson_with`], and with `evidence` each boundary's evidence figures
    /// ([`crate::Evidence::boundary`]): `observed_share` and `paint_contrast` per boundary,
    /// `support` and `contrast` per vertex, beside `confidence`, so a reviewer can sort by them.
    pub fn write_geojson_annotated(
        &self,
        path: &Path,
        extra: &JsonObject,
        evidence: Option<(&crate::Evidence, &crate::EvidenceConfig)>,
    ) -> Result<()> {
        let mut fc = self.to_geojson();
        if let Some((ev, cfg)) = evidence {
            annotate_evidence(&mut fc, ev, cfg);
        }
        if let Some(JsonValue::Object(d)) = fc
            .foreign_members
            .as_mut()
            .and_then(|fm| fm.get_mut("dagmap"))
        {
            for (k, v) in extra {
                d.insert(k.clone(), v.clone());
            }
        }
        write_atomically(path, |w| {
            serde_json::to_writer_pretty(&mut *w, &fc).map_err(std::io::Error::other)
        })
        .map_err(|source| GraphError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}

/// The lane boundaries of a GeoJSON FeatureCollection, without building the graph.
pub fn boundaries_from_geojson(fc: &FeatureCollection, context: &str) -> Result<Vec<LaneBoundary>> {
    let mut out = Vec::new();
    for (i, f) in fc.features.iter().enumerate() {
        let err = |reason: String| GraphError::GeoJson {
            context: format!("{context}: feature {i}"),
            reason,
        };
        let props = f.properties.as_ref();
        let get = |k: &str| props.and_then(|p| p.get(k)).filter(|v| !v.is_null());
        let kind = match get("kind") {
            None => KIND_BOUNDARY,
            Some(JsonValue::String(s)) => s.as_str(),
            Some(other) => return Err(err(format!("`kind` must be a string, found {other}"))),
        };
        if kind == KIND_FORK || kind == KIND_MERGE {
            continue;
        }
        if kind != KIND_BOUNDARY {
            return Err(err(format!("unknown kind `{kind}`")));
        }
        let coords = match f.geometry.as_ref().map(|g| &g.value) {
            Some(GeometryValue::LineString { coordinates }) => coordinates,
            Some(other) => {
                return Err(err(format!(
                    "a lane boundary must be a LineString, found {}",
                    other.type_name()
                )));
            }
            None => return Err(err("a lane boundary has no geometry".into())),
        };
        let mut pts = Vec::with_capacity(coords.len());
        for (k, c) in coords.iter().enumerate() {
            let s = c.as_slice();
            if s.len() < 2 {
                return Err(err(format!("position {k} has {} coordinates", s.len())));
            }
            pts.push(Point2::new(s[0], s[1]));
        }
        let id_of = |key: &str| -> Result<Option<BoundaryId>> {
            match get(key) {
                None => Ok(None),
                Some(v) => v
                    .as_u64()
                    .and_then(|n| u32::try_from(n).ok())
                    .map(|n| Some(BoundaryId(n)))
                    .ok_or_else(|| {
                        err(format!("`{key}` must be a non-negative integer, found {v}"))
                    }),
            }
        };
        // Per-point arrays we write (`states`, `confidence`) must match the vertices: one of
        // another length means the file was edited inconsistently.
        for key in ["states", "confidence"] {
            match get(key) {
                None | Some(JsonValue::Null) => {}
                Some(JsonValue::Array(a)) if a.len() == pts.len() => {}
                Some(JsonValue::Array(a)) => {
                    return Err(err(format!(
                        "`{key}` has {} entries for {} vertices",
                        a.len(),
                        pts.len()
                    )));
                }
                Some(v) => return Err(err(format!("`{key}` must be a list, found {v}"))),
            }
        }
        let id = id_of("id")?.unwrap_or(BoundaryId(i as u32));
        let polyline = Polyline::new(pts).map_err(|e| err(format!("boundary {id}: {e}")))?;
        let marking = match get("marking") {
            None => Marking::Unknown,
            Some(v) => serde_json::from_value(v.clone()).map_err(|_| {
                err(format!(
                    "`marking` must be solid, dashed, none or unknown, found {v}"
                ))
            })?,
        };
        let segment_markings = match get("segment_markings") {
            None => Vec::new(),
            Some(v) => serde_json::from_value::<Vec<Marking>>(v.clone()).map_err(|_| {
                err(format!(
                    "`segment_markings` must be a list of markings, found {v}"
                ))
            })?,
        };
        let origin_of = |key: &str| -> Result<EventOrigin> {
            match get(key) {
                None | Some(JsonValue::Null) => Ok(EventOrigin::Given),
                Some(v) => serde_json::from_value(v.clone()).map_err(|_| {
                    err(format!(
                        "`{key}` must be given, state_header, event_map or geometry, found {v}"
                    ))
                }),
            }
        };
        out.push(LaneBoundary {
            id,
            polyline,
            marking,
            parent: id_of("parent")?,
            merges_into: id_of("merges_into")?,
            segment_markings,
            fork_origin: origin_of("fork_origin")?,
            merge_origin: origin_of("merge_origin")?,
        });
    }
    Ok(out)
}

/// Add each boundary feature's evidence figures (see [`LaneGraph::write_geojson_annotated`]).
fn annotate_evidence(
    fc: &mut FeatureCollection,
    evidence: &crate::Evidence,
    config: &crate::EvidenceConfig,
) {
    let round = |v: f64| (v * 1000.0).round() / 1000.0;
    for f in &mut fc.features {
        let Some(GeometryValue::LineString { coordinates }) = f.geometry.as_ref().map(|g| &g.value)
        else {
            continue;
        };
        let pts: Vec<Point2> = coordinates
            .iter()
            .map(|c| Point2::new(c.as_slice()[0], c.as_slice()[1]))
            .collect();
        let Ok(line) = Polyline::new(pts) else {
            continue;
        };
        let e = evidence.boundary(&line, config);
        let props = f.properties.get_or_insert_with(JsonObject::new);
        props.insert("observed_share".into(), round(e.observed_share).into());
        props.insert("paint_contrast".into(), round(e.paint_contrast).into());
        let per_vertex = |v: &[f32]| -> JsonValue {
            v.iter()
                .map(|&x| JsonValue::from(round(f64::from(x))))
                .collect::<Vec<_>>()
                .into()
        };
        props.insert("support".into(), per_vertex(&e.support));
        props.insert("contrast".into(), per_vertex(&e.contrast));
    }
}
