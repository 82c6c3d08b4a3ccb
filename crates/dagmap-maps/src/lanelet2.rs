//! Lanelet2 OSM output: every lane boundary as line strings, lanelets made by pairing
//! neighbouring boundaries that run the same way, successors through shared end points.

use crate::error::{MapError, Result, element_error, parse_xml, read_text};
use crate::geo::GeoFrame;
use dagmap_geom::{Point2, Polyline, Vector2, write_atomically};
use dagmap_graph::{LaneBoundary, LaneGraph, Marking};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// `text` escaped for a double-quoted XML attribute.
fn xml_attr(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\n' | '\r' | '\t' => out.push(' '),
            c if c.is_control() => {}
            c => out.push(c),
        }
    }
    out
}

/// Settings of the Lanelet2 writer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Lanelet2WriteOptions {
    /// Spacing (metres) of the stations at which neighbours are looked for.
    pub station_m: f64,
    /// Narrowest lane (metres) that makes a lanelet.
    pub min_lane_width_m: f64,
    /// Widest lane (metres) that makes a lanelet.
    pub max_lane_width_m: f64,
    /// Shortest lanelet (metres).
    pub min_lanelet_m: f64,
    /// Cuts closer than this (metres) along a boundary are one cut.
    pub snap_m: f64,
    /// `ele` written on every node (the DAG is 2-D).
    pub elevation_m: f64,
    /// The `<osm generator="...">` attribute: what made the file (the CLI names its version and
    /// the model, for map audits).
    pub generator: String,
}

impl Default for Lanelet2WriteOptions {
    fn default() -> Self {
        Self {
            station_m: 1.0,
            min_lane_width_m: 1.5,
            max_lane_width_m: 6.0,
            min_lanelet_m: 2.0,
            snap_m: 0.5,
            elevation_m: 0.0,
            generator: "dagmap".into(),
        }
    }
}

/// What the writer produced.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Lanelet2Stats {
    /// Nodes written.
    pub nodes: usize,
    /// Line strings (ways) written.
    pub linestrings: usize,
    /// Lanelets (relations) written.
    pub lanelets: usize,
}

/// One neighbour pairing: boundary `left` from `s0` to `s1` has boundary `right` on its right,
/// at arcs `t0 .. t1`; `map` holds `(s, t)` station pairs for interpolation.
#[derive(Clone, Debug)]
struct Run {
    left: usize,
    right: usize,
    map: Vec<(f64, f64)>,
}

impl Run {
    fn t_of(&self, s: f64) -> f64 {
        interp(&self.map, s, |p| p.0, |p| p.1)
    }
    fn s_of(&self, t: f64) -> f64 {
        interp(&self.map, t, |p| p.1, |p| p.0)
    }
    fn s_range(&self) -> (f64, f64) {
        (self.map[0].0, self.map[self.map.len() - 1].0)
    }
    fn t_range(&self) -> (f64, f64) {
        (self.map[0].1, self.map[self.map.len() - 1].1)
    }
}

fn interp(
    map: &[(f64, f64)],
    x: f64,
    fx: impl Fn(&(f64, f64)) -> f64,
    fy: impl Fn(&(f64, f64)) -> f64,
) -> f64 {
    let k = map.partition_point(|p| fx(p) < x).clamp(1, map.len() - 1);
    let (a, b) = (&map[k - 1], &map[k]);
    let (xa, xb) = (fx(a), fx(b));
    if (xb - xa).abs() < 1e-12 {
        fy(a)
    } else {
        fy(a) + (fy(b) - fy(a)) * (x - xa) / (xb - xa)
    }
}

/// Nearest crossing of the ray `p + lambda dir`, `lambda` in `[0, max]`, with boundary `b`:
/// `(lambda, arc on b, heading of b there)`.
fn ray_hit(
    p: Point2,
    dir: Vector2,
    max: f64,
    b: &Polyline,
    cum: &[f64],
) -> Option<(f64, f64, f64)> {
    let mut best: Option<(f64, f64, f64)> = None;
    for (k, (q0, q1)) in b.segments().enumerate() {
        let e = q1 - q0;
        let denom = dir.perp(&e);
        if denom.abs() < 1e-12 {
            continue;
        }
        let w = q0 - p;
        let lambda = w.perp(&e) / denom;
        let mu = w.perp(&dir) / denom;
        if (0.0..=max).contains(&lambda)
            && (0.0..=1.0).contains(&mu)
            && best.is_none_or(|b| lambda < b.0)
        {
            best = Some((lambda, cum[k] + mu * e.norm(), e.y.atan2(e.x)));
        }
    }
    best
}

fn marking_tags(m: Marking) -> (&'static str, Option<&'static str>) {
    match m {
        Marking::Solid => ("line_thin", Some("solid")),
        Marking::Dashed => ("line_thin", Some("dashed")),
        Marking::None => ("virtual", None),
        Marking::Unknown => ("line_thin", None),
    }
}

/// Write `graph` as Lanelet2 OSM text. `frame` places the graph's metric frame on the globe
/// (for a graph without georeference use any frame, e.g. [`GeoFrame::at`] of a chosen origin,
/// and load the file in Lanelet2 with the same origin).
pub fn to_lanelet2(
    graph: &LaneGraph,
    frame: &GeoFrame,
    options: &Lanelet2WriteOptions,
) -> (String, Lanelet2Stats) {
    let bs: Vec<LaneBoundary> = graph.to_boundaries();
    let cums: Vec<Vec<f64>> = bs.iter().map(|b| b.polyline.cumulative_lengths()).collect();
    let lens: Vec<f64> = bs.iter().map(|b| b.polyline.length()).collect();
    let index_of = |id| bs.iter().position(|b| b.id == id);
    // 1. Right-hand neighbours at stations.
    let mut runs: Vec<Run> = Vec::new();
    for (ai, a) in bs.iter().enumerate() {
        let n = (lens[ai] / options.station_m).floor() as usize;
        let mut current: Option<Run> = None;
        let flush = |r: Option<Run>, runs: &mut Vec<Run>| {
            if let Some(r) = r {
                let (s0, s1) = r.s_range();
                if r.map.len() >= 2 && s1 - s0 >= options.min_lanelet_m {
                    runs.push(r);
                }
            }
        };
        for k in 0..=n {
            let s = (k as f64 * options.station_m).min(lens[ai]);
            let p = a.polyline.point_at(s);
            let h = a.polyline.heading_at(s);
            let right = Vector2::new(h.sin(), -h.cos());
            let mut best: Option<(f64, usize, f64)> = None;
            for (bi, b) in bs.iter().enumerate() {
                if bi == ai {
                    continue;
                }
                if let Some((d, t, hb)) =
                    ray_hit(p, right, options.max_lane_width_m, &b.polyline, &cums[bi])
                {
                    let same_way = dagmap_geom::wrap_angle(hb - h).abs() < 0.6;
                    if best.is_none_or(|x| d < x.0) {
                        best = Some((
                            d,
                            if same_way && d >= options.min_lane_width_m {
                                bi
                            } else {
                                usize::MAX
                            },
                            t,
                        ));
                    }
                }
            }
            match best {
                Some((_, bi, t)) if bi != usize::MAX => {
                    let extend = current
                        .as_ref()
                        .is_some_and(|r| r.right == bi && r.map.last().is_some_and(|l| t >= l.1));
                    if extend {
                        if let Some(r) = current.as_mut() {
                            r.map.push((s, t));
                        }
                    } else {
                        flush(current.take(), &mut runs);
                        current = Some(Run {
                            left: ai,
                            right: bi,
                            map: vec![(s, t)],
                        });
                    }
                }
                _ => flush(current.take(), &mut runs),
            }
        }
        flush(current.take(), &mut runs);
    }
    // 2. Cuts per boundary. Hard cuts (the ends, and the points where another boundary forks
    // off or merges in, which must be shared nodes) stay exact; soft cuts (where pairings start
    // and end) are dropped when within `snap_m` of another cut.
    let mut hard: Vec<Vec<f64>> = lens.iter().map(|&l| vec![0.0, l]).collect();
    for b in &bs {
        if let Some(pi) = b.parent.and_then(index_of) {
            hard[pi].push(bs[pi].polyline.nearest(b.polyline.start()).arc);
        }
        if let Some(ti) = b.merges_into.and_then(index_of) {
            hard[ti].push(bs[ti].polyline.nearest(b.polyline.end()).arc);
        }
    }
    // Marking changes: each line string carries one marking.
    for ((b, cum), h) in bs.iter().zip(&cums).zip(hard.iter_mut()) {
        for (k, &arc) in cum
            .iter()
            .enumerate()
            .take(b.polyline.num_points() - 1)
            .skip(1)
        {
            if b.segment_marking(k) != b.segment_marking(k - 1) {
                h.push(arc);
            }
        }
    }
    for h in &mut hard {
        h.sort_by(f64::total_cmp);
        h.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
    }
    let mut cuts = hard.clone();
    let add_soft = |cuts: &mut Vec<f64>, v: f64, len: f64| -> bool {
        let v = v.clamp(0.0, len);
        if cuts.iter().any(|&c| (c - v).abs() <= options.snap_m) {
            return false;
        }
        let k = cuts.partition_point(|&c| c < v);
        cuts.insert(k, v);
        true
    };
    for r in &runs {
        let (s0, s1) = r.s_range();
        let (t0, t1) = r.t_range();
        for v in [s0, s1] {
            add_soft(&mut cuts[r.left], v, lens[r.left]);
        }
        for v in [t0, t1] {
            add_soft(&mut cuts[r.right], v, lens[r.right]);
        }
    }
    // 3. Propagate cuts across every pairing until both sides of each lanelet agree.
    for _ in 0..12 {
        let mut changed = false;
        for r in &runs {
            let (s0, s1) = r.s_range();
            let (t0, t1) = r.t_range();
            let from_left: Vec<f64> = cuts[r.left]
                .iter()
                .copied()
                .filter(|&s| s > s0 && s < s1)
                .map(|s| r.t_of(s))
                .collect();
            let from_right: Vec<f64> = cuts[r.right]
                .iter()
                .copied()
                .filter(|&t| t > t0 && t < t1)
                .map(|t| r.s_of(t))
                .collect();
            for (side, add) in [(r.right, from_left), (r.left, from_right)] {
                for v in add {
                    changed |= add_soft(&mut cuts[side], v, lens[side]);
                }
            }
        }
        if !changed {
            break;
        }
    }
    // 4. Nodes and line strings.
    let mut out = String::new();
    let _ = writeln!(out, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>");
    let _ = writeln!(
        out,
        "<osm version=\"0.6\" generator=\"{}\">",
        xml_attr(&options.generator)
    );
    let mut next_id: i64 = 1;
    let mut nodes: Vec<(i64, Point2)> = Vec::new();
    // Points within a millimetre are one node: fork and merge points land on their parent's.
    let mut node_index: std::collections::HashMap<(i64, i64), i64> =
        std::collections::HashMap::new();
    let key = |p: Point2| ((p.x * 1000.0).round() as i64, (p.y * 1000.0).round() as i64);
    let mut pieces: Vec<Vec<(f64, f64, Vec<i64>)>> = Vec::with_capacity(bs.len());
    for (bi, b) in bs.iter().enumerate() {
        let c = &cuts[bi];
        let mut list = Vec::new();
        for w in c.windows(2) {
            let (s0, s1) = (w[0], w[1]);
            let Some(line) = b.polyline.slice(s0, s1) else {
                continue;
            };
            let ids: Vec<i64> = line
                .points()
                .iter()
                .map(|&p| {
                    let (kx, ky) = key(p);
                    let found = (-1..=1)
                        .flat_map(|dx| (-1..=1).map(move |dy| (kx + dx, ky + dy)))
                        .find_map(|k| node_index.get(&k).copied());
                    found.unwrap_or_else(|| {
                        let id = next_id;
                        next_id += 1;
                        nodes.push((id, p));
                        node_index.insert((kx, ky), id);
                        id
                    })
                })
                .collect();
            list.push((s0, s1, ids));
        }
        pieces.push(list);
    }
    for &(id, p) in &nodes {
        let (lat, lon) = frame.wgs84_from_local(p);
        let _ = writeln!(
            out,
            "  <node id=\"{id}\" visible=\"true\" version=\"1\" lat=\"{lat:.11}\" lon=\"{lon:.11}\"><tag k=\"ele\" v=\"{:.3}\"/></node>",
            options.elevation_m
        );
    }
    let mut way_of: Vec<Vec<i64>> = Vec::with_capacity(bs.len());
    let mut ways = 0;
    for (bi, list) in pieces.iter().enumerate() {
        let mut ids = Vec::new();
        for (s0, s1, nds) in list {
            let mid = 0.5 * (s0 + s1);
            let seg = cums[bi]
                .partition_point(|&c| c <= mid)
                .saturating_sub(1)
                .min(cums[bi].len() - 2);
            let (ty, sub) = marking_tags(bs[bi].segment_marking(seg));
            let id = next_id;
            next_id += 1;
            ids.push(id);
            ways += 1;
            let _ = writeln!(out, "  <way id=\"{id}\" visible=\"true\" version=\"1\">");
            for n in nds {
                let _ = writeln!(out, "    <nd ref=\"{n}\"/>");
            }
            let _ = writeln!(out, "    <tag k=\"type\" v=\"{ty}\"/>");
            if let Some(sub) = sub {
                let _ = writeln!(out, "    <tag k=\"subtype\" v=\"{sub}\"/>");
            }
            let _ = writeln!(out, "    <tag k=\"dagmap:boundary\" v=\"{}\"/>", bs[bi].id);
            let _ = writeln!(out, "  </way>");
        }
        way_of.push(ids);
    }
    // 5. Lanelets: each pairing, cut into pieces that match on both sides.
    let mut lanelets = 0;
    let mut made: std::collections::HashSet<(i64, i64)> = std::collections::HashSet::new();
    for r in &runs {
        let (s0, s1) = r.s_range();
        for (k, &(a0, a1, _)) in pieces[r.left].iter().enumerate() {
            if a0 < s0 - options.snap_m || a1 > s1 + options.snap_m {
                continue;
            }
            let (b0, b1) = (r.t_of(a0.max(s0)), r.t_of(a1.min(s1)));
            let Some(j) = pieces[r.right].iter().position(|&(c0, c1, _)| {
                (c0 - b0).abs() <= options.snap_m * 1.5 && (c1 - b1).abs() <= options.snap_m * 1.5
            }) else {
                continue;
            };
            let (l, rw) = (way_of[r.left][k], way_of[r.right][j]);
            if a1 - a0 < options.min_lanelet_m * 0.5 || !made.insert((l, rw)) {
                continue;
            }
            let id = next_id;
            next_id += 1;
            lanelets += 1;
            let _ = writeln!(
                out,
                "  <relation id=\"{id}\" visible=\"true\" version=\"1\">"
            );
            let _ = writeln!(out, "    <member type=\"way\" role=\"left\" ref=\"{l}\"/>");
            let _ = writeln!(
                out,
                "    <member type=\"way\" role=\"right\" ref=\"{rw}\"/>"
            );
            for (k, v) in [
                ("type", "lanelet"),
                ("subtype", "road"),
                ("location", "nonurban"),
                ("one_way", "yes"),
            ] {
                let _ = writeln!(out, "    <tag k=\"{k}\" v=\"{v}\"/>");
            }
            let _ = writeln!(out, "  </relation>");
        }
    }
    let _ = writeln!(out, "</osm>");
    let stats = Lanelet2Stats {
        nodes: nodes.len(),
        linestrings: ways,
        lanelets,
    };
    (out, stats)
}

/// Write a Lanelet2 OSM file atomically.
pub fn write_lanelet2(
    graph: &LaneGraph,
    frame: &GeoFrame,
    options: &Lanelet2WriteOptions,
    path: &Path,
) -> Result<Lanelet2Stats> {
    let (text, stats) = to_lanelet2(graph, frame, options);
    write_atomically(path, |w| std::io::Write::write_all(w, text.as_bytes())).map_err(
        |source| MapError::Io {
            path: path.to_path_buf(),
            source,
        },
    )?;
    Ok(stats)
}

/// One Lanelet2 lanelet: its bounds oriented in the driving direction, left on the left.
#[derive(Clone, Debug, PartialEq)]
pub struct Lanelet2Lanelet {
    /// Relation id.
    pub id: i64,
    /// `subtype` (`road`, `highway`, `crosswalk`, ...).
    pub subtype: String,
    /// Left bound.
    pub left: Polyline,
    /// Right bound.
    pub right: Polyline,
    /// Markings from the ways' `type`/`subtype` (left, right).
    pub markings: [Marking; 2],
}

/// A parsed Lanelet2 OSM map, projected to a local metric frame.
///
/// Nodes in lat/lon are projected with UTM (the zone of the first node), the local origin at
/// the first node; nodes with `local_x`/`local_y` tags (and no lat/lon) are taken as local metres.
#[derive(Clone, Debug, PartialEq)]
pub struct Lanelet2Map {
    /// The local frame (origin at the first node).
    pub frame: GeoFrame,
    /// Lanelets in file order.
    pub lanelets: Vec<Lanelet2Lanelet>,
}

/// Lanelet2 line string type and subtype to our marking: painted lines keep solid or dashed
/// (`solid_dashed` and `dashed_solid` count as dashed: a lane change is allowed on one side),
/// `virtual` is unmarked, physical borders (curbstone, road_border, walls) are `Unknown`.
pub fn lanelet2_marking(ty: &str, subtype: &str) -> Marking {
    match ty {
        "line_thin" | "line_thick" => match subtype {
            "solid" | "solid_solid" => Marking::Solid,
            "dashed" | "solid_dashed" | "dashed_solid" => Marking::Dashed,
            _ => Marking::Unknown,
        },
        "virtual" => Marking::None,
        _ => Marking::Unknown,
    }
}

impl Lanelet2Map {
    /// Read a Lanelet2 OSM file.
    pub fn read(path: &Path) -> Result<Self> {
        Self::parse(&read_text(path)?, &path.display().to_string())
    }

    /// Parse Lanelet2 OSM text; `context` (a file name) prefixes errors.
    pub fn parse(text: &str, context: &str) -> Result<Self> {
        use std::collections::HashMap;
        let doc = parse_xml(text, context)?;
        let root = doc.root_element();
        let err = |element: String, node: roxmltree::Node<'_, '_>, reason: String| {
            element_error(&doc, context, element, node, reason)
        };
        if !root.has_tag_name("osm") {
            return Err(err(
                "root".into(),
                root,
                format!("expected <osm>, found <{}>", root.tag_name().name()),
            ));
        }
        let tags = |n: roxmltree::Node<'_, '_>| -> HashMap<String, String> {
            n.children()
                .filter(|c| c.has_tag_name("tag"))
                .filter_map(|c| Some((c.attribute("k")?.to_owned(), c.attribute("v")?.to_owned())))
                .collect()
        };
        let id_of = |n: roxmltree::Node<'_, '_>, what: &str| -> Result<i64> {
            let t = n.attribute("id").unwrap_or("");
            t.parse().map_err(|_| {
                err(
                    format!("{what} {t:?}"),
                    n,
                    "missing or non-integer id".into(),
                )
            })
        };
        let mut frame: Option<GeoFrame> = None;
        let mut nodes: HashMap<i64, Point2> = HashMap::new();
        for n in root.children().filter(|c| c.has_tag_name("node")) {
            let id = id_of(n, "node")?;
            let num = |v: Option<&str>, what: &str| -> Result<Option<f64>> {
                match v {
                    None => Ok(None),
                    Some(t) => match t.trim().parse::<f64>() {
                        Ok(x) if x.is_finite() => Ok(Some(x)),
                        _ => Err(err(
                            format!("node {id}"),
                            n,
                            format!("{what} is not a finite number: {t:?}"),
                        )),
                    },
                }
            };
            let t = tags(n);
            let p = match (
                num(n.attribute("lat"), "lat")?,
                num(n.attribute("lon"), "lon")?,
            ) {
                (Some(lat), Some(lon)) => {
                    if !(-90.0..=90.0).contains(&lat) || !(-180.0..=180.0).contains(&lon) {
                        return Err(err(
                            format!("node {id}"),
                            n,
                            format!("lat/lon out of range: {lat}, {lon}"),
                        ));
                    }
                    let f = *frame.get_or_insert_with(|| GeoFrame::at(lat, lon));
                    f.local_from_wgs84(lat, lon)
                }
                _ => match (
                    num(t.get("local_x").map(String::as_str), "local_x")?,
                    num(t.get("local_y").map(String::as_str), "local_y")?,
                ) {
                    (Some(x), Some(y))
                        if x.abs() <= crate::MAX_COORDINATE_M
                            && y.abs() <= crate::MAX_COORDINATE_M =>
                    {
                        Point2::new(x, y)
                    }
                    (Some(_), Some(_)) => {
                        return Err(err(
                            format!("node {id}"),
                            n,
                            format!("local_x/local_y beyond {} m", crate::MAX_COORDINATE_M),
                        ));
                    }
                    _ => {
                        return Err(err(
                            format!("node {id}"),
                            n,
                            "neither lat/lon nor local_x/local_y".into(),
                        ));
                    }
                },
            };
            nodes.insert(id, p);
        }
        let mut ways: HashMap<i64, (Polyline, Marking)> = HashMap::new();
        for w in root.children().filter(|c| c.has_tag_name("way")) {
            let id = id_of(w, "way")?;
            let mut pts = Vec::new();
            for nd in w.children().filter(|c| c.has_tag_name("nd")) {
                let r: i64 = nd
                    .attribute("ref")
                    .and_then(|r| r.parse().ok())
                    .ok_or_else(|| {
                        err(
                            format!("way {id}"),
                            nd,
                            "<nd> without an integer ref".into(),
                        )
                    })?;
                let p = nodes.get(&r).ok_or_else(|| MapError::DanglingReference {
                    context: context.to_owned(),
                    element: format!("way {id}"),
                    missing: format!("node {r}"),
                })?;
                pts.push(*p);
            }
            let t = tags(w);
            let marking = lanelet2_marking(
                t.get("type").map_or("", String::as_str),
                t.get("subtype").map_or("", String::as_str),
            );
            // Areas and single-point ways are not bounds; only fail when a lanelet uses them.
            if let Ok(line) = Polyline::new(pts) {
                ways.insert(id, (line, marking));
            }
        }
        let mut lanelets = Vec::new();
        for r in root.children().filter(|c| c.has_tag_name("relation")) {
            let t = tags(r);
            if t.get("type").map(String::as_str) != Some("lanelet") {
                continue;
            }
            let id = id_of(r, "relation")?;
            let member = |role: &str| -> Result<(Polyline, Marking)> {
                let m = r
                    .children()
                    .find(|c| c.has_tag_name("member") && c.attribute("role") == Some(role))
                    .ok_or_else(|| err(format!("lanelet {id}"), r, format!("no {role} member")))?;
                let wr: i64 = m
                    .attribute("ref")
                    .and_then(|v| v.parse().ok())
                    .ok_or_else(|| {
                        err(
                            format!("lanelet {id}"),
                            m,
                            "member without an integer ref".into(),
                        )
                    })?;
                ways.get(&wr)
                    .cloned()
                    .ok_or_else(|| MapError::DanglingReference {
                        context: context.to_owned(),
                        element: format!("lanelet {id}"),
                        missing: format!("way {wr} (or it has fewer than 2 distinct points)"),
                    })
            };
            let (mut left, lm) = member("left")?;
            let (mut right, rm) = member("right")?;
            // Orient the right bound like the left one, then make sure left is on the left.
            let same = (left.start() - right.start()).norm() + (left.end() - right.end()).norm();
            let flipped = (left.start() - right.end()).norm() + (left.end() - right.start()).norm();
            if flipped < same {
                right = right.reversed();
            }
            let dir = (left.end() - left.start()) + (right.end() - right.start());
            let across = left.point_at(left.length() / 2.0) - right.point_at(right.length() / 2.0);
            if dir.perp(&across) < 0.0 {
                left = left.reversed();
                right = right.reversed();
                std::mem::swap(&mut left, &mut right);
                let lanelet = Lanelet2Lanelet {
                    id,
                    subtype: t.get("subtype").cloned().unwrap_or_default(),
                    left,
                    right,
                    markings: [rm, lm],
                };
                lanelets.push(lanelet);
                continue;
            }
            lanelets.push(Lanelet2Lanelet {
                id,
                subtype: t.get("subtype").cloned().unwrap_or_default(),
                left,
                right,
                markings: [lm, rm],
            });
        }
        Ok(Self {
            frame: frame.unwrap_or_else(|| GeoFrame::at(0.0, 0.0)),
            lanelets,
        })
    }

    /// The lane-boundary DAG of the vehicle lanelets (`subtype` `road`, `highway` or absent),
    /// see [`crate::assemble`].
    pub fn to_lane_graph(
        &self,
        options: &crate::AssembleOptions,
        context: &str,
    ) -> Result<(LaneGraph, crate::AssembleStats)> {
        let mut pieces = Vec::new();
        for l in self
            .lanelets
            .iter()
            .filter(|l| matches!(l.subtype.as_str(), "road" | "highway" | ""))
        {
            pieces.push(crate::Piece {
                line: l.left.clone(),
                marking: l.markings[0],
                source: format!("lanelet {} left", l.id),
            });
            pieces.push(crate::Piece {
                line: l.right.clone(),
                marking: l.markings[1],
                source: format!("lanelet {} right", l.id),
            });
        }
        crate::assemble(pieces, options).map_err(|source| MapError::Graph {
            context: context.to_owned(),
            source,
        })
    }
}
