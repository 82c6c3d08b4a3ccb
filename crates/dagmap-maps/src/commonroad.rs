//! CommonRoad XML (2020a) lanelet networks.

use crate::assemble::{AssembleOptions, AssembleStats, Piece, assemble};
use crate::error::{MapError, Result, element_error, parse_xml, read_text};
use dagmap_geom::{Point2, Polyline, segment_distance};
use dagmap_graph::{LaneGraph, Marking};
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};
use std::path::Path;

/// A lanelet as CommonRoad stores it.
#[derive(Clone, Debug, PartialEq)]
pub struct Lanelet {
    /// Its id.
    pub id: i64,
    /// Left bound, in the driving direction.
    pub left: Polyline,
    /// Right bound, in the driving direction.
    pub right: Polyline,
    /// `lineMarking` of the left bound (absent: `Unknown`).
    pub left_marking: Marking,
    /// `lineMarking` of the right bound.
    pub right_marking: Marking,
    /// The raw `lineMarking` strings (`solid`, `broad_dashed`, ...), left then right.
    pub raw_markings: [Option<String>; 2],
    /// Predecessor ids.
    pub predecessors: Vec<i64>,
    /// Successor ids.
    pub successors: Vec<i64>,
    /// Left neighbour and whether it drives the same way.
    pub adjacent_left: Option<(i64, bool)>,
    /// Right neighbour and whether it drives the same way.
    pub adjacent_right: Option<(i64, bool)>,
    /// `laneletType`s (`mainCarriageWay`, `accessRamp`, `exitRamp`, `shoulder`, ...).
    pub types: Vec<String>,
}

/// A parsed CommonRoad lanelet network with its geo-reference.
#[derive(Clone, Debug, PartialEq)]
pub struct CommonRoadMap {
    /// The scenario's `benchmarkID`.
    pub benchmark_id: String,
    /// The lanelets, in file order.
    pub lanelets: Vec<Lanelet>,
    /// The `geoReference` proj string, if any (for example `+proj=utm +zone=32 +ellps=WGS84`).
    pub geo_reference: Option<String>,
}

/// What a bound without `<lineMarking>` means.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MissingMarking {
    /// Unmarked if the map marks any bound (exiD marks every painted line, so a bound left
    /// without is a lanelet-model line), unknown if the map marks none (the commonroad-io A9).
    #[default]
    Auto,
    /// Always `Marking::Unknown`.
    Unknown,
    /// Always `Marking::None` (unmarked).
    Unmarked,
}

/// Settings of [`CommonRoadMap::to_lane_graph`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct CommonRoadOptions {
    /// How pieces become boundaries.
    pub assemble: AssembleOptions,
    /// What a bound without `<lineMarking>` means.
    pub missing_marking: MissingMarking,
}

/// CommonRoad's `lineMarking` to ours: `broad_*` keep their kind, `no_marking` is unmarked.
pub fn commonroad_marking(s: &str) -> Marking {
    match s {
        "solid" | "broad_solid" => Marking::Solid,
        "dashed" | "broad_dashed" => Marking::Dashed,
        "no_marking" => Marking::None,
        _ => Marking::Unknown,
    }
}

fn child<'a, 'i>(n: roxmltree::Node<'a, 'i>, name: &str) -> Option<roxmltree::Node<'a, 'i>> {
    n.children().find(|c| c.has_tag_name(name))
}

/// Whether a polyline crosses itself (two non-adjacent segments intersect).
fn self_intersects(l: &Polyline) -> bool {
    let p = l.points();
    let n = p.len();
    if n < 4 {
        return false;
    }
    let orient = |a: Point2, b: Point2, c: Point2| (b - a).perp(&(c - a));
    for i in 0..n - 1 {
        for j in i + 2..n - 1 {
            let (a, b, c, d) = (p[i], p[i + 1], p[j], p[j + 1]);
            let (d1, d2) = (orient(c, d, a), orient(c, d, b));
            let (d3, d4) = (orient(a, b, c), orient(a, b, d));
            if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
                return true;
            }
            // Touching: a vertex of one non-adjacent segment on the other.
            if segment_distance(c, a, b).0 == 0.0 || segment_distance(d, a, b).0 == 0.0 {
                return true;
            }
        }
    }
    false
}

impl CommonRoadMap {
    /// Read a CommonRoad XML file.
    pub fn read(path: &Path) -> Result<Self> {
        Self::parse(&read_text(path)?, &path.display().to_string())
    }

    /// Parse CommonRoad XML text; `context` (a file name) prefixes errors.
    pub fn parse(text: &str, context: &str) -> Result<Self> {
        let doc = parse_xml(text, context)?;
        let root = doc.root_element();
        let err = |element: String, node: roxmltree::Node<'_, '_>, reason: String| {
            element_error(&doc, context, element, node, reason)
        };
        if !root.has_tag_name("commonRoad") {
            return Err(err(
                "root".into(),
                root,
                format!("expected <commonRoad>, found <{}>", root.tag_name().name()),
            ));
        }
        let benchmark_id = root.attribute("benchmarkID").unwrap_or("").to_owned();
        let geo_reference = root
            .descendants()
            .find(|n| n.has_tag_name("geoReference"))
            .and_then(|n| n.text())
            .map(|t| t.trim().to_owned())
            .filter(|t| !t.is_empty());
        let mut lanelets = Vec::new();
        let mut seen = HashSet::new();
        for node in root.children().filter(|n| n.has_tag_name("lanelet")) {
            let id_text = node.attribute("id").unwrap_or("");
            let id: i64 = id_text.parse().map_err(|_| {
                err(
                    format!("lanelet {id_text:?}"),
                    node,
                    "missing or non-integer id".into(),
                )
            })?;
            let name = format!("lanelet {id}");
            if !seen.insert(id) {
                return Err(err(name, node, "duplicate id".into()));
            }
            let bound = |tag: &str| -> Result<(Polyline, Option<String>)> {
                let b = child(node, tag)
                    .ok_or_else(|| err(name.clone(), node, format!("no <{tag}>")))?;
                let mut pts = Vec::new();
                for p in b.children().filter(|c| c.has_tag_name("point")) {
                    let coord = |axis: &str| -> Result<f64> {
                        let t = child(p, axis)
                            .and_then(|c| c.text())
                            .map(str::trim)
                            .unwrap_or("");
                        let v: f64 = t.parse().map_err(|_| {
                            err(
                                format!("{name} {tag}"),
                                p,
                                format!("<{axis}> is not a number: {t:?}"),
                            )
                        })?;
                        if !v.is_finite() {
                            return Err(err(
                                format!("{name} {tag}"),
                                p,
                                format!("<{axis}> is not finite: {t}"),
                            ));
                        }
                        Ok(v)
                    };
                    pts.push(Point2::new(coord("x")?, coord("y")?));
                }
                let line = Polyline::new(pts)
                    .map_err(|e| err(format!("{name} {tag}"), b, e.to_string()))?;
                if self_intersects(&line) {
                    return Err(err(
                        format!("{name} {tag}"),
                        b,
                        "the bound crosses itself".into(),
                    ));
                }
                let marking = child(b, "lineMarking")
                    .and_then(|m| m.text())
                    .map(|t| t.trim().to_owned());
                Ok((line, marking))
            };
            let (left, lm) = bound("leftBound")?;
            let (right, rm) = bound("rightBound")?;
            // CommonRoad pairs the bounds point by point: both hold the same number of points.
            let count = |tag: &str| {
                child(node, tag).map_or(0, |b| {
                    b.children().filter(|c| c.has_tag_name("point")).count()
                })
            };
            let (nl, nr) = (count("leftBound"), count("rightBound"));
            if nl != nr {
                return Err(err(
                    name.clone(),
                    node,
                    format!(
                        "<leftBound> has {nl} points, <rightBound> {nr}: CommonRoad pairs them point by point"
                    ),
                ));
            }
            let refs = |tag: &str| -> Result<Vec<i64>> {
                node.children()
                    .filter(|c| c.has_tag_name(tag))
                    .map(|c| {
                        let r = c.attribute("ref").unwrap_or("");
                        r.parse().map_err(|_| {
                            err(
                                name.clone(),
                                c,
                                format!("<{tag}> has no integer ref: {r:?}"),
                            )
                        })
                    })
                    .collect()
            };
            let adjacent = |tag: &str| -> Result<Option<(i64, bool)>> {
                match child(node, tag) {
                    None => Ok(None),
                    Some(c) => {
                        let r = c.attribute("ref").unwrap_or("");
                        let id = r.parse().map_err(|_| {
                            err(
                                name.clone(),
                                c,
                                format!("<{tag}> has no integer ref: {r:?}"),
                            )
                        })?;
                        Ok(Some((id, c.attribute("drivingDir") != Some("opposite"))))
                    }
                }
            };
            lanelets.push(Lanelet {
                id,
                left_marking: lm.as_deref().map_or(Marking::Unknown, commonroad_marking),
                right_marking: rm.as_deref().map_or(Marking::Unknown, commonroad_marking),
                raw_markings: [lm, rm],
                left,
                right,
                predecessors: refs("predecessor")?,
                successors: refs("successor")?,
                adjacent_left: adjacent("adjacentLeft")?,
                adjacent_right: adjacent("adjacentRight")?,
                types: node
                    .children()
                    .filter(|c| c.has_tag_name("laneletType"))
                    .filter_map(|c| c.text().map(|t| t.trim().to_owned()))
                    .collect(),
            });
        }
        let map = Self {
            benchmark_id,
            lanelets,
            geo_reference,
        };
        map.check_references(context)?;
        Ok(map)
    }

    fn check_references(&self, context: &str) -> Result<()> {
        let index: HashMap<i64, usize> = self
            .lanelets
            .iter()
            .enumerate()
            .map(|(i, l)| (l.id, i))
            .collect();
        for l in &self.lanelets {
            let all = l
                .predecessors
                .iter()
                .chain(&l.successors)
                .chain(l.adjacent_left.iter().map(|a| &a.0))
                .chain(l.adjacent_right.iter().map(|a| &a.0));
            for r in all {
                if !index.contains_key(r) {
                    return Err(MapError::DanglingReference {
                        context: context.to_owned(),
                        element: format!("lanelet {}", l.id),
                        missing: format!("lanelet {r}"),
                    });
                }
            }
        }
        // Successor cycles (iterative three-colour DFS).
        let mut colour = vec![0u8; self.lanelets.len()];
        for start in 0..self.lanelets.len() {
            if colour[start] != 0 {
                continue;
            }
            let mut stack = vec![(start, 0usize)];
            colour[start] = 1;
            while let Some(&mut (v, ref mut k)) = stack.last_mut() {
                let succ = &self.lanelets[v].successors;
                if *k < succ.len() {
                    let w = index[&succ[*k]];
                    *k += 1;
                    match colour[w] {
                        0 => {
                            colour[w] = 1;
                            stack.push((w, 0));
                        }
                        1 => {
                            return Err(MapError::SuccessorCycle {
                                context: context.to_owned(),
                                element: format!("lanelet {}", self.lanelets[w].id),
                            });
                        }
                        _ => {}
                    }
                } else {
                    colour[v] = 2;
                    stack.pop();
                }
            }
        }
        Ok(())
    }

    /// Lanelets with two or more successors (diverges) and with two or more predecessors
    /// (merges), from the successor structure alone.
    pub fn diverges_and_merges(&self) -> (Vec<i64>, Vec<i64>) {
        let d = self
            .lanelets
            .iter()
            .filter(|l| l.successors.len() >= 2)
            .map(|l| l.id)
            .collect();
        let m = self
            .lanelets
            .iter()
            .filter(|l| l.predecessors.len() >= 2)
            .map(|l| l.id)
            .collect();
        (d, m)
    }

    /// The ground-truth lane-boundary DAG: every bound a piece, shared bounds merged, pieces
    /// chained along the road into maximal boundaries, forks where a boundary splits off another
    /// and merges where one ends on another (see [`assemble`]).
    pub fn to_lane_graph(
        &self,
        options: &CommonRoadOptions,
        context: &str,
    ) -> Result<(LaneGraph, AssembleStats)> {
        let any_marked = self
            .lanelets
            .iter()
            .any(|l| l.raw_markings.iter().any(Option::is_some));
        let missing = match options.missing_marking {
            MissingMarking::Auto if any_marked => Marking::None,
            MissingMarking::Unmarked => Marking::None,
            _ => Marking::Unknown,
        };
        let fill = |m: Marking, raw: &Option<String>| if raw.is_none() { missing } else { m };
        let mut pieces = Vec::with_capacity(self.lanelets.len() * 2);
        for l in &self.lanelets {
            pieces.push(Piece {
                line: l.left.clone(),
                marking: fill(l.left_marking, &l.raw_markings[0]),
                source: format!("lanelet {} leftBound", l.id),
            });
            pieces.push(Piece {
                line: l.right.clone(),
                marking: fill(l.right_marking, &l.raw_markings[1]),
                source: format!("lanelet {} rightBound", l.id),
            });
        }
        assemble(pieces, &options.assemble).map_err(|source| MapError::Graph {
            context: context.to_owned(),
            source,
        })
    }
}
