//! AMSGrad (Reddi, Kale & Kumar, "On the Convergence of Adam and Beyond", ICLR 2018), the
//! optimizer of DAGMapper's "Training Details"; candle has only AdamW.
//!
//! The update, per parameter, with bias correction as in PyTorch's `Adam(amsgrad=True)`:
//!
//! ```text
//! m_t = b1 m_{t-1} + (1 - b1) g_t
//! v_t = b2 v_{t-1} + (1 - b2) g_t^2
//! vmax_t = max(vmax_{t-1}, v_t)
//! theta_t = theta_{t-1} - lr * (m_t / (1 - b1^t)) / (sqrt(vmax_t / (1 - b2^t)) + eps)
//! ```

use candle_core::{Result, Tensor, Var, backprop::GradStore};
use serde::{Deserialize, Serialize};

/// Hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AmsGradConfig {
    /// Learning rate (the paper: 1e-3).
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Added to the denominator.
    pub eps: f64,
}

impl Default for AmsGradConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// The variables of `varmap` in name order: a stable order, so that optimizer state saved by one
/// run lines up with the variables of the next (`VarMap::all_vars` is in hash order).
pub fn sorted_vars(varmap: &candle_nn::VarMap) -> Vec<Var> {
    let data = varmap.data().lock().expect("variable map lock");
    let mut named: Vec<(&String, &Var)> = data.iter().collect();
    named.sort_by(|a, b| a.0.cmp(b.0));
    named.into_iter().map(|(_, v)| v.clone()).collect()
}

/// The variables of `varmap` whose names start with `prefix`, in name order (a second
/// training stage's: `"event."` for the event header alone).
pub fn sorted_vars_under(varmap: &candle_nn::VarMap, prefix: &str) -> Vec<Var> {
    let data = varmap.data().lock().expect("variable map lock");
    let mut named: Vec<(&String, &Var)> =
        data.iter().filter(|(k, _)| k.starts_with(prefix)).collect();
    named.sort_by(|a, b| a.0.cmp(b.0));
    named.into_iter().map(|(_, v)| v.clone()).collect()
}

/// Re-initialise every variable of `varmap` from `uniform()` (values in `[0, 1)`, drawn in
/// variable-name order), so that a seed fixes the initial network: candle's CPU initialisers
/// cannot be seeded. Convolution and linear weights (2-D and up) become Kaiming-uniform
/// (`U(-b, b)`, `b = 1 / sqrt(fan_in)`, candle's default bound); 1-D variables named `*.n.weight`
/// (instance-norm scales) become 1, every other 1-D variable (biases, norm shifts) 0.
pub fn reinit(varmap: &candle_nn::VarMap, mut uniform: impl FnMut() -> f64) -> Result<()> {
    let data = varmap.data().lock().expect("variable map lock");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let n: usize = dims.iter().product();
        let values: Vec<f32> = if dims.len() >= 2 {
            let fan_in: usize = dims[1..].iter().product();
            let b = 1.0 / (fan_in.max(1) as f64).sqrt();
            (0..n)
                .map(|_| ((uniform() * 2.0 - 1.0) * b) as f32)
                .collect()
        } else if name.ends_with(".n.weight") {
            vec![1.0; n]
        } else {
            vec![0.0; n]
        };
        var.set(&Tensor::from_vec(values, dims, var.device())?)?;
    }
    Ok(())
}

/// The optimizer over a list of variables, with its state (moments per variable, step count).
pub struct AmsGrad {
    /// Hyper-parameters.
    pub config: AmsGradConfig,
    vars: Vec<Var>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    vmax: Vec<Tensor>,
    /// Steps taken.
    pub t: u64,
}

impl AmsGrad {
    /// An optimizer over `vars` with zeroed moments.
    pub fn new(vars: Vec<Var>, config: AmsGradConfig) -> Result<Self> {
        let zeros = |v: &Var| v.as_tensor().zeros_like();
        let m = vars.iter().map(zeros).collect::<Result<Vec<_>>>()?;
        let v = vars.iter().map(zeros).collect::<Result<Vec<_>>>()?;
        let vmax = vars.iter().map(zeros).collect::<Result<Vec<_>>>()?;
        Ok(Self {
            config,
            vars,
            m,
            v,
            vmax,
            t: 0,
        })
    }

    /// One update from `grads`; variables without a gradient are left alone.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.t += 1;
        let c = self.config;
        let t = self.t as i32;
        let bc1 = 1.0 - c.beta1.powi(t);
        let bc2 = 1.0 - c.beta2.powi(t);
        for (i, var) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            // Gradients carry the graph that made them: detach, or the moments would keep
            // every step's graph alive (memory grows without bound).
            let g = &g.detach();
            let m = ((&self.m[i] * c.beta1)? + (g * (1.0 - c.beta1))?)?;
            let v = ((&self.v[i] * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            let vmax = self.vmax[i].maximum(&v)?;
            let denom = ((&vmax / bc2)?.sqrt()? + c.eps)?;
            let update = ((&m / bc1)? / denom)?;
            var.set(&(var.as_tensor().detach() - (update * c.lr)?)?)?;
            self.m[i] = m.detach();
            self.v[i] = v.detach();
            self.vmax[i] = vmax.detach();
        }
        Ok(())
    }

    /// The state as named tensors (`m.<i>`, `v.<i>`, `vmax.<i>`), for checkpoints.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (name, list) in [("m", &self.m), ("v", &self.v), ("vmax", &self.vmax)] {
            for (i, t) in list.iter().enumerate() {
                out.push((format!("{name}.{i}"), t.clone()));
            }
        }
        out
    }

    /// Restore the state written by [`AmsGrad::state`]; shapes must match.
    pub fn load_state(
        &mut self,
        t: u64,
        mut get: impl FnMut(&str) -> Option<Tensor>,
    ) -> std::result::Result<(), String> {
        for (name, list) in [
            ("m", &mut self.m),
            ("v", &mut self.v),
            ("vmax", &mut self.vmax),
        ] {
            for (i, slot) in list.iter_mut().enumerate() {
                let key = format!("{name}.{i}");
                let x = get(&key).ok_or_else(|| format!("optimizer state {key} missing"))?;
                if x.dims() != slot.dims() {
                    return Err(format!(
                        "optimizer state {key} has shape {:?}, the model needs {:?}",
                        x.dims(),
                        slot.dims()
                    ));
                }
                *slot = x;
            }
        }
        self.t = t;
        Ok(())
    }
}
