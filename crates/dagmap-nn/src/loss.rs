//! Losses (DAGMapper, "Learning"): symmetric Chamfer distance on dense samples, cosine loss on
//! directions, focal loss on states normalised by the sum of focal weights, L2 on the DT.

use candle_core::{D, Result, Tensor};

/// Symmetric Chamfer distance between point sets `a` (`[N, 2]`) and `b` (`[M, 2]`): the mean
/// over `a` of the distance to the nearest point of `b`, plus the same from `b` to `a`.
pub fn chamfer(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    let (n, _) = a.dims2()?;
    let (m, _) = b.dims2()?;
    let diff = a.unsqueeze(1)?.broadcast_sub(&b.unsqueeze(0)?)?; // [N, M, 2]
    let d = (diff.sqr()?.sum(D::Minus1)? + 1e-6)?.sqrt()?; // [N, M]
    let ab = d.min(1)?.sum_all()?.affine(1.0 / n as f64, 0.0)?;
    let ba = d.min(0)?.sum_all()?.affine(1.0 / m as f64, 0.0)?;
    ab + ba
}

/// Cosine loss `1 - <d, g>` between unit directions `[2]`.
pub fn cosine(d: &Tensor, g: &Tensor) -> Result<Tensor> {
    (d * g)?.sum_all()?.affine(-1.0, 1.0)
}

/// A numerically stable `log(sigmoid(x))` (candle's BCE with logits returns inf for large
/// |x|): `min(x, 0) - log(1 + exp(-|x|))`.
pub fn log_sigmoid(x: &Tensor) -> Result<Tensor> {
    let neg_abs = x.abs()?.neg()?;
    let soft = (neg_abs.exp()? + 1.0)?.log()?;
    x.minimum(0f32)? - soft
}

/// Multi-class focal loss terms for logits `[3]` and the true class: returns
/// `(loss, weight)` with `weight = (1 - p_t)^gamma` (detached), `loss = -weight * log p_t`.
/// The paper normalises the sum of losses by the sum of weights; callers sum both.
pub fn focal(logits: &Tensor, class: usize, gamma: f64) -> Result<(Tensor, Tensor)> {
    let logp = candle_nn::ops::log_softmax(logits, D::Minus1)?; // [3]
    let lp = logp.narrow(0, class, 1)?.squeeze(0)?;
    let p = lp.exp()?;
    let w = p.affine(-1.0, 1.0)?.powf(gamma)?.detach();
    Ok(((&w * &lp)?.neg()?, w))
}

/// Mean squared error.
pub fn l2(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    (a - b)?.sqr()?.mean_all()
}
