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
use crate::ops::{channel_stats, f32_slice, lane_sum};
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor, bail};
use rayon::prelude::*;
use std::sync::{Arc, OnceLock};

/// What [`ConvIn`]'s forward keeps for its backward: the convolution's output `[O, Ho Wo]`
/// and each channel's mean and `1 / sqrt(var + eps)`.
struct Saved {
    z: Vec<f32>,
    stats: Vec<(f32, f32)>,
}

/// `y = relu?((conv(x, w) - mean) * inv_std * gamma + beta)` over (x, w, [gamma; beta]).
struct ConvIn {
    g: Geometry,
    o: usize,
    eps: f64,
    relu: bool,
    saved: OnceLock<Arc<Saved>>,
}

/// The affine of channel `c` folded with its statistics: `y = z * scale + shift`.
#[inline]
fn scale_shift(gamma: &[f32], beta: &[f32], c: usize, (mean, inv): (f32, f32)) -> (f32, f32) {
    let scale = inv * gamma[c];
    (scale, beta[c] - mean * scale)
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
        let g = &self.g;
        if x.len() != g.c * g.h * g.w || w.len() != self.o * g.c * g.k * g.k {
            bail!(
                "{}: {} inputs and {} weights for {g:?}",
                self.name(),
                x.len(),
                w.len()
            );
        }
        if gb.len() != 2 * self.o {
            bail!(
                "{}: {} affine parameters for {} channels",
                self.name(),
                gb.len(),
                self.o
            );
        }
        let (gamma, beta) = gb.split_at(self.o);
        let (ho, wo) = g.out_hw();
        let hw = ho * wo;
        let z = conv_forward(x, w, self.o, g); // [O, Ho Wo]
        let mut y = vec![0f32; z.len()];
        let (eps, relu) = (self.eps, self.relu);
        let stats: Vec<(f32, f32)> = y
            .par_chunks_mut(hw)
            .zip(z.par_chunks(hw))
            .enumerate()
            .map(|(c, (dst, src))| {
                let st = channel_stats(src, eps);
                let (scale, shift) = scale_shift(gamma, beta, c, st);
                for (d, &v) in dst.iter_mut().zip(src) {
                    let a = v * scale + shift;
                    *d = if relu { a.max(0.0) } else { a };
                }
                st
            })
            .collect();
        if self.saved.set(Arc::new(Saved { z, stats })).is_err() {
            bail!("{}: the op ran twice", self.name());
        }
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

/// The backward of [`ConvIn`] over (x, w, dy). Per channel, with `xhat = (z - mean) * inv_std`
/// and `g` the output gradient masked by the ReLU: `dbeta = sum g`, `dgamma = sum g xhat`,
/// `dz = inv_std * gamma * (g - mean(g) - xhat * mean(g xhat))`; then the convolution's
/// gradients of `dz`.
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
        let (o, relu) = (self.o, self.relu);
        let Saved { z, stats } = &*self.saved;
        if gy.len() != z.len() || self.gb.len() != 2 * o {
            bail!(
                "{}: gradient of {} for {} outputs",
                self.name(),
                gy.len(),
                z.len()
            );
        }
        let (gamma, beta) = self.gb.split_at(o);
        let hw = z.len() / o;
        let mut dz = vec![0f32; z.len()];
        let sums: Vec<(f32, f32)> = dz
            .par_chunks_mut(hw)
            .zip(gy.par_chunks(hw).zip(z.par_chunks(hw)))
            .enumerate()
            .map(|(c, (dst, (gs, zs)))| {
                let (mean, inv) = stats[c];
                let (scale, shift) = scale_shift(gamma, beta, c, stats[c]);
                if relu {
                    // The ReLU passes the gradient where its input is >= 0, as candle's does.
                    for ((d, &gv), &zv) in dst.iter_mut().zip(gs).zip(zs) {
                        *d = if zv * scale + shift < 0.0 { 0.0 } else { gv };
                    }
                } else {
                    dst.copy_from_slice(gs);
                }
                let sg = lane_sum(dst, dst, |g, _| g);
                let sgx = lane_sum(dst, zs, |g, z| g * ((z - mean) * inv));
                let n = hw as f64;
                let (mg, mgx) = ((sg / n) as f32, (sgx / n) as f32);
                let k = inv * gamma[c];
                for (d, &zv) in dst.iter_mut().zip(zs) {
                    *d = k * (*d - mg - (zv - mean) * inv * mgx);
                }
                (sgx as f32, sg as f32)
            })
            .collect();
        let mut out = conv_backward_packed(x, &dz, w, o, &self.g, self.need_dx, 2 * o);
        let n = out.len();
        for (c, &(dgamma, dbeta)) in sums.iter().enumerate() {
            out[n - 2 * o + c] = dgamma;
            out[n - o + c] = dbeta;
        }
        Ok((CpuStorage::F32(out), Shape::from(n)))
    }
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
    let (o, c, k, k2) = weight.dims4()?;
    let (b, cx, h, w) = x.dims4()?;
    if b != 1 || k != k2 || c != cx || gamma.dims() != [o] || beta.dims() != [o] {
        bail!(
            "conv_in_relu: weight {:?}, gamma {:?}, beta {:?} for input {:?}",
            weight.dims(),
            gamma.dims(),
            beta.dims(),
            x.dims()
        );
    }
    if stride == 0 || h + 2 * pad < k || w + 2 * pad < k {
        bail!("conv_in_relu: kernel {k}, stride {stride}, padding {pad} on {h} x {w}");
    }
    let g = Geometry {
        c,
        h,
        w,
        k,
        stride,
        pad,
    };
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
