//! `dagmap map` on one crop of the paper's size: 400 m along the road at 5 cm/px, padded to
//! 60 m across (8000 x 1200 px), with the bundled model, both threads. Prints the time per stage
//! of one run, then criterion's timing of the whole of `map_raster` (the resolution change to
//! the model's 10 cm/px included), with the model's own `map.json`, on a rayon worker as the
//! CLI runs it.
//!
//! `cargo bench -p dagmap --bench map` (needs `models/cpu-s0`, the bundled model). A second
//! group maps the same crop with `models/cpu-roi-events-real` and `models/cpu-roi-events-ens`
//! (one event header against two).

use criterion::{Criterion, criterion_group, criterion_main};
use dagmap::models::{load_model, map_raster, model_map_config};
use dagmap_geom::{BevGrid, Raster};
use dagmap_nn::candle_core::Device;
use dagmap_nn::in_rayon_pool;
use dagmap_synth::{SynthConfig, World, make_area};
use std::path::Path;

/// The demo's crop (seed 2026, two passes) on a 1200-row canvas.
fn crop() -> Raster<u8> {
    let mut config = SynthConfig::default();
    config.drive.min_passes = 2;
    config.drive.max_passes = 2;
    let world = World::procedural(&config, 2026).expect("world");
    let area = make_area(&world, &config, 2026, None).expect("area");
    let c = &area.crops[0];
    let img = c.image.intensity.map(|&v| v.min(255) as u8);
    let g = c.grid;
    let rows = 1200.max(g.height);
    let grid = BevGrid { height: rows, ..g };
    let mut data = vec![0u8; g.width * rows];
    data[..g.width * g.height].copy_from_slice(img.data());
    Raster::from_vec(grid, data).expect("raster")
}

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/cpu-s0");
    if !root.exists() {
        eprintln!("skipped: {} is missing", root.display());
        return;
    }
    let dev = Device::Cpu;
    let model = load_model(&root, &dev).expect("model");
    let img = crop();
    let cfg = model_map_config(None, &model).expect("the model's map.json");
    let what = Path::new("bench crop");
    let out = in_rayon_pool(|| map_raster(&model, &img, &cfg, what)).expect("map");
    let t = out.times;
    eprintln!(
        "{} x {} px: features {:.2} s, initial vertices {:.2} s, decoding {:.2} s, recovery {:.2} s; {} boundaries",
        img.width(),
        img.height(),
        t.features_s,
        t.initial_s,
        t.decode_s,
        t.recovery_s,
        out.graph.boundary_metas().len()
    );
    let mut g = c.benchmark_group("map");
    g.sample_size(10);
    g.bench_function("400m_x_60m_crop_5cm", |b| {
        b.iter(|| in_rayon_pool(|| map_raster(&model, &img, &cfg, what)).expect("map"))
    });
    // Side by side: without session 22's wavering-step rule and paint step (its cost).
    let before = dagmap_nn::MapConfig {
        coast_steps: 0,
        paint: None,
        ..cfg.clone()
    };
    g.bench_function("400m_x_60m_crop_5cm_no_coast_no_paint", |b| {
        b.iter(|| in_rayon_pool(|| map_raster(&model, &img, &before, what)).expect("map"))
    });
    // And session 30's paint step (11 profiles along the line, two passes) against the one
    // profile, one pass of sessions 22-29.
    let single = dagmap_nn::MapConfig {
        paint: cfg.paint.map(|p| dagmap_graph::PaintSnapConfig {
            along_m: 0.0,
            min_contrast: 12.0,
            passes: 1,
            ..p
        }),
        ..cfg.clone()
    };
    g.bench_function("400m_x_60m_crop_5cm_single_profile_paint", |b| {
        b.iter(|| in_rayon_pool(|| map_raster(&model, &img, &single, what)).expect("map"))
    });
    g.finish();

    // Side by side (session 29): the default model's one event header against the
    // ensemble's two on the same tracer (models/cpu-roi-events-ens), each with its map.json.
    let mut g = c.benchmark_group("map_event_headers");
    g.sample_size(10);
    for name in ["cpu-roi-events-real", "cpu-roi-events-ens"] {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../models")
            .join(name);
        let model = load_model(&dir, &dev).expect("model");
        let cfg = model_map_config(None, &model).expect("the model's map.json");
        g.bench_function(name, |b| {
            b.iter(|| in_rayon_pool(|| map_raster(&model, &img, &cfg, what)).expect("map"))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
