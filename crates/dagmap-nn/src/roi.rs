//! Bilinear sampling of a feature map at arbitrary points, differentiable with respect to the
//! features and to the points: the axis-aligned crops of the direction and state headers and the
//! rotated RoI of the position header (DAGMapper, "Network Design"). candle has no
//! `grid_sample`: on the CPU it is our custom op ([`crate::ops::bilinear_sample_fused`]), elsewhere
//! (and with [`crate::set_fast_ops`] off) `index_select` of the four neighbours with bilinear
//! weights, zero outside the map.

use crate::ops::bilinear_sample_fused;
use candle_core::{DType, Result, Tensor};

/// Sample `features` (`[C, H, W]`) at continuous pixel coordinates `(gx, gy)` (`[P]` each, pixel
/// `(c, r)` covering `[c, c+1) x [r, r+1)`, so its centre is `c + 0.5`). Returns `[C, P]`.
pub fn bilinear_sample(features: &Tensor, gx: &Tensor, gy: &Tensor) -> Result<Tensor> {
    if crate::fast_ops_on(features.device()) && features.dtype() == DType::F32 {
        bilinear_sample_fused(features, gx, gy)
    } else {
        bilinear_sample_composed(features, gx, gy)
    }
}

/// [`bilinear_sample`] from stock candle ops (four `index_select`s with bilinear weights), on any
/// device and dtype.
pub fn bilinear_sample_composed(features: &Tensor, gx: &Tensor, gy: &Tensor) -> Result<Tensor> {
    let (c, h, w) = features.dims3()?;
    let dev = features.device();
    let xs: Vec<f32> = gx.to_dtype(DType::F32)?.to_vec1()?;
    let ys: Vec<f32> = gy.to_dtype(DType::F32)?.to_vec1()?;
    let p = xs.len();
    // Index space: sample centres at integers.
    let x0: Vec<f32> = xs.iter().map(|&x| (x - 0.5).floor()).collect();
    let y0: Vec<f32> = ys.iter().map(|&y| (y - 0.5).floor()).collect();
    let fx = (gx.affine(1.0, -0.5)? - Tensor::from_vec(x0.clone(), p, dev)?)?; // [P] in [0, 1)
    let fy = (gy.affine(1.0, -0.5)? - Tensor::from_vec(y0.clone(), p, dev)?)?;
    let flat = features.reshape((c, h * w))?;
    let mut out: Option<Tensor> = None;
    for (dx, dy) in [(0i64, 0i64), (1, 0), (0, 1), (1, 1)] {
        let mut idx = Vec::with_capacity(p);
        let mut mask = Vec::with_capacity(p);
        for k in 0..p {
            let (cx, cy) = (x0[k] as i64 + dx, y0[k] as i64 + dy);
            let inside = cx >= 0 && cy >= 0 && (cx as usize) < w && (cy as usize) < h;
            idx.push(if inside {
                (cy as usize * w + cx as usize) as u32
            } else {
                0
            });
            mask.push(if inside { 1f32 } else { 0.0 });
        }
        let idx = Tensor::from_vec(idx, p, dev)?;
        let mask = Tensor::from_vec(mask, p, dev)?;
        let wx = if dx == 0 {
            fx.affine(-1.0, 1.0)?
        } else {
            fx.clone()
        };
        let wy = if dy == 0 {
            fy.affine(-1.0, 1.0)?
        } else {
            fy.clone()
        };
        let weight = ((wx * wy)? * mask)?; // [P]
        let vals = flat.index_select(&idx, 1)?; // [C, P]
        let term = vals.broadcast_mul(&weight.unsqueeze(0)?)?;
        out = Some(match out {
            None => term,
            Some(o) => (o + term)?,
        });
    }
    out.ok_or_else(|| candle_core::Error::Msg("no taps".into()))
}

/// Sample points of a RoI: `rows x cols` points spaced one pixel, columns along `theta` (pixel
/// frame: x right, y down, theta from +x towards +y), rows across. The RoI's left edge centre is
/// at `anchor` when `ahead`, else the RoI is centred on it. `anchor` is `[2]` (x, y) and carries
/// gradients; `theta` is a constant. Returns `(gx, gy)`, `[rows * cols]` each, row-major.
pub fn roi_points(
    anchor: &Tensor,
    theta: f64,
    rows: usize,
    cols: usize,
    ahead: bool,
) -> Result<(Tensor, Tensor)> {
    let dev = anchor.device();
    let (c, s) = (theta.cos() as f32, theta.sin() as f32);
    let mut ox = Vec::with_capacity(rows * cols);
    let mut oy = Vec::with_capacity(rows * cols);
    for r in 0..rows {
        for k in 0..cols {
            let along = if ahead {
                k as f32 + 0.5
            } else {
                k as f32 - (cols as f32 - 1.0) / 2.0
            };
            let across = r as f32 - (rows as f32 - 1.0) / 2.0;
            ox.push(along * c - across * s);
            oy.push(along * s + across * c);
        }
    }
    let n = rows * cols;
    let ax = anchor.narrow(0, 0, 1)?;
    let ay = anchor.narrow(0, 1, 1)?;
    let gx = Tensor::from_vec(ox, n, dev)?.broadcast_add(&ax)?;
    let gy = Tensor::from_vec(oy, n, dev)?.broadcast_add(&ay)?;
    Ok((gx, gy))
}
