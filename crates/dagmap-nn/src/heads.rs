//! The headers on the global features (DAGMapper, "Network Design"): the distance transform D,
//! and the recurrent direction, position and state headers.

use crate::backbone::{ResBlock, res_block};
use crate::config::NetConfig;
use crate::ops::Conv;
use crate::roi::bilinear_sample;
use candle_core::{D, Module, Result, Tensor};
use candle_nn::{Conv2dConfig, Linear, VarBuilder};

pub(crate) fn conv3(cin: usize, cout: usize, vb: VarBuilder<'_>) -> Result<Conv> {
    let cfg = Conv2dConfig {
        padding: 1,
        ..Default::default()
    };
    Ok(Conv::new(candle_nn::conv2d(cin, cout, 3, cfg, vb)?, &cfg))
}

/// The distance-transform header: residual blocks on F, then a 3x3 convolution to one channel,
/// ReLU and a clip to `[0, 10]`: the thresholded inverse DT (section "Network Design").
pub struct DtHeader {
    blocks: Vec<ResBlock>,
    out: Conv,
}

/// Build the DT header.
pub fn dt_header(cfg: &NetConfig, vb: VarBuilder<'_>) -> Result<DtHeader> {
    let c = cfg.feature_channels;
    Ok(DtHeader {
        blocks: (0..cfg.dt_blocks)
            .map(|i| res_block(c, c, 1, vb.pp(format!("res{i}"))))
            .collect::<Result<_>>()?,
        out: conv3(c, 1, vb.pp("out"))?,
    })
}

impl Module for DtHeader {
    fn forward(&self, f: &Tensor) -> Result<Tensor> {
        let mut h = f.clone(); // [1, C, H/4, W/4]
        for b in &self.blocks {
            h = b.forward(&h)?;
        }
        self.out.forward(&h)?.relu()?.clamp(0f32, 10f32) // [1, 1, H/4, W/4]
    }
}

/// A vanilla RNN with convolutions and ReLU: `h' = relu(conv_x(x) + conv_h(h))`; without
/// memory (the ablation's M off) `h' = relu(conv_x(x))`.
pub struct ConvRnn {
    wx: Conv,
    wh: Option<Conv>,
    hidden: usize,
}

/// Build a ConvRNN of `cin` input and `hidden` state channels; `memory` false leaves out the
/// recurrent convolution.
pub fn conv_rnn(cin: usize, hidden: usize, memory: bool, vb: VarBuilder<'_>) -> Result<ConvRnn> {
    let wh = if memory {
        let cfg = Conv2dConfig {
            padding: 1,
            ..Default::default()
        };
        Some(Conv::new(
            candle_nn::conv2d_no_bias(hidden, hidden, 3, cfg, vb.pp("wh"))?,
            &cfg,
        ))
    } else {
        None
    };
    Ok(ConvRnn {
        wx: conv3(cin, hidden, vb.pp("wx"))?,
        wh,
        hidden,
    })
}

impl ConvRnn {
    /// One step; `h` is `None` at the start of a boundary (and ignored without memory).
    pub fn step(&self, x: &Tensor, h: Option<&Tensor>) -> Result<Tensor> {
        let a = self.wx.forward(x)?; // [1, hidden, h, w]
        match (h, &self.wh) {
            (Some(h), Some(wh)) if crate::ops::fast_ops_on(a.device()) => {
                crate::fused::add_relu(&a, &wh.forward(h)?)
            }
            (Some(h), Some(wh)) => (a + wh.forward(h)?)?.relu(),
            _ => a.relu(),
        }
    }

    /// Hidden channels.
    pub fn hidden(&self) -> usize {
        self.hidden
    }
}

/// `[1, C + 1 + 3, rows, cols]`: concat(F, D) (`fd`, or whatever the headers sample) at the
/// RoI points, plus the one-hot parent state as constant channels when there is one (the
/// ablation's S off: `None`, `[1, C + 1, rows, cols]`).
pub fn roi_input(
    fd: &Tensor,
    gx: &Tensor,
    gy: &Tensor,
    rows: usize,
    cols: usize,
    state: Option<[f32; 3]>,
) -> Result<Tensor> {
    let s = bilinear_sample(&fd.squeeze(0)?, gx, gy)?; // [C+1, rows*cols]
    let c = s.dim(0)?;
    let s = s.reshape((1, c, rows, cols))?;
    let Some(state) = state else {
        return Ok(s);
    };
    let dev = fd.device();
    let planes: Vec<Tensor> = state
        .iter()
        .map(|&v| Tensor::full(v, (1, 1, rows, cols), dev))
        .collect::<Result<_>>()?;
    let mut all = vec![s];
    all.extend(planes);
    Tensor::cat(&all, 1)
}

/// Direction header: axis-aligned crop around `x_P(i)` -> ConvRNN -> global max pool -> linear
/// -> a unit direction `(cos, sin)` in the pixel frame.
pub struct DirectionHeader {
    /// Its ConvRNN.
    pub rnn: ConvRnn,
    out: Linear,
}

/// Build the direction header.
pub fn direction_header(cfg: &NetConfig, vb: VarBuilder<'_>) -> Result<DirectionHeader> {
    Ok(DirectionHeader {
        rnn: conv_rnn(
            cfg.header_channels(),
            cfg.rnn_hidden,
            cfg.memory,
            vb.pp("rnn"),
        )?,
        out: candle_nn::linear(cfg.rnn_hidden, 2, vb.pp("out"))?,
    })
}

impl DirectionHeader {
    /// From the crop input (`roi_input`) and the previous hidden state: (direction `[2]`, unit
    /// length; new hidden state).
    pub fn step(&self, x: &Tensor, h: Option<&Tensor>) -> Result<(Tensor, Tensor)> {
        let h = self.rnn.step(x, h)?; // [1, hidden, S, S]
        let pooled = h
            .flatten_from(2)?
            .max_keepdim(D::Minus1)?
            .squeeze(D::Minus1)?; // [1, hidden]
        let d = self.out.forward(&pooled)?.squeeze(0)?; // [2]
        let n = (d.sqr()?.sum_all()? + 1e-8)?.sqrt()?;
        Ok((d.broadcast_div(&n)?, h))
    }
}

/// State header: the direction header's architecture with global average pooling, on the
/// position header's rotated RoI (appendix, "State Header") -> logits over
/// {Normal, Fork, Terminate}. With `[net] state_max_pool` (ours) the maximum over the RoI
/// joins the average.
pub struct StateHeader {
    /// Its ConvRNN.
    pub rnn: ConvRnn,
    out: Linear,
    max_pool: bool,
}

/// Build the state header.
pub fn state_header(cfg: &NetConfig, vb: VarBuilder<'_>) -> Result<StateHeader> {
    let events = if cfg.state_events { 2 } else { 0 };
    Ok(StateHeader {
        rnn: conv_rnn(
            cfg.header_channels() + events,
            cfg.rnn_hidden,
            cfg.memory,
            vb.pp("rnn"),
        )?,
        out: candle_nn::linear(
            cfg.rnn_hidden * (1 + usize::from(cfg.state_max_pool)),
            3,
            vb.pp("out"),
        )?,
        max_pool: cfg.state_max_pool,
    })
}

impl StateHeader {
    /// (logits `[3]`, new hidden state).
    pub fn step(&self, x: &Tensor, h: Option<&Tensor>) -> Result<(Tensor, Tensor)> {
        let h = self.rnn.step(x, h)?; // [1, hidden, S, S]
        let flat = h.flatten_from(2)?; // [1, hidden, S * S]
        let mean = flat.mean_keepdim(D::Minus1)?.squeeze(D::Minus1)?; // [1, hidden]
        let pooled = if self.max_pool {
            let max = flat.max_keepdim(D::Minus1)?.squeeze(D::Minus1)?; // [1, hidden]
            Tensor::cat(&[&mean, &max], 1)? // [1, 2 hidden]
        } else {
            mean
        };
        Ok((self.out.forward(&pooled)?.squeeze(0)?, h))
    }
}

/// Position header: the rotated RoI ahead of `x_P(i)` -> ConvRNN -> a light encoder-decoder ->
/// softmax over the RoI -> the expected position (soft-argmax), differentiable.
pub struct PositionHeader {
    /// Its ConvRNN.
    pub rnn: ConvRnn,
    down: Conv,
    mid: Conv,
    up: Conv,
    out: Conv,
}

/// Build the position header.
pub fn position_header(cfg: &NetConfig, vb: VarBuilder<'_>) -> Result<PositionHeader> {
    let h = cfg.rnn_hidden;
    Ok(PositionHeader {
        rnn: conv_rnn(cfg.header_channels(), h, cfg.memory, vb.pp("rnn"))?,
        down: {
            let cfg = Conv2dConfig {
                padding: 1,
                stride: 2,
                ..Default::default()
            };
            Conv::new(candle_nn::conv2d(h, h, 3, cfg, vb.pp("down"))?, &cfg)
        },
        mid: conv3(h, h, vb.pp("mid"))?,
        up: conv3(2 * h, h, vb.pp("up"))?,
        out: conv3(h, 1, vb.pp("out"))?,
    })
}

impl PositionHeader {
    /// From the RoI input and points: (expected position `[2]` in feature pixels, probabilities
    /// `[P]`, new hidden state).
    pub fn step(
        &self,
        x: &Tensor,
        h: Option<&Tensor>,
        gx: &Tensor,
        gy: &Tensor,
    ) -> Result<(Tensor, Tensor, Tensor)> {
        let h = self.rnn.step(x, h)?; // [1, hidden, rows, cols]
        let (_, _, rows, cols) = h.dims4()?;
        let d = self.down.forward(&h)?.relu()?; // [1, hidden, rows/2, cols/2]
        let d = self.mid.forward(&d)?.relu()?;
        let u = d.affine(1.0, 0.0)?.upsample_nearest2d(rows, cols)?; // [1, hidden, rows, cols]
        let u = self.up.forward(&Tensor::cat(&[&u, &h], 1)?)?.relu()?;
        let logits = self.out.forward(&u)?.flatten_all()?; // [rows * cols]
        let p = candle_nn::ops::softmax(&logits, D::Minus1)?; // composed softmax: has a backward
        let x = (&p * gx)?.sum_all()?;
        let y = (&p * gy)?.sum_all()?;
        Ok((Tensor::stack(&[x, y], 0)?, p, h))
    }
}
