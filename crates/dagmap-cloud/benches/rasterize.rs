//! Rasterization throughput: 10 M points into the paper's crop, 400 m x 60 m at 5 cm/px
//! (8000 x 1200 px), both threads; and the road surface grown over such a crop.
//!
//! `cargo bench -p dagmap-cloud --bench rasterize`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dagmap_cloud::{BevImage, LowestReturnRaster, RasterizeConfig, RoadSurface, RoadSurfaceConfig};
use dagmap_geom::{BevGrid, Point2, Raster};
use nalgebra::Point3;
use std::hint::black_box;

const N: usize = 10_000_000;

/// Points in scan order: the vehicle advances along x while a spinning sensor sweeps across
/// the 60 m width, as consecutive points of a mapping drive arrive.
fn scan_ordered() -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<u16>) {
    let (mut x, mut y, mut z, mut i) = (
        Vec::with_capacity(N),
        Vec::with_capacity(N),
        Vec::with_capacity(N),
        Vec::with_capacity(N),
    );
    let per_sweep = 2000;
    for k in 0..N {
        let sweep = k / per_sweep;
        let a = (k % per_sweep) as f64 / per_sweep as f64 * std::f64::consts::TAU;
        let r = 2.0 + 28.0 * ((k * 7919) % 1000) as f64 / 1000.0;
        x.push((sweep as f64 * 400.0 / (N / per_sweep) as f64 + r * a.cos()).clamp(0.0, 399.99));
        y.push(-30.0 + 30.0 + r * a.sin() * 0.999);
        z.push(0.01 * ((k * 31) % 17) as f64);
        i.push((k % 256) as u16);
    }
    (x, y, z, i)
}

/// Points in a spinning multi-beam sensor's firing order: at each of 1800 azimuth steps (0.2
/// deg) the 64 beams fire together (elevations -25 to +2 deg, mounted 2 m high, so each beam
/// meets flat ground at its own range; beams missing the ground or the 60 m wide grid return
/// nothing), 10 sweeps a second at 25 m/s. Consecutive points of one beam are neighbours on the
/// ground: this is the order a real mapping run's points come in.
fn multibeam_ordered() -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<u16>) {
    let (mut x, mut y, mut z, mut i) = (
        Vec::with_capacity(N),
        Vec::with_capacity(N),
        Vec::with_capacity(N),
        Vec::with_capacity(N),
    );
    let ranges: Vec<f64> = (0..64)
        .map(|b| (-25.0 + 27.0 * b as f64 / 63.0_f64).to_radians())
        .filter(|e| *e < -0.01)
        .map(|e| 2.0 / (-e).tan())
        .collect();
    let mut k = 0usize;
    'outer: for sweep in 0.. {
        for step in 0..1800 {
            let a = step as f64 * 0.2_f64.to_radians();
            let car = 5.0 + (sweep as f64 + step as f64 / 1800.0) * 2.5;
            for &r in &ranges {
                let (px, py) = (car + r * a.cos(), 30.0 + r * a.sin());
                if !(0.0..399.99).contains(&px) || !(0.0..59.99).contains(&py) {
                    continue;
                }
                x.push(px);
                y.push(py);
                z.push(0.01 * ((k * 31) % 17) as f64);
                i.push((k % 256) as u16);
                k += 1;
                if k == N {
                    break 'outer;
                }
            }
        }
    }
    (x, y, z, i)
}

/// A cheap deterministic shuffle of the same points (random order: cache-hostile).
fn shuffled(
    v: &(Vec<f64>, Vec<f64>, Vec<f64>, Vec<u16>),
) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<u16>) {
    let idx: Vec<usize> = (0..N)
        .map(|k| (k.wrapping_mul(2_654_435_761)) % N)
        .collect();
    (
        idx.iter().map(|&k| v.0[k]).collect(),
        idx.iter().map(|&k| v.1[k]).collect(),
        idx.iter().map(|&k| v.2[k]).collect(),
        idx.iter().map(|&k| v.3[k]).collect(),
    )
}

fn benches(c: &mut Criterion) {
    let grid = BevGrid::new(Point2::new(0.0, 30.0), 0.05, 8000, 1200).expect("grid");
    let scan = scan_ordered();
    let random = shuffled(&scan);
    let beams = multibeam_ordered();
    let mut g = c.benchmark_group("rasterize_10M_into_8000x1200");
    g.sample_size(10);
    g.throughput(Throughput::Elements(N as u64));
    for (name, pts, count) in [
        ("multibeam_ordered", &beams, true),
        ("scan_ordered", &scan, true),
        ("scan_ordered_no_counts", &scan, false),
        ("random_order", &random, true),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut r = LowestReturnRaster::new(
                    grid,
                    RasterizeConfig {
                        count_points: count,
                        ..RasterizeConfig::default()
                    },
                )
                .expect("raster");
                r.add(black_box(&pts.0), &pts.1, &pts.2, &pts.3);
                r.finish().expect("finish")
            })
        });
    }
    // The grid alone (allocation + page faults + finish), to see what the points cost.
    g.bench_function("empty_grid_only", |b| {
        b.iter(|| {
            LowestReturnRaster::new(grid, RasterizeConfig::default())
                .expect("raster")
                .finish()
                .expect("finish")
        })
    });
    g.finish();
}

/// A 400 m x 60 m street at 5 cm/px: a 12 m road climbing 4 %, 15 cm curbs and sidewalks,
/// either covered everywhere (an aggregated drive) or, beyond 15 m of the middle, only in
/// single-sweep rings every 2 m.
fn street(rings: bool) -> BevImage {
    let grid = BevGrid::new(Point2::new(0.0, 30.0), 0.05, 8000, 1200).expect("grid");
    let mut min_z = Raster::new(grid, f32::NAN).expect("raster");
    for r in 0..1200 {
        for col in 0..8000 {
            let x = col as f32 * 0.05;
            if rings && (x - 200.0).abs() > 15.0 && col % 40 != 0 {
                continue;
            }
            let kerb = if (480..720).contains(&r) { 0.0 } else { 0.15 };
            min_z[(col, r)] = 0.04 * x + kerb;
        }
    }
    BevImage {
        count: min_z.map(|v| u32::from(!v.is_nan())),
        intensity: min_z.map(|v| if v.is_nan() { 0 } else { 10 }),
        min_z,
    }
}

/// `RoadSurface::grow` over a paper crop, from a drive along the road's middle (a position
/// every 0.1 m).
fn road_surface(c: &mut Criterion) {
    let drive: Vec<Point3<f64>> = (0..4000)
        .map(|k| {
            let x = 0.1 * f64::from(k);
            Point3::new(x, 0.0, 0.04 * x + 1.5)
        })
        .collect();
    let mut g = c.benchmark_group("road_surface_8000x1200");
    g.sample_size(10);
    for (name, rings) in [("grow_dense", false), ("grow_single_sweep_rings", true)] {
        let image = street(rings);
        g.bench_function(name, |b| {
            b.iter(|| {
                RoadSurface::grow(black_box(&image), &drive, &RoadSurfaceConfig::default())
                    .expect("road")
            })
        });
    }
    g.finish();
}

criterion_group!(rasterize, benches, road_surface);
criterion_main!(rasterize);
