//! The custom CPU ops against candle's stock ops and against finite differences.

use candle_core::{DType, Device, Module, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use dagmap_nn::*;

/// Held by the tests that switch the process-wide [`set_fast_ops`], so that no two of them
/// interleave (a stock run inside another test's "fast" run would make it compare stock with
/// stock).
static FAST_OPS_FLAG: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn cpu() -> Device {
    Device::Cpu
}

fn pseudo(n: usize, seed: u32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(2654435761).wrapping_add(12345);
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s % 2000) as f32 / 1000.0 - 1.0
        })
        .collect()
}

fn max_abs(t: &Tensor) -> f32 {
    t.abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar()
        .unwrap()
}

/// The gradients of `sum(y * r)`.
fn weighted_grads(y: &Tensor, r: &Tensor) -> candle_core::backprop::GradStore {
    (y * r).unwrap().sum_all().unwrap().backward().unwrap()
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    max_abs(&(a - b).unwrap())
}

#[test]
fn im2col_convolution_matches_candle() {
    // (C, O, H, W, k, stride, pad): odd and even sides, strides 1 and 2, 1x1 and 3x3.
    for (i, &(c, o, h, w, k, s, p)) in [
        (3, 4, 9, 12, 3, 1, 1),
        (3, 4, 9, 12, 3, 2, 1),
        (2, 5, 8, 8, 1, 2, 0),
        (2, 5, 7, 6, 1, 1, 0),
        (1, 2, 10, 13, 3, 1, 0),
        (4, 3, 11, 5, 3, 2, 1),
    ]
    .iter()
    .enumerate()
    {
        let x = Tensor::from_vec(pseudo(c * h * w, i as u32), (1, c, h, w), &cpu()).unwrap();
        let wt =
            Tensor::from_vec(pseudo(o * c * k * k, 100 + i as u32), (o, c, k, k), &cpu()).unwrap();
        let b = Tensor::from_vec(pseudo(o, 200 + i as u32), o, &cpu()).unwrap();
        let ours = conv2d_im2col(&x, &wt, Some(&b), s, p).unwrap();
        let theirs = x
            .conv2d(&wt, p, s, 1, 1)
            .unwrap()
            .broadcast_add(&b.reshape((1, o, 1, 1)).unwrap())
            .unwrap();
        assert_eq!(ours.dims(), theirs.dims(), "case {i}");
        assert!(max_abs_diff(&ours, &theirs) < 1e-4, "case {i}");
    }
}

/// Central finite differences of `loss(params)` against its backward, for every element of
/// every parameter.
fn grad_check(params: &[Var], loss: impl Fn() -> Tensor, what: &str) {
    grad_check_with(params, loss, 1e-2, false, what)
}

/// [`grad_check`] with differences of step `eps`. With `kinks` (a loss through ReLUs) an
/// element also passes when the backward equals one of the one-sided differences: a ReLU's
/// kink inside `[-eps, eps]` bends the central difference, not the slope on its other side.
fn grad_check_with(params: &[Var], loss: impl Fn() -> Tensor, eps: f32, kinks: bool, what: &str) {
    let l = loss();
    let grads = l.backward().unwrap();
    for (pi, v) in params.iter().enumerate() {
        let g: Vec<f32> = grads
            .get(v.as_tensor())
            .unwrap_or_else(|| panic!("{what}: no gradient for parameter {pi}"))
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let base: Vec<f32> = v.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        let shape = v.as_tensor().shape().clone();
        for k in 0..base.len() {
            let at = |d: f32| {
                let mut b = base.clone();
                b[k] += d;
                v.set(&Tensor::from_vec(b, shape.clone(), &cpu()).unwrap())
                    .unwrap();
                f64::from(loss().to_scalar::<f32>().unwrap())
            };
            let (up, down) = (at(eps), at(-eps));
            let fd = (up - down) / (2.0 * f64::from(eps));
            let one_sided = if kinks {
                let mid = at(0.0);
                [(up - mid) / f64::from(eps), (mid - down) / f64::from(eps)]
            } else {
                [fd, fd]
            };
            v.set(&Tensor::from_vec(base.clone(), shape.clone(), &cpu()).unwrap())
                .unwrap();
            let an = f64::from(g[k]);
            let close = |d: f64| (d - an).abs() <= 2e-2 * d.abs().max(an.abs()).max(1.0);
            assert!(
                close(fd) || one_sided.into_iter().any(close),
                "{what}: parameter {pi}, element {k}: finite difference {fd} (one-sided \
                 {one_sided:?}), backward {an}"
            );
        }
    }
}

#[test]
fn im2col_convolution_gradients_match_finite_differences() {
    for &(k, s, p) in &[(3usize, 1usize, 1usize), (3, 2, 1), (1, 2, 0)] {
        let (c, o, h, w) = (2, 3, 6, 7);
        let x = Var::from_tensor(
            &Tensor::from_vec(pseudo(c * h * w, 1), (1, c, h, w), &cpu()).unwrap(),
        )
        .unwrap();
        let wt = Var::from_tensor(
            &Tensor::from_vec(pseudo(o * c * k * k, 2), (o, c, k, k), &cpu()).unwrap(),
        )
        .unwrap();
        let b = Var::from_tensor(&Tensor::from_vec(pseudo(o, 3), o, &cpu()).unwrap()).unwrap();
        let (_, _, ho, wo) = conv2d_im2col(x.as_tensor(), wt.as_tensor(), None, s, p)
            .unwrap()
            .dims4()
            .unwrap();
        let r = Tensor::from_vec(pseudo(o * ho * wo, 4), (1, o, ho, wo), &cpu()).unwrap();
        grad_check(
            &[x.clone(), wt.clone(), b.clone()],
            || {
                let y = conv2d_im2col(x.as_tensor(), wt.as_tensor(), Some(b.as_tensor()), s, p)
                    .unwrap();
                (y.sqr().unwrap() * &r).unwrap().sum_all().unwrap()
            },
            &format!("conv k {k} stride {s} pad {p}"),
        );
    }
}

#[test]
fn instance_norm_matches_group_norm_and_finite_differences() {
    let (c, h, w) = (3, 5, 4);
    let x =
        Var::from_tensor(&Tensor::from_vec(pseudo(c * h * w, 7), (1, c, h, w), &cpu()).unwrap())
            .unwrap();
    let g = Var::from_tensor(&Tensor::from_vec(pseudo(c, 8), c, &cpu()).unwrap()).unwrap();
    let b = Var::from_tensor(&Tensor::from_vec(pseudo(c, 9), c, &cpu()).unwrap()).unwrap();
    let ours = instance_norm(x.as_tensor(), g.as_tensor(), b.as_tensor(), 1e-5).unwrap();
    let gn = candle_nn::GroupNorm::new(g.as_tensor().clone(), b.as_tensor().clone(), c, c, 1e-5)
        .unwrap();
    let theirs = gn.forward(x.as_tensor()).unwrap();
    assert!(max_abs_diff(&ours, &theirs) < 1e-4);
    let r = Tensor::from_vec(pseudo(c * h * w, 10), (1, c, h, w), &cpu()).unwrap();
    grad_check(
        &[x.clone(), g.clone(), b.clone()],
        || {
            let y = instance_norm(x.as_tensor(), g.as_tensor(), b.as_tensor(), 1e-5).unwrap();
            (y.sqr().unwrap() * &r).unwrap().sum_all().unwrap()
        },
        "instance norm",
    );
}

/// (x, w, gamma, beta) for a fused convolution + instance norm of `c -> o` channels.
fn conv_in_inputs(c: usize, o: usize, h: usize, w: usize, k: usize, seed: u32) -> [Var; 4] {
    let t = |n: usize, shape: &[usize], s: u32| {
        Var::from_tensor(&Tensor::from_vec(pseudo(n, seed + s), shape, &cpu()).unwrap()).unwrap()
    };
    [
        t(c * h * w, &[1, c, h, w], 0),
        t(o * c * k * k, &[o, c, k, k], 1),
        t(o, &[o], 2),
        t(o, &[o], 3),
    ]
}

#[test]
fn fused_conv_instance_norm_gradients_match_finite_differences() {
    for &(k, s, p) in &[(3usize, 1usize, 1usize), (3, 2, 1), (1, 2, 0)] {
        let (c, o, h, w) = (2, 3, 6, 7);
        let [x, wt, g, b] = conv_in_inputs(c, o, h, w, k, 30);
        let (_, _, ho, wo) = conv_in_relu(
            x.as_tensor(),
            wt.as_tensor(),
            g.as_tensor(),
            b.as_tensor(),
            s,
            p,
            false,
            1e-5,
        )
        .unwrap()
        .dims4()
        .unwrap();
        let r = Tensor::from_vec(pseudo(o * ho * wo, 34), (1, o, ho, wo), &cpu()).unwrap();
        grad_check(
            &[x.clone(), wt.clone(), g.clone(), b.clone()],
            || {
                let (x, wt, g, b) = (x.as_tensor(), wt.as_tensor(), g.as_tensor(), b.as_tensor());
                let y = conv_in_relu(x, wt, g, b, s, p, false, 1e-5).unwrap();
                (y * &r).unwrap().sum_all().unwrap()
            },
            &format!("conv + instance norm, k {k} stride {s} pad {p}"),
        );
    }
}

#[test]
fn fused_conv_instance_norm_relu_matches_the_composed_ops() {
    // Big enough for several bands of the convolution; with and without the ReLU.
    for (i, &(c, o, h, w, k, s)) in [
        (16, 8, 40, 96, 3, 1),
        (8, 16, 48, 100, 3, 2),
        (16, 8, 30, 64, 1, 2),
    ]
    .iter()
    .enumerate()
    {
        for relu in [false, true] {
            let [x, wt, g, b] = conv_in_inputs(c, o, h, w, k, 40 + i as u32);
            let vars = [x.clone(), wt.clone(), g.clone(), b.clone()];
            let p = k / 2;
            let gn =
                candle_nn::GroupNorm::new(g.as_tensor().clone(), b.as_tensor().clone(), o, o, 1e-5)
                    .unwrap();
            let composed = {
                let y = gn
                    .forward(&x.as_tensor().conv2d(wt.as_tensor(), p, s, 1, 1).unwrap())
                    .unwrap();
                if relu { y.relu().unwrap() } else { y }
            };
            let fused = conv_in_relu(
                x.as_tensor(),
                wt.as_tensor(),
                g.as_tensor(),
                b.as_tensor(),
                s,
                p,
                relu,
                1e-5,
            )
            .unwrap();
            assert!(
                max_abs_diff(&fused, &composed) < 1e-4,
                "case {i}, relu {relu}: values"
            );
            let r =
                Tensor::from_vec(pseudo(fused.elem_count(), 50), fused.shape(), &cpu()).unwrap();
            let gf = weighted_grads(&fused, &r);
            let gc = weighted_grads(&composed, &r);
            for (j, v) in vars.iter().enumerate() {
                let (a, e) = (
                    gf.get(v.as_tensor()).unwrap(),
                    gc.get(v.as_tensor()).unwrap(),
                );
                let d = max_abs_diff(a, e);
                assert!(
                    d <= 1e-3 * max_abs(e).max(1.0),
                    "case {i}, relu {relu}, input {j}: off by {d}"
                );
            }
        }
    }
}

#[test]
fn fused_conv_gives_no_gradient_to_a_constant_input() {
    let [x, wt, g, b] = conv_in_inputs(1, 4, 8, 8, 3, 60);
    let image = x.as_tensor().detach();
    let y = conv_in_relu(
        &image,
        wt.as_tensor(),
        g.as_tensor(),
        b.as_tensor(),
        2,
        1,
        true,
        1e-5,
    )
    .unwrap();
    let grads = y.sum_all().unwrap().backward().unwrap();
    assert!(grads.get(&image).is_none());
    assert!(grads.get(wt.as_tensor()).is_some());
    let y = conv2d_im2col(&image, wt.as_tensor(), None, 2, 1).unwrap();
    let grads = y.sqr().unwrap().sum_all().unwrap().backward().unwrap();
    assert!(grads.get(&image).is_none());
    assert!(grads.get(wt.as_tensor()).is_some());
}

#[test]
fn add_relu_matches_the_composed_ops() {
    let n = 3 * 50 * 70;
    let a = Var::from_tensor(&Tensor::from_vec(pseudo(n, 70), (1, 3, 50, 70), &cpu()).unwrap())
        .unwrap();
    let b = Var::from_tensor(&Tensor::from_vec(pseudo(n, 71), (1, 3, 50, 70), &cpu()).unwrap())
        .unwrap();
    let r = Tensor::from_vec(pseudo(n, 72), (1, 3, 50, 70), &cpu()).unwrap();
    let fused = add_relu(a.as_tensor(), b.as_tensor()).unwrap();
    let composed = (a.as_tensor() + b.as_tensor()).unwrap().relu().unwrap();
    assert_eq!(max_abs_diff(&fused, &composed), 0.0);
    let gf = weighted_grads(&fused, &r);
    let gc = weighted_grads(&composed, &r);
    for v in [&a, &b] {
        assert_eq!(
            max_abs_diff(
                gf.get(v.as_tensor()).unwrap(),
                gc.get(v.as_tensor()).unwrap()
            ),
            0.0
        );
    }
    assert!(add_relu(a.as_tensor(), &r.narrow(3, 0, 69).unwrap()).is_err());
}

#[test]
fn backbone_with_custom_ops_matches_the_stock_ops_in_value_and_gradient() {
    let _flag = FAST_OPS_FLAG.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = NetConfig {
        width: 4,
        feature_channels: 4,
        ..NetConfig::default()
    };
    let vm = VarMap::new();
    let net = backbone(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &cpu())).unwrap();
    let x = Tensor::from_vec(pseudo(64 * 96, 11), (1, 1, 64, 96), &cpu()).unwrap();
    let run = |fast: bool| {
        set_fast_ops(fast);
        let y = net.forward(&x).unwrap();
        let loss = y.sqr().unwrap().sum_all().unwrap();
        let grads = loss.backward().unwrap();
        let gs: Vec<Tensor> = sorted_vars(&vm)
            .iter()
            .map(|v| grads.get(v.as_tensor()).unwrap().clone())
            .collect();
        (y, gs)
    };
    let (y_fast, g_fast) = run(true);
    let (y_stock, g_stock) = run(false);
    set_fast_ops(true);
    assert!(max_abs_diff(&y_fast, &y_stock) < 1e-3);
    for (k, (a, b)) in g_fast.iter().zip(&g_stock).enumerate() {
        let scale = max_abs(b);
        let d = max_abs_diff(a, b);
        assert!(
            d <= 1e-3 * scale.max(1.0),
            "parameter {k}: max diff {d}, scale {scale}"
        );
    }
}

/// Features `[3, 5, 6]` and 9 points: inside, near the edges, one outside (zero padding), none
/// on a pixel centre.
fn sampler_inputs() -> (Var, Var, Var) {
    let f = Var::from_tensor(&Tensor::from_vec(pseudo(3 * 5 * 6, 21), (3, 5, 6), &cpu()).unwrap())
        .unwrap();
    let xs = [1.3f32, 2.7, 0.2, 5.9, 3.33, -0.4, 4.1, 6.2, 0.45];
    let ys = [1.1f32, 3.6, 0.7, 4.2, 2.21, 2.0, 5.3, 1.7, -0.3];
    let gx = Var::from_tensor(&Tensor::new(&xs, &cpu()).unwrap()).unwrap();
    let gy = Var::from_tensor(&Tensor::new(&ys, &cpu()).unwrap()).unwrap();
    (f, gx, gy)
}

#[test]
fn fused_bilinear_sampler_matches_the_composed_one_in_value_and_gradient() {
    let (f, gx, gy) = sampler_inputs();
    let r = Tensor::from_vec(pseudo(3 * 9, 22), (3, 9), &cpu()).unwrap();
    type Sampler = fn(&Tensor, &Tensor, &Tensor) -> candle_core::Result<Tensor>;
    let run = |sample: Sampler| {
        let y = sample(f.as_tensor(), gx.as_tensor(), gy.as_tensor()).unwrap();
        let grads = weighted_grads(&y, &r);
        let g = |v: &Var| grads.get(v.as_tensor()).unwrap().clone();
        (y, [g(&f), g(&gx), g(&gy)])
    };
    let (y_fused, g_fused) = run(bilinear_sample_fused);
    let (y_stock, g_stock) = run(bilinear_sample_composed);
    assert_eq!(y_fused.dims(), [3, 9]);
    assert!(max_abs_diff(&y_fused, &y_stock) < 1e-6);
    for (what, a, b) in [
        ("d features", &g_fused[0], &g_stock[0]),
        ("d x", &g_fused[1], &g_stock[1]),
        ("d y", &g_fused[2], &g_stock[2]),
    ] {
        assert_eq!(a.dims(), b.dims(), "{what}");
        assert!(max_abs_diff(a, b) < 1e-5, "{what}");
        assert!(max_abs(a) > 0.0, "{what} is all zero");
    }
}

#[test]
fn fused_bilinear_sampler_gradients_match_finite_differences() {
    let (f, gx, gy) = sampler_inputs();
    let r = Tensor::from_vec(pseudo(3 * 9, 23), (3, 9), &cpu()).unwrap();
    // A loss quadratic in the samples, so d/dF depends on where the points are.
    grad_check(
        &[f.clone(), gx.clone(), gy.clone()],
        || {
            let y = bilinear_sample_fused(f.as_tensor(), gx.as_tensor(), gy.as_tensor()).unwrap();
            ((y.sqr().unwrap() + &y).unwrap() * &r)
                .unwrap()
                .sum_all()
                .unwrap()
        },
        "fused bilinear sampler",
    );
}

#[test]
fn upsample2_matches_nearest_upsampling_and_adds_its_gradient() {
    let (c, h, w) = (3, 5, 7);
    let x =
        Var::from_tensor(&Tensor::from_vec(pseudo(c * h * w, 80), (1, c, h, w), &cpu()).unwrap())
            .unwrap();
    let ours = upsample2(x.as_tensor()).unwrap();
    let theirs = x.as_tensor().upsample_nearest2d(2 * h, 2 * w).unwrap();
    assert_eq!(ours.dims(), [1, c, 2 * h, 2 * w]);
    assert_eq!(max_abs_diff(&ours, &theirs), 0.0);
    // x is used twice, so its gradient must be the sum of both uses (candle's own op assigns).
    let r = Tensor::from_vec(pseudo(4 * c * h * w, 81), (1, c, 2 * h, 2 * w), &cpu()).unwrap();
    let loss =
        ((&ours * &r).unwrap().sum_all().unwrap() + x.as_tensor().sum_all().unwrap()).unwrap();
    let got = loss.backward().unwrap().get(x.as_tensor()).unwrap().clone();
    let r4: Vec<f32> = r.flatten_all().unwrap().to_vec1().unwrap();
    let want: Vec<f32> = (0..c * h * w)
        .map(|i| {
            let (ch, y, xx) = (i / (h * w), (i / w) % h, i % w);
            let at = |dy: usize, dx: usize| r4[(ch * 2 * h + 2 * y + dy) * 2 * w + 2 * xx + dx];
            1.0 + at(0, 0) + at(0, 1) + at(1, 0) + at(1, 1)
        })
        .collect();
    let want = Tensor::from_vec(want, (1, c, h, w), &cpu()).unwrap();
    assert!(max_abs_diff(&got, &want) < 1e-5);
}

#[test]
fn fused_residual_block_matches_the_composed_layers() {
    let _flag = FAST_OPS_FLAG.lock().unwrap_or_else(|e| e.into_inner());
    // (C in, C out, H, W, stride): an identity shortcut, and a strided 1x1 ConvIn shortcut;
    // big enough for several bands of each convolution.
    for (i, &(cin, cout, h, w, stride)) in [(16, 16, 40, 96, 1), (8, 16, 48, 100, 2)]
        .iter()
        .enumerate()
    {
        let vm = VarMap::new();
        let block = res_block(
            cin,
            cout,
            stride,
            VarBuilder::from_varmap(&vm, DType::F32, &cpu()),
        )
        .unwrap();
        // Non-trivial affine parameters, so a swapped gamma / beta gradient would show.
        for (k, v) in sorted_vars(&vm).iter().enumerate() {
            let n = v.as_tensor().elem_count();
            let t =
                Tensor::from_vec(pseudo(n, 90 + k as u32), v.as_tensor().shape(), &cpu()).unwrap();
            v.set(&(t * 0.5).unwrap()).unwrap();
        }
        let x = Var::from_tensor(
            &Tensor::from_vec(pseudo(cin * h * w, 99), (1, cin, h, w), &cpu()).unwrap(),
        )
        .unwrap();
        let run = |fast: bool| {
            set_fast_ops(fast);
            let y = block.forward(x.as_tensor()).unwrap();
            let r = Tensor::from_vec(pseudo(y.elem_count(), 98), y.shape(), &cpu()).unwrap();
            let grads = weighted_grads(&y, &r);
            let mut gs = vec![grads.get(x.as_tensor()).unwrap().clone()];
            for v in sorted_vars(&vm) {
                gs.push(grads.get(v.as_tensor()).unwrap().clone());
            }
            (y, gs)
        };
        let (y_fast, g_fast) = run(true);
        let (y_stock, g_stock) = run(false);
        set_fast_ops(true);
        assert!(max_abs_diff(&y_fast, &y_stock) < 1e-4, "case {i}: values");
        for (k, (a, b)) in g_fast.iter().zip(&g_stock).enumerate() {
            let d = max_abs_diff(a, b);
            assert!(
                d <= 1e-3 * max_abs(b).max(1.0),
                "case {i}, gradient {k} (0 is the input): off by {d}"
            );
        }
    }
}

#[test]
fn fused_residual_block_gradients_match_finite_differences() {
    // (C in, C out, stride): an identity shortcut and a strided 1x1 ConvIn shortcut. Steps of
    // 1e-3, and one-sided differences allowed: on maps this small some perturbation always
    // crosses one of the ~300 ReLUs' kinks (measured: one-sided slopes -0.744 and -0.507 at
    // one input, the backward -0.507, candle's stock layers the same).
    for &(cin, cout, stride) in &[(3usize, 3usize, 1usize), (2, 3, 2)] {
        let (h, w) = (6, 8);
        let [x, wa, ga, ba] = conv_in_inputs(cin, cout, h, w, 3, 210);
        let [_, wb, gb, bb] = conv_in_inputs(cout, cout, h, w, 3, 220);
        let [_, ws, gs, bs] = conv_in_inputs(cin, cout, h, w, 1, 230);
        let short = stride != 1 || cin != cout;
        let (ho, wo) = (h.div_ceil(stride), w.div_ceil(stride));
        let r = Tensor::from_vec(pseudo(cout * ho * wo, 240), (1, cout, ho, wo), &cpu()).unwrap();
        let mut params = vec![
            x.clone(),
            wa.clone(),
            ga.clone(),
            ba.clone(),
            wb.clone(),
            gb.clone(),
            bb.clone(),
        ];
        if short {
            params.extend([ws.clone(), gs.clone(), bs.clone()]);
        }
        grad_check_with(
            &params,
            || {
                let t = |v: &Var| v.as_tensor().clone();
                let (wa, ga, ba, wb, gb, bb) = (t(&wa), t(&ga), t(&ba), t(&wb), t(&gb), t(&bb));
                let (ws, gs, bs) = (t(&ws), t(&gs), t(&bs));
                let y = res_block_fused(
                    x.as_tensor(),
                    [&wa, &ga, &ba],
                    [&wb, &gb, &bb],
                    short.then_some([&ws, &gs, &bs]),
                    stride,
                    1e-5,
                )
                .unwrap();
                (y * &r).unwrap().sum_all().unwrap()
            },
            1e-3,
            true,
            &format!("residual block {cin} -> {cout}, stride {stride}"),
        );
    }
}
