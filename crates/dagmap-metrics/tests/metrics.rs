//! Data-driven and property tests of the paper's metrics.

use dagmap_geom::{Point2, Polyline, Vector2, unit_from_heading};
use dagmap_graph::{AttachOptions, BoundaryId, LaneBoundary, LaneGraph};
use dagmap_metrics::*;
use proptest::prelude::*;

fn line(xy: &[(f64, f64)]) -> Polyline {
    Polyline::from_xy(xy).expect("valid")
}

fn graph(lines: &[Polyline]) -> LaneGraph {
    let bs: Vec<LaneBoundary> = lines
        .iter()
        .enumerate()
        .map(|(i, l)| LaneBoundary::new(i as u32, l.clone()))
        .collect();
    LaneGraph::from_boundaries(&bs, &AttachOptions::default()).expect("graph")
}

fn shifted(l: &Polyline, by: Vector2) -> Polyline {
    l.map_points(|p| p + by).expect("shifted")
}

/// Data-driven: score `pred` against `gt` and compare precision and recall at 2/3/5/10 px and the
/// topology share with `expect`, within the densification tolerance (a 1 px piece, 5 cm, of
/// the 100 m lines used here).
fn check(
    pred: &[Polyline],
    gt: &[Polyline],
    expect_p: [f64; 4],
    expect_r: [f64; 4],
    expect_topology: f64,
) {
    let c = score_pair(&graph(pred), &graph(gt), &MetricsConfig::default()).expect("score");
    let r = Report::from_counts(&c, 0.05);
    for (k, t) in r.thresholds.iter().enumerate() {
        let p = t.rates.precision.expect("has prediction");
        let rc = t.rates.recall.expect("has gt");
        assert!(
            (p - expect_p[k]).abs() < 6e-4,
            "precision @ {} px: {p} != {}",
            t.threshold_px,
            expect_p[k]
        );
        assert!(
            (rc - expect_r[k]).abs() < 6e-4,
            "recall @ {} px: {rc} != {}",
            t.threshold_px,
            expect_r[k]
        );
    }
    let share = r.topology.share_correct.expect("gt");
    assert!((share - expect_topology).abs() < 1e-9, "topology {share}");
}

#[test]
fn cases() {
    let a = line(&[(0.0, 0.0), (50.0, 0.0), (100.0, 2.0)]);
    let b = line(&[(0.0, 3.5), (100.0, 3.5)]);
    // Identical.
    check(
        &[a.clone(), b.clone()],
        &[a.clone(), b.clone()],
        [1.0; 4],
        [1.0; 4],
        1.0,
    );
    // Shifted sideways by 2.5 px (12.5 cm): wrong at 2 px, right from 3 px.
    let s = [shifted(&b, Vector2::new(0.0, 0.125))];
    check(
        &s,
        std::slice::from_ref(&b),
        [0.0, 1.0, 1.0, 1.0],
        [0.0, 1.0, 1.0, 1.0],
        1.0,
    );
    // Shifted by 4 px.
    let s = [shifted(&b, Vector2::new(0.0, 0.2))];
    check(
        &s,
        std::slice::from_ref(&b),
        [0.0, 0.0, 1.0, 1.0],
        [0.0, 0.0, 1.0, 1.0],
        1.0,
    );
    // Half of the GT predicted: precision 1, recall 0.5 plus the GT within tau of its end.
    let half = [line(&[(0.0, 3.5), (50.0, 3.5)])];
    check(
        &half,
        std::slice::from_ref(&b),
        [1.0; 4],
        [0.501, 0.5015, 0.5025, 0.505],
        1.0,
    );
    // A spurious prediction 2 m away: precision halves, and it is assigned to no boundary.
    let spurious = [b.clone(), shifted(&b, Vector2::new(0.0, 2.0))];
    check(&spurious, std::slice::from_ref(&b), [0.5; 4], [1.0; 4], 1.0);
}

#[test]
fn a_boundary_predicted_in_two_pieces_has_wrong_topology() {
    let gt = line(&[(0.0, 0.0), (100.0, 0.0)]);
    let one = [line(&[(0.0, 0.0), (100.0, 0.0)])];
    let two = [
        line(&[(0.0, 0.0), (49.0, 0.0)]),
        line(&[(51.0, 0.0), (100.0, 0.0)]),
    ];
    check(&one, std::slice::from_ref(&gt), [1.0; 4], [1.0; 4], 1.0);
    // The 2 m gap costs recall except within tau of either piece's end.
    check(
        &two,
        std::slice::from_ref(&gt),
        [1.0; 4],
        [0.982, 0.983, 0.985, 0.99],
        0.0,
    );
    // Two GT boundaries both covered by one long prediction each: both correct.
    let gt2 = [gt.clone(), line(&[(0.0, 3.5), (100.0, 3.5)])];
    check(&gt2, &gt2, [1.0; 4], [1.0; 4], 1.0);
}

#[test]
fn pooled_and_per_image_averages_differ() {
    let long = line(&[(0.0, 0.0), (100.0, 0.0)]);
    let short_gt = line(&[(0.0, 0.0), (10.0, 0.0)]);
    let short_wrong = line(&[(0.0, 5.0), (10.0, 5.0)]);
    let mut ev = Evaluator::new(MetricsConfig::default()).expect("config");
    ev.add(
        &graph(std::slice::from_ref(&long)),
        &graph(std::slice::from_ref(&long)),
    )
    .expect("image 1");
    ev.add(&graph(&[short_wrong]), &graph(&[short_gt]))
        .expect("image 2");
    let pooled = ev.report().at(2.0).copied().expect("2 px");
    let mean = ev.report_per_image_mean().at(2.0).copied().expect("2 px");
    assert!((pooled.precision.expect("p") - 100.0 / 110.0).abs() < 1e-9);
    assert!((mean.precision.expect("p") - 0.5).abs() < 1e-9);
    assert_eq!(ev.report().images, 2);
}

/// The mean over cross-validation test sets: rates are the sets' means, topology counts sums.
#[test]
fn the_mean_over_test_sets_averages_rates_and_sums_counts() {
    let long = line(&[(0.0, 0.0), (100.0, 0.0)]);
    let set = |pred: &[Polyline], gt: &[Polyline]| {
        let mut ev = Evaluator::new(MetricsConfig::default()).expect("config");
        ev.add(&graph(pred), &graph(gt)).expect("image");
        ev.report()
    };
    // Set 1 perfect; set 2 predicts the line 1 m off (every threshold misses) and one more.
    let a = set(std::slice::from_ref(&long), std::slice::from_ref(&long));
    let b = set(
        &[shifted(&long, Vector2::new(0.0, 1.0))],
        &[long.clone(), shifted(&long, Vector2::new(0.0, 20.0))],
    );
    let m = Report::mean_over_sets(&[a.clone(), b.clone()]).expect("same thresholds");
    for k in 0..m.thresholds.len() {
        let want =
            (a.thresholds[k].rates.f1.expect("f1") + b.thresholds[k].rates.f1.expect("f1")) / 2.0;
        assert!((m.thresholds[k].rates.f1.expect("f1") - want).abs() < 1e-12);
    }
    assert!((m.at(2.0).expect("2 px").precision.expect("p") - 0.5).abs() < 1e-9);
    assert_eq!(
        m.topology.gt_boundaries,
        a.topology.gt_boundaries + b.topology.gt_boundaries
    );
    assert_eq!(m.topology.correct, a.topology.correct + b.topology.correct);
    assert_eq!(m.images, 2);
    assert!(Report::mean_over_sets(&[]).is_none());
}

#[test]
fn fork_and_merge_events_are_matched_within_the_radius() {
    let main = line(&[(0.0, 0.0), (200.0, 0.0)]);
    let mut exit = LaneBoundary::new(1, line(&[(50.0, 0.0), (100.0, -5.0)]));
    exit.parent = Some(BoundaryId(0));
    let mut entry = LaneBoundary::new(2, line(&[(120.0, -5.0), (170.0, 0.0)]));
    entry.merges_into = Some(BoundaryId(0));
    let gt = LaneGraph::from_boundaries(
        &[
            LaneBoundary::new(0, main.clone()),
            exit.clone(),
            entry.clone(),
        ],
        &AttachOptions::default(),
    )
    .expect("gt");
    // The prediction forks 1.5 m later (inside the 2 m radius) and misses the merge.
    let mut exit_p = LaneBoundary::new(1, line(&[(51.5, 0.0), (100.0, -5.0)]));
    exit_p.parent = Some(BoundaryId(0));
    let pred = LaneGraph::from_boundaries(
        &[
            LaneBoundary::new(0, main),
            exit_p,
            LaneBoundary::new(2, entry.polyline.clone()),
        ],
        &AttachOptions::default(),
    )
    .expect("pred");
    let r = Report::from_counts(
        &score_pair(&pred, &gt, &MetricsConfig::default()).expect("score"),
        0.05,
    );
    assert_eq!(
        (r.forks.predicted, r.forks.ground_truth, r.forks.matched),
        (1, 1, 1)
    );
    assert_eq!(
        (r.merges.predicted, r.merges.ground_truth, r.merges.matched),
        (0, 1, 0)
    );
    assert_eq!(r.merges.rates.recall, Some(0.0));
    assert_eq!(r.merges.rates.precision, None);
    let md = r.to_markdown("test");
    assert!(
        md.contains("| test |") && md.contains("P @ 2 px (10 cm)"),
        "{md}"
    );
}

#[test]
fn events_are_matched_one_to_one_at_2_5_and_10_m() {
    // Ground truth: two exits (forks at x = 50 and x = 150) and one entry (merge at x = 260).
    let fork = |at: f64, id: u32| {
        let mut b = LaneBoundary::new(id, line(&[(at, 0.0), (at + 60.0, -8.0)]));
        b.parent = Some(BoundaryId(0));
        b
    };
    let merge = |at: f64, id: u32| {
        let mut b = LaneBoundary::new(id, line(&[(at - 60.0, -8.0), (at, 0.0)]));
        b.merges_into = Some(BoundaryId(0));
        b
    };
    let main = LaneBoundary::new(0, line(&[(0.0, 0.0), (400.0, 0.0)]));
    let gt = LaneGraph::from_boundaries(
        &[main.clone(), fork(50.0, 1), fork(150.0, 2), merge(260.0, 3)],
        &AttachOptions::default(),
    )
    .expect("gt");
    // Predicted: a fork 1 m after the first (within 2 m), one 4 m after the second (within
    // 5 m), a spurious fork at x = 330, and the merge 7 m early (within 10 m only).
    let pred = LaneGraph::from_boundaries(
        &[
            main,
            fork(51.0, 1),
            fork(154.0, 2),
            fork(330.0, 3),
            merge(253.0, 4),
        ],
        &AttachOptions::default(),
    )
    .expect("pred");
    let r = Report::from_counts(
        &score_pair(&pred, &gt, &MetricsConfig::default()).expect("score"),
        0.05,
    );
    let at = |m: f64| {
        r.events_by_radius
            .iter()
            .find(|e| e.radius_m == m)
            .copied()
            .expect("radius")
    };
    let f = |e: &dagmap_metrics::EventScores| (e.predicted, e.ground_truth, e.matched);
    assert_eq!(f(&at(2.0).forks), (3, 2, 1));
    assert_eq!(f(&at(5.0).forks), (3, 2, 2));
    assert_eq!(f(&at(10.0).forks), (3, 2, 2));
    assert_eq!(f(&at(5.0).merges), (1, 1, 0));
    assert_eq!(f(&at(10.0).merges), (1, 1, 1));
    // Split detection TP / (TP + FP + FN): at 5 m, 2 / (2 + 1 + 0).
    assert!((at(5.0).fork_split_detection.unwrap() - 2.0 / 3.0).abs() < 1e-12);
    assert!((at(2.0).fork_split_detection.unwrap() - 1.0 / 4.0).abs() < 1e-12);
    assert_eq!(at(5.0).merge_split_detection, Some(0.0));
    let md = r.to_markdown("x");
    assert!(
        md.contains("| within 5 m | 66.7% | 100.0% | 66.7% |"),
        "{md}"
    );
    // Pooled over two images and over two sets the counts add up.
    let mut ev = dagmap_metrics::Evaluator::new(MetricsConfig::default()).unwrap();
    ev.add(&pred, &gt).unwrap();
    ev.add(&pred, &gt).unwrap();
    let pooled = ev.report();
    assert_eq!(f(&pooled.events_by_radius[1].forks), (6, 4, 4));
    let mean = Report::mean_over_sets(&[r.clone(), pooled]).unwrap();
    assert_eq!(f(&mean.events_by_radius[1].forks), (9, 6, 6));
}

#[test]
fn empty_prediction_and_bad_config() {
    let gt = graph(&[line(&[(0.0, 0.0), (10.0, 0.0)])]);
    let c = score_pair(&LaneGraph::empty(), &gt, &MetricsConfig::default()).expect("score");
    let r = Report::from_counts(&c, 0.05);
    assert_eq!(r.thresholds[0].rates.precision, None);
    assert_eq!(r.thresholds[0].rates.recall, Some(0.0));
    assert_eq!(r.topology.share_correct, Some(0.0));
    let bad = MetricsConfig {
        thresholds_px: vec![2.0, f64::NAN],
        ..MetricsConfig::default()
    };
    assert!(matches!(
        score_pair(&gt, &gt, &bad),
        Err(MetricsError::InvalidConfig { .. })
    ));
    let none = MetricsConfig {
        metres_per_pixel: 0.0,
        ..MetricsConfig::default()
    };
    assert!(Evaluator::new(none).is_err());
    let mut a = score_pair(&gt, &gt, &MetricsConfig::default()).expect("score");
    let b = score_pair(
        &gt,
        &gt,
        &MetricsConfig {
            thresholds_px: vec![1.0],
            ..MetricsConfig::default()
        },
    )
    .expect("score");
    assert!(matches!(
        a.add(&b),
        Err(MetricsError::ThresholdMismatch { .. })
    ));
}

fn random_walk() -> impl Strategy<Value = Polyline> {
    (
        -50.0..50.0f64,
        -50.0..50.0f64,
        -3.1..3.1f64,
        prop::collection::vec((1.0..20.0f64, -0.3..0.3f64), 1..12),
    )
        .prop_map(|(x, y, h0, steps)| {
            let mut p = Point2::new(x, y);
            let mut h = h0;
            let mut pts = vec![p];
            for (len, turn) in steps {
                h += turn;
                p += unit_from_heading(h) * len;
                pts.push(p);
            }
            Polyline::new(pts).expect("walk")
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn identical_scores_one(lines in prop::collection::vec(random_walk(), 1..4)) {
        let g = graph(&lines);
        let r = Report::from_counts(&score_pair(&g, &g, &MetricsConfig::default()).expect("score"), 0.05);
        for t in &r.thresholds {
            prop_assert!((t.rates.precision.expect("p") - 1.0).abs() < 1e-9);
            prop_assert!((t.rates.recall.expect("r") - 1.0).abs() < 1e-9);
            prop_assert!((t.rates.f1.expect("f1") - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn sideways_shift_scores_zero_below_and_one_above(
        x in -100.0..100.0f64, y in -100.0..100.0f64, h in -3.1..3.1f64,
        len in 5.0..200.0f64, d_px in 0.5..9.5f64,
    ) {
        let a = Point2::new(x, y);
        let gt = Polyline::new(vec![a, a + unit_from_heading(h) * len]).expect("gt");
        let normal = unit_from_heading(h + std::f64::consts::FRAC_PI_2);
        let pred = shifted(&gt, normal * d_px * 0.05);
        let r = Report::from_counts(&score_pair(&graph(&[pred]), &graph(&[gt]), &MetricsConfig::default()).expect("score"), 0.05);
        for t in &r.thresholds {
            let (p, rc) = (t.rates.precision.expect("p"), t.rates.recall.expect("r"));
            if t.threshold_px < d_px - 1e-6 {
                prop_assert!(p == 0.0 && rc == 0.0, "tau {} d {d_px}: {p} {rc}", t.threshold_px);
            } else if t.threshold_px > d_px + 1e-6 {
                prop_assert!((p - 1.0).abs() < 1e-9 && (rc - 1.0).abs() < 1e-9, "tau {} d {d_px}: {p} {rc}", t.threshold_px);
            }
        }
    }

    #[test]
    fn splitting_a_boundary_breaks_its_topology(gt in random_walk(), cut in 0.2..0.8f64, gap_m in 0.0..0.5f64) {
        let len = gt.length();
        // A gap of at most half what follows the cut, so a second piece is always left (a 1 m
        // walk cut at 0.8 with a 0.5 m gap had none: the test failed on such draws).
        let gap_m = gap_m.min(0.5 * (1.0 - cut) * len);
        let first = gt.slice(0.0, cut * len).expect("first");
        let second = gt.slice(cut * len + gap_m, len).expect("second");
        let c = score_pair(&graph(&[first, second]), &graph(std::slice::from_ref(&gt)), &MetricsConfig::default()).expect("score");
        prop_assert_eq!(c.gt_topology_correct, 0);
        let whole = score_pair(&graph(std::slice::from_ref(&gt)), &graph(&[gt]), &MetricsConfig::default()).expect("score");
        prop_assert_eq!(whole.gt_topology_correct, 1);
    }

    #[test]
    fn rates_stay_in_unit_interval(pred in prop::collection::vec(random_walk(), 1..4), gt in prop::collection::vec(random_walk(), 1..4)) {
        let r = Report::from_counts(&score_pair(&graph(&pred), &graph(&gt), &MetricsConfig::default()).expect("score"), 0.05);
        let mut last = (0.0, 0.0);
        for t in &r.thresholds {
            let (p, rc) = (t.rates.precision.expect("p"), t.rates.recall.expect("r"));
            prop_assert!((0.0..=1.0 + 1e-9).contains(&p) && (0.0..=1.0 + 1e-9).contains(&rc));
            // Monotone in the threshold.
            prop_assert!(p >= last.0 - 1e-12 && rc >= last.1 - 1e-12);
            last = (p, rc);
        }
    }
}

/// A decoded line along y = 0, a vertex every 2 m from x = 0 to 300, all Normal; vertices within
/// `near` of x = 60 have confidence `conf_near`, the rest 0.97.
fn decoded(near: f64, conf_near: f32) -> LaneGraph {
    use dagmap_graph::{BoundaryMeta, GraphBuilder, Marking, Vertex, VertexState};
    let mut b = GraphBuilder::new();
    let k = b.add_boundary(BoundaryMeta {
        id: BoundaryId(0),
        marking: Marking::default(),
        parent: None,
        merges_into: None,
    });
    let mut prev = None;
    for i in 0..=150 {
        let x = 2.0 * f64::from(i);
        let conf = if (x - 60.0).abs() <= near {
            conf_near
        } else {
            0.97
        };
        let v = b.add_vertex(
            Vertex {
                confidence: conf,
                ..Vertex::new(Point2::new(x, 0.0), 0.0, VertexState::Normal)
            },
            k,
        );
        if let Some(p) = prev {
            b.add_edge(p, v);
        }
        prev = Some(v);
    }
    b.build().expect("decoded line")
}

/// Ground truth: a straight line with an exit forking off at x = 60 m.
fn exit_at_60() -> LaneGraph {
    let mut exit = LaneBoundary::new(1, line(&[(60.0, 0.0), (100.0, -1.6), (160.0, -10.0)]));
    exit.parent = Some(BoundaryId(0));
    let main = LaneBoundary::new(0, line(&[(0.0, 0.0), (150.0, 0.0), (300.0, 0.0)]));
    LaneGraph::from_boundaries(&[main, exit], &AttachOptions::default()).unwrap()
}

#[test]
fn state_signal_compares_event_probability_near_and_far_from_events() {
    let gt = exit_at_60();
    assert_eq!(gt.forks().count(), 1);
    let mut s = StateSignal::default();
    s.add(&decoded(4.0, 0.6), &gt);
    // Vertices within 10 m of the fork: x = 50..70, 11 of them, 5 (x = 56..64) at p = 0.4.
    assert_eq!(s.near_vertices, 11);
    let near = s.near_mean().unwrap();
    assert!(
        (near - (5.0 * 0.4 + 6.0 * 0.03) / 11.0).abs() < 1e-6,
        "{near}"
    );
    // Far: more than 50 m from x = 60 (x < 10 or x > 110).
    assert_eq!(s.far_vertices, 5 + 95);
    assert!((s.far_mean().unwrap() - 0.03).abs() < 1e-6);
    // A state header with no signal scores the same near and far.
    let mut flat = StateSignal::default();
    flat.add(&decoded(4.0, 0.97), &gt);
    assert!((flat.near_mean().unwrap() - flat.far_mean().unwrap()).abs() < 1e-6);
    // The rank figure: 150 steps; the RoI (6.4 m ahead) of the parents at x = 54..60 holds the
    // fork, so the vertices at x = 56..62 are the 4 positive steps, all at p = 0.4; of the 146
    // others one (x = 64) ties with them at 0.4 and the rest have 0.03.
    assert_eq!(s.roi_steps(), (4, 146));
    let auroc = s.auroc().unwrap();
    assert!((auroc - (145.0 + 0.5) / 146.0).abs() < 1e-9, "{auroc}");
    assert!((flat.auroc().unwrap() - 0.5).abs() < 1e-9);
    // No events in the ground truth: nothing is near.
    let mut none = StateSignal::default();
    none.add(
        &decoded(4.0, 0.6),
        &graph(&[line(&[(0.0, 0.0), (300.0, 0.0)])]),
    );
    assert_eq!((none.near_mean(), none.near_vertices), (None, 0));
    assert_eq!(none.auroc(), None);
    s.merge(&flat);
    assert_eq!(s.near_vertices, 22);
}

#[test]
fn any_per_step_signal_is_ranked_in_the_same_rois() {
    // A signal that is 1 exactly at the 4 steps whose RoI holds the fork (x = 56..62) ranks
    // perfectly, its complement as badly as can be.
    let gt = exit_at_60();
    let pred = decoded(4.0, 0.97);
    let x = |v: usize| pred.vertex(v).position.x;
    let hit = |v: usize| (56.0..=62.0).contains(&x(v));
    let mut s = StateSignal::default();
    s.add_scored(&pred, &gt, |v| if hit(v) { 1.0 } else { 0.0 });
    assert_eq!(s.roi_steps(), (4, 146));
    assert_eq!(s.auroc(), Some(1.0));
    // Near (x = 50..70): the 4 hits of 11 vertices; far: none.
    assert!((s.near_mean().unwrap() - 4.0 / 11.0).abs() < 1e-9);
    assert_eq!(s.far_mean(), Some(0.0));
    let mut inverse = StateSignal::default();
    inverse.add_scored(&pred, &gt, |v| if hit(v) { 0.0 } else { 1.0 });
    assert_eq!(inverse.auroc(), Some(0.0));
    // `add` is `add_scored` with the state's own probability.
    let (mut a, mut b) = (StateSignal::default(), StateSignal::default());
    a.add(&pred, &gt);
    b.add_scored(&pred, &gt, |v| 1.0 - f64::from(pred.vertex(v).confidence));
    assert_eq!(a, b);
}
