//! One training step of the reference backbone (`../shared/bench/torch_backbone.py`: the same
//! layers, 395,904 parameters at w = 16): forward, MSE against a random target at H/4, backward,
//! AdamW, at 256 x 1024, w = 16, 16 output channels, 2 blocks per stage, on the threads candle
//! uses (`RAYON_NUM_THREADS`, default the physical cores). Stock candle ops and our custom ops
//! side by side in one run; the PyTorch twin is timed by the script above (docs/benchmarks.md).
//! Each step runs on a rayon worker ([`in_rayon_pool`]), as the `dagmap` CLI runs it.
//!
//! `cargo bench -p dagmap-nn --bench backbone`

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use criterion::{Criterion, criterion_group, criterion_main};
use dagmap_nn::{NetConfig, backbone, in_rayon_pool, set_fast_ops};

fn bench(c: &mut Criterion) {
    let dev = Device::Cpu;
    let cfg = NetConfig {
        width: 16,
        feature_channels: 16,
        blocks: 2,
        ..NetConfig::default()
    };
    let (h, w) = (256, 1024);
    let vm = VarMap::new();
    let net = backbone(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev)).expect("backbone");
    let x = Tensor::randn(0f32, 1.0, (1, 1, h, w), &dev).expect("input");
    let target = Tensor::randn(0f32, 1.0, (1, 16, h / 4, w / 4), &dev).expect("target");
    let mut opt = AdamW::new(
        vm.all_vars(),
        ParamsAdamW {
            lr: 1e-3,
            ..ParamsAdamW::default()
        },
    )
    .expect("optimizer");
    let mut g = c.benchmark_group("backbone_train_step_256x1024_w16");
    g.sample_size(10);
    for (name, fast) in [("stock_candle", false), ("custom_ops", true)] {
        set_fast_ops(fast);
        g.bench_function(name, |b| {
            b.iter(|| {
                in_rayon_pool(|| {
                    let y = net.forward(&x).expect("forward");
                    let loss = (y - &target)
                        .and_then(|d| d.sqr())
                        .and_then(|d| d.mean_all())
                        .expect("loss");
                    opt.backward_step(&loss).expect("step");
                })
            })
        });
    }
    set_fast_ops(true);
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
