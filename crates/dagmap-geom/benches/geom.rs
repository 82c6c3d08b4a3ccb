//! Benchmarks of the hot geometry: the exact EDT and the DT target at the paper's image size
//! (8000 x 1200 px = 400 m x 60 m at 5 cm/px), skeletonization, polyline densification.
//!
//! `cargo bench -p dagmap-geom --bench geom`

use criterion::{Criterion, criterion_group, criterion_main};
use dagmap_geom::*;
use std::hint::black_box;

/// Ten gently curving lane boundaries 3.5 m apart across an oriented 400 m x 60 m crop.
fn paper_scale() -> (BevGrid, Vec<Polyline>) {
    let grid = BevGrid::oriented(Point2::new(200.0, 0.0), 0.0, 400.0, 60.0, 0.05).expect("grid");
    let lines = (0..10)
        .map(|k| {
            let y0 = -15.75 + 3.5 * k as f64;
            let pts: Vec<Point2> = (0..=80)
                .map(|i| {
                    let x = i as f64 * 5.0;
                    Point2::new(x, y0 + 1.5 * (x / 120.0).sin())
                })
                .collect();
            Polyline::new(pts).expect("line")
        })
        .collect();
    (grid, lines)
}

fn benches(c: &mut Criterion) {
    let (grid, lines) = paper_scale();
    let mut mask = Raster::new(grid, false).expect("mask");
    for l in &lines {
        draw_polyline(&mut mask, l, true);
    }
    let mut g = c.benchmark_group("edt_8000x1200");
    g.sample_size(20);
    g.bench_function("distance_transform/2_threads", |b| {
        b.iter(|| distance_transform(black_box(&mask)))
    });
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    g.bench_function("distance_transform/1_thread", |b| {
        b.iter(|| one.install(|| distance_transform(black_box(&mask))))
    });
    g.bench_function("lane_boundary_dt_target/2_threads", |b| {
        b.iter(|| {
            lane_boundary_dt_target(
                black_box(&grid),
                black_box(&lines),
                &InverseDtConfig::default(),
            )
        })
    });
    g.finish();

    // Skeleton of the binarized DT at the DT header's H/4 resolution (2000 x 300).
    let quarter = grid.downsampled(4);
    let target =
        lane_boundary_dt_target(&quarter, &lines, &InverseDtConfig::default()).expect("target");
    let band = target.map(|&v| v > 4.0);
    let mut g = c.benchmark_group("skeleton_2000x300");
    g.sample_size(20);
    g.bench_function("skeletonize", |b| b.iter(|| skeletonize(black_box(&band))));
    let skel = skeletonize(&band);
    g.bench_function("trace_skeleton", |b| {
        b.iter(|| trace_skeleton(black_box(&skel), 10.0))
    });
    g.finish();

    let mut g = c.benchmark_group("polyline");
    g.bench_function("densify_400m_at_5cm", |b| {
        b.iter(|| black_box(&lines[0]).densify(0.05))
    });
    let dense = lines[0].densify(0.05).expect("dense");
    g.bench_function("simplify_8000_points", |b| {
        b.iter(|| black_box(&dense).simplify(0.01))
    });
    g.finish();
}

criterion_group!(geom, benches);
criterion_main!(geom);
