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

/// A predictor that wanders: each step about `step_m` along a heading that drifts, a Fork or a
/// Terminate now and then, a branch leaving at an angle. Its traces run close to each other,
/// cross, stop beside each other's ends and fork off and back: what a poorly trained network
/// decodes on clutter (the decoder's guards may fire).
struct Wanderer {
    rng: u64,
    heading: f64,
    steps: usize,
    fork_p: f64,
    stop_p: f64,
    step_m: f64,
}

impl Wanderer {
    fn uniform(&mut self) -> f64 {
        // SplitMix64: deterministic per case.
        self.rng = self.rng.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / u64::MAX as f64
    }
}

impl VertexPredictor for Wanderer {
    type Error = String;
    fn begin(&mut self, start: &Vertex, why: TraceStart) -> Result<(), String> {
        self.steps = 0;
        self.heading = start.direction;
        if why == TraceStart::ForkBranch {
            let side = if self.uniform() < 0.5 { -1.0 } else { 1.0 };
            self.heading += side * (0.1 + 0.4 * self.uniform());
        }
        Ok(())
    }
    fn step(&mut self, parent: &Vertex) -> Result<Step, String> {
        self.steps += 1;
        if self.steps > 60 {
            return Ok(Step::End);
        }
        self.heading = (self.heading + 0.3 * (self.uniform() - 0.5)).clamp(-0.8, 0.8);
        let r = self.uniform();
        let state = if r < self.stop_p {
            VertexState::Terminate
        } else if r < self.stop_p + self.fork_p {
            VertexState::Fork
        } else {
            VertexState::Normal
        };
        let d = dagmap_geom::Vector2::new(self.heading.cos(), self.heading.sin()) * self.step_m;
        Ok(Step::Vertex(Prediction {
            direction: self.heading,
            position: parent.position + d,
            state,
            confidence: self.uniform() as f32,
        }))
    }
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

proptest! {
    // Each case decodes and runs the whole chain: fewer cases.
    #![proptest_config(ProptestConfig { cases: 200, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn the_clean_up_chain_keeps_any_decoded_graph_valid(
        seed in any::<u64>(),
        gaps in prop::collection::vec(0.2..4.0f64, 1..6),
        fork_p in 0.0..0.15f64,
        stop_p in 0.0..0.1f64,
        step_m in 0.5..3.0f64,
        events in prop::collection::vec((0.0..80.0f64, -10.0..20.0f64, any::<bool>(), 0.3..1.0f32), 0..6),
        band in 0.0..80.0f64,
        max_boundaries in 4usize..60,
        ridge in any::<bool>(),
    ) {
        // Starts in a column, some close enough for their traces to touch.
        let mut y = 0.0;
        let starts: Vec<Vertex> = gaps
            .iter()
            .map(|g| {
                y += g;
                Vertex::new(Point2::new(0.0, y), 0.0, VertexState::Normal)
            })
            .collect();
        let grid = dagmap_geom::BevGrid::covering(Point2::new(-1.0, -40.0), Point2::new(120.0, 60.0), 0.2, 0.0).expect("grid");
        let mut w = Wanderer { rng: seed, heading: 0.0, steps: 0, fork_p, stop_p, step_m };
        // Few boundaries allowed, so the limit is often hit with branches still queued.
        let cfg = DecoderConfig { max_boundaries, ..DecoderConfig::default() };
        let decoded = decode(&mut w, &grid, &starts, &cfg).expect("decode");
        let events: Vec<EventPoint> = events
            .into_iter()
            .map(|(x, y, fork, probability)| EventPoint {
                kind: if fork { EventKind::Fork } else { EventKind::Merge },
                position_in_world: Point2::new(x, y),
                probability,
            })
            .collect();
        // The chain of `extract_topology`'s clean-up, then the evidence rule over a raster
        // with returns everywhere but a 6 m band.
        let g = decoded.graph.without_duplicate_runs(&DuplicateConfig::default()).expect("dedupe");
        let g = g.stitched(&StitchConfig::default()).expect("stitch");
        let g = g.attached_at_events(&AttachLooseConfig::default(), &events).expect("attach");
        let g = g.with_through_lines(&ThroughConfig::default()).expect("through lines");
        // The end of the chain as `extract_topology` runs it: ridge snapping on a D with
        // ridges every 1.7 m across (or, without a ridge step, the merges landed).
        let field = dagmap_geom::Raster::from_vec(
            grid,
            (0..grid.height)
                .flat_map(|r| (0..grid.width).map(move |c| {
                    let y = grid.world_from_pixel_centre(c, r).y;
                    (10.0 * (y * std::f64::consts::TAU / 1.7).cos().max(0.0)) as f32
                }))
                .collect(),
        ).expect("field");
        let g = if ridge {
            g.snapped_to_ridge(&field, &RidgeConfig::default()).expect("ridge")
        } else {
            g.with_merges_on_target().expect("merges landed")
        };
        let img = dagmap_geom::Raster::from_vec(
            grid,
            (0..grid.height)
                .flat_map(|_| (0..grid.width).map(move |c| {
                    let x = grid.world_from_pixel_centre(c, 0).x;
                    if (band..band + 6.0).contains(&x) { 0u8 } else { 20 }
                }))
                .collect(),
        ).expect("raster");
        let cut = g.evidence_only(&Evidence::from_intensity(&img), &EvidenceConfig::default()).expect("evidence rule");
        for graph in [&g, &cut] {
            prop_assert!(graph.validate().is_ok());
            let text = serde_json::to_string(&graph.to_geojson()).expect("geojson");
            let back = LaneGraph::from_geojson_str(&text, "prop", &AttachOptions::default());
            prop_assert!(back.is_ok(), "{:?}", back.err());
        }
    }
}

/// A 210 m x 40 m raster at 5 cm around [`random_boundaries`]: asphalt at 30 with per-pixel
/// noise of +-`noise`, and a stripe 12 cm wide `offset_m` beside each parallel boundary
/// (y = 3.5 k + `offset_m`), 60 brighter. Forks and ramps have no paint of their own.
fn striped_raster(seed: u64, noise: u32, offset_m: f64) -> dagmap_geom::Raster<u8> {
    let grid = dagmap_geom::BevGrid::oriented(Point2::new(100.0, 2.0), 0.0, 210.0, 40.0, 0.05)
        .expect("grid");
    let mut img = dagmap_geom::Raster::<u8>::new(grid, 0).expect("raster");
    let mut state = seed | 1;
    for row in 0..img.height() {
        for col in 0..img.width() {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let n = (state % u64::from(2 * noise + 1)) as i32 - noise as i32;
            let p = grid.world_from_pixel_centre(col, row);
            let k = ((p.y - offset_m) / 3.5).round();
            let paint = (0.0..5.0).contains(&k) && (p.y - offset_m - 3.5 * k).abs() <= 0.06;
            *img.get_mut(col, row).expect("in the grid") =
                (30 + if paint { 60 } else { 0 } + n) as u8;
        }
    }
    img
}

proptest! {
    // Each case fills a 4200 x 800 px raster: few cases.
    #![proptest_config(ProptestConfig { cases: 16, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn the_paint_step_keeps_the_graph_and_bounds_each_move(
        bs in random_boundaries(),
        seed in any::<u64>(),
        noise in 0u32..25,
        offset in -0.3..0.3f64,
        passes in 1u32..4,
        along_m in prop::sample::select(vec![0.0, 1.0, 2.0]),
    ) {
        let g = LaneGraph::from_boundaries(&bs, &AttachOptions::default()).expect("valid by construction");
        let img = striped_raster(seed, noise, offset);
        let cfg = PaintSnapConfig { passes, along_m, ..PaintSnapConfig::default() };
        let s = g.snapped_to_paint(&img, &cfg).expect("a valid graph");
        prop_assert!(s.validate().is_ok());
        prop_assert_eq!(s.num_vertices(), g.num_vertices());
        prop_assert_eq!(s.forks().count(), g.forks().count());
        prop_assert_eq!(s.merges().count(), g.merges().count());
        // Every vertex moves by at most max_shift_m a pass, but a merge's last vertex, which
        // lands on its target again.
        let landed: Vec<VertexId> = s.merges().collect();
        for v in (0..g.num_vertices()).filter(|v| !landed.contains(v)) {
            let moved = (s.vertex(v).position - g.vertex(v).position).norm();
            prop_assert!(moved <= f64::from(passes) * cfg.max_shift_m + 1e-9, "vertex {} moved {}", v, moved);
        }
        // And it does move them: the parallel boundaries' middle vertices (x = 100 m) reach
        // a clear stripe within the window.
        if noise < 10 && (0.05..0.2).contains(&offset.abs()) {
            for v in (0..g.num_vertices()).filter(|&v| (g.vertex(v).position.x - 100.0).abs() < 1e-9 && g.vertex(v).position.y >= -1e-9) {
                let dy = s.vertex(v).position.y - g.vertex(v).position.y;
                prop_assert!((dy - offset).abs() < 0.02, "vertex {} moved {} towards {}", v, dy, offset);
            }
        }
    }
}
