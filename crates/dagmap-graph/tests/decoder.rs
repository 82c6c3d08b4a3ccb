//! The greedy decoder (Algorithm 1) driven by the ground-truth-following predictor.

mod common;

use common::{fork_and_merge, line};
use dagmap_geom::{BevGrid, Point2};
use dagmap_graph::*;

fn grid_for(bs: &[LaneBoundary]) -> BevGrid {
    let (mut lo, mut hi) = bs[0].polyline.bounds();
    for b in bs {
        let (a, c) = b.polyline.bounds();
        lo = Point2::new(lo.x.min(a.x), lo.y.min(a.y));
        hi = Point2::new(hi.x.max(c.x), hi.y.max(c.y));
    }
    BevGrid::covering(lo, hi, 0.05, 5.0).expect("grid")
}

/// Symmetric Hausdorff distance between two polylines' vertices and the other line.
fn hausdorff(a: &dagmap_geom::Polyline, b: &dagmap_geom::Polyline) -> f64 {
    let d = |x: &dagmap_geom::Polyline, y: &dagmap_geom::Polyline| {
        x.densify(0.25)
            .expect("densify")
            .points()
            .iter()
            .map(|p| y.nearest(*p).distance)
            .fold(0.0, f64::max)
    };
    d(a, b).max(d(b, a))
}

/// Data-driven: decode `gt` with perfect predictions at `step_m` and check that the result has
/// the same topology and lies within 1 px (5 cm) of it.
fn check(gt: Vec<LaneBoundary>, step_m: f64) {
    let graph = LaneGraph::from_boundaries(&gt, &AttachOptions::default()).expect("gt graph");
    let grid = grid_for(&gt);
    let mut follower = GroundTruthPredictor::new(&graph, step_m);
    let init = follower.initial_vertices();
    let decoded = decode(&mut follower, &grid, &init, &DecoderConfig::default()).expect("decode");
    let out = decoded.graph;
    assert_eq!(out.forks().count(), graph.forks().count(), "forks");
    assert_eq!(out.merges().count(), graph.merges().count(), "merges");
    // The predictor's states placed every event.
    for v in out.forks().chain(out.merges()) {
        assert_eq!(out.vertex(v).origin, EventOrigin::StateHeader);
    }
    let got = out.to_boundaries();
    let want = graph.to_boundaries();
    assert_eq!(got.len(), want.len(), "boundaries");
    // Match each decoded boundary to its GT boundary by geometry.
    let matched: Vec<usize> = got
        .iter()
        .map(|g| {
            let (i, d) = want
                .iter()
                .enumerate()
                .map(|(i, w)| (i, hausdorff(&g.polyline, &w.polyline)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("non-empty");
            assert!(d <= 0.05, "boundary {} is {d:.4} m from its GT", g.id);
            i
        })
        .collect();
    let mut sorted = matched.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(
        sorted.len(),
        want.len(),
        "one decoded boundary per GT boundary"
    );
    // Topology links map onto the GT links.
    let gt_index = |id: BoundaryId| want.iter().position(|w| w.id == id);
    let dec_index = |id: BoundaryId| got.iter().position(|g| g.id == id);
    for (gi, g) in got.iter().enumerate() {
        let w = &want[matched[gi]];
        assert_eq!(
            g.parent.and_then(dec_index).map(|i| matched[i]),
            w.parent.and_then(gt_index),
            "parent of {}",
            g.id
        );
        assert_eq!(
            g.merges_into.and_then(dec_index).map(|i| matched[i]),
            w.merges_into.and_then(gt_index),
            "merge target of {}",
            g.id
        );
    }
}

#[test]
fn reproduces_fork_and_merge() {
    // Steps up to 2 m keep the chords within 1 px of the GT's corners.
    for step in [0.5, 1.0, 2.0] {
        check(fork_and_merge(), step);
    }
}

#[test]
fn reproduces_two_forks_and_a_nested_fork() {
    let mut bs = fork_and_merge();
    let mut second = LaneBoundary::new(9, line(&[(150.0, 3.5), (200.0, 8.0)]));
    second.parent = Some(BoundaryId(0));
    bs.push(second);
    let mut grandchild = LaneBoundary::new(4, line(&[(130.0, -5.0), (160.0, -6.0)]));
    grandchild.parent = Some(BoundaryId(2));
    bs.push(grandchild);
    check(bs, 2.0);
}

#[test]
fn a_curved_merge_is_reproduced() {
    let pts: Vec<(f64, f64)> = (0..=40)
        .map(|k| {
            let a = k as f64 / 40.0 * 1.2;
            (200.0 * a.sin(), 200.0 * (1.0 - a.cos()))
        })
        .collect();
    let main = LaneBoundary::new(0, line(&pts));
    let mut ramp = LaneBoundary::new(
        1,
        line(&[(60.0, -20.0), (100.0, 10.0), (pts[20].0, pts[20].1)]),
    );
    ramp.merges_into = Some(BoundaryId(0));
    let near = main.polyline.nearest(ramp.polyline.end());
    ramp.polyline = line(&[(60.0, -20.0), (100.0, 10.0), (near.point.x, near.point.y)]);
    check(vec![main, ramp], 1.0);
}

/// A predictor that walks in a circle forever: the loop guard must stop it.
struct Circler {
    centre: Point2,
    angle: f64,
}

impl VertexPredictor for Circler {
    type Error = std::convert::Infallible;
    fn begin(&mut self, _: &Vertex, _: TraceStart) -> Result<(), Self::Error> {
        self.angle = 0.0;
        Ok(())
    }
    fn step(&mut self, _: &Vertex) -> Result<Step, Self::Error> {
        self.angle += 0.05;
        let p = self.centre + dagmap_geom::unit_from_heading(self.angle) * 10.0;
        Ok(Step::Vertex(Prediction {
            direction: self.angle,
            position: p,
            state: VertexState::Normal,
            confidence: 0.5,
        }))
    }
}

#[test]
fn loop_guard_stops_a_circling_predictor() {
    let grid = BevGrid::covering(
        Point2::new(-20.0, -20.0),
        Point2::new(20.0, 20.0),
        0.05,
        0.0,
    )
    .expect("grid");
    let mut p = Circler {
        centre: Point2::origin(),
        angle: 0.0,
    };
    let start = Vertex::new(
        Point2::new(10.0, 0.0),
        std::f64::consts::FRAC_PI_2,
        VertexState::Normal,
    );
    let d = decode(&mut p, &grid, &[start], &DecoderConfig::default()).expect("decode");
    assert_eq!(d.stats.ends.get(&TraceEnd::Retrace), Some(&1));
    // The guard, not the predictor, ended it.
    let ends: Vec<EventOrigin> = d.graph.merges().map(|v| d.graph.vertex(v).origin).collect();
    assert_eq!(ends, vec![EventOrigin::Geometry]);
    let b = d.graph.to_boundaries();
    assert_eq!(b.len(), 1);
    // One lap (62.8 m) plus at most the patience.
    let len = b[0].polyline.length();
    assert!(len > 55.0 && len < 62.9 + 10.5, "{len} {:?}", d.stats);
}

#[test]
fn step_limit_and_leaving_the_image_end_traces() {
    let grid =
        BevGrid::covering(Point2::new(0.0, -1.0), Point2::new(50.0, 1.0), 0.05, 0.0).expect("grid");
    struct Straight;
    impl VertexPredictor for Straight {
        type Error = String;
        fn begin(&mut self, _: &Vertex, _: TraceStart) -> Result<(), String> {
            Ok(())
        }
        fn step(&mut self, parent: &Vertex) -> Result<Step, String> {
            Ok(Step::Vertex(Prediction {
                direction: 0.0,
                position: parent.position + dagmap_geom::Vector2::new(1.0, 0.0),
                state: VertexState::Normal,
                confidence: 1.0,
            }))
        }
    }
    let start = Vertex::new(Point2::new(0.5, 0.0), 0.0, VertexState::Normal);
    let d = decode(&mut Straight, &grid, &[start], &DecoderConfig::default()).expect("decode");
    assert_eq!(d.stats.ends.get(&TraceEnd::LeftImage), Some(&1));
    assert_eq!(d.graph.num_vertices(), 50);
    let cfg = DecoderConfig {
        max_steps: 7,
        ..DecoderConfig::default()
    };
    let d = decode(&mut Straight, &grid, &[start], &cfg).expect("decode");
    assert_eq!(d.stats.ends.get(&TraceEnd::StepLimit), Some(&1));
    assert_eq!(d.graph.num_vertices(), 8);
    // Outside the image the initial vertex is skipped.
    let outside = Vertex::new(Point2::new(-5.0, 0.0), 0.0, VertexState::Normal);
    let d = decode(&mut Straight, &grid, &[outside], &cfg).expect("decode");
    assert_eq!((d.stats.skipped_initial, d.graph.num_vertices()), (1, 0));
}

#[test]
fn predictor_errors_name_the_boundary_and_step() {
    struct Failing;
    impl VertexPredictor for Failing {
        type Error = String;
        fn begin(&mut self, _: &Vertex, _: TraceStart) -> Result<(), String> {
            Ok(())
        }
        fn step(&mut self, _: &Vertex) -> Result<Step, String> {
            Err("tensor shape mismatch".into())
        }
    }
    let grid =
        BevGrid::covering(Point2::new(0.0, 0.0), Point2::new(10.0, 10.0), 0.05, 0.0).expect("grid");
    let start = Vertex::new(Point2::new(1.0, 1.0), 0.0, VertexState::Normal);
    let e = decode(&mut Failing, &grid, &[start], &DecoderConfig::default()).expect_err("fails");
    assert!(matches!(e, GraphError::Predictor { step: 1, .. }), "{e}");
}

/// A predictor that walks +x one metre a step, says Fork at the trunk's steps listed in
/// `forks`, and traces each branch down-right for a few steps.
struct Scripted {
    forks: Vec<usize>,
    step: usize,
    branch: bool,
}

impl VertexPredictor for Scripted {
    type Error = String;

    fn begin(&mut self, _start: &Vertex, why: TraceStart) -> Result<(), String> {
        self.step = 0;
        self.branch = why == TraceStart::ForkBranch;
        Ok(())
    }

    fn step(&mut self, parent: &Vertex) -> Result<Step, String> {
        self.step += 1;
        let (dir, limit) = if self.branch { (-0.5f64, 6) } else { (0.0, 40) };
        if self.step > limit {
            return Ok(Step::End);
        }
        let state = if !self.branch && self.forks.contains(&self.step) {
            VertexState::Fork
        } else {
            VertexState::Normal
        };
        Ok(Step::Vertex(Prediction {
            direction: dir,
            position: parent.position + Point2::new(dir.cos(), dir.sin()).coords,
            state,
            confidence: 0.9,
        }))
    }
}

#[test]
fn one_branch_per_run_of_fork_steps() {
    let grid = BevGrid::covering(Point2::new(-1.0, -20.0), Point2::new(50.0, 5.0), 0.05, 1.0)
        .expect("grid");
    let start = [Vertex::new(Point2::new(0.0, 0.0), 0.0, VertexState::Normal)];
    let run = |forks: Vec<usize>, one: bool| {
        let mut p = Scripted {
            forks,
            step: 0,
            branch: false,
        };
        let cfg = DecoderConfig {
            one_branch_per_run: one,
            fork_grace_steps: 10,
            ..DecoderConfig::default()
        };
        decode(&mut p, &grid, &start, &cfg).expect("decode").graph
    };
    // A run of three Fork steps (10, 11, 12) and, after a gap, a second event at 30.
    let each = run(vec![10, 11, 12, 30], false);
    let once = run(vec![10, 11, 12, 30], true);
    assert_eq!(
        each.forks().count(),
        4,
        "Algorithm 1 as written: a branch per Fork"
    );
    assert_eq!(once.forks().count(), 2, "one branch per run");
    // The branch of the run hangs off its last Fork, x = 12.
    let xs: Vec<f64> = once.forks().map(|v| once.vertex(v).position.x).collect();
    assert!(xs.iter().any(|&x| (x - 12.0).abs() < 1e-9), "{xs:?}");
    assert!(xs.iter().any(|&x| (x - 30.0).abs() < 1e-9), "{xs:?}");
    // One Normal step inside a run keeps it one event.
    assert_eq!(run(vec![10, 12], true).forks().count(), 1);
    assert_eq!(run(vec![10, 13], true).forks().count(), 2);
}

#[test]
fn two_traces_that_stop_beside_each_other_do_not_end_on_each_other() {
    // Two traces 0.3 m apart walk +x and stop at x = 10, each within the merge tolerance of
    // the other's line: the first ends on the second, the second then has nothing to end on
    // (ending on the first would close a merge cycle: the graph would have no valid reading).
    struct Stopping;
    impl VertexPredictor for Stopping {
        type Error = String;
        fn begin(&mut self, _: &Vertex, _: TraceStart) -> Result<(), String> {
            Ok(())
        }
        fn step(&mut self, parent: &Vertex) -> Result<Step, String> {
            let position = parent.position + dagmap_geom::Vector2::new(1.0, 0.0);
            let state = if position.x >= 10.0 {
                VertexState::Terminate
            } else {
                VertexState::Normal
            };
            Ok(Step::Vertex(Prediction {
                direction: 0.0,
                position,
                state,
                confidence: 1.0,
            }))
        }
    }
    let grid = BevGrid::covering(Point2::new(-1.0, -2.0), Point2::new(20.0, 2.0), 0.05, 0.0)
        .expect("grid");
    let starts = [
        Vertex::new(Point2::new(0.0, 0.0), 0.0, VertexState::Normal),
        Vertex::new(Point2::new(0.0, 0.3), 0.0, VertexState::Normal),
    ];
    let d = decode(&mut Stopping, &grid, &starts, &DecoderConfig::default()).expect("decode");
    let bs = d.graph.to_boundaries();
    assert_eq!(bs.len(), 2);
    let targets: Vec<Option<BoundaryId>> = bs.iter().map(|b| b.merges_into).collect();
    assert_eq!(targets, vec![Some(bs[1].id), None], "{bs:?}");
    // The output reads back: the boundaries rebuild a graph.
    LaneGraph::from_boundaries(&bs, &AttachOptions::default()).expect("valid graph");
}
