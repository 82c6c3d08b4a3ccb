//! Fast CPU versions of the network's hot operations, as candle custom ops with backward
//! (`../shared/notes/candle-cpu.md`: stock candle's conv2d input gradient runs through a naive
//! `conv_transpose2d`, and instance norm as `GroupNorm(C, C)` reduces over a strided path):
//!
//! - [`conv2d_im2col`]: convolution as im2col and gemm, run in bands of output rows that stay
//!   in cache (`crate::conv`), one op each way (its backward gives dx and dw);
//! - [`instance_norm`]: per-channel normalisation and its affine in one op, with a fused
//!   one-pass backward giving dx, dw and db
//!   (`dx = inv_std * w * (g - mean(g) - xhat * mean(g * xhat))`);
//! - [`bilinear_sample_fused`]: the headers' bilinear crops and rotated RoI in one op whose
//!   backward gives the features' and the points' gradients in one pass (the stock version is
//!   four `index_select`s, each with a full-map scatter in its backward, and a dozen small ops).
//!
//! Whole layers and residual blocks built on these kernels are in `crate::fused`. All run on
//! the CPU only; callers fall back to the stock ops elsewhere.

use crate::conv::{Geometry, conv_backward_packed, conv_forward};
use candle_core::{
    CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor, bail,
};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

static FAST_OPS: AtomicBool = AtomicBool::new(true);

/// Use the custom ops on the CPU (the default) or candle's stock ones everywhere: the same
/// parameters and, up to rounding, the same results (for benchmarks and tests).
pub fn set_fast_ops(on: bool) {
    FAST_OPS.store(on, Ordering::Relaxed);
}

/// Whether the custom ops run for tensors on `device`.
pub fn fast_ops_on(device: &candle_core::Device) -> bool {
    device.is_cpu() && FAST_OPS.load(Ordering::Relaxed)
}

/// A convolution layer that runs [`conv2d_im2col`] on the CPU and candle's conv2d elsewhere;
/// its parameters are those of the wrapped `candle_nn::Conv2d` (same names in checkpoints).
pub struct Conv {
    inner: candle_nn::Conv2d,
    stride: usize,
    pad: usize,
}

impl Conv {
    /// Wrap a square-kernel convolution built with `cfg` (dilation 1, one group).
    pub fn new(inner: candle_nn::Conv2d, cfg: &candle_nn::Conv2dConfig) -> Self {
        Self {
            inner,
            stride: cfg.stride,
            pad: cfg.padding,
        }
    }

    /// The `[O, C, k, k]` weights.
    pub fn weight(&self) -> &Tensor {
        self.inner.weight()
    }

    /// Stride and zero padding, the same on both axes.
    pub fn stride_pad(&self) -> (usize, usize) {
        (self.stride, self.pad)
    }
}

impl candle_core::Module for Conv {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if fast_ops_on(x.device()) && x.rank() == 4 && x.dim(0)? == 1 {
            conv2d_im2col(
                x,
                self.inner.weight(),
                self.inner.bias(),
                self.stride,
                self.pad,
            )
        } else {
            self.inner.forward(x)
        }
    }
}

pub(crate) fn f32_slice<'a>(
    storage: &'a CpuStorage,
    layout: &Layout,
    what: &str,
) -> Result<&'a [f32]> {
    let CpuStorage::F32(v) = storage else {
        bail!("{what}: only f32 is supported");
    };
    if !layout.is_contiguous() {
        bail!("{what}: the input must be contiguous");
    }
    let n = layout.shape().elem_count();
    Ok(&v[layout.start_offset()..layout.start_offset() + n])
}

/// `[C, H, W]` -> `[C * k * k, Ho * Wo]`; row `c * k * k + ky * k + kx`.
struct Im2Col(Geometry);

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "dagmap-im2col"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.0;
        let x = f32_slice(storage, layout, self.name())?;
        let (ho, wo) = g.out_hw();
        let kk = g.k * g.k;
        let mut out = vec![0f32; g.c * kk * ho * wo];
        out.par_chunks_mut(ho * wo)
            .enumerate()
            .for_each(|(row, dst)| {
                let (c, ky, kx) = (row / kk, (row % kk) / g.k, row % g.k);
                let plane = &x[c * g.h * g.w..(c + 1) * g.h * g.w];
                for oy in 0..ho {
                    let Some(iy) = g.src(oy, ky, g.h) else {
                        continue;
                    };
                    let src_row = &plane[iy * g.w..(iy + 1) * g.w];
                    let dst_row = &mut dst[oy * wo..(oy + 1) * wo];
                    if g.stride == 1 {
                        // A shifted copy with zeros at the borders.
                        if let Some((lo, hi, s0)) = g.stride1_span(kx, wo) {
                            dst_row[lo..hi].copy_from_slice(&src_row[s0..s0 + (hi - lo)]);
                        }
                    } else {
                        for (ox, d) in dst_row.iter_mut().enumerate() {
                            if let Some(ix) = g.src(ox, kx, g.w) {
                                *d = src_row[ix];
                            }
                        }
                    }
                }
            });
        Ok((CpuStorage::F32(out), Shape::from((g.c * kk, ho * wo))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad_res.contiguous()?.apply_op1(Col2Im(self.0))?))
    }
}

/// The adjoint of [`Im2Col`]: `[C * k * k, Ho * Wo]` -> `[C, H, W]`, overlapping taps summed.
struct Col2Im(Geometry);

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "dagmap-col2im"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.0;
        let cols = f32_slice(storage, layout, self.name())?;
        let (ho, wo) = g.out_hw();
        let kk = g.k * g.k;
        let mut out = vec![0f32; g.c * g.h * g.w];
        out.par_chunks_mut(g.h * g.w)
            .enumerate()
            .for_each(|(c, plane)| {
                for ky in 0..g.k {
                    for kx in 0..g.k {
                        let row = c * kk + ky * g.k + kx;
                        let src = &cols[row * ho * wo..(row + 1) * ho * wo];
                        for oy in 0..ho {
                            let Some(iy) = g.src(oy, ky, g.h) else {
                                continue;
                            };
                            let dst_row = &mut plane[iy * g.w..(iy + 1) * g.w];
                            let src_row = &src[oy * wo..(oy + 1) * wo];
                            if g.stride == 1 {
                                if let Some((lo, hi, s0)) = g.stride1_span(kx, wo) {
                                    for (d, s) in
                                        dst_row[s0..s0 + (hi - lo)].iter_mut().zip(&src_row[lo..hi])
                                    {
                                        *d += s;
                                    }
                                }
                            } else {
                                for (ox, s) in src_row.iter().enumerate() {
                                    if let Some(ix) = g.src(ox, kx, g.w) {
                                        dst_row[ix] += s;
                                    }
                                }
                            }
                        }
                    }
                }
            });
        Ok((CpuStorage::F32(out), Shape::from((g.c, g.h, g.w))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad_res.contiguous()?.apply_op1(Im2Col(self.0))?))
    }
}

/// `im2col` of a `[1, C, H, W]` (or `[C, H, W]`) image for a `k x k` kernel: `[C k k, Ho Wo]`,
/// differentiable (its backward is `col2im`).
pub fn im2col(x: &Tensor, k: usize, stride: usize, pad: usize) -> Result<Tensor> {
    let x = match x.rank() {
        4 => x.squeeze(0)?,
        3 => x.clone(),
        r => bail!("im2col: expected [1, C, H, W] or [C, H, W], got rank {r}"),
    };
    let (c, h, w) = x.dims3()?;
    if stride == 0 || k == 0 || h + 2 * pad < k || w + 2 * pad < k {
        bail!("im2col: kernel {k}, stride {stride}, padding {pad} on {h} x {w}");
    }
    x.contiguous()?.apply_op1(Im2Col(Geometry {
        c,
        h,
        w,
        k,
        stride,
        pad,
    }))
}

/// A 2-D convolution of a `[1, C, H, W]` image with `weight` `[O, C, k, k]` (square kernel,
/// the same stride and zero padding on both axes), as `weight [O, C k k] x im2col(x)`.
pub fn conv2d_im2col(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    stride: usize,
    pad: usize,
) -> Result<Tensor> {
    let (g, o) = conv_geometry(x.dims(), weight, stride, pad, "conv2d_im2col")?;
    let y = x
        .contiguous()?
        .apply_op2(&weight.contiguous()?, Conv2d { g, o })?; // [1, O, Ho, Wo]
    match bias {
        Some(b) => y.broadcast_add(&b.reshape((1, o, 1, 1))?),
        None => Ok(y),
    }
}

/// The geometry of convolving an input of dims `x` (`[1, C, H, W]`) with `weight`
/// (`[O, C, k, k]`, square) at `stride` with zero padding `pad`, and `O`; errors name `what`.
pub(crate) fn conv_geometry(
    x: &[usize],
    weight: &Tensor,
    stride: usize,
    pad: usize,
    what: &str,
) -> Result<(Geometry, usize)> {
    let (o, c, k, k2) = weight.dims4()?;
    let &[b, cx, h, w] = x else {
        bail!("{what}: input {x:?}, expected [1, C, H, W]");
    };
    if b != 1 || k != k2 || c != cx {
        bail!("{what}: weight {:?} for input {x:?}", weight.dims());
    }
    if stride == 0 || h + 2 * pad < k || w + 2 * pad < k {
        bail!("{what}: kernel {k}, stride {stride}, padding {pad} on {h} x {w}");
    }
    let g = Geometry {
        c,
        h,
        w,
        k,
        stride,
        pad,
    };
    Ok((g, o))
}

/// A convolution of one image (`[1, C, H, W]` or `[C, H, W]`) with `[O, C, k, k]` weights,
/// run band by band (`crate::conv`); its backward gives both gradients in one op.
struct Conv2d {
    g: Geometry,
    o: usize,
}

impl Conv2d {
    fn check(&self, x: &[f32], w: &[f32]) -> Result<()> {
        let g = &self.g;
        if x.len() != g.c * g.h * g.w || w.len() != self.o * g.c * g.k * g.k {
            bail!(
                "dagmap-conv2d: {} inputs and {} weights for {g:?}",
                x.len(),
                w.len()
            );
        }
        Ok(())
    }
}

impl CustomOp2 for Conv2d {
    fn name(&self) -> &'static str {
        "dagmap-conv2d"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(sx, lx, self.name())?;
        let w = f32_slice(sw, lw, self.name())?;
        self.check(x, w)?;
        let (ho, wo) = self.g.out_hw();
        let y = conv_forward(x, w, self.o, &self.g);
        Ok((CpuStorage::F32(y), Shape::from((1, self.o, ho, wo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let g = grad_res.contiguous()?;
        let need_dx = x.track_op();
        let bwd = Conv2dBwd {
            g: self.g,
            o: self.o,
            need_dx,
        };
        // [C H W + O C k k]: dx (when x needs one), then dw.
        let packed = x.apply_op3_no_bwd(w, &g, &bwd)?;
        let n = if need_dx { x.elem_count() } else { 0 };
        let dx = match need_dx {
            true => Some(packed.narrow(0, 0, n)?.reshape(x.shape())?),
            false => None,
        };
        let dw = packed.narrow(0, n, w.elem_count())?.reshape(w.shape())?;
        Ok((dx, Some(dw)))
    }
}

/// The backward of [`Conv2d`] over (x, w, dy): `[dx, dw]` packed into one vector (`dw` alone
/// when x needs no gradient).
struct Conv2dBwd {
    g: Geometry,
    o: usize,
    need_dx: bool,
}

impl CustomOp3 for Conv2dBwd {
    fn name(&self) -> &'static str {
        "dagmap-conv2d-bwd"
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
        let op = Conv2d {
            g: self.g,
            o: self.o,
        };
        op.check(x, w)?;
        let (ho, wo) = self.g.out_hw();
        if gy.len() != self.o * ho * wo {
            bail!("{}: gradient of {} for {:?}", self.name(), gy.len(), self.g);
        }
        let packed = conv_backward_packed(x, gy, w, self.o, &self.g, self.need_dx, 0);
        let n = packed.len();
        Ok((CpuStorage::F32(packed), Shape::from(n)))
    }
}

/// `sum f(a[i], b[i])`: eight `f32` lanes over blocks of 1024 elements (which the compiler
/// vectorises), the blocks' sums added in `f64`.
#[inline]
pub(crate) fn lane_sum(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32 + Copy) -> f64 {
    const LANES: usize = 8;
    let mut total = 0f64;
    for (ca, cb) in a.chunks(1024).zip(b.chunks(1024)) {
        let mut acc = [0f32; LANES];
        let mut ia = ca.chunks_exact(LANES);
        let mut ib = cb.chunks_exact(LANES);
        for (xa, xb) in (&mut ia).zip(&mut ib) {
            for l in 0..LANES {
                acc[l] += f(xa[l], xb[l]);
            }
        }
        for (&xa, &xb) in ia.remainder().iter().zip(ib.remainder()) {
            acc[0] += f(xa, xb);
        }
        total += acc.iter().map(|&v| f64::from(v)).sum::<f64>();
    }
    total
}

/// Mean and `1 / sqrt(var + eps)` of one channel (two passes, blocks summed in `f64`).
pub(crate) fn channel_stats(src: &[f32], eps: f64) -> (f32, f32) {
    let n = src.len() as f64;
    let mean = (lane_sum(src, src, |v, _| v) / n) as f32;
    let var = lane_sum(src, src, |v, _| (v - mean) * (v - mean)) / n;
    (mean, (1.0 / (var + eps).sqrt()) as f32)
}

/// Instance norm with its per-channel affine, fused: `y = (x - mean) * inv_std * w + b` for
/// `x: [1, C, H, W]`, `w, b: [C]`. Its backward is one pass per channel over x and the output
/// gradient, giving all three gradients (see [`InstanceNormBwd`]).
struct InstanceNorm {
    eps: f64,
}

impl CustomOp3 for InstanceNorm {
    fn name(&self) -> &'static str {
        "dagmap-instance-norm"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
        sb: &CpuStorage,
        lb: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(sx, lx, self.name())?;
        let (w, b) = (
            f32_slice(sw, lw, self.name())?,
            f32_slice(sb, lb, self.name())?,
        );
        let dims = lx.shape().dims();
        let hw: usize = dims[2..].iter().product();
        let mut out = vec![0f32; x.len()];
        let eps = self.eps;
        out.par_chunks_mut(hw)
            .zip(x.par_chunks(hw))
            .enumerate()
            .for_each(|(c, (dst, src))| {
                let (m, inv) = channel_stats(src, eps);
                let (scale, shift) = (inv * w[c], b[c] - m * inv * w[c]);
                for (d, &v) in dst.iter_mut().zip(src) {
                    *d = v * scale + shift;
                }
            });
        Ok((CpuStorage::F32(out), lx.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let dims = x.dims().to_vec();
        let (c, hw) = (dims[1], dims[2..].iter().product::<usize>());
        let g = grad_res.contiguous()?;
        // [C H W + 2 C]: dx, then dw, then db.
        let packed = x.apply_op3_no_bwd(w, &g, &InstanceNormBwd { eps: self.eps })?;
        let dx = packed.narrow(0, 0, c * hw)?.reshape(dims)?;
        let dw = packed.narrow(0, c * hw, c)?;
        let db = packed.narrow(0, c * hw + c, c)?;
        Ok((Some(dx), Some(dw), Some(db)))
    }
}

/// The backward of [`InstanceNorm`] as one op over (x, w, g): per channel, with
/// `xhat = (x - mean) * inv_std`, `db = sum g`, `dw = sum g xhat` and
/// `dx = inv_std * w * (g - mean(g) - xhat * mean(g xhat))`, packed as `[dx, dw, db]`.
struct InstanceNormBwd {
    eps: f64,
}

impl CustomOp3 for InstanceNormBwd {
    fn name(&self) -> &'static str {
        "dagmap-instance-norm-bwd"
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
        let g = f32_slice(sg, lg, self.name())?;
        let dims = lx.shape().dims();
        let (c, hw) = (dims[1], dims[2..].iter().product::<usize>());
        if g.len() != x.len() || w.len() != c {
            bail!("{}: gradient or weight does not fit {dims:?}", self.name());
        }
        let mut out = vec![0f32; c * hw + 2 * c];
        let (dx, dwb) = out.split_at_mut(c * hw);
        let eps = self.eps;
        let sums: Vec<(f32, f32)> = dx
            .par_chunks_mut(hw)
            .zip(x.par_chunks(hw).zip(g.par_chunks(hw)))
            .enumerate()
            .map(|(ch, (dst, (xs, gs)))| {
                let (m, inv) = channel_stats(xs, eps);
                let (mut sg, mut sgx) = (0f64, 0f64);
                for (&xv, &gv) in xs.iter().zip(gs) {
                    sg += f64::from(gv);
                    sgx += f64::from(gv) * f64::from((xv - m) * inv);
                }
                let n = hw as f64;
                let (mg, mgx) = ((sg / n) as f32, (sgx / n) as f32);
                let k = inv * w[ch];
                for ((d, &xv), &gv) in dst.iter_mut().zip(xs).zip(gs) {
                    *d = k * (gv - mg - (xv - m) * inv * mgx);
                }
                (sgx as f32, sg as f32)
            })
            .collect();
        for (ch, (dw, db)) in sums.into_iter().enumerate() {
            dwb[ch] = dw;
            dwb[c + ch] = db;
        }
        Ok((CpuStorage::F32(out), Shape::from(c * hw + 2 * c)))
    }
}

/// Instance norm of `[1, C, H, W]` with a per-channel affine (`weight`, `bias`: `[C]`), the
/// same as `GroupNorm(C, C)`.
pub fn instance_norm(x: &Tensor, weight: &Tensor, bias: &Tensor, eps: f64) -> Result<Tensor> {
    let (b, c, _, _) = x.dims4()?;
    if b != 1 {
        bail!("instance_norm: batch {b}: only batch 1 is supported");
    }
    if weight.dims() != [c] || bias.dims() != [c] {
        bail!(
            "instance_norm: weight {:?} and bias {:?} for {c} channels",
            weight.dims(),
            bias.dims()
        );
    }
    x.contiguous()?.apply_op3(
        &weight.contiguous()?,
        &bias.contiguous()?,
        InstanceNorm { eps },
    )
}

/// The four bilinear taps of a sample at continuous pixel coordinates `(x, y)` (pixel `(c, r)`
/// covers `[c, c+1) x [r, r+1)`) on an `h x w` map: for each tap its flat index (`None` outside
/// the map, which reads as zero), its weight, and the weight's derivatives by x and by y.
#[inline]
fn taps(x: f32, y: f32, h: usize, w: usize) -> [(Option<usize>, f32, f32, f32); 4] {
    let (x, y) = (x - 0.5, y - 0.5);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (cx, cy) = (x0 as i64, y0 as i64);
    let at = |dx: i64, dy: i64| {
        let (c, r) = (cx + dx, cy + dy);
        (c >= 0 && r >= 0 && (c as usize) < w && (r as usize) < h)
            .then(|| r as usize * w + c as usize)
    };
    [
        (at(0, 0), (1.0 - fx) * (1.0 - fy), -(1.0 - fy), -(1.0 - fx)),
        (at(1, 0), fx * (1.0 - fy), 1.0 - fy, -fx),
        (at(0, 1), (1.0 - fx) * fy, -fy, 1.0 - fx),
        (at(1, 1), fx * fy, fy, fx),
    ]
}

/// Bilinear sampling of `[C, H, W]` at the points `[2, P]` (x row, then y row) -> `[C, P]`.
struct BilinearSample;

impl candle_core::CustomOp2 for BilinearSample {
    fn name(&self) -> &'static str {
        "dagmap-bilinear-sample"
    }

    fn cpu_fwd(
        &self,
        sf: &CpuStorage,
        lf: &Layout,
        sp: &CpuStorage,
        lp: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let f = f32_slice(sf, lf, self.name())?;
        let pts = f32_slice(sp, lp, self.name())?;
        let (c, h, w) = lf.shape().dims3()?;
        let p = pts.len() / 2;
        let (xs, ys) = pts.split_at(p);
        let taps: Vec<_> = xs.iter().zip(ys).map(|(&x, &y)| taps(x, y, h, w)).collect();
        let mut out = vec![0f32; c * p];
        let plane = h * w;
        let body = |(ch, dst): (usize, &mut [f32])| {
            let src = &f[ch * plane..(ch + 1) * plane];
            for (d, t) in dst.iter_mut().zip(&taps) {
                *d = t
                    .iter()
                    .map(|&(i, wt, _, _)| i.map_or(0.0, |i| wt * src[i]))
                    .sum();
            }
        };
        // Small RoIs (the headers' crops are a few hundred points) run serially: a rayon split
        // costs more than the work.
        if c * p >= 1 << 15 {
            out.par_chunks_mut(p).enumerate().for_each(body);
        } else {
            out.chunks_mut(p).enumerate().for_each(body);
        }
        Ok((CpuStorage::F32(out), Shape::from((c, p))))
    }

    fn bwd(
        &self,
        f: &Tensor,
        pts: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (c, h, w) = f.dims3()?;
        let p = pts.dim(1)?;
        // [C H W + 2 P]: d features, then d x, then d y.
        let packed = f.apply_op3_no_bwd(pts, &grad_res.contiguous()?, &BilinearSampleBwd)?;
        let df = packed.narrow(0, 0, c * h * w)?.reshape((c, h, w))?;
        let dp = packed.narrow(0, c * h * w, 2 * p)?.reshape((2, p))?;
        Ok((Some(df), Some(dp)))
    }
}

/// The backward of [`BilinearSample`] over (features, points, output gradient): the features'
/// gradient scatters each output gradient to its four taps with their weights; a point's
/// gradient is the sum over channels of the output gradient times the weights' derivatives
/// times the tapped features. Packed as `[dF, dx, dy]`.
struct BilinearSampleBwd;

impl CustomOp3 for BilinearSampleBwd {
    fn name(&self) -> &'static str {
        "dagmap-bilinear-sample-bwd"
    }

    fn cpu_fwd(
        &self,
        sf: &CpuStorage,
        lf: &Layout,
        sp: &CpuStorage,
        lp: &Layout,
        sg: &CpuStorage,
        lg: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let f = f32_slice(sf, lf, self.name())?;
        let pts = f32_slice(sp, lp, self.name())?;
        let g = f32_slice(sg, lg, self.name())?;
        let (c, h, w) = lf.shape().dims3()?;
        let p = pts.len() / 2;
        if g.len() != c * p {
            bail!("{}: gradient {:?} for {c} x {p}", self.name(), lg.shape());
        }
        let (xs, ys) = pts.split_at(p);
        let taps: Vec<_> = xs.iter().zip(ys).map(|(&x, &y)| taps(x, y, h, w)).collect();
        let plane = h * w;
        let mut out = vec![0f32; c * plane + 2 * p];
        let (df, dp) = out.split_at_mut(c * plane);
        // Per channel: its plane of dF, and its share of dx and dy.
        let body = |(ch, dst): (usize, &mut [f32])| -> Vec<f32> {
            let src = &f[ch * plane..(ch + 1) * plane];
            let gs = &g[ch * p..(ch + 1) * p];
            let mut dxy = vec![0f32; 2 * p];
            for (k, (t, &gv)) in taps.iter().zip(gs).enumerate() {
                let (mut sx, mut sy) = (0f32, 0f32);
                for &(i, wt, wx, wy) in t {
                    if let Some(i) = i {
                        dst[i] += wt * gv;
                        sx += wx * src[i];
                        sy += wy * src[i];
                    }
                }
                dxy[k] = sx * gv;
                dxy[p + k] = sy * gv;
            }
            dxy
        };
        let parts: Vec<Vec<f32>> = if c * p >= 1 << 15 {
            df.par_chunks_mut(plane).enumerate().map(body).collect()
        } else {
            df.chunks_mut(plane).enumerate().map(body).collect()
        };
        for part in parts {
            for (d, v) in dp.iter_mut().zip(part) {
                *d += v;
            }
        }
        Ok((CpuStorage::F32(out), Shape::from(c * plane + 2 * p)))
    }
}

/// [`crate::bilinear_sample`] as one custom op with a fused backward (CPU, f32): `features`
/// `[C, H, W]` at the points `(gx, gy)` (`[P]` each) -> `[C, P]`, differentiable with respect to
/// the features and the points, zero outside the map.
pub fn bilinear_sample_fused(features: &Tensor, gx: &Tensor, gy: &Tensor) -> Result<Tensor> {
    let pts = Tensor::stack(&[gx, gy], 0)?.contiguous()?; // [2, P]
    features.contiguous()?.apply_op2(&pts, BilinearSample)
}
