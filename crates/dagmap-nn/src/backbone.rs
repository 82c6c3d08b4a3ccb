//! The global feature network: an encoder-decoder of residual blocks (DAGMapper, "Network
//! Design" and appendix "Network Architecture"), the same layers as
//! `../shared/bench/torch_backbone.py`.

use crate::config::NetConfig;
use crate::fused::{conv_in_relu, res_block_fused, upsample2};
use crate::ops::{Conv, fast_ops_on};
use candle_core::{Module, Result, Tensor};
use candle_nn::{Conv2dConfig, GroupNorm, VarBuilder};

/// Convolution (no bias) followed by instance norm (`GroupNorm(C, C)`, affine), and in
/// [`ConvIn::forward_relu`] a ReLU. On the CPU all of it is one custom op
/// ([`crate::conv_in_relu`]).
pub struct ConvIn {
    conv: Conv,
    norm: GroupNorm,
    norm_weight: Tensor,
    norm_bias: Tensor,
}

/// A `ConvIn` of `cin -> cout` channels, kernel `k`, stride `stride`, padding `k / 2`.
pub fn conv_in(
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    vb: VarBuilder<'_>,
) -> Result<ConvIn> {
    let cfg = Conv2dConfig {
        padding: k / 2,
        stride,
        ..Default::default()
    };
    // The parameters candle_nn::group_norm would create, under the same names.
    let vn = vb.pp("n");
    let norm_weight = vn.get_with_hints(cout, "weight", candle_nn::Init::Const(1.0))?;
    let norm_bias = vn.get_with_hints(cout, "bias", candle_nn::Init::Const(0.0))?;
    Ok(ConvIn {
        conv: Conv::new(
            candle_nn::conv2d_no_bias(cin, cout, k, cfg, vb.pp("c"))?,
            &cfg,
        ),
        norm: GroupNorm::new(norm_weight.clone(), norm_bias.clone(), cout, cout, 1e-5)?,
        norm_weight,
        norm_bias,
    })
}

impl ConvIn {
    /// `relu(self.forward(x))`, fused on the CPU.
    pub fn forward_relu(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, true)
    }

    /// The convolution's weights and the norm's weight and bias.
    fn parts(&self) -> [&Tensor; 3] {
        [self.conv.weight(), &self.norm_weight, &self.norm_bias]
    }

    fn run(&self, x: &Tensor, relu: bool) -> Result<Tensor> {
        if fast_ops_on(x.device()) && x.rank() == 4 && x.dim(0)? == 1 {
            let (stride, pad) = self.conv.stride_pad();
            let w = self.conv.weight();
            return conv_in_relu(
                x,
                w,
                &self.norm_weight,
                &self.norm_bias,
                stride,
                pad,
                relu,
                1e-5,
            );
        }
        let y = self.norm.forward(&self.conv.forward(x)?)?;
        if relu { y.relu() } else { Ok(y) }
    }
}

impl Module for ConvIn {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, false)
    }
}

/// A residual block: `relu(b(relu(a(x))) + shortcut(x))`.
pub struct ResBlock {
    a: ConvIn,
    b: ConvIn,
    short: Option<ConvIn>,
}

/// A residual block; the shortcut is a 1x1 `ConvIn` when the shape changes.
pub fn res_block(cin: usize, cout: usize, stride: usize, vb: VarBuilder<'_>) -> Result<ResBlock> {
    Ok(ResBlock {
        a: conv_in(cin, cout, 3, stride, vb.pp("a"))?,
        b: conv_in(cout, cout, 3, 1, vb.pp("b"))?,
        short: if stride != 1 || cin != cout {
            Some(conv_in(cin, cout, 1, stride, vb.pp("short"))?)
        } else {
            None
        },
    })
}

impl Module for ResBlock {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if fast_ops_on(x.device()) && x.rank() == 4 && x.dim(0)? == 1 {
            let (stride, _) = self.a.conv.stride_pad();
            return res_block_fused(
                x,
                self.a.parts(),
                self.b.parts(),
                self.short.as_ref().map(ConvIn::parts),
                stride,
                1e-5,
            );
        }
        let y = self.b.forward(&self.a.forward_relu(x)?)?;
        let s = match &self.short {
            Some(s) => s.forward(x)?,
            None => x.clone(),
        };
        (y + s)?.relu()
    }
}

/// The backbone: a stride-2 stem, four stages of residual blocks (the first of each with
/// stride 2; `w, 2w, 4w, 4w` channels), a three-level FPN decoder (nearest x2 upsampling, 1x1
/// laterals) back to H/4, and a 3x3 head to `feature_channels`.
pub struct Backbone {
    stem: ConvIn,
    stages: Vec<Vec<ResBlock>>,
    laterals: Vec<Conv>,
    decoders: Vec<ConvIn>,
    head: Conv,
}

/// Build the backbone under `vb`.
pub fn backbone(cfg: &NetConfig, vb: VarBuilder<'_>) -> Result<Backbone> {
    let w = cfg.width;
    let chans = [w, 2 * w, 4 * w, 4 * w];
    let stem = conv_in(1, w, 3, 2, vb.pp("stem"))?;
    let mut stages = Vec::new();
    let mut cin = w;
    for (i, &c) in chans.iter().enumerate() {
        let mut st = Vec::new();
        for j in 0..cfg.blocks {
            let stride = if j == 0 { 2 } else { 1 };
            st.push(res_block(
                if j == 0 { cin } else { c },
                c,
                stride,
                vb.pp(format!("enc{i}.{j}")),
            )?);
        }
        cin = c;
        stages.push(st);
    }
    let mut laterals = Vec::new();
    let mut decoders = Vec::new();
    let mut prev = chans[3];
    for (k, lvl) in [2usize, 1, 0].into_iter().enumerate() {
        let c = chans[lvl];
        laterals.push(Conv::new(
            candle_nn::conv2d_no_bias(
                c,
                prev,
                1,
                Conv2dConfig::default(),
                vb.pp(format!("lat{k}")),
            )?,
            &Conv2dConfig::default(),
        ));
        decoders.push(conv_in(prev, c, 3, 1, vb.pp(format!("dec{k}")))?);
        prev = c;
    }
    let head_cfg = Conv2dConfig {
        padding: 1,
        ..Default::default()
    };
    let head = Conv::new(
        candle_nn::conv2d(prev, cfg.feature_channels, 3, head_cfg, vb.pp("head"))?,
        &head_cfg,
    );
    Ok(Backbone {
        stem,
        stages,
        laterals,
        decoders,
        head,
    })
}

/// Input sides must be multiples of this: five stride-2 levels. (It also keeps every stride-2
/// convolution on even sides, away from candle's conv2d backward bug on inputs whose height
/// and width differ in parity.)
pub const INPUT_MULTIPLE: usize = 32;

/// Nearest-neighbour upsampling of `y` (`[1, C, h, w]`) to `sh x sw`: the fused x2 op when it
/// applies, else candle's on a copy (its `upsample_nearest2d` backward assigns instead of
/// adding).
pub(crate) fn upsample_to(y: &Tensor, sh: usize, sw: usize) -> Result<Tensor> {
    if fast_ops_on(y.device()) && (sh, sw) == (2 * y.dim(2)?, 2 * y.dim(3)?) {
        upsample2(y)
    } else {
        y.affine(1.0, 0.0)?.upsample_nearest2d(sh, sw)
    }
}

impl Module for Backbone {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        // x: [1, 1, H, W]
        let mut h = self.stem.forward_relu(x)?; // [1, w, H/2, W/2]
        let mut skips = Vec::with_capacity(4);
        for st in &self.stages {
            for b in st {
                h = b.forward(&h)?;
            }
            skips.push(h.clone()); // [1, w, H/4, W/4], [1, 2w, H/8, W/8], [1, 4w, H/16, W/16], [1, 4w, H/32, W/32]
        }
        let mut y = skips[3].clone();
        for (k, lvl) in [2usize, 1, 0].into_iter().enumerate() {
            let s = &skips[lvl];
            let (_, _, sh, sw) = s.dims4()?;
            let up = upsample_to(&y, sh, sw)?;
            y = self.decoders[k].forward_relu(&(up + self.laterals[k].forward(s)?)?)?; // [1, chans[lvl], H/2^(lvl+2), ...]
        }
        self.head.forward(&y) // [1, C, H/4, W/4]
    }
}
