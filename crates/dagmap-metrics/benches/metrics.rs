//! Benchmark of the metrics on one image pair at the paper's scale: 8000 x 1200 px (400 m x
//! 60 m at 5 cm/px) with ten boundaries on each side, on one core (the metrics are serial).
//!
//! `cargo bench -p dagmap-metrics --bench metrics`

use criterion::{Criterion, criterion_group, criterion_main};
use dagmap_geom::{Point2, Polyline};
use dagmap_graph::{AttachOptions, LaneBoundary, LaneGraph};
use dagmap_metrics::{MetricsConfig, score_pair};
use std::hint::black_box;

fn lines(offset: f64, wobble: f64, split: bool) -> LaneGraph {
    let mut bs = Vec::new();
    for k in 0..10 {
        let y0 = -15.75 + 3.5 * k as f64;
        let pts: Vec<Point2> = (0..=400)
            .map(|i| {
                let x = i as f64;
                Point2::new(
                    x,
                    y0 + offset + 1.5 * (x / 120.0).sin() + wobble * (x * 0.7 + k as f64).sin(),
                )
            })
            .collect();
        let line = Polyline::new(pts).expect("line");
        if split && k % 3 == 0 {
            let n = bs.len() as u32;
            bs.push(LaneBoundary::new(n, line.slice(0.0, 190.0).expect("a")));
            bs.push(LaneBoundary::new(n + 1, line.slice(195.0, 1e9).expect("b")));
        } else {
            bs.push(LaneBoundary::new(bs.len() as u32, line));
        }
    }
    LaneGraph::from_boundaries(&bs, &AttachOptions::default()).expect("graph")
}

fn benches(c: &mut Criterion) {
    let gt = lines(0.0, 0.0, false);
    let pred = lines(0.04, 0.08, true);
    let config = MetricsConfig::default();
    let mut g = c.benchmark_group("metrics_8000x1200_10_boundaries");
    g.sample_size(30);
    g.bench_function("score_pair", |b| {
        b.iter(|| score_pair(black_box(&pred), black_box(&gt), &config))
    });
    g.finish();
}

criterion_group!(metrics, benches);
criterion_main!(metrics);
