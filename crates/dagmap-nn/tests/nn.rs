//! The network's parts: AMSGrad against its published rule, gradient checks of the bilinear
//! sampler, regressions for the candle bugs we work around, shapes, checkpoints, and an overfit.

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use dagmap_geom::Polyline;
use dagmap_graph::{AttachOptions, LaneBoundary, LaneGraph};
use dagmap_nn::*;

fn cpu() -> Device {
    Device::Cpu
}

#[test]
fn amsgrad_follows_the_published_update_rule() {
    let x = Var::new(&[1.0f32, -2.0], &cpu()).unwrap();
    let cfg = AmsGradConfig {
        lr: 0.1,
        ..AmsGradConfig::default()
    };
    let mut opt = AmsGrad::new(vec![x.clone()], cfg).unwrap();
    // Gradients chosen so that v_t falls after step 2: vmax must keep the maximum.
    let grads = [[0.5f64, -1.0], [3.0, 0.2], [0.1, 0.1], [-0.4, 2.0]];
    let (mut m, mut v, mut vmax, mut theta) =
        ([0.0f64; 2], [0.0f64; 2], [0.0f64; 2], [1.0f64, -2.0]);
    for (t, g) in grads.iter().enumerate() {
        let gt = Tensor::new(&[g[0] as f32, g[1] as f32], &cpu()).unwrap();
        let loss = (x.as_tensor() * &gt).unwrap().sum_all().unwrap();
        opt.step(&loss.backward().unwrap()).unwrap();
        let t = (t + 1) as i32;
        for i in 0..2 {
            m[i] = 0.9 * m[i] + 0.1 * g[i];
            v[i] = 0.999 * v[i] + 0.001 * g[i] * g[i];
            vmax[i] = vmax[i].max(v[i]);
            let mhat = m[i] / (1.0 - 0.9f64.powi(t));
            let vhat = vmax[i] / (1.0 - 0.999f64.powi(t));
            theta[i] -= 0.1 * mhat / (vhat.sqrt() + 1e-8);
        }
        let got: Vec<f32> = x.as_tensor().to_vec1().unwrap();
        for i in 0..2 {
            assert!(
                (f64::from(got[i]) - theta[i]).abs() < 1e-5,
                "step {t}: {got:?} vs {theta:?}"
            );
        }
    }
    assert_eq!(opt.t, 4);
}

/// A loss of the sampled values with fixed random weights, for finite differences.
fn sampled_loss(f: &Tensor, gx: &Tensor, gy: &Tensor, w: &Tensor) -> Tensor {
    (bilinear_sample(f, gx, gy).unwrap() * w)
        .unwrap()
        .sum_all()
        .unwrap()
}

fn pseudo(n: usize, seed: u32) -> Vec<f32> {
    (0..n)
        .map(|k| {
            let x = ((k as u32).wrapping_mul(2_654_435_761) ^ seed.wrapping_mul(40503)) % 1000;
            x as f32 / 1000.0 - 0.5
        })
        .collect()
}

#[test]
fn bilinear_sampler_gradients_match_finite_differences() {
    let (c, h, w, p) = (2, 5, 6, 7);
    let f = Var::from_tensor(&Tensor::from_vec(pseudo(c * h * w, 1), (c, h, w), &cpu()).unwrap())
        .unwrap();
    // Points inside, near the edge and one outside (zero padding), none on a pixel centre.
    let xs = vec![1.3f32, 2.7, 0.2, 5.9, 3.33, -0.4, 4.1];
    let ys = vec![1.1f32, 3.6, 0.7, 4.2, 2.21, 2.0, 5.3];
    let gx = Var::from_tensor(&Tensor::new(xs.as_slice(), &cpu()).unwrap()).unwrap();
    let gy = Var::from_tensor(&Tensor::new(ys.as_slice(), &cpu()).unwrap()).unwrap();
    let wt = Tensor::from_vec(pseudo(c * p, 2), (c, p), &cpu()).unwrap();
    let loss = sampled_loss(f.as_tensor(), gx.as_tensor(), gy.as_tensor(), &wt);
    let grads = loss.backward().unwrap();
    let eps = 1e-3f32;
    let eval = |f: &Tensor, gx: &Tensor, gy: &Tensor| -> f64 {
        f64::from(sampled_loss(f, gx, gy, &wt).to_scalar::<f32>().unwrap())
    };
    // d/d features, every entry.
    let gf: Vec<f32> = grads
        .get(f.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let base: Vec<f32> = f.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
    for k in 0..base.len() {
        let mut a = base.clone();
        let mut b = base.clone();
        a[k] += eps;
        b[k] -= eps;
        let ta = Tensor::from_vec(a, (c, h, w), &cpu()).unwrap();
        let tb = Tensor::from_vec(b, (c, h, w), &cpu()).unwrap();
        let num = (eval(&ta, gx.as_tensor(), gy.as_tensor())
            - eval(&tb, gx.as_tensor(), gy.as_tensor()))
            / (2.0 * f64::from(eps));
        assert!(
            (num - f64::from(gf[k])).abs() < 2e-3,
            "d/df[{k}]: {num} vs {}",
            gf[k]
        );
    }
    // d/d grid, every point and axis.
    for (axis, var, vals) in [(0, &gx, &xs), (1, &gy, &ys)] {
        let g: Vec<f32> = grads.get(var.as_tensor()).unwrap().to_vec1().unwrap();
        for k in 0..p {
            let mut a = vals.clone();
            let mut b = vals.clone();
            a[k] += eps;
            b[k] -= eps;
            let (ta, tb) = (
                Tensor::new(a.as_slice(), &cpu()).unwrap(),
                Tensor::new(b.as_slice(), &cpu()).unwrap(),
            );
            let num = if axis == 0 {
                (eval(f.as_tensor(), &ta, gy.as_tensor())
                    - eval(f.as_tensor(), &tb, gy.as_tensor()))
                    / (2.0 * f64::from(eps))
            } else {
                (eval(f.as_tensor(), gx.as_tensor(), &ta)
                    - eval(f.as_tensor(), gx.as_tensor(), &tb))
                    / (2.0 * f64::from(eps))
            };
            assert!(
                (num - f64::from(g[k])).abs() < 5e-3,
                "d/dg{axis}[{k}]: {num} vs {}",
                g[k]
            );
        }
    }
}

#[test]
fn rotated_roi_samples_a_linear_field_exactly() {
    // f(x, y) = x + 2 y at pixel centres: bilinear interpolation reproduces it inside.
    let (h, w) = (20, 30);
    let v: Vec<f32> = (0..h * w)
        .map(|k| ((k % w) as f32 + 0.5) + 2.0 * ((k / w) as f32 + 0.5))
        .collect();
    let f = Tensor::from_vec(v, (1, h, w), &cpu()).unwrap();
    let anchor = Tensor::new(&[10.0f32, 9.0], &cpu()).unwrap();
    let theta = 0.6f64;
    let (gx, gy) = roi_points(&anchor, theta, 4, 6, true).unwrap();
    let s: Vec<f32> = bilinear_sample(&f, &gx, &gy)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let (xs, ys): (Vec<f32>, Vec<f32>) = (gx.to_vec1().unwrap(), gy.to_vec1().unwrap());
    for k in 0..s.len() {
        assert!((s[k] - (xs[k] + 2.0 * ys[k])).abs() < 1e-3, "{k}");
    }
    // The first column starts half a pixel ahead of the anchor, along theta.
    let dx = xs[0] - 10.0;
    let dy = ys[0] - 9.0;
    let along = dx * theta.cos() as f32 + dy * theta.sin() as f32;
    assert!((along - 0.5).abs() < 1e-5, "{along}");
}

#[test]
fn candle_workarounds_hold() {
    // 1. upsample_nearest2d backward assigns instead of adding: we upsample a copy.
    let x = Var::new(&[[[[1.0f32, 2.0], [3.0, 4.0]]]], &cpu()).unwrap();
    let up = x
        .as_tensor()
        .affine(1.0, 0.0)
        .unwrap()
        .upsample_nearest2d(4, 4)
        .unwrap();
    let loss = (up.sum_all().unwrap() + (x.as_tensor() * 2.0).unwrap().sum_all().unwrap()).unwrap();
    let g: Vec<f32> = loss
        .backward()
        .unwrap()
        .get(x.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(
        g,
        vec![6.0; 4],
        "each input feeds 4 outputs and itself twice"
    );
    // 2. softmax_last_dim has no backward: the composed softmax we use has one.
    let l = Var::new(&[0.3f32, -1.0, 2.0], &cpu()).unwrap();
    let wts = Tensor::new(&[1.0f32, 2.0, 3.0], &cpu()).unwrap();
    let s = candle_nn::ops::softmax(l.as_tensor(), 0).unwrap();
    let loss = (s * &wts).unwrap().sum_all().unwrap();
    let g: Vec<f32> = loss
        .backward()
        .unwrap()
        .get(l.as_tensor())
        .unwrap()
        .to_vec1()
        .unwrap();
    assert!(g.iter().map(|v| v.abs()).sum::<f32>() > 0.1, "{g:?}");
    // 3. BCE with logits overflows: our log-sigmoid and focal loss stay finite.
    let big = Tensor::new(&[-40.0f32, 40.0], &cpu()).unwrap();
    let ls: Vec<f32> = log_sigmoid(&big).unwrap().to_vec1().unwrap();
    assert!(
        ls.iter().all(|v| v.is_finite()) && (ls[0] + 40.0).abs() < 1e-3 && ls[1].abs() < 1e-6,
        "{ls:?}"
    );
    let logits = Tensor::new(&[60.0f32, -60.0, 0.0], &cpu()).unwrap();
    let (fl, fw) = focal(&logits, 1, 2.0).unwrap();
    assert!(
        fl.to_scalar::<f32>().unwrap().is_finite() && fw.to_scalar::<f32>().unwrap().is_finite()
    );
    // 4. conv2d backward fails on odd-parity sides: the network refuses them, image_tensor pads.
    let cfg = NetConfig {
        width: 4,
        feature_channels: 4,
        rnn_hidden: 4,
        ..NetConfig::default()
    };
    let vm = VarMap::new();
    let net = dagmapper(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &cpu())).unwrap();
    let odd = Tensor::zeros((1, 1, 36, 64), DType::F32, &cpu()).unwrap();
    assert!(net.features(&odd).is_err());
    let padded = image_tensor(&vec![0.5; 36 * 50], 50, 36, &cpu()).unwrap();
    assert_eq!(padded.dims(), &[1, 1, 64, 64]);
    let f = net.features(&padded).unwrap();
    let loss = f.fd.sum_all().unwrap();
    assert!(loss.backward().is_ok());
}

fn two_lines(w: usize) -> LaneGraph {
    let b = |id: u32, y: f64| {
        LaneBoundary::new(
            id,
            Polyline::from_xy(&[(2.0, y), (w as f64 - 2.0, y)]).unwrap(),
        )
    };
    LaneGraph::from_boundaries(&[b(0, 20.0), b(1, 44.0)], &AttachOptions::default()).unwrap()
}

fn two_line_image(w: usize, h: usize) -> Vec<f32> {
    (0..w * h)
        .map(|k| {
            let r = k / w;
            if r == 20 || r == 44 { 1.0 } else { 0.05 }
        })
        .collect()
}

#[test]
fn shapes_and_checkpoints() {
    let cfg = Config {
        net: NetConfig {
            width: 4,
            feature_channels: 4,
            rnn_hidden: 4,
            ..NetConfig::default()
        },
        ..Config::default()
    };
    let vm = VarMap::new();
    let net = dagmapper(&cfg.net, VarBuilder::from_varmap(&vm, DType::F32, &cpu())).unwrap();
    let img = image_tensor(&two_line_image(128, 64), 128, 64, &cpu()).unwrap();
    let f = net.features(&img).unwrap();
    assert_eq!(f.f.dims(), &[1, 4, 16, 32]);
    assert_eq!(f.d.dims(), &[1, 1, 16, 32]);
    let d: Vec<f32> = f.d.flatten_all().unwrap().to_vec1().unwrap();
    assert!(d.iter().all(|v| (0.0..=10.0).contains(v)));
    // A checkpoint round trip, then bad ones.
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    let mut opt = AmsGrad::new(sorted_vars(&vm), AmsGradConfig::default()).unwrap();
    let mut n = {
        let mut k = 0u32;
        move || {
            k += 1;
            ((k * 7919) % 100) as f64 / 50.0 - 1.0
        }
    };
    let sample = Sample {
        image: img.clone(),
        graph: two_lines(128),
    };
    train_step(&net, &mut opt, &sample, &cfg.train, 0, &mut n).unwrap();
    save_checkpoint(&dir, &vm, &opt, &cfg, 1).unwrap();
    let vm2 = VarMap::new();
    let _net2 = dagmapper(&cfg.net, VarBuilder::from_varmap(&vm2, DType::F32, &cpu())).unwrap();
    let mut opt2 = AmsGrad::new(sorted_vars(&vm2), AmsGradConfig::default()).unwrap();
    let st = load_checkpoint(&dir, &vm2, &cfg, Some(&mut opt2), &cpu()).unwrap();
    assert_eq!((st.step, opt2.t), (1, 1));
    for (name, v) in vm.data().lock().unwrap().iter() {
        let a: Vec<f32> = v.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        let b: Vec<f32> = vm2.data().lock().unwrap()[name]
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(a, b, "{name}");
    }
    // Another configuration.
    let other = Config {
        net: NetConfig {
            width: 8,
            ..cfg.net.clone()
        },
        ..cfg.clone()
    };
    let vm3 = VarMap::new();
    let _ = dagmapper(
        &other.net,
        VarBuilder::from_varmap(&vm3, DType::F32, &cpu()),
    )
    .unwrap();
    let e = load_checkpoint(&dir, &vm3, &other, None, &cpu()).unwrap_err();
    assert!(
        e.to_string().contains("another network configuration"),
        "{e}"
    );
    // Truncated weights.
    let wpath = dir.join("weights.safetensors");
    let bytes = std::fs::read(&wpath).unwrap();
    std::fs::write(&wpath, &bytes[..bytes.len() / 2]).unwrap();
    let e = load_checkpoint(&dir, &vm2, &cfg, None, &cpu()).unwrap_err();
    assert!(
        e.to_string().contains("weights.safetensors") && e.to_string().contains("ckpt"),
        "{e}"
    );
    // Missing directory.
    let e = load_checkpoint(&tmp.path().join("nope"), &vm2, &cfg, None, &cpu()).unwrap_err();
    assert!(matches!(e, NnError::Checkpoint { .. }), "{e}");
}

/// The ablations of the paper's Table 2 build networks without their part: no `state.*` and no
/// state channels (S), no recurrent `wh` convolutions (M), headers that read the image rather
/// than concat(F, D) (G), so the header losses never reach the backbone. Each trains a step and
/// maps an image.
#[test]
fn ablated_networks_lack_their_parts_and_still_train_and_map() {
    let base = NetConfig {
        width: 4,
        feature_channels: 4,
        rnn_hidden: 4,
        ..NetConfig::default()
    };
    let img = image_tensor(&two_line_image(128, 64), 128, 64, &cpu()).unwrap();
    let sample = Sample {
        image: img.clone(),
        graph: two_lines(128),
    };
    let variants = [
        (
            "G M",
            NetConfig {
                global_features: false,
                memory: false,
                ..base.clone()
            },
        ),
        (
            "M",
            NetConfig {
                memory: false,
                ..base.clone()
            },
        ),
        (
            "S",
            NetConfig {
                state: false,
                ..base.clone()
            },
        ),
        ("", base.clone()),
    ];
    for (ablated, net_cfg) in variants {
        assert_eq!(net_cfg.ablated(), ablated);
        let vm = VarMap::new();
        let net = dagmapper(&net_cfg, VarBuilder::from_varmap(&vm, DType::F32, &cpu())).unwrap();
        let names: Vec<String> = vm.data().lock().unwrap().keys().cloned().collect();
        let has = |part: &str| names.iter().any(|n| n.contains(part));
        assert_eq!(has("state."), net_cfg.state, "{ablated:?}: {names:?}");
        assert_eq!(has(".wh."), net_cfg.memory, "{ablated:?}");
        assert!(
            has("backbone.") && has("dt.") && has("position."),
            "{ablated:?}"
        );
        let f = net.features(&img).unwrap();
        let sampled = if net_cfg.global_features { 5 } else { 2 };
        assert_eq!(f.fd.dims(), &[1, sampled, 16, 32], "{ablated:?}");
        assert_eq!(
            net_cfg.header_channels(),
            sampled + if net_cfg.state { 3 } else { 0 }
        );
        // One step with the DT loss weighted 0: the backbone moves only if the header losses
        // reach it, which they must not without G.
        let train = TrainConfig {
            weights: [1.0, 100.0, 10.0, 0.0],
            ..TrainConfig::default()
        };
        let backbone = |vm: &VarMap| -> Vec<f32> {
            let data = vm.data().lock().unwrap();
            let mut keys: Vec<&String> =
                data.keys().filter(|k| k.starts_with("backbone.")).collect();
            keys.sort();
            keys.iter()
                .flat_map(|k| {
                    data[*k]
                        .as_tensor()
                        .flatten_all()
                        .unwrap()
                        .to_vec1::<f32>()
                        .unwrap()
                })
                .collect()
        };
        let before = backbone(&vm);
        let mut opt = AmsGrad::new(sorted_vars(&vm), AmsGradConfig::default()).unwrap();
        let mut n = || 0.0;
        let losses = train_step(&net, &mut opt, &sample, &train, 0, &mut n).unwrap();
        assert!(
            losses.steps > 0 && losses.total.is_finite(),
            "{ablated:?}: {losses:?}"
        );
        assert_eq!(
            losses.state == 0.0,
            !net_cfg.state,
            "{ablated:?}: {losses:?}"
        );
        assert_eq!(
            backbone(&vm) == before,
            !net_cfg.global_features,
            "{ablated:?}: the backbone moved iff the headers see F"
        );
        // Mapping runs; without state every vertex is Normal.
        let grid =
            dagmap_geom::BevGrid::new(dagmap_geom::Point2::new(0.0, 0.0), 0.1, 128, 64).unwrap();
        let starts = [dagmap_graph::Vertex::new(
            grid.world_from_pixel(dagmap_geom::Point2::new(2.0, 20.0)),
            0.0,
            dagmap_graph::VertexState::Normal,
        )];
        let out = map_image(
            &net,
            &two_line_image(128, 64),
            &grid,
            &MapConfig {
                extract: dagmap_graph::ExtractConfig {
                    recovery: false,
                    ..Default::default()
                },
                ..MapConfig::default()
            },
            Some(&starts),
            &cpu(),
        )
        .unwrap();
        if !net_cfg.state {
            assert!(
                out.graph
                    .vertices()
                    .iter()
                    .all(|v| v.state == dagmap_graph::VertexState::Normal)
            );
        }
    }
}

/// The DT baseline network predicts the DT at the input's resolution, and learns it: on two
/// painted lines its L2 loss falls below half its first value within 60 steps, and its
/// full-resolution target is 8 on a line and 0 from 32 px away.
#[test]
fn dt_baseline_network_predicts_and_learns_the_full_resolution_dt() {
    let cfg = NetConfig {
        kind: NetKind::DtBaseline,
        width: 4,
        blocks: 1,
        feature_channels: 4,
        dt_blocks: 1,
        ..NetConfig::default()
    };
    let vm = VarMap::new();
    let net = dt_net(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &cpu())).unwrap();
    let img = image_tensor(&two_line_image(128, 64), 128, 64, &cpu()).unwrap();
    assert_eq!(net.forward(&img).unwrap().dims(), &[1, 1, 64, 128]);
    let sample = Sample {
        image: img,
        graph: two_lines(128),
    };
    let t = full_res_dt_target(&sample.graph, 64, 128, &cpu()).unwrap();
    let t: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
    assert_eq!(t[20 * 128 + 64], FULL_RES_DT_PEAK);
    assert!(
        (t[28 * 128 + 64] - 6.0).abs() < 1e-5,
        "{}",
        t[28 * 128 + 64]
    );
    // 20 px from the nearest line: 8 (1 - 20 / 32), where D at H/4 (8 feature px) is 0.
    assert!((t[64] - 3.0).abs() < 1e-5, "{}", t[64]);
    let mut opt = AmsGrad::new(
        sorted_vars(&vm),
        AmsGradConfig {
            lr: 1e-2,
            ..AmsGradConfig::default()
        },
    )
    .unwrap();
    let train = TrainConfig::default();
    let first = train_dt_step(&net, &mut opt, &sample, &train).unwrap().dt;
    let mut last = first;
    for _ in 0..60 {
        last = train_dt_step(&net, &mut opt, &sample, &train).unwrap().dt;
    }
    assert!(last < 0.5 * first, "{first} -> {last}");
    // On a grid: the padding is cut off again.
    let grid = dagmap_geom::BevGrid::new(dagmap_geom::Point2::new(0.0, 0.0), 0.1, 120, 60).unwrap();
    let d = net.dt_on_grid(&vec![0.1; 120 * 60], &grid, &cpu()).unwrap();
    assert_eq!((d.width(), d.height()), (120, 60));
    assert!(net.dt_on_grid(&[0.0; 10], &grid, &cpu()).is_err());
}

/// Overfit one tiny window (two straight painted lines, 64 x 256 px): the total loss must fall
/// to under 40 % of its first value within 80 steps; after 120, mapping the image must find
/// both lines. (At 80 steps D's bands of the two lines, 8 px apart, can still touch at the
/// image's left edge, leaving one skeleton path with no free end there: whether they do
/// turned on the rounding of the convolutions' sums.)
#[test]
fn overfits_one_tiny_crop() {
    let t0 = std::time::Instant::now();
    let cfg = Config {
        net: NetConfig {
            width: 8,
            feature_channels: 8,
            rnn_hidden: 8,
            dt_blocks: 1,
            blocks: 1,
            ..NetConfig::default()
        },
        train: TrainConfig {
            lr: 3e-3,
            step_px: 16.0,
            boundaries_per_step: 2,
            init_noise_px: 0.5,
            ..TrainConfig::default()
        },
    };
    let vm = VarMap::new();
    let net = dagmapper(&cfg.net, VarBuilder::from_varmap(&vm, DType::F32, &cpu())).unwrap();
    // Seeded initialisation and a fixed variable order: the run is the same every time.
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    reinit(&vm, || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    })
    .unwrap();
    let mut opt = AmsGrad::new(
        sorted_vars(&vm),
        AmsGradConfig {
            lr: cfg.train.lr,
            ..AmsGradConfig::default()
        },
    )
    .unwrap();
    let img = image_tensor(&two_line_image(256, 64), 256, 64, &cpu()).unwrap();
    let sample = Sample {
        image: img,
        graph: two_lines(256),
    };
    let mut n = {
        let mut k = 0u32;
        move || {
            k += 1;
            ((k * 7919) % 100) as f64 / 50.0 - 1.0
        }
    };
    let mut first = None;
    let mut last = Vec::new();
    for step in 0..120 {
        let l = train_step(&net, &mut opt, &sample, &cfg.train, step, &mut n).unwrap();
        first.get_or_insert(l.total);
        last.push(l.total);
    }
    let first = first.unwrap();
    let tail: f64 = last[70..80].iter().sum::<f64>() / 10.0;
    eprintln!(
        "overfit: first {first:.3}, mean of steps 70-79 {tail:.3}, {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    assert!(tail < 0.4 * first, "first {first:.3}, last {tail:.3}");

    // Inference on the image it learned: the DT's skeleton ends start traces that follow both
    // lines (world frame of an identity-like grid: pixel (x, y) is world (x, -y)).
    let grid = dagmap_geom::BevGrid::new(dagmap_geom::Point2::new(0.0, 0.0), 1.0, 256, 64).unwrap();
    let out = map_image(
        &net,
        &two_line_image(256, 64),
        &grid,
        &MapConfig {
            extract: dagmap_graph::ExtractConfig {
                min_path_px: 16.0,
                recovery_min_px: 16.0,
                ..Default::default()
            },
            ..MapConfig::default()
        },
        None,
        &cpu(),
    )
    .unwrap();
    let gt = two_lines(256).world_from_grid_pixels(&grid).unwrap();
    let score = |g: &LaneGraph| {
        let mut ev = dagmap_metrics::Evaluator::new(dagmap_metrics::MetricsConfig {
            metres_per_pixel: 1.0,
            thresholds_px: vec![3.0],
            ..Default::default()
        })
        .unwrap();
        ev.add(g, &gt).unwrap();
        let r = ev.report();
        let t = r.at(3.0).unwrap();
        (t.precision.unwrap_or(0.0), t.recall.unwrap_or(0.0))
    };
    let (p, r) = score(&out.graph);
    let (dp, dr) = score(&dagmap_graph::dt_baseline(&out.dt, 6.0, 16.0, 2.0).unwrap());
    eprintln!(
        "overfit map: {} boundaries, P {p:.2} R {r:.2} at 3 px; DT baseline P {dp:.2} R {dr:.2}; {} initial vertices",
        out.graph.boundary_metas().len(),
        out.initial.len()
    );
    assert!(p > 0.8 && r > 0.8, "P {p:.2}, R {r:.2}");
}

#[test]
fn a_network_that_sees_no_line_maps_an_empty_graph() {
    // All weights zero: D = 0 everywhere, so no skeleton, no initial vertex, no boundary.
    let cfg = NetConfig {
        width: 4,
        feature_channels: 4,
        rnn_hidden: 4,
        ..NetConfig::default()
    };
    let net = dagmapper(&cfg, VarBuilder::zeros(DType::F32, &cpu())).unwrap();
    let grid = dagmap_geom::BevGrid::new(dagmap_geom::Point2::new(0.0, 0.0), 0.1, 128, 64).unwrap();
    let out = map_image(
        &net,
        &two_line_image(128, 64),
        &grid,
        &MapConfig::default(),
        None,
        &cpu(),
    )
    .unwrap();
    assert_eq!(out.graph.num_vertices(), 0);
    assert!(out.initial.is_empty());
    assert_eq!(
        dagmap_graph::dt_baseline(&out.dt, 6.0, 4.0, 1.0)
            .unwrap()
            .num_vertices(),
        0
    );
    // A wrong-sized image is an error, not a panic.
    assert!(map_image(&net, &[0.0; 10], &grid, &MapConfig::default(), None, &cpu()).is_err());
}

/// The backbone has the layers of `../shared/bench/torch_backbone.py`: at w = 16 with 16 output
/// channels that script's network has 395,904 parameters (counted layer by layer: convolutions
/// without bias, affine instance norms, 1x1 laterals without bias, a 3x3 head with bias).
#[test]
fn backbone_has_the_reference_parameter_count() {
    let cfg = NetConfig::default();
    assert_eq!((cfg.width, cfg.blocks, cfg.feature_channels), (16, 2, 16));
    let vm = VarMap::new();
    let _ = backbone(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &cpu())).unwrap();
    let n: usize = vm
        .all_vars()
        .iter()
        .map(|v| v.as_tensor().elem_count())
        .sum();
    assert_eq!(n, 395_904);
}

#[test]
fn the_state_header_reads_the_event_maps_only_with_both_headers() {
    let small = NetConfig {
        width: 4,
        feature_channels: 4,
        rnn_hidden: 4,
        ..NetConfig::default()
    };
    // Refused, the field named, without the event header (or without the state header).
    for cfg in [
        NetConfig {
            state_events: true,
            ..small.clone()
        },
        NetConfig {
            state_events: true,
            events: true,
            state: false,
            ..small.clone()
        },
    ] {
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("net.state_events"), "{e}");
    }
    let cfg = NetConfig {
        events: true,
        state_events: true,
        ..small.clone()
    };
    cfg.validate().unwrap();
    let vm = VarMap::new();
    let net = dagmapper(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &cpu())).unwrap();
    // Two input channels more than the other headers read: the fork and merge maps.
    let wx = vm.data().lock().unwrap()["state.rnn.wx.weight"]
        .as_tensor()
        .dims()
        .to_vec();
    assert_eq!(wx[1], cfg.header_channels() + 2);
    let img = image_tensor(&two_line_image(128, 64), 128, 64, &cpu()).unwrap();
    let parent = Tensor::new(&[4.0f32, 8.0], &cpu()).unwrap();
    let step = |feats: &Features| {
        let mut hidden = Hidden::default();
        net.position_and_state(
            feats,
            &parent,
            0.0,
            dagmap_graph::VertexState::Normal,
            &mut hidden,
        )
    };
    let (_, _, logits) = step(&net.features(&img).unwrap()).unwrap();
    assert_eq!(logits.unwrap().dims(), &[3]);
    // Features without the event maps cannot feed it.
    let e = step(&net.features_without_events(&img).unwrap()).unwrap_err();
    assert!(e.to_string().contains("state_events"), "{e}");
}

/// A network small enough for a test, with the event header and the paper's RoI labels.
fn small_event_net() -> NetConfig {
    NetConfig {
        width: 4,
        feature_channels: 4,
        rnn_hidden: 4,
        events: true,
        state_labels: StateLabels::Roi,
        ..NetConfig::default()
    }
}

#[test]
fn a_state_header_widened_for_the_event_maps_and_the_max_pool_starts_as_it_was() {
    let small = small_event_net();
    let e = NetConfig {
        state_max_pool: true,
        state: false,
        events: false,
        ..small.clone()
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(e.contains("net.state_max_pool"), "{e}");
    let old = Config {
        net: small.clone(),
        ..Config::default()
    };
    let vm = VarMap::new();
    let net = dagmapper(&old.net, VarBuilder::from_varmap(&vm, DType::F32, &cpu())).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    let opt = AmsGrad::new(sorted_vars(&vm), AmsGradConfig::default()).unwrap();
    save_checkpoint(&dir, &vm, &opt, &old, 1).unwrap();
    let new = Config {
        net: NetConfig {
            state_events: true,
            state_max_pool: true,
            ..small
        },
        ..Config::default()
    };
    new.net.validate().unwrap();
    let vm2 = VarMap::new();
    let net2 = dagmapper(&new.net, VarBuilder::from_varmap(&vm2, DType::F32, &cpu())).unwrap();
    let img = image_tensor(&two_line_image(128, 64), 128, 64, &cpu()).unwrap();
    let parent = Tensor::new(&[4.0f32, 8.0], &cpu()).unwrap();
    let logits = |net: &DagMapperNet| -> Vec<f32> {
        let feats = net.features(&img).unwrap();
        let mut hidden = Hidden::default();
        let mut all = Vec::new();
        // Two steps, so the ConvRNN's memory of the new channels counts too.
        for _ in 0..2 {
            let (_, _, l) = net
                .position_and_state(
                    &feats,
                    &parent,
                    0.3,
                    dagmap_graph::VertexState::Normal,
                    &mut hidden,
                )
                .unwrap();
            all.extend(l.unwrap().to_vec1::<f32>().unwrap());
        }
        all
    };
    // Before the initialisation the new header differs (its own random weights).
    let (a, fresh) = (logits(&net), logits(&net2));
    assert!(
        a.iter().zip(&fresh).any(|(x, y)| (x - y).abs() > 1e-3),
        "{a:?} against {fresh:?}"
    );
    init_from_checkpoint(&dir, &vm2, &new, &cpu()).unwrap();
    let out = vm2.data().lock().unwrap()["state.out.weight"]
        .as_tensor()
        .dims()
        .to_vec();
    assert_eq!(out, vec![3, 2 * new.net.rnn_hidden]);
    let b = logits(&net2);
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() < 1e-5, "{a:?} against {b:?}");
    }
}

#[test]
fn an_event_ensemble_takes_the_pixelwise_maximum_and_refuses_another_tracer() {
    let small = Config {
        net: small_event_net(),
        ..Config::default()
    };
    let tmp = tempfile::tempdir().unwrap();
    // A model, then the same tracer with its event header redrawn (as a second events_only
    // run would leave it), then a model with a tracer of its own.
    let vm = VarMap::new();
    dagmapper(&small.net, VarBuilder::from_varmap(&vm, DType::F32, &cpu())).unwrap();
    let opt = AmsGrad::new(sorted_vars(&vm), AmsGradConfig::default()).unwrap();
    let save = |name: &str, vm: &VarMap| {
        let dir = tmp.path().join(name);
        save_checkpoint(&dir, vm, &opt, &small, 1).unwrap();
        dir
    };
    let a = save("a", &vm);
    for (name, var) in vm.data().lock().unwrap().iter() {
        if name.starts_with("event.") {
            let t = var.as_tensor();
            var.set(&(t.affine(-3.0, 0.1).unwrap())).unwrap();
        }
    }
    let b = save("b", &vm);
    let vm_other = VarMap::new();
    dagmapper(
        &small.net,
        VarBuilder::from_varmap(&vm_other, DType::F32, &cpu()),
    )
    .unwrap();
    let other = save("other", &vm_other);

    let files = |d: &std::path::Path| ModelFiles::read_dir(d).unwrap();
    let out = tmp.path().join("ab");
    write_event_ensemble(&files(&a), &[files(&b)], &out).unwrap();
    let cfg = files(&out).config().unwrap();
    assert_eq!(cfg.net.extra_event_heads, 1);
    let sources = std::fs::read_to_string(out.join("ensemble.json")).unwrap();
    assert!(sources.contains("event2") && sources.contains(&files(&b).sha256()));
    let img = image_tensor(&two_line_image(128, 64), 128, 64, &cpu()).unwrap();
    let events = |d: &std::path::Path| -> Vec<f32> {
        let m = Model::load(d, &cpu()).unwrap();
        let e = m.net.features(&img).unwrap().events.unwrap();
        e.flatten_all().unwrap().to_vec1().unwrap()
    };
    let (ea, eb, eab) = (events(&a), events(&b), events(&out));
    assert!(ea.iter().zip(&eb).any(|(x, y)| (x - y).abs() > 1e-3));
    for ((x, y), m) in ea.iter().zip(&eb).zip(&eab) {
        assert!((x.max(*y) - m).abs() < 1e-6, "max({x}, {y}) = {m}");
    }

    // Another tracer is refused, naming a tensor outside the event header and the model.
    let e = write_event_ensemble(&files(&a), &[files(&other)], &tmp.path().join("ao"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("differs from the base") && e.contains("other"),
        "{e}"
    );
    assert!(!e.contains("tensor event."), "{e}");
    assert!(!tmp.path().join("ao").exists());
    // So is an existing folder, and an ensemble as a base.
    let e = write_event_ensemble(&files(&a), &[files(&b)], &out)
        .unwrap_err()
        .to_string();
    assert!(e.contains("already exists"), "{e}");
    let e = write_event_ensemble(&files(&out), &[files(&b)], &tmp.path().join("x"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("one event header"), "{e}");
    // Validation: extra heads need the event header.
    let e = NetConfig {
        events: false,
        extra_event_heads: 1,
        ..NetConfig::default()
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(e.contains("net.extra_event_heads"), "{e}");
}
