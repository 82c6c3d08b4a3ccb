//! Fused layers of the residual network, as candle custom ops with one-op backwards:
//!
//! - [`conv_in_relu`]: convolution, instance norm with its affine and an optional ReLU (the
//!   paper's "residual blocks (instance norm, ReLU, conv)", appendix "Network Architecture");
//! - [`add_relu`]: a residual block's `relu(y + shortcut)`.
//!
//! Composed from single ops, each layer's backward was a dozen graph edges, and candle seeds
//! every edge's gradient with a zeroed tensor of the activation's size before adding into it
//! (`backprop.rs`): ReLU's backward alone is six full-size ops. Here a layer's backward is one
//! op that reads the saved convolution output once per pass.

use crate::conv::{Geometry, conv_backward_packed, conv_forward};
use crate::ops::{channel_stats, conv_geometry, f32_slice, lane_sum};
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor, bail};
use rayon::prelude::*;
use std::sync::{Arc, OnceLock};

/// One convolution + instance norm layer over slices: geometry, output channels and
/// parameters (`w` `[O, C, k, k]`, `gamma` and `beta` `[O]`).
#[derive(Clone, Copy)]
struct Layer<'a> {
    g: Geometry,
    o: usize,
    w: &'a [f32],
    gamma: &'a [f32],
    beta: &'a [f32],
}

/// What a layer's forward keeps for its backward: the convolution's output `[O, Ho Wo]` and
/// each channel's mean and `1 / sqrt(var + eps)`.
struct Saved {
    z: Vec<f32>,
    stats: Vec<(f32, f32)>,
}

/// The affine of channel `c` folded with its statistics: `y = z * scale + shift`.
#[inline]
fn scale_shift(gamma: &[f32], beta: &[f32], c: usize, (mean, inv): (f32, f32)) -> (f32, f32) {
    let scale = inv * gamma[c];
    (scale, beta[c] - mean * scale)
}

impl Layer<'_> {
    fn check(&self, x: &[f32], what: &str) -> Result<()> {
        let g = &self.g;
        if x.len() != g.c * g.h * g.w
            || self.w.len() != self.o * g.c * g.k * g.k
            || self.gamma.len() != self.o
            || self.beta.len() != self.o
        {
            bail!(
                "{what}: {} inputs, {} weights and {} / {} affine parameters for {g:?} to {} channels",
                x.len(),
                self.w.len(),
                self.gamma.len(),
                self.beta.len(),
                self.o
            );
        }
        Ok(())
    }

    /// `y = relu?((z - mean) * inv_std * gamma + beta [+ residual])` with `z = conv(x, w)`.
    fn forward(
        &self,
        x: &[f32],
        eps: f64,
        relu: bool,
        residual: Option<&[f32]>,
    ) -> (Vec<f32>, Saved) {
        let z = conv_forward(x, self.w, self.o, &self.g); // [O, Ho Wo]
        let hw = z.len() / self.o;
        let mut y = vec![0f32; z.len()];
        let stats: Vec<(f32, f32)> = y
            .par_chunks_mut(hw)
            .zip(z.par_chunks(hw))
            .enumerate()
            .map(|(c, (dst, src))| {
                let st = channel_stats(src, eps);
                let (scale, shift) = scale_shift(self.gamma, self.beta, c, st);
                match residual {
                    Some(r) => {
                        let r = &r[c * hw..(c + 1) * hw];
                        for ((d, &v), &rv) in dst.iter_mut().zip(src).zip(r) {
                            let a = v * scale + shift + rv;
                            *d = if relu { a.max(0.0) } else { a };
                        }
                    }
                    None => {
                        for (d, &v) in dst.iter_mut().zip(src) {
                            let a = v * scale + shift;
                            *d = if relu { a.max(0.0) } else { a };
                        }
                    }
                }
                st
            })
            .collect();
        (y, Saved { z, stats })
    }

    /// Zeroes `g` where this layer's ReLU input (without a residual) was negative: the ReLU
    /// passes the gradient where its input is >= 0, as candle's does.
    fn relu_mask(&self, saved: &Saved, g: &mut [f32]) {
        let hw = saved.z.len() / self.o;
        g.par_chunks_mut(hw)
            .zip(saved.z.par_chunks(hw))
            .enumerate()
            .for_each(|(c, (gs, zs))| {
                let (scale, shift) = scale_shift(self.gamma, self.beta, c, saved.stats[c]);
                for (gv, &zv) in gs.iter_mut().zip(zs) {
                    if zv * scale + shift < 0.0 {
                        *gv = 0.0;
                    }
                }
            });
    }

    /// The instance norm's backward, in place: `g` (the gradient at the norm's output) becomes
    /// `dz`; returns `(dgamma, dbeta)`. Per channel, with `xhat = (z - mean) * inv_std`:
    /// `dbeta = sum g`, `dgamma = sum g xhat`,
    /// `dz = inv_std * gamma * (g - mean(g) - xhat * mean(g xhat))`.
    fn norm_backward(&self, saved: &Saved, g: &mut [f32]) -> (Vec<f32>, Vec<f32>) {
        let hw = saved.z.len() / self.o;
        let sums: Vec<(f32, f32)> = g
            .par_chunks_mut(hw)
            .zip(saved.z.par_chunks(hw))
            .enumerate()
            .map(|(c, (gs, zs))| {
                let (mean, inv) = saved.stats[c];
                let sg = lane_sum(gs, gs, |g, _| g);
                let sgx = lane_sum(gs, zs, |g, z| g * ((z - mean) * inv));
                let n = hw as f64;
                let (mg, mgx) = ((sg / n) as f32, (sgx / n) as f32);
                let k = inv * self.gamma[c];
                for (d, &zv) in gs.iter_mut().zip(zs) {
                    *d = k * (*d - mg - (zv - mean) * inv * mgx);
                }
                (sgx as f32, sg as f32)
            })
            .collect();
        sums.into_iter().unzip()
    }

    /// Number of parameters: `O C k k + 2 O`.
    fn n_params(g: &Geometry, o: usize) -> usize {
        o * g.c * g.k * g.k + 2 * o
    }

    /// The layer whose parameters are `params[..]` packed as `[w, gamma, beta]`.
    fn from_packed(g: Geometry, o: usize, params: &[f32]) -> Layer<'_> {
        let nw = o * g.c * g.k * g.k;
        Layer {
            g,
            o,
            w: &params[..nw],
            gamma: &params[nw..nw + o],
            beta: &params[nw + o..nw + 2 * o],
        }
    }
}

/// `y = relu?((conv(x, w) - mean) * inv_std * gamma + beta)` over (x, w, [gamma; beta]).
struct ConvIn {
    g: Geometry,
    o: usize,
    eps: f64,
    relu: bool,
    saved: OnceLock<Arc<Saved>>,
}

impl CustomOp3 for ConvIn {
    fn name(&self) -> &'static str {
        "dagmap-conv-in-relu"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
        sgb: &CpuStorage,
        lgb: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(sx, lx, self.name())?;
        let w = f32_slice(sw, lw, self.name())?;
        let gb = f32_slice(sgb, lgb, self.name())?;
        let (gamma, beta) = gb.split_at(gb.len() / 2);
        let layer = Layer {
            g: self.g,
            o: self.o,
            w,
            gamma,
            beta,
        };
        layer.check(x, self.name())?;
        let (y, saved) = layer.forward(x, self.eps, self.relu, None);
        if self.saved.set(Arc::new(saved)).is_err() {
            bail!("{}: the op ran twice", self.name());
        }
        let (ho, wo) = self.g.out_hw();
        Ok((CpuStorage::F32(y), Shape::from((1, self.o, ho, wo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        gb: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let Some(saved) = self.saved.get() else {
            bail!("{}: backward before forward", self.name());
        };
        let bwd = ConvInBwd {
            g: self.g,
            o: self.o,
            relu: self.relu,
            saved: Arc::clone(saved),
            gb: gb.flatten_all()?.to_vec1()?,
            need_dx: x.track_op(),
        };
        // [C H W + O C k k + 2 O]: dx (when x needs one), dw, then [dgamma; dbeta].
        let packed = x.apply_op3_no_bwd(w, &grad_res.contiguous()?, &bwd)?;
        let n = if bwd.need_dx { x.elem_count() } else { 0 };
        let dx = match bwd.need_dx {
            true => Some(packed.narrow(0, 0, n)?.reshape(x.shape())?),
            false => None,
        };
        let dw = packed.narrow(0, n, w.elem_count())?.reshape(w.shape())?;
        let dgb = packed
            .narrow(0, n + w.elem_count(), 2 * self.o)?
            .reshape(gb.shape())?;
        Ok((dx, Some(dw), Some(dgb)))
    }
}

/// The backward of [`ConvIn`] over (x, w, dy): the output gradient masked by the ReLU, the
/// instance norm's backward ([`Layer::norm_backward`]), then the convolution's gradients.
struct ConvInBwd {
    g: Geometry,
    o: usize,
    relu: bool,
    saved: Arc<Saved>,
    gb: Vec<f32>,
    /// Whether to compute dx: not for the network's input image.
    need_dx: bool,
}

impl CustomOp3 for ConvInBwd {
    fn name(&self) -> &'static str {
        "dagmap-conv-in-relu-bwd"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
        sg: &CpuStorage,
        lg: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(sx, lx, self.name())?;
        let w = f32_slice(sw, lw, self.name())?;
        let gy = f32_slice(sg, lg, self.name())?;
        let o = self.o;
        let (gamma, beta) = self.gb.split_at(self.gb.len() / 2);
        let layer = Layer {
            g: self.g,
            o,
            w,
            gamma,
            beta,
        };
        layer.check(x, self.name())?;
        if gy.len() != self.saved.z.len() {
            bail!(
                "{}: gradient of {} for {} outputs",
                self.name(),
                gy.len(),
                self.saved.z.len()
            );
        }
        let mut dz = gy.to_vec();
        if self.relu {
            layer.relu_mask(&self.saved, &mut dz);
        }
        let (dgamma, dbeta) = layer.norm_backward(&self.saved, &mut dz);
        let mut out = conv_backward_packed(x, &dz, w, o, &self.g, self.need_dx, 2 * o);
        let n = out.len();
        out[n - 2 * o..n - o].copy_from_slice(&dgamma);
        out[n - o..].copy_from_slice(&dbeta);
        Ok((CpuStorage::F32(out), Shape::from(n)))
    }
}

/// A whole residual block, `y = relu(b(relu(a(x))) + shortcut(x))` with `a`, `b` and the
/// optional shortcut each a convolution + instance norm, over (x, params): the parameters
/// packed as `[a, b, shortcut]`, each `[w, gamma, beta]`. One op each way, so none of the
/// block's inner activations or their gradients becomes a candle tensor or graph edge.
struct ResBlockOp {
    shape: BlockShape,
    eps: f64,
    saved: OnceLock<Arc<BlockSaved>>,
}

/// A residual block's layer geometries and its output channels.
#[derive(Clone, Copy)]
struct BlockShape {
    a: Geometry,
    b: Geometry,
    short: Option<Geometry>,
    o: usize,
}

/// What [`ResBlockOp`]'s forward keeps: each layer's [`Saved`] and `relu(a(x))`.
struct BlockSaved {
    a: Saved,
    ya: Vec<f32>,
    b: Saved,
    short: Option<Saved>,
}

impl BlockShape {
    /// The three layers over the packed parameters.
    fn layers<'p>(&self, params: &'p [f32]) -> Result<(Layer<'p>, Layer<'p>, Option<Layer<'p>>)> {
        let na = Layer::n_params(&self.a, self.o);
        let nb = Layer::n_params(&self.b, self.o);
        let ns = self.short.map_or(0, |g| Layer::n_params(&g, self.o));
        if params.len() != na + nb + ns {
            bail!(
                "dagmap-res-block: {} parameters for {na} + {nb} + {ns}",
                params.len()
            );
        }
        Ok((
            Layer::from_packed(self.a, self.o, &params[..na]),
            Layer::from_packed(self.b, self.o, &params[na..na + nb]),
            self.short
                .map(|g| Layer::from_packed(g, self.o, &params[na + nb..])),
        ))
    }
}

impl CustomOp2 for ResBlockOp {
    fn name(&self) -> &'static str {
        "dagmap-res-block"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sp: &CpuStorage,
        lp: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(sx, lx, self.name())?;
        let params = f32_slice(sp, lp, self.name())?;
        let shape = &self.shape;
        let (a, b, short) = shape.layers(params)?;
        a.check(x, self.name())?;
        if let Some(sh) = &short {
            sh.check(x, self.name())?;
        } else if shape.a.stride != 1 || shape.a.c != shape.o {
            bail!(
                "{}: an identity shortcut for {:?} to {}",
                self.name(),
                shape.a,
                shape.o
            );
        }
        let eps = self.eps;
        let ((ya, sa), short_out) = rayon::join(
            || a.forward(x, eps, true, None),
            || short.map(|sh| sh.forward(x, eps, false, None)),
        );
        b.check(&ya, self.name())?;
        let residual = short_out.as_ref().map_or(x, |(s, _)| s.as_slice());
        let (y, sb) = b.forward(&ya, eps, true, Some(residual));
        let saved = BlockSaved {
            a: sa,
            ya,
            b: sb,
            short: short_out.map(|(_, saved)| saved),
        };
        if self.saved.set(Arc::new(saved)).is_err() {
            bail!("{}: the op ran twice", self.name());
        }
        let (ho, wo) = shape.b.out_hw();
        Ok((CpuStorage::F32(y), Shape::from((1, shape.o, ho, wo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        params: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let Some(saved) = self.saved.get() else {
            bail!("{}: backward before forward", self.name());
        };
        let bwd = ResBlockBwd {
            shape: self.shape,
            saved: Arc::clone(saved),
            params: params.to_vec1()?,
            need_dx: x.track_op(),
        };
        // [C H W + P]: dx (when x needs one), then the parameters' gradients, packed alike.
        let packed = x.apply_op3_no_bwd(res, &grad_res.contiguous()?, &bwd)?;
        let n = if bwd.need_dx { x.elem_count() } else { 0 };
        let dx = match bwd.need_dx {
            true => Some(packed.narrow(0, 0, n)?.reshape(x.shape())?),
            false => None,
        };
        Ok((dx, Some(packed.narrow(0, n, params.elem_count())?)))
    }
}

/// The backward of [`ResBlockOp`] over (x, y, dy). With `g` the output gradient masked where
/// `y > 0`: `b`'s backward from `g` gives `d relu(a(x))`, masked by `a`'s ReLU, then `a`'s
/// backward; the shortcut's runs from `g` alongside (or `g` is added to dx as it is).
struct ResBlockBwd {
    shape: BlockShape,
    saved: Arc<BlockSaved>,
    params: Vec<f32>,
    need_dx: bool,
}

impl CustomOp3 for ResBlockBwd {
    fn name(&self) -> &'static str {
        "dagmap-res-block-bwd"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sy: &CpuStorage,
        ly: &Layout,
        sg: &CpuStorage,
        lg: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(sx, lx, self.name())?;
        let y = f32_slice(sy, ly, self.name())?;
        let gy = f32_slice(sg, lg, self.name())?;
        let (a, b, short) = self.shape.layers(&self.params)?;
        let sv = &*self.saved;
        if y.len() != gy.len() || y.len() != sv.b.z.len() || x.len() != a.g.c * a.g.h * a.g.w {
            bail!(
                "{}: sizes {}, {}, {}",
                self.name(),
                x.len(),
                y.len(),
                gy.len()
            );
        }
        // The final ReLU's gradient, shared by b's branch and the shortcut.
        let mut g = vec![0f32; gy.len()];
        g.par_chunks_mut(1 << 14)
            .zip(gy.par_chunks(1 << 14).zip(y.par_chunks(1 << 14)))
            .for_each(|(d, (gs, ys))| {
                for ((d, &gv), &yv) in d.iter_mut().zip(gs).zip(ys) {
                    *d = if yv > 0.0 { gv } else { 0.0 };
                }
            });
        let nx = if self.need_dx { x.len() } else { 0 };
        let branch_a = || {
            let mut dzb = g.clone();
            let (dgb, dbb) = b.norm_backward(&sv.b, &mut dzb);
            let packed_b = conv_backward_packed(&sv.ya, &dzb, b.w, b.o, &b.g, true, 0);
            let (dya, dwb) = packed_b.split_at(sv.ya.len());
            let mut dza = dya.to_vec();
            a.relu_mask(&sv.a, &mut dza);
            let (dga, dba) = a.norm_backward(&sv.a, &mut dza);
            let packed_a = conv_backward_packed(x, &dza, a.w, a.o, &a.g, self.need_dx, 0);
            let mut grads = packed_a; // [dx, dwa]
            for part in [&dga[..], &dba, dwb, &dgb, &dbb] {
                grads.extend_from_slice(part);
            }
            grads // [dx, dwa, dga, dba, dwb, dgb, dbb]
        };
        let branch_short = || {
            short.map(|sh| {
                let mut dzs = g.clone();
                let sv_s = sv.short.as_ref().expect("a shortcut saves its layer");
                let (dgs, dbs) = sh.norm_backward(sv_s, &mut dzs);
                let mut grads = conv_backward_packed(x, &dzs, sh.w, sh.o, &sh.g, self.need_dx, 0);
                grads.extend_from_slice(&dgs);
                grads.extend_from_slice(&dbs);
                grads // [dx, dws, dgs, dbs]
            })
        };
        let (mut out, short_grads) = rayon::join(branch_a, branch_short);
        let (dx, _) = out.split_at_mut(nx);
        match &short_grads {
            Some(sg) => {
                for (d, s) in dx.iter_mut().zip(&sg[..nx]) {
                    *d += s;
                }
                out.extend_from_slice(&sg[nx..]);
            }
            None => {
                for (d, s) in dx.iter_mut().zip(&g) {
                    *d += s;
                }
            }
        }
        let n = out.len();
        if n != nx + self.params.len() {
            bail!(
                "{}: {n} gradients for {} parameters",
                self.name(),
                self.params.len()
            );
        }
        Ok((CpuStorage::F32(out), Shape::from(n)))
    }
}

/// A residual block `relu(b(relu(a(x))) + shortcut(x))` of `[1, C, H, W]` f32 input, one op
/// each way on the CPU. `a`, `b` and `short` are each a convolution's `[O, C, k, k]` weights
/// (square kernel, padding `k / 2`) with the instance norm's `gamma` and `beta` (`[O]`); `a`
/// and the shortcut run at `stride`, `b` at 1; no shortcut means the identity.
pub fn res_block_fused(
    x: &Tensor,
    a: [&Tensor; 3],
    b: [&Tensor; 3],
    short: Option<[&Tensor; 3]>,
    stride: usize,
    eps: f64,
) -> Result<Tensor> {
    let what = "res_block_fused";
    let pad = |wt: &Tensor| -> Result<usize> { Ok(wt.dim(2)? / 2) };
    let (ga, o) = conv_geometry(x.dims(), a[0], stride, pad(a[0])?, what)?;
    let (ho, wo) = ga.out_hw();
    let (gb, _) = conv_geometry(&[1, o, ho, wo], b[0], 1, pad(b[0])?, what)?;
    let gs = match &short {
        Some(s) => Some(conv_geometry(x.dims(), s[0], stride, pad(s[0])?, what)?.0),
        None => None,
    };
    let mut parts = Vec::with_capacity(9);
    for layer in [Some(a), Some(b), short].into_iter().flatten() {
        if layer[0].dim(0)? != o || layer[1].dims() != [o] || layer[2].dims() != [o] {
            bail!(
                "res_block_fused: a layer of {:?} in a block of {o} channels",
                layer[0].dims()
            );
        }
        parts.push(layer[0].flatten_all()?);
        parts.push(layer[1].clone());
        parts.push(layer[2].clone());
    }
    let params = Tensor::cat(&parts, 0)?;
    x.contiguous()?.apply_op2(
        &params,
        ResBlockOp {
            shape: BlockShape {
                a: ga,
                b: gb,
                short: gs,
                o,
            },
            eps,
            saved: OnceLock::new(),
        },
    )
}

/// Convolution of a `[1, C, H, W]` image with `weight` `[O, C, k, k]` (square kernel, the same
/// stride and zero padding on both axes, no bias), then instance norm with the per-channel
/// affine `gamma`, `beta` (`[O]`; the same as `GroupNorm(O, O)`), then a ReLU if `relu`: one
/// op forward and one backward, on the CPU.
#[allow(clippy::too_many_arguments)]
pub fn conv_in_relu(
    x: &Tensor,
    weight: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    stride: usize,
    pad: usize,
    relu: bool,
    eps: f64,
) -> Result<Tensor> {
    let (g, o) = conv_geometry(x.dims(), weight, stride, pad, "conv_in_relu")?;
    if gamma.dims() != [o] || beta.dims() != [o] {
        bail!(
            "conv_in_relu: gamma {:?} and beta {:?} for {o} channels",
            gamma.dims(),
            beta.dims()
        );
    }
    let gb = Tensor::stack(&[gamma, beta], 0)?; // [2, O]
    x.contiguous()?.apply_op3(
        &weight.contiguous()?,
        &gb,
        ConvIn {
            g,
            o,
            eps,
            relu,
            saved: OnceLock::new(),
        },
    )
}

/// `relu(a + b)` of two same-shaped f32 tensors.
struct AddRelu;

impl CustomOp2 for AddRelu {
    fn name(&self) -> &'static str {
        "dagmap-add-relu"
    }

    fn cpu_fwd(
        &self,
        sa: &CpuStorage,
        la: &Layout,
        sb: &CpuStorage,
        lb: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let a = f32_slice(sa, la, self.name())?;
        let b = f32_slice(sb, lb, self.name())?;
        if la.shape() != lb.shape() {
            bail!(
                "{}: shapes {:?} and {:?}",
                self.name(),
                la.shape(),
                lb.shape()
            );
        }
        let mut y = vec![0f32; a.len()];
        y.par_chunks_mut(1 << 14)
            .zip(a.par_chunks(1 << 14).zip(b.par_chunks(1 << 14)))
            .for_each(|(d, (a, b))| {
                for ((d, a), b) in d.iter_mut().zip(a).zip(b) {
                    *d = (a + b).max(0.0);
                }
            });
        Ok((CpuStorage::F32(y), la.shape().clone()))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let g = grad_res.contiguous()?.apply_op3_no_bwd(a, b, &AddReluBwd)?;
        Ok((Some(g.clone()), Some(g)))
    }
}

/// The gradient of [`AddRelu`] over (dy, a, b): `dy` where `a + b >= 0`, else 0.
struct AddReluBwd;

impl CustomOp3 for AddReluBwd {
    fn name(&self) -> &'static str {
        "dagmap-add-relu-bwd"
    }

    fn cpu_fwd(
        &self,
        sg: &CpuStorage,
        lg: &Layout,
        sa: &CpuStorage,
        la: &Layout,
        sb: &CpuStorage,
        lb: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = f32_slice(sg, lg, self.name())?;
        let a = f32_slice(sa, la, self.name())?;
        let b = f32_slice(sb, lb, self.name())?;
        if g.len() != a.len() || a.len() != b.len() {
            bail!(
                "{}: sizes {}, {}, {}",
                self.name(),
                g.len(),
                a.len(),
                b.len()
            );
        }
        let mut d = vec![0f32; g.len()];
        d.par_chunks_mut(1 << 14)
            .zip(g.par_chunks(1 << 14))
            .zip(a.par_chunks(1 << 14).zip(b.par_chunks(1 << 14)))
            .for_each(|((d, g), (a, b))| {
                for (((d, g), a), b) in d.iter_mut().zip(g).zip(a).zip(b) {
                    *d = if a + b >= 0.0 { *g } else { 0.0 };
                }
            });
        Ok((CpuStorage::F32(d), lg.shape().clone()))
    }
}

/// `relu(a + b)` for two f32 tensors of one shape, one op each way on the CPU (a residual
/// block's join).
pub fn add_relu(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    if a.dims() != b.dims() {
        bail!("add_relu: shapes {:?} and {:?}", a.dims(), b.dims());
    }
    a.contiguous()?.apply_op2(&b.contiguous()?, AddRelu)
}

/// Nearest-neighbour x2 upsampling of `[1, C, H, W]` to `[1, C, 2H, 2W]`; its backward sums
/// each 2 x 2 block ([`SumPool2`]). candle's `upsample_nearest2d` backward is a grouped
/// convolution with a kernel of ones and, in candle 0.11, assigns where it should add.
struct Upsample2;

impl candle_core::CustomOp1 for Upsample2 {
    fn name(&self) -> &'static str {
        "dagmap-upsample2"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(storage, layout, self.name())?;
        let (_, c, h, w) = layout.shape().dims4()?;
        let mut y = vec![0f32; 4 * x.len()];
        y.par_chunks_mut(4 * h * w)
            .zip(x.par_chunks(h * w))
            .for_each(|(dst, src)| {
                for (pair, row) in dst.chunks_exact_mut(4 * w).zip(src.chunks_exact(w)) {
                    let (top, bottom) = pair.split_at_mut(2 * w);
                    for (d, &v) in top.chunks_exact_mut(2).zip(row) {
                        d.fill(v);
                    }
                    bottom.copy_from_slice(top);
                }
            });
        Ok((CpuStorage::F32(y), Shape::from((1, c, 2 * h, 2 * w))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad_res.contiguous()?.apply_op1_no_bwd(&SumPool2)?))
    }
}

/// The adjoint of [`Upsample2`]: `[1, C, 2H, 2W]` -> `[1, C, H, W]`, each output the sum of
/// its 2 x 2 block.
struct SumPool2;

impl candle_core::CustomOp1 for SumPool2 {
    fn name(&self) -> &'static str {
        "dagmap-sum-pool2"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = f32_slice(storage, layout, self.name())?;
        let (_, c, h2, w2) = layout.shape().dims4()?;
        let (h, w) = (h2 / 2, w2 / 2);
        let mut x = vec![0f32; c * h * w];
        x.par_chunks_mut(h * w)
            .zip(g.par_chunks(h2 * w2))
            .for_each(|(dst, src)| {
                for (row, pair) in dst.chunks_exact_mut(w).zip(src.chunks_exact(4 * w)) {
                    let (top, bottom) = pair.split_at(2 * w);
                    for ((d, t), b) in row
                        .iter_mut()
                        .zip(top.chunks_exact(2))
                        .zip(bottom.chunks_exact(2))
                    {
                        *d = t[0] + t[1] + b[0] + b[1];
                    }
                }
            });
        Ok((CpuStorage::F32(x), Shape::from((1, c, h, w))))
    }
}

/// Nearest-neighbour x2 upsampling of a `[1, C, H, W]` f32 tensor, one op each way on the
/// CPU (the feature network's decoder).
pub fn upsample2(x: &Tensor) -> Result<Tensor> {
    let (b, _, _, _) = x.dims4()?;
    if b != 1 {
        bail!("upsample2: batch {b}: only batch 1 is supported");
    }
    x.contiguous()?.apply_op1(Upsample2)
}
