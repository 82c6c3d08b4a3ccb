//! The convolution kernels behind [`crate::conv2d_im2col`]: im2col and gemm, in bands.
//!
//! The output rows are cut into bands of about [`BAND_FLOATS`] column entries. Each band's
//! im2col columns go to a scratch buffer that stays in the core's cache, and one
//! single-threaded gemm per band turns them into output. The bands run in parallel on rayon.
//! So no `[C k k, Ho Wo]` matrix is ever materialised: it was 9x the input for a 3x3 kernel,
//! written once and read again from memory. Nor is a gemm split across threads: our gemms are
//! short and wide (`O` of 16 to 64 rows), and gemm's own split of them scaled badly.
//!
//! The backward runs band by band in the same way:
//! - the weight gradient `dY [O, n] x cols^T [n, C k k]` accumulates per thread and is summed
//!   at the end;
//! - the input gradient `W^T [C k k, O] x dY [O, n]` is scattered (col2im) into a private
//!   strip of input rows per band. The strips are then added into `dX`, one channel plane per
//!   task, so no two threads ever write the same memory.

use rayon::prelude::*;

/// About how many `f32`s one band's im2col scratch holds (256 KiB), so that it stays in L2.
const BAND_FLOATS: usize = 64 * 1024;

/// Geometry of a square-kernel convolution over one `[C, H, W]` image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Geometry {
    pub(crate) c: usize,
    pub(crate) h: usize,
    pub(crate) w: usize,
    pub(crate) k: usize,
    pub(crate) stride: usize,
    pub(crate) pad: usize,
}

impl Geometry {
    /// Output height and width.
    pub(crate) fn out_hw(&self) -> (usize, usize) {
        (
            (self.h + 2 * self.pad - self.k) / self.stride + 1,
            (self.w + 2 * self.pad - self.k) / self.stride + 1,
        )
    }

    /// Rows of the im2col matrix: `C k k`.
    fn ckk(&self) -> usize {
        self.c * self.k * self.k
    }

    /// A 1x1 convolution at stride 1 without padding: the input is its own im2col matrix.
    fn pointwise(&self) -> bool {
        self.k == 1 && self.stride == 1 && self.pad == 0
    }

    /// At stride 1, kernel column `kx` reads input column `ox + kx - pad` for the output
    /// columns `lo..hi`: returns `(lo, hi, lo + kx - pad)`, or `None` when no column is inside.
    #[inline]
    pub(crate) fn stride1_span(&self, kx: usize, wo: usize) -> Option<(usize, usize, usize)> {
        let lo = self.pad.saturating_sub(kx);
        let hi = (self.w + self.pad).saturating_sub(kx).min(wo);
        (lo < hi).then(|| (lo, hi, lo + kx - self.pad))
    }

    /// For output index `o` and kernel tap `kk`, the input index (or `None` in padding).
    #[inline]
    pub(crate) fn src(&self, o: usize, kk: usize, size: usize) -> Option<usize> {
        let i = (o * self.stride + kk) as isize - self.pad as isize;
        (i >= 0 && (i as usize) < size).then_some(i as usize)
    }

    /// The bands of output rows, `[r0, r1)` each.
    fn bands(&self) -> Vec<(usize, usize)> {
        let (ho, wo) = self.out_hw();
        let rows = (BAND_FLOATS / (self.ckk() * wo).max(1)).clamp(1, ho.max(1));
        (0..ho)
            .step_by(rows)
            .map(|r0| (r0, (r0 + rows).min(ho)))
            .collect()
    }

    /// The input rows `[lo, hi)` that the output rows `[r0, r1)` read.
    fn input_rows(&self, r0: usize, r1: usize) -> (usize, usize) {
        let lo = (r0 * self.stride).saturating_sub(self.pad);
        let hi = ((r1 - 1) * self.stride + self.k)
            .saturating_sub(self.pad)
            .min(self.h);
        (lo, hi.max(lo))
    }
}

/// A read-only strided matrix over a slice: element `(i, j)` is `data[i * rs + j * cs]`.
#[derive(Clone, Copy)]
struct View<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl View<'_> {
    /// Whether every element lies inside `data`.
    fn in_bounds(&self) -> bool {
        self.rows == 0
            || self.cols == 0
            || (self.rows - 1) * self.rs + (self.cols - 1) * self.cs < self.data.len()
    }
}

/// Checks a product's shapes and operands; `false` when it is empty (nothing to do).
fn check_product(lhs: &View<'_>, rhs: &View<'_>) -> bool {
    assert!(
        rhs.rows == lhs.cols,
        "sgemm: inner dimensions {} and {}",
        lhs.cols,
        rhs.rows
    );
    assert!(
        lhs.in_bounds() && rhs.in_bounds(),
        "sgemm: operand out of bounds"
    );
    lhs.rows > 0 && rhs.cols > 0
}

/// `dst [m, n] (+)= lhs [m, k] x rhs [k, n]`, single-threaded, with `dst`'s rows `dst_rs`
/// apart and its columns contiguous; adds into `dst` when `accumulate`, else overwrites it.
fn sgemm(dst: &mut [f32], dst_rs: usize, lhs: View<'_>, rhs: View<'_>, accumulate: bool) {
    if !check_product(&lhs, &rhs) {
        return;
    }
    let (m, n) = (lhs.rows, rhs.cols);
    assert!(
        dst_rs >= n && (m - 1) * dst_rs + n <= dst.len(),
        "sgemm: destination out of bounds"
    );
    // SAFETY: `dst` is a unique borrow holding every element written (the assert above), so
    // no other reference sees them while gemm runs.
    #[allow(unsafe_code)]
    unsafe {
        gemm_unchecked(dst.as_mut_ptr(), dst_rs, lhs, rhs, accumulate)
    };
}

/// An `[m, len / m]` row-major output that parallel tasks fill column band by column band:
/// each task writes only its own columns of every row ([`BandedOutput::product`]).
struct BandedOutput<'a> {
    ptr: *mut f32,
    rows: usize,
    cols: usize,
    _out: std::marker::PhantomData<&'a mut [f32]>,
}

// SAFETY: tasks write disjoint columns (see `product`), and the borrow of the output lives
// as long as the struct, so sharing it across rayon's threads is sound.
#[allow(unsafe_code)]
unsafe impl Sync for BandedOutput<'_> {}

impl<'a> BandedOutput<'a> {
    fn new(out: &'a mut [f32], rows: usize) -> Self {
        assert!(
            rows > 0 && out.len().is_multiple_of(rows),
            "banded output of {rows} rows"
        );
        Self {
            ptr: out.as_mut_ptr(),
            rows,
            cols: out.len() / rows,
            _out: std::marker::PhantomData,
        }
    }

    /// `out[:, col0 .. col0 + n] = lhs [rows, k] x rhs [k, n]`. The caller's tasks must pass
    /// disjoint column ranges: each band of output rows of a convolution is one range.
    fn product(&self, col0: usize, lhs: View<'_>, rhs: View<'_>) {
        if !check_product(&lhs, &rhs) {
            return;
        }
        assert!(
            lhs.rows == self.rows && col0 + rhs.cols <= self.cols,
            "banded product out of bounds"
        );
        // SAFETY: the assert keeps the writes inside the output, in the columns
        // `col0 .. col0 + n` of each row; other tasks write other columns, and nothing reads
        // the output while the tasks run (it is borrowed mutably by `self`).
        #[allow(unsafe_code)]
        unsafe {
            gemm_unchecked(self.ptr.add(col0), self.cols, lhs, rhs, false)
        };
    }
}

/// gemm's single-threaded `dst = (dst +) lhs x rhs` with `dst`'s rows `dst_rs` apart.
///
/// # Safety
/// The operands passed `check_product`, `dst_rs >= n`, and `dst` is valid for writes of the
/// `[m, n]` block with nothing else reading or writing it meanwhile.
#[allow(unsafe_code)]
unsafe fn gemm_unchecked(
    dst: *mut f32,
    dst_rs: usize,
    lhs: View<'_>,
    rhs: View<'_>,
    accumulate: bool,
) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                // SAFETY: inside the `[m, n]` block (the caller's contract).
                unsafe { std::slice::from_raw_parts_mut(dst.add(r * dst_rs), n).fill(0.0) };
            }
        }
        return;
    }
    // SAFETY: every element gemm reads lies inside `lhs.data` and `rhs.data`
    // (`check_product`), every element it writes inside the caller's block, and
    // `Parallelism::None` runs on this thread only.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.data.as_ptr(),
            rhs.cs as isize,
            rhs.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// im2col of the output rows `[r0, r1)` of image `x` (`[C, H, W]`) into `buf`, resized to
/// `[C k k, n]` with `n = (r1 - r0) Wo`; row `c k k + ky k + kx`. Every entry is written.
fn im2col_band(x: &[f32], g: &Geometry, r0: usize, r1: usize, buf: &mut Vec<f32>) {
    let (_, wo) = g.out_hw();
    let (kk, n) = (g.k * g.k, (r1 - r0) * wo);
    buf.resize(g.ckk() * n, 0.0);
    for (row, dst) in buf.chunks_exact_mut(n).enumerate() {
        let (c, ky, kx) = (row / kk, (row % kk) / g.k, row % g.k);
        let plane = &x[c * g.h * g.w..(c + 1) * g.h * g.w];
        for (oy, dst_row) in (r0..r1).zip(dst.chunks_exact_mut(wo)) {
            let Some(iy) = g.src(oy, ky, g.h) else {
                dst_row.fill(0.0);
                continue;
            };
            let src_row = &plane[iy * g.w..(iy + 1) * g.w];
            if g.stride == 1 {
                // A shifted copy with zeros at the borders.
                match g.stride1_span(kx, wo) {
                    Some((lo, hi, s0)) => {
                        dst_row[..lo].fill(0.0);
                        dst_row[lo..hi].copy_from_slice(&src_row[s0..s0 + (hi - lo)]);
                        dst_row[hi..].fill(0.0);
                    }
                    None => dst_row.fill(0.0),
                }
            } else {
                for (ox, d) in dst_row.iter_mut().enumerate() {
                    *d = g.src(ox, kx, g.w).map_or(0.0, |ix| src_row[ix]);
                }
            }
        }
    }
}

/// The adjoint of [`im2col_band`]: adds the columns `cols` (`[C k k, n]`) of the output rows
/// `[r0, r1)` into `strip`, the input rows `[lo, hi)` of a `[C, H, W]` gradient
/// (`[C, hi - lo, W]`).
fn col2im_band(cols: &[f32], g: &Geometry, r0: usize, r1: usize, lo: usize, strip: &mut [f32]) {
    let (_, wo) = g.out_hw();
    let (kk, n) = (g.k * g.k, (r1 - r0) * wo);
    let rows = strip.len() / (g.c * g.w);
    for (row, src) in cols.chunks_exact(n).enumerate() {
        let (c, ky, kx) = (row / kk, (row % kk) / g.k, row % g.k);
        let plane = &mut strip[c * rows * g.w..(c + 1) * rows * g.w];
        for (oy, src_row) in (r0..r1).zip(src.chunks_exact(wo)) {
            let Some(iy) = g.src(oy, ky, g.h) else {
                continue;
            };
            let dst_row = &mut plane[(iy - lo) * g.w..(iy - lo + 1) * g.w];
            if g.stride == 1 {
                if let Some((lo_x, hi_x, s0)) = g.stride1_span(kx, wo) {
                    for (d, s) in dst_row[s0..s0 + (hi_x - lo_x)]
                        .iter_mut()
                        .zip(&src_row[lo_x..hi_x])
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

/// The im2col columns of a band as a `[C k k, n]` view: the input itself for a pointwise
/// convolution, else the band's columns written into `scratch`.
fn band_columns<'a>(
    x: &'a [f32],
    g: &Geometry,
    (r0, r1): (usize, usize),
    scratch: &'a mut Vec<f32>,
) -> View<'a> {
    let (_, wo) = g.out_hw();
    let n = (r1 - r0) * wo;
    if g.pointwise() {
        View {
            data: &x[r0 * wo..],
            rows: g.c,
            cols: n,
            rs: g.h * g.w,
            cs: 1,
        }
    } else {
        im2col_band(x, g, r0, r1, scratch);
        View {
            data: scratch,
            rows: g.ckk(),
            cols: n,
            rs: n,
            cs: 1,
        }
    }
}

/// `y = conv(x, w)`: `x` `[C, H, W]`, `w` `[O, C, k, k]`, `y` `[O, Ho, Wo]`.
pub(crate) fn conv_forward(x: &[f32], w: &[f32], o: usize, g: &Geometry) -> Vec<f32> {
    let (ho, wo) = g.out_hw();
    let mut y = vec![0f32; o * ho * wo];
    conv_forward_into(x, w, o, g, &mut y);
    y
}

/// [`conv_forward`] into `y` (`[O, Ho, Wo]`), every element of which it writes.
pub(crate) fn conv_forward_into(x: &[f32], w: &[f32], o: usize, g: &Geometry, y: &mut [f32]) {
    let (_, wo) = g.out_hw();
    let ckk = g.ckk();
    let lhs = View {
        data: w,
        rows: o,
        cols: ckk,
        rs: ckk,
        cs: 1,
    };
    let out = BandedOutput::new(y, o);
    g.bands()
        .par_iter()
        .for_each_init(Vec::new, |scratch, &(r0, r1)| {
            out.product(r0 * wo, lhs, band_columns(x, g, (r0, r1), scratch));
        });
}

/// The weight gradient `dW = dY x cols^T` (`[O, C k k]`) for the output gradient `gy`
/// (`[O, Ho, Wo]`), accumulated per thread as its transpose `cols x dY^T` (`[C k k, O]`):
/// gemm runs that orientation about a third faster on our shapes (a long `C k k` side, a
/// short `O` one).
pub(crate) fn conv_backward_weight(x: &[f32], gy: &[f32], o: usize, g: &Geometry) -> Vec<f32> {
    let (ho, wo) = g.out_hw();
    let ckk = g.ckk();
    let dw_t = g
        .bands()
        .par_iter()
        .fold(
            || (vec![0f32; ckk * o], Vec::new()),
            |(mut acc, mut scratch), &(r0, r1)| {
                let dy_t = View {
                    data: &gy[r0 * wo..],
                    rows: (r1 - r0) * wo,
                    cols: o,
                    rs: 1,
                    cs: ho * wo,
                };
                sgemm(
                    &mut acc,
                    o,
                    band_columns(x, g, (r0, r1), &mut scratch),
                    dy_t,
                    true,
                );
                (acc, scratch)
            },
        )
        .map(|(acc, _)| acc)
        .reduce(
            || vec![0f32; ckk * o],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(&b) {
                    *x += y;
                }
                a
            },
        );
    let mut dw = vec![0f32; o * ckk];
    for (i, row) in dw_t.chunks_exact(o).enumerate() {
        for (j, &v) in row.iter().enumerate() {
            dw[j * ckk + i] = v;
        }
    }
    dw
}

/// The input gradient `dX = col2im(W^T x dY)` (`[C, H, W]`) for the output gradient `gy`;
/// at stride 1, the flipped kernels' convolution of `gy`, which is the same sum.
#[cfg(test)]
fn conv_backward_input(gy: &[f32], w: &[f32], o: usize, g: &Geometry) -> Vec<f32> {
    let mut dx = vec![0f32; g.c * g.h * g.w];
    conv_backward_input_into(gy, w, o, g, &mut dx);
    dx
}

/// [`conv_backward_input`] into `dx` (`[C, H, W]`), every element of which it writes.
pub(crate) fn conv_backward_input_into(
    gy: &[f32],
    w: &[f32],
    o: usize,
    g: &Geometry,
    dx: &mut [f32],
) {
    let (ho, wo) = g.out_hw();
    let ckk = g.ckk();
    if g.stride == 1 && !g.pointwise() && g.pad < g.k {
        // At stride 1 the adjoint is itself a convolution: of dY, padded by k - 1 - pad,
        // with the kernels flipped and the channel axes swapped. So it runs as the forward
        // does, without a scatter.
        let k = g.k;
        let mut w_flip = vec![0f32; w.len()]; // [C, O, k, k]
        for oc in 0..o {
            for c in 0..g.c {
                for ky in 0..k {
                    for kx in 0..k {
                        w_flip[((c * o + oc) * k + (k - 1 - ky)) * k + (k - 1 - kx)] =
                            w[((oc * g.c + c) * k + ky) * k + kx];
                    }
                }
            }
        }
        let adjoint = Geometry {
            c: o,
            h: ho,
            w: wo,
            k,
            stride: 1,
            pad: k - 1 - g.pad,
        };
        debug_assert_eq!(adjoint.out_hw(), (g.h, g.w));
        return conv_forward_into(gy, &w_flip, g.c, &adjoint, dx);
    }
    let w_t = View {
        data: w,
        rows: ckk,
        cols: o,
        rs: 1,
        cs: ckk,
    };
    let bands = g.bands();
    let dy_band = |(r0, r1): (usize, usize)| View {
        data: &gy[r0 * wo..],
        rows: o,
        cols: (r1 - r0) * wo,
        rs: ho * wo,
        cs: 1,
    };
    if g.pointwise() {
        // dX = W^T dY, band by band in place.
        let out = BandedOutput::new(dx, g.c);
        bands
            .par_iter()
            .for_each(|&(r0, r1)| out.product(r0 * wo, w_t, dy_band((r0, r1))));
        return;
    }
    // Per band: the input rows it touches and their gradient, `[C, hi - lo, W]`.
    let strips: Vec<(usize, usize, Vec<f32>)> = bands
        .par_iter()
        .map_init(Vec::new, |scratch: &mut Vec<f32>, &(r0, r1)| {
            let n = (r1 - r0) * wo;
            scratch.resize(ckk * n, 0.0);
            sgemm(scratch, n, w_t, dy_band((r0, r1)), false);
            let (lo, hi) = g.input_rows(r0, r1);
            let mut strip = vec![0f32; g.c * (hi - lo) * g.w];
            col2im_band(scratch, g, r0, r1, lo, &mut strip);
            (lo, hi, strip)
        })
        .collect();
    dx.fill(0.0);
    dx.par_chunks_mut(g.h * g.w)
        .enumerate()
        .for_each(|(c, plane)| {
            for (lo, hi, strip) in &strips {
                let len = (hi - lo) * g.w;
                let src = &strip[c * len..(c + 1) * len];
                for (d, s) in plane[lo * g.w..hi * g.w].iter_mut().zip(src) {
                    *d += s;
                }
            }
        });
}

/// Both gradients of `y = conv(x, w)` for the output gradient `gy`, packed as
/// `[dx, dw, tail]`: `dx` (`[C, H, W]`) only when `need_dx`, `dw` (`[O, C k k]`), then
/// `tail` zeros for the caller to fill. The two run side by side.
pub(crate) fn conv_backward_packed(
    x: &[f32],
    gy: &[f32],
    w: &[f32],
    o: usize,
    g: &Geometry,
    need_dx: bool,
    tail: usize,
) -> Vec<f32> {
    let n_dx = if need_dx { g.c * g.h * g.w } else { 0 };
    let mut out = vec![0f32; n_dx + o * g.ckk() + tail];
    let (dx, rest) = out.split_at_mut(n_dx);
    let ((), dw) = rayon::join(
        || {
            if need_dx {
                conv_backward_input_into(gy, w, o, g, dx);
            }
        },
        || conv_backward_weight(x, gy, o, g),
    );
    rest[..dw.len()].copy_from_slice(&dw);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The direct sums: `y[o, oy, ox] = sum w[o, c, ky, kx] x[c, oy s + ky - p, ox s + kx - p]`
    /// and, for an output gradient `gy`, the gradients of `<y, gy>` by `x` and by `w`.
    fn naive(
        x: &[f32],
        w: &[f32],
        gy: &[f32],
        o: usize,
        g: &Geometry,
    ) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let (ho, wo) = g.out_hw();
        let mut y = vec![0f32; o * ho * wo];
        let mut dx = vec![0f32; x.len()];
        let mut dw = vec![0f32; w.len()];
        for oc in 0..o {
            for oy in 0..ho {
                for ox in 0..wo {
                    let at = (oc * ho + oy) * wo + ox;
                    for c in 0..g.c {
                        for ky in 0..g.k {
                            for kx in 0..g.k {
                                if let (Some(iy), Some(ix)) =
                                    (g.src(oy, ky, g.h), g.src(ox, kx, g.w))
                                {
                                    let wi = ((oc * g.c + c) * g.k + ky) * g.k + kx;
                                    let xi = (c * g.h + iy) * g.w + ix;
                                    y[at] += w[wi] * x[xi];
                                    dx[xi] += w[wi] * gy[at];
                                    dw[wi] += x[xi] * gy[at];
                                }
                            }
                        }
                    }
                }
            }
        }
        (y, dx, dw)
    }

    fn max_err(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(p, q)| (p - q).abs())
            .fold(0f32, f32::max)
    }

    fn values(n: usize, seed: usize) -> Vec<f32> {
        (0..n)
            .map(|i| (((i * 7919 + seed * 104_729) % 997) as f32 / 498.5) - 1.0)
            .collect()
    }

    #[test]
    fn banded_kernels_match_the_direct_sum_and_its_adjoints() {
        // Big enough for many bands (C k k x Wo over BAND_FLOATS), with odd sizes and strides.
        for g in [
            Geometry {
                c: 16,
                h: 37,
                w: 301,
                k: 3,
                stride: 1,
                pad: 1,
            },
            Geometry {
                c: 16,
                h: 38,
                w: 300,
                k: 3,
                stride: 2,
                pad: 1,
            },
            Geometry {
                c: 24,
                h: 41,
                w: 290,
                k: 1,
                stride: 1,
                pad: 0,
            },
            Geometry {
                c: 24,
                h: 161,
                w: 290,
                k: 1,
                stride: 2,
                pad: 0,
            },
        ] {
            assert!(g.bands().len() > 3, "{g:?}: {} bands", g.bands().len());
            let o = 5;
            let x = values(g.c * g.h * g.w, 1);
            let w = values(o * g.ckk(), 2);
            let (ho, wo) = g.out_hw();
            let gy = values(o * ho * wo, 3);
            let (want_y, want_dx, want_dw) = naive(&x, &w, &gy, o, &g);
            let y = conv_forward(&x, &w, o, &g);
            let dx = conv_backward_input(&gy, &w, o, &g);
            let dw = conv_backward_weight(&x, &gy, o, &g);
            assert!(max_err(&y, &want_y) < 1e-3, "{g:?}: forward");
            assert!(max_err(&dx, &want_dx) < 1e-3, "{g:?}: input gradient");
            let scale = want_dw.iter().fold(1f32, |m, v| m.max(v.abs()));
            let err = max_err(&dw, &want_dw);
            assert!(
                err < 1e-4 * scale,
                "{g:?}: weight gradient off by {err} of {scale}"
            );
        }
    }
}
