//! Property tests of the DAG invariants and conversions.

use dagmap_geom::{Point2, Polyline};
use dagmap_graph::*;
use proptest::prelude::*;

/// Random parallel boundaries with random forks (exits leave the lowest boundary downwards at
/// distinct 30 m slots, so branches never overlap) and random merges (a ramp starting in the
/// middle of the lane above its target ends on it). Geometry stays clear of other boundaries,
/// so the decoder's guards never fire.
fn random_boundaries() -> impl Strategy<Value = Vec<LaneBoundary>> {
    (
        1usize..5,
        prop::collection::btree_set(0usize..6, 0..5),
        prop::collection::btree_set((0usize..8, 0usize..6), 0..3),
    )
        .prop_map(|(lanes, forks, merges)| {
            let mut bs: Vec<LaneBoundary> = (0..lanes)
                .map(|k| {
                    let y = k as f64 * 3.5;
                    LaneBoundary::new(
                        k as u32,
                        Polyline::from_xy(&[(0.0, y), (100.0, y), (200.0, y)]).expect("line"),
                    )
                })
                .collect();
            for slot in forks {
                let p = &bs[0];
                let start = p.polyline.point_at(10.0 + 30.0 * slot as f64);
                let end = start + dagmap_geom::Vector2::new(30.0, -8.0);
                let mut b = LaneBoundary::new(
                    bs.len() as u32,
                    Polyline::new(vec![start, end]).expect("branch"),
                );
                b.parent = Some(p.id);
                bs.push(b);
            }
            let merges: std::collections::BTreeSet<(usize, usize)> =
                merges.into_iter().map(|(t, s)| (t % lanes, s)).collect();
            for (target, slot) in merges {
                let t = &bs[target];
                let end = t.polyline.point_at(25.0 + 30.0 * slot as f64);
                let start = end + dagmap_geom::Vector2::new(-30.0, 1.75);
                let mut b = LaneBoundary::new(
                    bs.len() as u32,
                    Polyline::new(vec![start, end]).expect("ramp"),
                );
                b.merges_into = Some(t.id);
                bs.push(b);
            }
            bs
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn built_graphs_satisfy_the_invariants(bs in random_boundaries()) {
        let g = LaneGraph::from_boundaries(&bs, &AttachOptions::default()).expect("valid by construction");
        prop_assert!(g.validate().is_ok());
        for v in 0..g.num_vertices() {
            let k = g.children(v).len();
            match g.vertex(v).state {
                VertexState::Fork => prop_assert_eq!(k, 2),
                VertexState::Terminate => prop_assert_eq!(k, 0),
                VertexState::Normal => prop_assert!(k <= 1),
            }
        }
        let forked = bs.iter().filter(|b| b.parent.is_some()).count();
        prop_assert_eq!(g.forks().count(), forked);
        prop_assert_eq!(g.merges().count(), bs.iter().filter(|b| b.merges_into.is_some()).count());
        prop_assert_eq!(g.roots().count(), bs.len() - forked);
        // Conversions round trip.
        let again = LaneGraph::from_boundaries(&g.to_boundaries(), &AttachOptions::default()).expect("round trip");
        prop_assert_eq!(&again, &g);
        let json: LaneGraph = serde_json::from_str(&serde_json::to_string(&g).expect("ser")).expect("de");
        prop_assert_eq!(&json, &g);
        let text = serde_json::to_string(&g.to_geojson()).expect("geojson");
        let back = LaneGraph::from_geojson_str(&text, "prop", &AttachOptions::default()).expect("parse");
        prop_assert_eq!(back.to_boundaries(), g.to_boundaries());
    }

    #[test]
    fn attached_loose_ends_read_back_from_geojson(bs in random_boundaries(), off in 0.0..1.5f64) {
        // What recovery decodes: no topology links, and the ramps' ends short of their target.
        let loose: Vec<LaneBoundary> = bs
            .iter()
            .map(|b| {
                let mut b = b.clone();
                if b.merges_into.is_some() {
                    let mut p = b.polyline.points().to_vec();
                    let k = p.len() - 1;
                    p[k].y += off;
                    b.polyline = Polyline::new(p).expect("ramp");
                }
                b.parent = None;
                b.merges_into = None;
                b
            })
            .collect();
        let g = LaneGraph::from_boundaries(&loose, &AttachOptions::default()).expect("loose graph");
        let a = g.attached(&AttachLooseConfig::default()).expect("a valid graph");
        let text = serde_json::to_string(&a.to_geojson()).expect("geojson");
        let back = LaneGraph::from_geojson_str(&text, "prop", &AttachOptions::default());
        prop_assert!(back.is_ok(), "{:?}", back.err());
        let back = back.expect("checked");
        prop_assert_eq!(back.merges().count(), a.merges().count());
        prop_assert_eq!(back.forks().count(), a.forks().count());
    }

    #[test]
    fn cutting_retraced_stretches_keeps_a_valid_graph_no_longer_than_before(bs in random_boundaries()) {
        let g = LaneGraph::from_boundaries(&bs, &AttachOptions::default()).expect("valid by construction");
        let cut = g.without_duplicate_runs(&DuplicateConfig::default()).expect("a valid graph");
        let length = |g: &LaneGraph| -> f64 { g.to_boundaries().iter().map(|b| b.polyline.length()).sum() };
        prop_assert!(length(&cut) <= length(&g) + 1e-9);
        prop_assert!(cut.num_vertices() <= g.num_vertices());
        // Forks stay (they and the vertex after them are never cut).
        prop_assert_eq!(cut.forks().count(), g.forks().count());
    }

    #[test]
    fn decoding_with_the_follower_reproduces_the_topology(bs in random_boundaries(), step in 0.5..5.0f64) {
        let g = LaneGraph::from_boundaries(&bs, &AttachOptions::default()).expect("valid");
        let grid = dagmap_geom::BevGrid::covering(Point2::new(-45.0, -50.0), Point2::new(240.0, 60.0), 0.05, 0.0).expect("grid");
        let mut f = GroundTruthPredictor::new(&g, step);
        let init = f.initial_vertices();
        let d = decode(&mut f, &grid, &init, &DecoderConfig::default()).expect("decode");
        prop_assert_eq!(d.graph.to_boundaries().len(), g.to_boundaries().len());
        prop_assert_eq!(d.graph.forks().count(), g.forks().count());
        prop_assert_eq!(d.graph.merges().count(), g.merges().count());
    }

    #[test]
    fn arbitrary_edge_lists_never_panic(
        states in prop::collection::vec(0u8..3, 1..12),
        edges in prop::collection::vec((0usize..14, 0usize..14), 0..16),
    ) {
        let mut b = GraphBuilder::new();
        let bi = b.add_boundary(BoundaryMeta { id: BoundaryId(0), marking: Marking::Unknown, parent: None, merges_into: None });
        for (i, s) in states.iter().enumerate() {
            let state = VertexState::ALL[*s as usize];
            b.add_vertex(Vertex::new(Point2::new(i as f64, 0.0), 0.0, state), bi);
        }
        for (p, c) in edges {
            b.add_edge(p, c);
        }
        if let Ok(g) = b.build() {
            prop_assert!(g.validate().is_ok());
            prop_assert!(g.roots().count() >= 1);
        }
    }
}
