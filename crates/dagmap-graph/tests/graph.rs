//! Public-API tests of the lane graph: invariants, conversions, serde, GeoJSON.

mod common;

use common::{fork_and_merge, line};
use dagmap_geom::Point2;
use dagmap_graph::*;

/// Data-driven: build a graph from boundaries and check (boundaries, forks, merges, roots).
fn check(boundaries: Vec<LaneBoundary>, expect: (usize, usize, usize, usize)) {
    let g =
        LaneGraph::from_boundaries(&boundaries, &AttachOptions::default()).expect("valid graph");
    let got = (
        g.to_boundaries().len(),
        g.forks().count(),
        g.merges().count(),
        g.roots().count(),
    );
    assert_eq!(got, expect, "(boundaries, forks, merges, roots)");
    // Round trip through polylines keeps the structure and the geometry.
    let again = LaneGraph::from_boundaries(&g.to_boundaries(), &AttachOptions::default())
        .expect("round trip");
    assert_eq!(again, g);
}

#[test]
fn topology_cases() {
    let straight = vec![LaneBoundary::new(7, line(&[(0.0, 0.0), (10.0, 0.0)]))];
    check(straight, (1, 0, 0, 1));
    check(fork_and_merge(), (4, 1, 1, 3));

    let mut two_forks = fork_and_merge();
    two_forks.truncate(3);
    let mut second = LaneBoundary::new(9, line(&[(150.0, 0.0), (200.0, -4.0)]));
    second.parent = Some(BoundaryId(1));
    two_forks.push(second);
    check(two_forks, (4, 2, 0, 2));

    let mut nested = fork_and_merge();
    nested.truncate(3);
    let mut grandchild = LaneBoundary::new(4, line(&[(130.0, -5.0), (160.0, -6.0)]));
    grandchild.parent = Some(BoundaryId(2));
    nested.push(grandchild);
    check(nested, (4, 2, 0, 2));
}

#[test]
fn fork_vertex_is_inserted_on_the_parent_with_continuation_first() {
    let g =
        LaneGraph::from_boundaries(&fork_and_merge(), &AttachOptions::default()).expect("graph");
    let fork = g.forks().next().expect("one fork");
    assert_eq!(g.vertex(fork).position, Point2::new(60.0, 0.0));
    assert_eq!(g.boundary_of(fork).id, BoundaryId(1));
    let kids = g.children(fork);
    assert_eq!(g.boundary_of(kids[0]).id, BoundaryId(1));
    assert_eq!(g.boundary_of(kids[1]).id, BoundaryId(2));
    let merge = g.merges().next().expect("one merge");
    assert_eq!(g.boundary_of(merge).id, BoundaryId(3));
    assert!(g.children(merge).is_empty());
    // Directions are headings of the incoming step.
    let b3 = g.boundary_vertices(BoundaryId(3)).expect("boundary 3");
    let v = g.vertex(b3[1]);
    assert!((v.direction - (5.0f64).atan2(30.0)).abs() < 1e-12);
}

#[test]
fn serde_json_round_trip_validates() {
    let g =
        LaneGraph::from_boundaries(&fork_and_merge(), &AttachOptions::default()).expect("graph");
    let json = serde_json::to_string(&g).expect("serialize");
    let back: LaneGraph = serde_json::from_str(&json).expect("deserialize");
    assert_eq!(back, g);
    // A ground-truth graph is written as before vertices had origins (every dataset's
    // ground truth keeps the bytes, and so the content hash, that its models record), and an
    // origin other than given is written and read back.
    assert!(!json.contains("origin"), "{json}");
    let mut placed = g.clone();
    let fork = placed.forks().next().expect("a fork");
    placed.set_origin(fork, EventOrigin::EventMap);
    let json = serde_json::to_string(&placed).expect("serialize");
    assert_eq!(json.matches("\"origin\":\"event_map\"").count(), 1);
    assert_eq!(serde_json::from_str::<LaneGraph>(&json).unwrap(), placed);
    // Tamper: make the fork a Normal vertex with two children.
    let tampered = json.replacen("\"fork\"", "\"normal\"", 1);
    let err = serde_json::from_str::<LaneGraph>(&tampered).expect_err("invalid");
    assert!(err.to_string().contains("at most one child"), "{err}");
}

#[test]
fn geojson_round_trip_keeps_ids_topology_and_marking() {
    let g =
        LaneGraph::from_boundaries(&fork_and_merge(), &AttachOptions::default()).expect("graph");
    let text = serde_json::to_string(&g.to_geojson()).expect("serialize");
    assert!(text.contains("\"local_metric\""));
    let back = LaneGraph::from_geojson_str(&text, "mem", &AttachOptions::default()).expect("parse");
    assert_eq!(back.to_boundaries(), g.to_boundaries());
    assert_eq!(back.forks().count(), 1);
    assert_eq!(back.merges().count(), 1);
}

/// A builder with one boundary and vertices at `(k, 0)` in the given states.
fn builder_with(states: &[VertexState]) -> (GraphBuilder, Vec<VertexId>) {
    let mut b = GraphBuilder::new();
    let bi = b.add_boundary(BoundaryMeta {
        id: BoundaryId(0),
        marking: Marking::Unknown,
        parent: None,
        merges_into: None,
    });
    let vs = states
        .iter()
        .enumerate()
        .map(|(k, &s)| b.add_vertex(Vertex::new(Point2::new(k as f64, 0.0), 0.0, s), bi))
        .collect();
    (b, vs)
}

#[test]
fn bad_input_gets_typed_errors() {
    let opts = AttachOptions::default();
    // A cycle: 0 -> 1 -> 0.
    let (mut b, v) = builder_with(&[VertexState::Normal, VertexState::Normal]);
    b.add_edge(v[0], v[1]);
    b.add_edge(v[1], v[0]);
    assert!(matches!(b.build(), Err(GraphError::Cycle { .. })));
    // A fork with one child.
    let (mut b, v) = builder_with(&[VertexState::Fork, VertexState::Normal]);
    b.add_edge(v[0], v[1]);
    assert!(matches!(
        b.build(),
        Err(GraphError::StateChildren { children: 1, .. })
    ));
    // An edge to nowhere.
    let (mut b, v) = builder_with(&[VertexState::Normal]);
    b.add_edge(v[0], 5);
    assert!(matches!(b.build(), Err(GraphError::MissingVertex { .. })));
    // A NaN position.
    let mut b = GraphBuilder::new();
    let bi = b.add_boundary(BoundaryMeta {
        id: BoundaryId(0),
        marking: Marking::Unknown,
        parent: None,
        merges_into: None,
    });
    let v0 = b.add_vertex(
        Vertex::new(Point2::new(f64::NAN, 0.0), 0.0, VertexState::Normal),
        bi,
    );
    let v1 = b.add_vertex(
        Vertex::new(Point2::new(1.0, 0.0), 0.0, VertexState::Normal),
        bi,
    );
    b.add_edge(v0, v1);
    assert!(matches!(
        b.build(),
        Err(GraphError::NonFiniteVertex { vertex: 0 })
    ));
    // Fork far from its parent; parent missing; duplicate id; fork at the parent's end.
    let mut bs = fork_and_merge();
    bs[2].polyline = line(&[(60.0, -3.0), (100.0, -5.0)]);
    assert!(matches!(
        LaneGraph::from_boundaries(&bs, &opts),
        Err(GraphError::ForkOffParent { .. })
    ));
    let mut bs = fork_and_merge();
    bs[2].parent = Some(BoundaryId(42));
    assert!(matches!(
        LaneGraph::from_boundaries(&bs, &opts),
        Err(GraphError::MissingBoundary { .. })
    ));
    let mut bs = fork_and_merge();
    bs[3].id = BoundaryId(0);
    assert!(matches!(
        LaneGraph::from_boundaries(&bs, &opts),
        Err(GraphError::DuplicateBoundary { .. })
    ));
    let mut bs = fork_and_merge();
    bs[2].polyline = line(&[(300.0, 0.0), (320.0, -5.0)]);
    assert!(matches!(
        LaneGraph::from_boundaries(&bs, &opts),
        Err(GraphError::ForkAtEnd { .. })
    ));
    let mut bs = fork_and_merge();
    bs[1].parent = Some(BoundaryId(2));
    assert!(matches!(
        LaneGraph::from_boundaries(&bs, &opts),
        Err(GraphError::ParentCycle { .. })
    ));
    // Two lines that each end on the other: the builder refuses it as from_boundaries does
    // (a merge is a Terminate vertex and a link, so the vertex edges alone cannot show it).
    let mut b = GraphBuilder::new();
    for (id, target, y) in [(0u32, 1u32, 0.0), (1, 0, 1.0)] {
        let bi = b.add_boundary(BoundaryMeta {
            id: BoundaryId(id),
            marking: Marking::Unknown,
            parent: None,
            merges_into: Some(BoundaryId(target)),
        });
        let v0 = b.add_vertex(
            Vertex::new(Point2::new(0.0, y), 0.0, VertexState::Normal),
            bi,
        );
        let v1 = b.add_vertex(
            Vertex::new(Point2::new(10.0, 0.5), 0.0, VertexState::Terminate),
            bi,
        );
        b.add_edge(v0, v1);
    }
    assert!(matches!(b.build(), Err(GraphError::MergeCycle { .. })));
}

#[test]
fn malformed_geojson_names_the_place() {
    let opts = AttachOptions::default();
    let e = LaneGraph::from_geojson_str("{\"type\": \"FeatureCollection\",", "a.geojson", &opts)
        .expect_err("syntax");
    assert!(matches!(e, GraphError::Json { line: 1, .. }), "{e}");
    let e = LaneGraph::from_geojson_str(
        "{\"type\": \"Point\", \"coordinates\": [1, 2]}",
        "a.geojson",
        &opts,
    )
    .expect_err("not a collection");
    assert!(e.to_string().contains("FeatureCollection"), "{e}");
    let one_point = r#"{"type":"FeatureCollection","features":[
        {"type":"Feature","properties":{},"geometry":{"type":"LineString","coordinates":[[0,0],[1,1]]}},
        {"type":"Feature","properties":{"id":3},"geometry":{"type":"LineString","coordinates":[[0,0]]}}]}"#;
    let e = LaneGraph::from_geojson_str(one_point, "b.geojson", &opts).expect_err("one point");
    let msg = e.to_string();
    assert!(
        msg.contains("b.geojson: feature 1") && msg.contains("at least 2"),
        "{msg}"
    );
    let polygon = r#"{"type":"FeatureCollection","features":[
        {"type":"Feature","properties":null,"geometry":{"type":"Polygon","coordinates":[[[0,0],[1,0],[1,1],[0,0]]]}}]}"#;
    let e = LaneGraph::from_geojson_str(polygon, "c.geojson", &opts).expect_err("polygon");
    assert!(e.to_string().contains("LineString"), "{e}");
    let bad_marking = r#"{"type":"FeatureCollection","features":[
        {"type":"Feature","properties":{"marking":"zigzag"},"geometry":{"type":"LineString","coordinates":[[0,0],[1,1]]}}]}"#;
    assert!(LaneGraph::from_geojson_str(bad_marking, "d", &opts).is_err());
}

#[test]
fn infer_topology_finds_forks_and_merges_from_geometry() {
    let mut bs = fork_and_merge();
    for b in &mut bs {
        b.parent = None;
        b.merges_into = None;
    }
    infer_topology(&mut bs, 0.1);
    assert_eq!(bs[2].parent, Some(BoundaryId(1)));
    assert_eq!(bs[3].merges_into, Some(BoundaryId(1)));
    assert_eq!(
        (bs[0].parent, bs[0].merges_into, bs[1].parent),
        (None, None, None)
    );
}

#[test]
fn markings_per_segment_survive_conversions() {
    let mut b = LaneBoundary::new(
        0,
        line(&[(0.0, 0.0), (50.0, 0.0), (100.0, 0.0), (150.0, 0.0)]),
    );
    b.marking = Marking::Dashed;
    b.segment_markings = vec![Marking::Dashed, Marking::Dashed, Marking::Solid];
    let mut exit = LaneBoundary::new(1, line(&[(75.0, 0.0), (150.0, -8.0)]));
    exit.parent = Some(BoundaryId(0));
    exit.marking = Marking::Solid;
    let g =
        LaneGraph::from_boundaries(&[b.clone(), exit], &AttachOptions::default()).expect("graph");
    let back = g.to_boundaries();
    // The fork vertex inserted at x = 75 splits the second segment: both halves stay dashed.
    assert_eq!(
        back[0].segment_markings,
        vec![
            Marking::Dashed,
            Marking::Dashed,
            Marking::Dashed,
            Marking::Solid
        ]
    );
    assert_eq!(back[1].segment_markings, Vec::<Marking>::new());
    let text = serde_json::to_string(&g.to_geojson()).expect("geojson");
    assert!(text.contains("segment_markings"));
    let again =
        LaneGraph::from_geojson_str(&text, "mem", &AttachOptions::default()).expect("parse");
    assert_eq!(again.to_boundaries(), back);
    // A wrong number of segment markings is refused.
    b.segment_markings.pop();
    let e = LaneGraph::from_boundaries(&[b], &AttachOptions::default()).expect_err("length");
    assert!(
        e.to_string().contains("2 segment markings for 3 segments"),
        "{e}"
    );
}

#[test]
fn visible_ground_truth_drops_unpainted_boundaries() {
    let mut bs = fork_and_merge();
    bs[2].marking = Marking::None; // the exit's boundary is a convention, not paint
    let g = LaneGraph::from_boundaries(&bs, &AttachOptions::default()).expect("graph");
    let visible = g.visible(&VisibilityOptions::default()).expect("visible");
    assert_eq!(visible.to_boundaries().len(), 3);
    assert_eq!(visible.forks().count(), 0);
    assert_eq!(visible.merges().count(), 1);
    let all = g
        .visible(&VisibilityOptions {
            include_unmarked: true,
        })
        .expect("all");
    assert_eq!(all, g);
    // Dropping the parent of a merge turns the merging boundary into a plain end.
    let mut bs = fork_and_merge();
    bs[1].marking = Marking::None;
    let g = LaneGraph::from_boundaries(&bs, &AttachOptions::default()).expect("graph");
    let visible = g.visible(&VisibilityOptions::default()).expect("visible");
    assert_eq!(
        (
            visible.to_boundaries().len(),
            visible.forks().count(),
            visible.merges().count()
        ),
        (3, 0, 0)
    );
}

#[test]
fn union_renames_the_second_graph_and_keeps_both_topologies() {
    let g =
        LaneGraph::from_boundaries(&fork_and_merge(), &AttachOptions::default()).expect("graph");
    let u = g.union(&g).expect("union");
    assert_eq!(u.boundary_metas().len(), 2 * g.boundary_metas().len());
    assert_eq!(u.forks().count(), 2);
    assert_eq!(u.merges().count(), 2);
    assert_eq!(u.num_vertices(), 2 * g.num_vertices());
    let max_id = g.boundary_metas().iter().map(|m| m.id.0).max().unwrap();
    let second: Vec<&BoundaryMeta> = u.boundary_metas()[g.boundary_metas().len()..]
        .iter()
        .collect();
    for (m, orig) in second.iter().zip(g.boundary_metas()) {
        assert_eq!(m.id.0, orig.id.0 + max_id + 1);
        assert_eq!(m.parent.map(|p| p.0), orig.parent.map(|p| p.0 + max_id + 1));
        assert_eq!(
            m.merges_into.map(|p| p.0),
            orig.merges_into.map(|p| p.0 + max_id + 1)
        );
    }
    // With the empty graph on either side it is the other graph.
    assert_eq!(LaneGraph::empty().union(&g).expect("union"), g);
    assert_eq!(g.union(&LaneGraph::empty()).expect("union"), g);
}

/// Data-driven: stitch decoded pieces and check (boundaries, forks, merges, vertices).
fn check_stitch(graph: &LaneGraph, expect: (usize, usize, usize, usize)) -> LaneGraph {
    check_stitch_with(graph, &StitchConfig::default(), expect)
}

fn check_stitch_with(
    graph: &LaneGraph,
    cfg: &StitchConfig,
    expect: (usize, usize, usize, usize),
) -> LaneGraph {
    let s = graph.stitched(cfg).expect("stitched");
    let got = (
        s.boundary_metas().len(),
        s.forks().count(),
        s.merges().count(),
        s.num_vertices(),
    );
    assert_eq!(got, expect, "(boundaries, forks, merges, vertices)");
    s
}

#[test]
fn stitching_joins_continuations_and_drops_stubs() {
    let v = |x: f64, y: f64, s: VertexState| Vertex {
        confidence: 0.5,
        ..Vertex::new(Point2::new(x, y), 0.0, s)
    };
    let meta = |id: u32| BoundaryMeta {
        id: BoundaryId(id),
        marking: Marking::Unknown,
        parent: None,
        merges_into: None,
    };
    // A line cut in two by a false Terminate that "merges" into its own continuation 1 m on,
    // plus a parallel line 3.5 m away (never stitched across) and a 3 m stub.
    let mut b = GraphBuilder::new();
    let a = b.add_boundary(BoundaryMeta {
        merges_into: Some(BoundaryId(1)),
        ..meta(0)
    });
    let c = b.add_boundary(meta(1));
    let far = b.add_boundary(meta(2));
    let stub = b.add_boundary(meta(3));
    let ids: Vec<usize> = [
        (0.0, VertexState::Normal),
        (10.0, VertexState::Normal),
        (20.0, VertexState::Terminate),
    ]
    .iter()
    .map(|&(x, s)| b.add_vertex(v(x, 0.0, s), a))
    .collect();
    b.add_edge(ids[0], ids[1]);
    b.add_edge(ids[1], ids[2]);
    let ids: Vec<usize> = [21.0, 30.0, 40.0]
        .iter()
        .map(|&x| b.add_vertex(v(x, 0.0, VertexState::Normal), c))
        .collect();
    b.add_edge(ids[0], ids[1]);
    b.add_edge(ids[1], ids[2]);
    let ids: Vec<usize> = [0.0, 40.0]
        .iter()
        .map(|&x| b.add_vertex(v(x, 3.5, VertexState::Normal), far))
        .collect();
    b.add_edge(ids[0], ids[1]);
    let ids: Vec<usize> = [50.0, 53.0]
        .iter()
        .map(|&x| b.add_vertex(v(x, -3.5, VertexState::Normal), stub))
        .collect();
    b.add_edge(ids[0], ids[1]);
    let g = b.build().expect("graph");
    assert_eq!(g.merges().count(), 1);
    let s = check_stitch(&g, (2, 0, 0, 8));
    // The joined boundary runs 0..40 m, keeps the first id and the confidences.
    let joined = s.boundary_vertices(BoundaryId(0)).expect("boundary 0");
    assert_eq!(joined.len(), 6);
    assert_eq!(
        s.vertex(*joined.last().unwrap()).position,
        Point2::new(40.0, 0.0)
    );
    assert!(s.vertices().iter().all(|v| v.confidence == 0.5));
    // A real fork and a real merge survive; the identity on a clean graph (whose exit ramp
    // ends 10 m before its entry ramp starts, nearly in line: with the default 15 m reach
    // those two would be joined, as a decoded line broken there should be).
    let clean =
        LaneGraph::from_boundaries(&fork_and_merge(), &AttachOptions::default()).expect("graph");
    let short = StitchConfig {
        max_gap_m: 5.0,
        ..StitchConfig::default()
    };
    let again = check_stitch_with(&clean, &short, (4, 1, 1, clean.num_vertices()));
    assert_eq!(again, clean);
    check_stitch(&clean, (3, 1, 1, clean.num_vertices()));
    // Nothing in, nothing out.
    check_stitch(&LaneGraph::empty(), (0, 0, 0, 0));
}

#[test]
fn stitching_joins_across_a_zigzag_scrap_and_drops_it() {
    // What recovery decodes where a trace lost its line: a line to x = 40, a three-vertex scrap
    // zigzagging off it (3.6 m long), and the line again from x = 47. The scrap's second
    // vertex is the nearest head (3.7 m) and its last step turns 16 degrees, so it was joined
    // first; its own first step turns 19 degrees, so nothing joined on and the line stayed in
    // two. Now the two traces join across it, and it is dropped as a stub (from the dev set).
    let mut b = GraphBuilder::new();
    let meta = |id: u32| BoundaryMeta {
        id: BoundaryId(id),
        marking: Marking::Unknown,
        parent: None,
        merges_into: None,
    };
    let mut add = |id: u32, pts: &[(f64, f64)]| {
        let k = b.add_boundary(meta(id));
        let vs: Vec<usize> = pts
            .iter()
            .map(|&(x, y)| {
                b.add_vertex(Vertex::new(Point2::new(x, y), 0.0, VertexState::Normal), k)
            })
            .collect();
        for w in vs.windows(2) {
            b.add_edge(w[0], w[1]);
        }
    };
    add(
        0,
        &[
            (0.0, 0.0),
            (10.0, 0.0),
            (20.0, 0.0),
            (30.0, 0.0),
            (40.0, 0.0),
        ],
    );
    add(1, &[(42.0, 0.6), (43.7, 0.0), (45.4, 0.5)]);
    add(
        2,
        &[
            (47.0, 0.0),
            (57.0, 0.0),
            (67.0, 0.0),
            (77.0, 0.0),
            (90.0, 0.0),
        ],
    );
    let g = b.build().expect("graph");
    let s = check_stitch(&g, (1, 0, 0, 10));
    let line = s.boundary_vertices(BoundaryId(0)).expect("boundary 0");
    assert!(
        line.iter().all(|&v| s.vertex(v).position.y == 0.0),
        "the scrap is gone"
    );
}

#[test]
fn loose_ends_beside_a_boundary_become_forks_and_merges() {
    // The fork-and-merge fixture with its topology links removed, and the ramps' ends pulled
    // 1 m off the carriageway: what recovery decodes.
    let mut bs = fork_and_merge();
    for b in &mut bs {
        b.parent = None;
        b.merges_into = None;
    }
    let shift = |b: &mut LaneBoundary, first: bool| {
        let mut p = b.polyline.points().to_vec();
        let k = if first { 0 } else { p.len() - 1 };
        p[k].y -= 1.0;
        b.polyline = dagmap_geom::Polyline::new(p).unwrap();
    };
    shift(&mut bs[2], true);
    shift(&mut bs[3], false);
    let loose = LaneGraph::from_boundaries(&bs, &AttachOptions::default()).unwrap();
    assert_eq!((loose.forks().count(), loose.merges().count()), (0, 0));
    let g = loose.attached(&AttachLooseConfig::default()).unwrap();
    assert_eq!((g.forks().count(), g.merges().count()), (1, 1));
    let fork = g.forks().next().unwrap();
    assert_eq!(g.vertex(fork).position, Point2::new(60.0, 0.0));
    let kids = g.children(fork);
    assert_eq!(
        g.boundary_of(kids[0]).id,
        BoundaryId(1),
        "continuation first"
    );
    assert_eq!(g.boundary_of(kids[1]).id, BoundaryId(2));
    let merge = g.merges().next().unwrap();
    assert_eq!(g.boundary_of(merge).id, BoundaryId(3));
    assert_eq!(g.boundary_of(merge).merges_into, Some(BoundaryId(1)));
    // The merge ends on the carriageway (its end was 1 m off), so its GeoJSON reads back.
    assert!(
        g.vertex(merge).position.y.abs() < 1e-9,
        "{:?}",
        g.vertex(merge)
    );
    let text = serde_json::to_string(&g.to_geojson()).unwrap();
    let back = LaneGraph::from_geojson_str(&text, "mem", &AttachOptions::default()).unwrap();
    assert_eq!((back.forks().count(), back.merges().count()), (1, 1));
    // Boundaries too far away stay loose; a graph with its topology is left as it is.
    let far = loose
        .attached(&AttachLooseConfig {
            tolerance_m: 0.5,
            ..AttachLooseConfig::default()
        })
        .unwrap();
    assert_eq!((far.forks().count(), far.merges().count()), (0, 0));
    let clean = LaneGraph::from_boundaries(&fork_and_merge(), &AttachOptions::default()).unwrap();
    assert_eq!(
        clean.attached(&AttachLooseConfig::default()).unwrap(),
        clean
    );
}

#[test]
fn merges_left_off_their_target_land_on_it() {
    // A decoded merge (the decoder accepts ends within 1 m) and one moved off by the ridge.
    let mut bs = fork_and_merge();
    for b in &mut bs {
        b.parent = None;
    }
    let mut p = bs[3].polyline.points().to_vec();
    let k = p.len() - 1;
    p[k].y -= 0.8;
    bs[3].polyline = dagmap_geom::Polyline::new(p).unwrap();
    let off = LaneGraph::from_boundaries(&bs, &AttachOptions { tolerance_m: 1.0 }).unwrap();
    let text = serde_json::to_string(&off.to_geojson()).unwrap();
    assert!(
        LaneGraph::from_geojson_str(&text, "mem", &AttachOptions::default()).is_err(),
        "0.8 m off its target: the reader refuses it"
    );
    let landed = off.with_merges_on_target().unwrap();
    assert_eq!(landed.num_vertices(), off.num_vertices() + 1);
    let merge = landed.merges().next().unwrap();
    assert!(landed.vertex(merge).position.y.abs() < 1e-9);
    let text = serde_json::to_string(&landed.to_geojson()).unwrap();
    let back = LaneGraph::from_geojson_str(&text, "mem", &AttachOptions::default()).unwrap();
    assert_eq!(back.merges().count(), 1);
    // Landed graphs stay as they are.
    assert_eq!(landed.with_merges_on_target().unwrap(), landed);
}

/// A branch leaving `y = 0` tangentially at `x0` on a 200 m circle (offset `(x - x0)^2 / 400`),
/// sampled every 2 m over `xs`; `sign` -1 for right of the line.
fn departing(x0: f64, xs: std::ops::Range<i32>, sign: f64) -> Vec<(f64, f64)> {
    xs.step_by(2)
        .map(|x| {
            let x = f64::from(x);
            (x, sign * (x - x0).powi(2) / 400.0)
        })
        .collect()
}

#[test]
fn loose_ends_are_extended_to_where_they_meet_their_parent() {
    // The carriageway's edge y = 0; an exit leaving it at x = 60 m, decoded only from x = 90 m
    // (already 2.25 m off: beyond the nearest-point tolerance); an entry meeting it at
    // x = 240 m, decoded only up to x = 210 m; a parallel line 3 m off that never meets it.
    let edge = LaneBoundary::new(0, line(&[(0.0, 0.0), (150.0, 0.0), (300.0, 0.0)]));
    let exit = LaneBoundary::new(1, line(&departing(60.0, 90..160, -1.0)));
    let entry_xy: Vec<(f64, f64)> = departing(240.0, 170..212, -1.0);
    let entry = LaneBoundary::new(2, line(&entry_xy));
    let parallel = LaneBoundary::new(3, line(&[(100.0, 3.0), (200.0, 3.0)]));
    let loose =
        LaneGraph::from_boundaries(&[edge, exit, entry, parallel], &AttachOptions::default())
            .unwrap();
    let g = loose.attached(&AttachLooseConfig::default()).unwrap();
    assert_eq!((g.forks().count(), g.merges().count()), (1, 1));
    // Geometry alone placed both; the loose boundaries' own vertices were given.
    for v in g.forks().chain(g.merges()) {
        assert_eq!(g.vertex(v).origin, EventOrigin::Geometry);
    }
    assert!(
        loose
            .vertices()
            .iter()
            .all(|v| v.origin == EventOrigin::Given)
    );
    let fork = g.vertex(g.forks().next().unwrap()).position;
    assert!(
        (fork - Point2::new(60.0, 0.0)).norm() < 1.0,
        "fork at {fork:?}, true one at (60, 0)"
    );
    let merge = g.merges().next().unwrap();
    assert_eq!(g.boundary_of(merge).id, BoundaryId(2));
    let at = g.vertex(merge).position;
    assert!(
        (at - Point2::new(240.0, 0.0)).norm() < 1.0,
        "merge at {at:?}, true one at (240, 0)"
    );
    let parallel = g.boundary_metas().iter().find(|m| m.id == BoundaryId(3));
    assert_eq!(
        parallel.map(|m| (m.parent, m.merges_into)),
        Some((None, None))
    );
    // Without the extension both ends are too far for the nearest-point rule.
    let plain = loose
        .attached(&AttachLooseConfig {
            extend_m: 0.0,
            ..AttachLooseConfig::default()
        })
        .unwrap();
    assert_eq!((plain.forks().count(), plain.merges().count()), (0, 0));
}

#[test]
fn a_loose_end_beside_a_line_that_left_at_an_angle_meets_it_where_it_left() {
    // As on the real maps' exits: a trace follows y = 0 to x = 100 m and then takes the exit,
    // which leaves at 0.1 rad; the line's own continuation is traced again only from x = 124
    // m, 2.4 m off (beyond the nearest-point tolerance), and it must fork from the trace
    // where the trace left the line. The tangential model (sqrt of the offset linear in the
    // arc) puts the meeting point 30 m or more too far back, or past `extend_m`; the offset
    // grows linearly, and the line fitted to it meets the trace where it left.
    let exit_xy: Vec<(f64, f64)> = (0..=100)
        .step_by(2)
        .map(|x| (f64::from(x), 0.0))
        .chain((1..=40).map(|k| {
            let t = 2.0 * f64::from(k);
            (100.0 + t * 0.1f64.cos(), -t * 0.1f64.sin())
        }))
        .collect();
    let went_on: Vec<(f64, f64)> = (124..=300)
        .step_by(2)
        .map(|x| (f64::from(x), 0.0))
        .collect();
    let loose = LaneGraph::from_boundaries(
        &[
            LaneBoundary::new(0, line(&exit_xy)),
            LaneBoundary::new(1, line(&went_on)),
        ],
        &AttachOptions::default(),
    )
    .unwrap();
    let g = loose.attached(&AttachLooseConfig::default()).unwrap();
    let fork = g.forks().next().map(|v| g.vertex(v).position);
    assert!(
        fork.is_some_and(|p| (p - Point2::new(100.0, 0.0)).norm() < 3.0),
        "fork at {fork:?}, where the trace left the line: (100, 0)"
    );
    let metas = g.boundary_metas();
    assert_eq!(
        metas
            .iter()
            .find(|m| m.id == BoundaryId(1))
            .map(|m| m.parent),
        Some(Some(BoundaryId(0)))
    );
    // The tangential model alone puts it tens of metres too far back (or leaves it loose).
    let tangential = loose
        .attached(&AttachLooseConfig {
            angled_fit: false,
            ..AttachLooseConfig::default()
        })
        .unwrap();
    let far_back = tangential
        .forks()
        .next()
        .map(|v| tangential.vertex(v).position);
    assert!(
        far_back.is_none_or(|p| p.x < 80.0),
        "tangential fork at {far_back:?}"
    );
}

/// Data-driven: attach the exit and the entry of
/// `loose_ends_are_extended_to_where_they_meet_their_parent` (the geometric extension off)
/// with `events`, and check where the fork and the merge land (`None`: no such event).
fn check_anchored(events: &[EventPoint], fork: Option<(f64, f64)>, merge: Option<(f64, f64)>) {
    let edge = LaneBoundary::new(0, line(&[(0.0, 0.0), (150.0, 0.0), (300.0, 0.0)]));
    let exit = LaneBoundary::new(1, line(&departing(60.0, 90..160, -1.0)));
    let entry = LaneBoundary::new(2, line(&departing(240.0, 170..212, -1.0)));
    let loose = LaneGraph::from_boundaries(&[edge, exit, entry], &AttachOptions::default())
        .expect("valid graph");
    let cfg = AttachLooseConfig {
        extend_m: 0.0,
        ..AttachLooseConfig::default()
    };
    let g = loose.attached_at_events(&cfg, events).expect("attached");
    let at = |ids: Vec<VertexId>| ids.first().map(|&v| g.vertex(v).position);
    for (got, expect, what) in [
        (at(g.forks().collect()), fork, "fork"),
        (at(g.merges().collect()), merge, "merge"),
    ] {
        match (got, expect) {
            (Some(p), Some((x, y))) => {
                assert!(
                    (p - Point2::new(x, y)).norm() < 0.05,
                    "{what} at {p:?}, expected ({x}, {y})"
                )
            }
            (None, None) => {}
            _ => panic!("{what}: got {got:?}, expected {expect:?}"),
        }
    }
    // The geometric extension is off: every event here was placed at an event point, and the
    // GeoJSON says so.
    for v in g.forks().chain(g.merges()) {
        assert_eq!(g.vertex(v).origin, EventOrigin::EventMap);
    }
    let text = serde_json::to_string(&g.to_geojson()).unwrap();
    assert_eq!(
        text.matches("\"origin\":\"event_map\"").count(),
        g.forks().count() + g.merges().count()
    );
    // Whatever was anchored still reads back from GeoJSON (merges end on their target).
    let back = LaneGraph::from_geojson_str(&text, "mem", &AttachOptions::default()).unwrap();
    assert_eq!(back.forks().count(), g.forks().count());
    assert_eq!(back.merges().count(), g.merges().count());
    // The origins read back too (the boundaries' `fork_origin` and `merge_origin`).
    for v in back.forks().chain(back.merges()) {
        assert_eq!(back.vertex(v).origin, EventOrigin::EventMap);
    }
}

fn event(kind: EventKind, x: f64, y: f64) -> EventPoint {
    EventPoint {
        kind,
        position_in_world: Point2::new(x, y),
        probability: 0.9,
    }
}

#[test]
fn event_points_anchor_forks_and_merges() {
    use EventKind::{Fork, Merge};
    // Without points, neither end is near enough for the nearest-point rule.
    check_anchored(&[], None, None);
    // A fork point upstream of the exit's first vertex, a merge point downstream of the
    // entry's last: the events land on the edge at the points' feet.
    check_anchored(
        &[event(Fork, 61.0, 0.5), event(Merge, 239.0, -0.3)],
        Some((61.0, 0.0)),
        Some((239.0, 0.0)),
    );
    // Each kind anchors only its own end.
    check_anchored(&[event(Merge, 61.0, 0.5)], None, None);
    check_anchored(&[event(Fork, 239.0, -0.3)], None, None);
    // Too far from the loose end (reach 40 m), too far off the edge (snap 2 m), or on the
    // wrong side of the end (downstream of a start): no anchor.
    check_anchored(&[event(Fork, 40.0, 0.0)], None, None);
    check_anchored(&[event(Fork, 70.0, 2.5)], None, None);
    check_anchored(&[event(Fork, 110.0, 0.0)], None, None);
    // Of two points, the more probable anchors.
    let weak = EventPoint {
        probability: 0.6,
        ..event(Fork, 75.0, 0.0)
    };
    check_anchored(&[weak, event(Fork, 62.0, 0.0)], Some((62.0, 0.0)), None);
}

/// Vertices at `pts` on `boundary`, joined in order, all Normal but the last (`last`).
fn chain(b: &mut GraphBuilder, pts: &[(f64, f64)], boundary: usize, last: VertexState) {
    let ids: Vec<VertexId> = pts
        .iter()
        .enumerate()
        .map(|(k, &(x, y))| {
            let state = if k + 1 == pts.len() {
                last
            } else {
                VertexState::Normal
            };
            b.add_vertex(Vertex::new(Point2::new(x, y), 0.0, state), boundary)
        })
        .collect();
    for w in ids.windows(2) {
        b.add_edge(w[0], w[1]);
    }
}

/// The entry of `check_anchored`, its trace ended by the state header (a Terminate vertex at
/// x = 210 m, 2.25 m off the edge, 30 m before the merge at x = 240 m): the attachment carries
/// it on to its target like a loose end, and the merge moves to the vertex on the target.
#[test]
fn a_trace_the_state_header_ended_early_merges_at_its_target() {
    let mut b = GraphBuilder::new();
    let meta = |id| BoundaryMeta {
        id: BoundaryId(id),
        marking: Marking::Unknown,
        parent: None,
        merges_into: None,
    };
    let edge = b.add_boundary(meta(0));
    let entry = b.add_boundary(meta(1));
    chain(
        &mut b,
        &[(0.0, 0.0), (150.0, 0.0), (300.0, 0.0)],
        edge,
        VertexState::Normal,
    );
    chain(
        &mut b,
        &departing(240.0, 170..212, -1.0),
        entry,
        VertexState::Terminate,
    );
    let ended = b.build().unwrap();
    for (events, x) in [
        // Anchored at the merge peak.
        (vec![event(EventKind::Merge, 239.0, -0.3)], 239.0),
        // No peak: the end's fitted departure meets the edge at 240 m.
        (vec![], 240.0),
    ] {
        let g = ended
            .attached_at_events(&AttachLooseConfig::default(), &events)
            .unwrap();
        let merges: Vec<Point2> = g.merges().map(|v| g.vertex(v).position).collect();
        assert_eq!(merges.len(), 1, "one merge, the old Terminate is Normal");
        assert!(
            (merges[0] - Point2::new(x, 0.0)).norm() < 0.5,
            "merge at {:?}, expected ({x}, 0)",
            merges[0]
        );
        let entry = &g.boundary_metas()[1];
        assert_eq!(entry.merges_into, Some(BoundaryId(0)));
    }
}

/// A branch whose first vertex (a skeleton end point) sits off its line: its first segment
/// turns 66 degrees from its parent, more than `max_angle_rad`, but its chord over 4 m does
/// not (`synth-dev` `area0001_0`, session 22: such a start was never attached).
#[test]
fn a_loose_start_with_a_kinked_first_vertex_still_forks() {
    let edge = LaneBoundary::new(0, line(&[(0.0, 0.0), (150.0, 0.0), (300.0, 0.0)]));
    let mut xy = vec![(89.5, -3.4)];
    xy.extend(departing(60.0, 90..160, -1.0));
    let exit = LaneBoundary::new(1, line(&xy));
    let loose = LaneGraph::from_boundaries(&[edge, exit], &AttachOptions::default()).unwrap();
    let forks = |cfg: &AttachLooseConfig| {
        let g = loose.attached(cfg).unwrap();
        g.forks().map(|v| g.vertex(v).position).collect::<Vec<_>>()
    };
    let got = forks(&AttachLooseConfig::default());
    assert_eq!(got.len(), 1);
    assert!(
        (got[0].x - 60.0).abs() < 5.0 && got[0].y.abs() < 1e-6,
        "{got:?}"
    );
    let first_segment = AttachLooseConfig {
        heading_chord_m: 0.0,
        ..AttachLooseConfig::default()
    };
    assert!(forks(&first_segment).is_empty());
}

/// A merge the decoder made where the entry's trace ran onto the edge 20 m before the true
/// merge (x = 220 m, 1 m off): a merge point on that edge downstream moves it there; a merge
/// point on another boundary does not.
#[test]
fn a_decoder_merge_moves_to_a_merge_point_downstream_on_its_target() {
    let meta = |id, merges_into| BoundaryMeta {
        id: BoundaryId(id),
        marking: Marking::Unknown,
        parent: None,
        merges_into,
    };
    let mut b = GraphBuilder::new();
    let edge = b.add_boundary(meta(0, None));
    let other = b.add_boundary(meta(2, None));
    let entry = b.add_boundary(meta(1, Some(BoundaryId(0))));
    chain(
        &mut b,
        &[(0.0, 0.0), (150.0, 0.0), (300.0, 0.0)],
        edge,
        VertexState::Normal,
    );
    chain(
        &mut b,
        &[(0.0, 3.5), (300.0, 3.5)],
        other,
        VertexState::Normal,
    );
    chain(
        &mut b,
        &departing(240.0, 170..222, -1.0),
        entry,
        VertexState::Terminate,
    );
    let merged = b.build().unwrap();
    let merge_at = |events: &[EventPoint]| {
        let g = merged
            .attached_at_events(&AttachLooseConfig::default(), events)
            .unwrap();
        let m: Vec<Point2> = g.merges().map(|v| g.vertex(v).position).collect();
        assert_eq!(m.len(), 1, "{m:?}");
        assert_eq!(g.boundary_metas()[2].merges_into, Some(BoundaryId(0)));
        m[0]
    };
    let moved = merge_at(&[event(EventKind::Merge, 239.0, -0.3)]);
    assert!((moved - Point2::new(239.0, 0.0)).norm() < 0.05, "{moved:?}");
    let kept = merge_at(&[event(EventKind::Merge, 239.0, 3.4)]);
    assert!((kept.x - 220.0).abs() < 1e-9, "{kept:?}");
}

#[test]
fn an_anchored_branch_leaves_its_parent_tangentially() {
    let edge = LaneBoundary::new(0, line(&[(0.0, 0.0), (150.0, 0.0), (300.0, 0.0)]));
    let exit = LaneBoundary::new(1, line(&departing(60.0, 90..160, -1.0)));
    let loose = LaneGraph::from_boundaries(&[edge, exit], &AttachOptions::default()).unwrap();
    let g = loose
        .attached_at_events(
            &AttachLooseConfig::default(),
            &[event(EventKind::Fork, 60.0, 0.2)],
        )
        .unwrap();
    let exit = g
        .to_boundaries()
        .into_iter()
        .find(|b| b.id == BoundaryId(1))
        .unwrap();
    // From the fork at (60, 0) to the first decoded vertex at (90, -2.25), every 2 m or so,
    // within 10 cm of the true curve y = -(x - 60)^2 / 400.
    let pts = exit.polyline.points();
    assert!(
        (pts[0] - Point2::new(60.0, 0.0)).norm() < 1e-6,
        "{:?}",
        pts[0]
    );
    let lead: Vec<_> = pts.iter().take_while(|p| p.x < 89.9).collect();
    assert!(
        lead.len() >= 14,
        "{} vertices before the decoded ones",
        lead.len()
    );
    for p in lead {
        let truth = -(p.x - 60.0).powi(2) / 400.0;
        assert!((p.y - truth).abs() < 0.1, "{p:?} vs y = {truth}");
    }
}

#[test]
fn stitching_joins_a_head_that_starts_beside_the_tail() {
    // One line decoded as two traces: 0..100 m, and a recovery trace starting 20 m back
    // beside it (0.4 m off) and running on to 200 m; its first vertex 1.3 m off its line (a
    // skeleton end point).
    let first = LaneBoundary::new(0, line(&[(0.0, 0.0), (50.0, 0.0), (100.0, 0.0)]));
    let mut xy = vec![(80.0, 1.3)];
    xy.extend((0..12).map(|k| (84.0 + 10.0 * f64::from(k), 0.4)));
    let second = LaneBoundary::new(1, line(&xy));
    let g = LaneGraph::from_boundaries(&[first, second], &AttachOptions::default()).unwrap();
    let s = g.stitched(&StitchConfig::default()).unwrap();
    assert_eq!(s.boundary_metas().len(), 1, "one boundary");
    let b = s.to_boundaries().remove(0);
    let xs: Vec<f64> = b.polyline.points().iter().map(|p| p.x).collect();
    assert!(
        xs.windows(2).all(|w| w[1] > w[0]),
        "runs forward without doubling back: {xs:?}"
    );
    assert_eq!(xs.last(), Some(&194.0));
    // With no overlap allowed the two stay apart.
    let apart = g
        .stitched(&StitchConfig {
            max_overlap_m: 0.0,
            ..StitchConfig::default()
        })
        .unwrap();
    assert_eq!(apart.boundary_metas().len(), 2);
}

#[test]
fn through_lines_are_on_by_default_null_turns_them_off_and_bad_settings_are_refused() {
    let on = ExtractConfig::default();
    assert_eq!(on.through, Some(ThroughConfig::default()));
    let off: ExtractConfig = serde_json::from_str(r#"{"through": null}"#).unwrap();
    assert_eq!(off.through, None);
    assert!(off.validate().is_ok());
    let bad: ExtractConfig = serde_json::from_str(r#"{"through": {"probe_m": 0.0}}"#).unwrap();
    let err = bad.validate().unwrap_err().to_string();
    assert!(err.contains("through.probe_m"), "{err}");
}

/// A 60 m x 6 m raster at 5 cm/px: asphalt at 20, a 12 cm stripe at y = 0.12 m painted at 200
/// along x = 0-20 m and 40-60 m (a gap between), nothing beyond y = 2.5 m.
fn painted_raster() -> dagmap_geom::Raster<u8> {
    painted_raster_with_gap(20.0..40.0)
}

/// [`painted_raster`] with the stripe's gap along `gap` (metres of x).
fn painted_raster_with_gap(gap: std::ops::Range<f64>) -> dagmap_geom::Raster<u8> {
    let grid =
        dagmap_geom::BevGrid::oriented(Point2::new(30.0, 0.0), 0.0, 60.0, 6.0, 0.05).unwrap();
    let mut img = dagmap_geom::Raster::<u8>::new(grid, 0).unwrap();
    for row in 0..img.height() {
        for col in 0..img.width() {
            let p = grid.world_from_pixel_centre(col, row);
            let v = if p.y.abs() > 2.5 {
                0
            } else if (p.y - 0.12).abs() <= 0.06 && !gap.contains(&p.x) {
                200
            } else {
                20
            };
            *img.get_mut(col, row).unwrap() = v;
        }
    }
    img
}

/// A line along y = 0 with a vertex every 2 m, x = 1 to 57 m, across [`painted_raster`].
fn line_every_2_m() -> LaneGraph {
    let xs: Vec<(f64, f64)> = (0..29).map(|k| (1.0 + 2.0 * f64::from(k), 0.0)).collect();
    LaneGraph::from_boundaries(
        &[LaneBoundary::new(0, line(&xs))],
        &AttachOptions::default(),
    )
    .unwrap()
}

/// Every vertex of `line_every_2_m` snapped by `cfg` onto `img` lies on the stripe (y = 0.12
/// m) outside `gap` and at y = `in_gap` inside it.
fn check_snapped(
    img: &dagmap_geom::Raster<u8>,
    cfg: &PaintSnapConfig,
    gap: std::ops::Range<f64>,
    in_gap: f64,
) {
    for v in line_every_2_m()
        .snapped_to_paint(img, cfg)
        .unwrap()
        .vertices()
    {
        let expect = if gap.contains(&v.position.x) {
            in_gap
        } else {
            0.12
        };
        assert!(
            (v.position.y - expect).abs() < 0.01,
            "vertex at x = {}: y = {}, expected {expect}",
            v.position.x,
            v.position.y
        );
    }
}

/// The paint step with one profile per vertex (`along_m` 0, sessions 22-29).
fn single_profile() -> PaintSnapConfig {
    PaintSnapConfig {
        along_m: 0.0,
        ..PaintSnapConfig::default()
    }
}

#[test]
fn vertices_in_a_dash_gap_take_the_move_of_the_painted_vertices_around_them() {
    // A 4 m gap (x = 20-24 m): its vertices at 21 and 23 m lie within `gap_fill_m` (6 m) of
    // snapped vertices on both sides, so they move as those did. With the fill off they stay.
    // One profile per vertex, so that the gap's vertices see no paint of their own (averaged
    // along the line they would see the dashes' ends, 1 m away).
    let single = single_profile();
    let img = painted_raster_with_gap(20.0..24.0);
    check_snapped(&img, &single, 20.0..24.0, 0.12);
    let no_fill = PaintSnapConfig {
        gap_fill_m: 0.0,
        ..single
    };
    check_snapped(&img, &no_fill, 20.0..24.0, 0.0);
    // Averaged along the line (the default), they find the paint at the dashes' ends.
    check_snapped(&img, &PaintSnapConfig::default(), 20.0..24.0, 0.12);
}

/// A worn stripe: asphalt at 30 with per-pixel noise of +-12, the stripe (y = 0.12 m, 12 cm
/// wide) 14 brighter. A deterministic generator, so the test is too.
fn worn_noisy_raster() -> dagmap_geom::Raster<u8> {
    let grid =
        dagmap_geom::BevGrid::oriented(Point2::new(30.0, 0.0), 0.0, 60.0, 6.0, 0.05).unwrap();
    let mut img = dagmap_geom::Raster::<u8>::new(grid, 0).unwrap();
    let mut state = 0x2545_f491_u32;
    for row in 0..img.height() {
        for col in 0..img.width() {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            let noise = (state % 25) as i32 - 12;
            let p = grid.world_from_pixel_centre(col, row);
            let paint = if (p.y - 0.12).abs() <= 0.06 { 14 } else { 0 };
            *img.get_mut(col, row).unwrap() = (30 + paint + noise) as u8;
        }
    }
    img
}

/// The largest distance of a vertex of `g` from y = 0.12 m (the stripe's middle).
fn worst_off_stripe(g: &LaneGraph) -> f64 {
    g.vertices()
        .iter()
        .map(|v| (v.position.y - 0.12).abs())
        .fold(0.0, f64::max)
}

#[test]
fn worn_paint_is_found_in_the_mean_of_profiles_along_the_line() {
    let img = worn_noisy_raster();
    // Averaged over +-1 m along the line (the default), the stripe stands out of the noise
    // and every vertex lands on its middle.
    let averaged = line_every_2_m()
        .snapped_to_paint(&img, &PaintSnapConfig::default())
        .unwrap();
    let worst = worst_off_stripe(&averaged);
    assert!(worst < 0.02, "{worst}");
    // One profile per vertex (sessions 22-29): the noise pulls some vertices off the stripe.
    let one = line_every_2_m()
        .snapped_to_paint(&img, &single_profile())
        .unwrap();
    let worst = worst_off_stripe(&one);
    assert!(worst > 0.03, "{worst}");
}

#[test]
fn a_second_pass_finishes_a_move_the_window_cut_short() {
    // The stripe (y = 0.06-0.18 m) seen from a line at y = -0.14 m lies 0.20-0.32 m from it,
    // mostly outside the 0.25 m window, so one pass stops short of its middle; a second one,
    // its window centred nearer, reaches it.
    let img = painted_raster_with_gap(100.0..100.0);
    let xs: Vec<(f64, f64)> = (0..29).map(|k| (1.0 + 2.0 * f64::from(k), -0.14)).collect();
    let off = LaneGraph::from_boundaries(
        &[LaneBoundary::new(0, line(&xs))],
        &AttachOptions::default(),
    )
    .unwrap();
    let one = PaintSnapConfig {
        passes: 1,
        ..PaintSnapConfig::default()
    };
    let once = off.snapped_to_paint(&img, &one).unwrap();
    let worst = worst_off_stripe(&once);
    assert!(worst > 0.02, "{worst}");
    let twice = PaintSnapConfig {
        passes: 2,
        ..PaintSnapConfig::default()
    };
    let done = off.snapped_to_paint(&img, &twice).unwrap();
    let worst = worst_off_stripe(&done);
    assert!(worst < 0.01, "{worst}");
    let bad = PaintSnapConfig {
        passes: 0,
        ..PaintSnapConfig::default()
    };
    assert!(off.snapped_to_paint(&img, &bad).is_err());
}

#[test]
fn vertices_move_onto_the_painted_stripe_and_stay_in_its_gaps() {
    let img = painted_raster();
    // The 20 m gap is wider than `gap_fill_m` allows: its vertices stay, but for the two
    // 1 m from the stripe's ends (x = 21 and 39 m), whose mean profile along the line (+-1 m)
    // reaches the paint: they move towards it, not past it.
    let snapped = line_every_2_m()
        .snapped_to_paint(&img, &PaintSnapConfig::default())
        .unwrap();
    for v in snapped.vertices() {
        let (x, y) = (v.position.x, v.position.y);
        if (x - 21.0).abs() < 0.5 || (x - 39.0).abs() < 0.5 {
            assert!((0.0..0.13).contains(&y), "vertex at x = {x}: y = {y}");
        } else {
            let expect = if (20.0..40.0).contains(&x) { 0.0 } else { 0.12 };
            assert!((y - expect).abs() < 0.01, "vertex at x = {x}: y = {y}");
        }
    }
    check_snapped(&img, &single_profile(), 20.0..40.0, 0.0);
    // A line off the paint by more than the search window, and a line with no returns
    // around it, stay where they are.
    for y in [0.6, 3.0] {
        let far = LaneGraph::from_boundaries(
            &[LaneBoundary::new(0, line(&[(5.0, y), (15.0, y)]))],
            &AttachOptions::default(),
        )
        .unwrap();
        let same = far
            .snapped_to_paint(&img, &PaintSnapConfig::default())
            .unwrap();
        assert_eq!(same.vertices(), far.vertices());
    }
    let bad = PaintSnapConfig {
        step_m: 0.0,
        ..PaintSnapConfig::default()
    };
    assert!(line_every_2_m().snapped_to_paint(&img, &bad).is_err());
}

#[test]
fn short_hops_go_and_long_links_stay() {
    // Two lines 500 m long, 3.5 m apart. A 31 m trace that leaves the first and comes back
    // (a bubble), a 36 m trace from the first onto the second (a hop across the lane), a
    // 360 m auxiliary line that leaves the first and comes back (kept), a spur off the bubble.
    let main = LaneBoundary::new(0, line(&[(0.0, 0.0), (500.0, 0.0)]));
    let second = LaneBoundary::new(5, line(&[(0.0, 3.5), (500.0, 3.5)]));
    let mut bubble = LaneBoundary::new(1, line(&[(50.0, 0.0), (65.0, -2.0), (80.0, 0.0)]));
    bubble.parent = Some(BoundaryId(0));
    bubble.merges_into = Some(BoundaryId(0));
    let mut aux = LaneBoundary::new(
        2,
        line(&[(100.0, 0.0), (130.0, -3.5), (420.0, -3.5), (450.0, 0.0)]),
    );
    aux.parent = Some(BoundaryId(0));
    aux.merges_into = Some(BoundaryId(0));
    let mut spur = LaneBoundary::new(3, line(&[(65.0, -2.0), (90.0, -6.0)]));
    spur.parent = Some(BoundaryId(1));
    let mut hop = LaneBoundary::new(4, line(&[(200.0, 0.0), (215.0, 1.75), (230.0, 3.5)]));
    hop.parent = Some(BoundaryId(0));
    hop.merges_into = Some(BoundaryId(5));
    let g = LaneGraph::from_boundaries(
        &[main, bubble, aux, spur, hop, second],
        &AttachOptions::default(),
    )
    .expect("graph");
    assert_eq!((g.forks().count(), g.merges().count()), (4, 3));
    let out = g.without_hops(60.0).expect("valid");
    let kept = out.to_boundaries();
    let ids: Vec<u32> = kept.iter().map(|b| b.id.0).collect();
    assert_eq!(ids, vec![0, 2, 3, 5]);
    // The long line keeps its fork and merge; the spur is loose now.
    assert_eq!((out.forks().count(), out.merges().count()), (1, 1));
    assert!(kept[2].parent.is_none());
    // Below every hop's length, nothing changes.
    assert_eq!(g.without_hops(10.0).expect("valid"), g);
}
