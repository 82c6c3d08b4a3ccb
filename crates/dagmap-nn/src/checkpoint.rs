//! Checkpoints: a directory with `weights.safetensors`, `optimizer.safetensors`, `config.toml`
//! and `state.json` (step, optimizer step), written atomically (into a temporary directory,
//! renamed), so a run killed at any moment resumes from the last complete one.

use crate::amsgrad::AmsGrad;
use crate::config::Config;
use crate::error::{NnError, Result};
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// `state.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointState {
    /// Training steps done.
    pub step: u64,
    /// Optimizer steps done.
    pub optimizer_step: u64,
}

pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> NnError + '_ {
    move |source| NnError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Write a checkpoint to `dir` (replacing an older one atomically).
pub fn save_checkpoint(
    dir: &Path,
    varmap: &VarMap,
    opt: &AmsGrad,
    config: &Config,
    step: u64,
) -> Result<()> {
    write_folder_atomically(dir, |tmp| {
        write_checkpoint_files(tmp, varmap, opt, config, step)
    })
}

/// Fill a temporary folder beside `dir` with `fill`, then rename it to `dir` (replacing an
/// older `dir` atomically). A failed `fill` (a full disk, a bad write) leaves `dir` as it was,
/// and no debris.
pub(crate) fn write_folder_atomically(
    dir: &Path,
    fill: impl FnOnce(&Path) -> Result<()>,
) -> Result<()> {
    let parent = dir.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(io(parent))?;
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "checkpoint".into());
    let tmp = parent.join(format!(".{name}.tmp"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    let written = fill(&tmp);
    if written.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    written?;
    let old = parent.join(format!(".{name}.old"));
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(io(dir))?;
    }
    std::fs::rename(&tmp, dir).map_err(io(dir))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// The four files of a checkpoint into `tmp`, each synced; errors name the file.
fn write_checkpoint_files(
    tmp: &Path,
    varmap: &VarMap,
    opt: &AmsGrad,
    config: &Config,
    step: u64,
) -> Result<()> {
    let candle_err = |path: &Path| {
        let path = path.to_path_buf();
        move |e: candle_core::Error| NnError::Checkpoint {
            path,
            reason: format!("writing failed: {e}"),
        }
    };
    let weights = tmp.join("weights.safetensors");
    varmap.save(&weights).map_err(candle_err(&weights))?;
    let optimizer = tmp.join("optimizer.safetensors");
    let state: HashMap<String, Tensor> = opt.state().into_iter().collect();
    candle_core::safetensors::save(&state, &optimizer).map_err(candle_err(&optimizer))?;
    let toml = toml::to_string_pretty(config).map_err(|e| NnError::Config {
        field: "config",
        reason: e.to_string(),
    })?;
    let config_path = tmp.join("config.toml");
    std::fs::write(&config_path, toml).map_err(io(&config_path))?;
    let st = serde_json::to_string_pretty(&CheckpointState {
        step,
        optimizer_step: opt.t,
    })
    .map_err(|e| NnError::Config {
        field: "state",
        reason: e.to_string(),
    })?;
    let state_path = tmp.join("state.json");
    std::fs::write(&state_path, st).map_err(io(&state_path))?;
    for f in [&weights, &optimizer, &config_path, &state_path] {
        std::fs::File::open(f)
            .and_then(|file| file.sync_all())
            .map_err(io(f))?;
    }
    Ok(())
}

/// A model folder's files in memory (`config.toml`, `state.json`, `weights.safetensors` and,
/// when calibrated, `map.json`): what a folder is read into and what a binary can embed, so
/// that both load through one path ([`load_model_weights`]) and give identical outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelFiles {
    /// The model's name: its folder's name (`cpu-s0`), or what the embedder calls it.
    pub name: String,
    /// Where it came from, for messages: the folder, or `embedded:<name>`.
    pub origin: String,
    /// `config.toml`.
    pub config_toml: String,
    /// `state.json`.
    pub state_json: String,
    /// `weights.safetensors`.
    pub weights: std::borrow::Cow<'static, [u8]>,
    /// `map.json`, the calibrated inference settings, if the model has them.
    pub map_json: Option<String>,
}

impl ModelFiles {
    /// Read a model folder. Missing files are errors naming the folder and the file;
    /// `map.json` is optional.
    pub fn read_dir(dir: &Path) -> Result<Self> {
        let bad = |reason: String| NnError::Checkpoint {
            path: dir.to_path_buf(),
            reason,
        };
        if !dir.is_dir() {
            return Err(bad(
                "no such model folder (one holding weights.safetensors, config.toml and state.json)"
                    .into(),
            ));
        }
        let text =
            |f: &str| std::fs::read_to_string(dir.join(f)).map_err(|e| bad(format!("{f}: {e}")));
        let map_path = dir.join("map.json");
        let map_json = if map_path.exists() {
            Some(text("map.json")?)
        } else {
            None
        };
        let name = std::fs::canonicalize(dir)
            .ok()
            .and_then(|d| d.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| dir.display().to_string());
        Ok(Self {
            name,
            origin: dir.display().to_string(),
            config_toml: text("config.toml")?,
            state_json: text("state.json")?,
            weights: std::fs::read(dir.join("weights.safetensors"))
                .map_err(|e| bad(format!("weights.safetensors: {e}")))?
                .into(),
            map_json,
        })
    }

    fn bad(&self, reason: String) -> NnError {
        NnError::Checkpoint {
            path: self.origin.clone().into(),
            reason,
        }
    }

    /// The parsed `config.toml` (unknown keys refused, the network's ranges checked).
    pub fn config(&self) -> Result<Config> {
        let c: Config =
            toml::from_str(&self.config_toml).map_err(|e| self.bad(format!("config.toml: {e}")))?;
        c.net.validate()?;
        Ok(c)
    }

    /// The SHA-256 of the model's content, lower-case hex: each file's name, length and bytes
    /// in a fixed order (config.toml, state.json, weights.safetensors, map.json when present),
    /// so a folder and its embedded copy hash the same and any changed byte changes it.
    pub fn sha256(&self) -> String {
        use sha2::Digest;
        let mut h = sha2::Sha256::new();
        let mut part = |name: &str, bytes: &[u8]| {
            h.update(name.as_bytes());
            h.update((bytes.len() as u64).to_le_bytes());
            h.update(bytes);
        };
        part("config.toml", self.config_toml.as_bytes());
        part("state.json", self.state_json.as_bytes());
        part("weights.safetensors", &self.weights);
        if let Some(m) = &self.map_json {
            part("map.json", m.as_bytes());
        }
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// Load a model's weights into `varmap` (built for `expected`): the network configuration must
/// be the one the weights were trained with, every variable present with its shape, and every
/// weight finite (a NaN or infinite tensor is refused with its name).
pub fn load_model_weights(
    files: &ModelFiles,
    varmap: &VarMap,
    expected: &Config,
    device: &Device,
) -> Result<CheckpointState> {
    let cfg = files.config()?;
    if cfg.net != expected.net {
        return Err(files.bad(format!(
            "it was trained with another network configuration ({:?}); this run uses {:?}",
            cfg.net, expected.net
        )));
    }
    let state: CheckpointState = serde_json::from_str(&files.state_json)
        .map_err(|e| files.bad(format!("state.json: {e}")))?;
    let weights = candle_core::safetensors::load_buffer(&files.weights, device)
        .map_err(|e| files.bad(format!("weights.safetensors: {e}")))?;
    set_vars(varmap, &weights, |r| files.bad(r))?;
    Ok(state)
}

/// Set every variable of `varmap` from `weights`, checking presence, shape and finiteness.
fn set_vars(
    varmap: &VarMap,
    weights: &HashMap<String, Tensor>,
    bad: impl Fn(String) -> NnError,
) -> Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| bad("poisoned variable map".into()))?;
    for (name, var) in data.iter() {
        let t = weights
            .get(name)
            .ok_or_else(|| bad(format!("weights.safetensors has no tensor {name}")))?;
        if t.dims() != var.dims() {
            return Err(bad(format!(
                "tensor {name} has shape {:?}, the network needs {:?}",
                t.dims(),
                var.dims()
            )));
        }
        let finite = t
            .flatten_all()?
            .to_dtype(candle_core::DType::F32)?
            .to_vec1::<f32>()?
            .iter()
            .all(|v| v.is_finite());
        if !finite {
            return Err(bad(format!(
                "tensor {name} holds NaN or infinite values (a diverged run?)"
            )));
        }
        var.set(t)?;
    }
    Ok(())
}

/// Start a second training stage from the trained model in `dir` (a checkpoint folder):
/// `varmap` (built for `expected`) takes every variable the checkpoint has. The network
/// configurations must agree except for `events`, `state_events` and `state_max_pool`, and
/// only the event header's variables (`event.*`) may be missing from it (they keep their
/// initialisation). A model without `state_events` gives one with it its state header: the
/// input convolution's two new channels (the event maps) start at zero, so the header starts
/// out as it was. Likewise without `state_max_pool`: the output layer's weights on the
/// maximum start at zero.
/// Returns how many variables were set.
pub fn init_from_checkpoint(
    dir: &Path,
    varmap: &VarMap,
    expected: &Config,
    device: &Device,
) -> Result<usize> {
    let bad = |reason: String| NnError::Checkpoint {
        path: dir.to_path_buf(),
        reason,
    };
    let cfg = read_checkpoint_config(dir)?;
    let mut theirs = cfg.net.clone();
    theirs.events = expected.net.events;
    let widened = expected.net.state_events && !cfg.net.state_events;
    theirs.state_events = expected.net.state_events;
    let pooled = expected.net.state_max_pool && !cfg.net.state_max_pool;
    theirs.state_max_pool = expected.net.state_max_pool;
    if theirs != expected.net {
        return Err(bad(format!(
            "it was trained with another network configuration ({:?}); this run extends {:?}",
            cfg.net, expected.net
        )));
    }
    let weights = candle_core::safetensors::load(dir.join("weights.safetensors"), device)
        .map_err(|e| bad(format!("weights.safetensors: {e}")))?;
    let present: HashMap<String, Tensor> = {
        let data = varmap
            .data()
            .lock()
            .map_err(|_| bad("poisoned variable map".into()))?;
        let mut out = HashMap::new();
        for (name, var) in data.iter() {
            match weights.get(name) {
                Some(t)
                    if (widened && name == STATE_INPUT_WEIGHT)
                        || (pooled && name == STATE_OUTPUT_WEIGHT) =>
                {
                    out.insert(
                        name.clone(),
                        with_zero_inputs(name, t, var.dims()).map_err(bad)?,
                    );
                }
                Some(t) => {
                    out.insert(name.clone(), t.clone());
                }
                None if name.starts_with("event.") => {}
                None => return Err(bad(format!("weights.safetensors has no tensor {name}"))),
            }
        }
        out
    };
    let n = present.len();
    let sub = VarMap::new();
    {
        let data = varmap
            .data()
            .lock()
            .map_err(|_| bad("poisoned variable map".into()))?;
        let mut into = sub
            .data()
            .lock()
            .map_err(|_| bad("poisoned variable map".into()))?;
        for (name, var) in data.iter().filter(|(k, _)| present.contains_key(*k)) {
            into.insert(name.clone(), var.clone());
        }
    }
    set_vars(&sub, &present, bad)?;
    Ok(n)
}

/// The state header's input convolution: `[hidden, channels, 3, 3]`.
const STATE_INPUT_WEIGHT: &str = "state.rnn.wx.weight";

/// The state header's output layer: `[3, hidden]`, `[3, 2 hidden]` with `state_max_pool`.
const STATE_OUTPUT_WEIGHT: &str = "state.out.weight";

/// Weight `name`, `t` (`[out, c, ...]`), with zero inputs appended up to `dims` (`[out, c + n,
/// ...]`).
fn with_zero_inputs(name: &str, t: &Tensor, dims: &[usize]) -> std::result::Result<Tensor, String> {
    let have = t.dims();
    if have.len() != dims.len()
        || have.len() < 2
        || have[0] != dims[0]
        || have[2..] != dims[2..]
        || have[1] > dims[1]
    {
        return Err(format!(
            "{name} is {have:?} in the checkpoint, {dims:?} here: not the same layer with inputs added"
        ));
    }
    let mut shape = dims.to_vec();
    shape[1] = dims[1] - have[1];
    let extra = Tensor::zeros(shape, t.dtype(), t.device()).map_err(|e| e.to_string())?;
    Tensor::cat(&[t, &extra], 1).map_err(|e| e.to_string())
}

/// Read a checkpoint's configuration (to build the network before loading weights).
pub fn read_checkpoint_config(dir: &Path) -> Result<Config> {
    Config::read(&dir.join("config.toml")).map_err(|e| NnError::Checkpoint {
        path: dir.to_path_buf(),
        reason: e.to_string(),
    })
}

/// Load weights into `varmap` (built for `expected`) and, when given, the optimizer state.
/// Errors name the checkpoint: missing files, truncated safetensors, another configuration,
/// wrong shapes.
pub fn load_checkpoint(
    dir: &Path,
    varmap: &VarMap,
    expected: &Config,
    opt: Option<&mut AmsGrad>,
    device: &Device,
) -> Result<CheckpointState> {
    let bad = |reason: String| NnError::Checkpoint {
        path: dir.to_path_buf(),
        reason,
    };
    let cfg = read_checkpoint_config(dir)?;
    if cfg.net != expected.net {
        return Err(bad(format!(
            "it was trained with another network configuration ({:?}); this run uses {:?}",
            cfg.net, expected.net
        )));
    }
    let st_path = dir.join("state.json");
    let text = std::fs::read_to_string(&st_path).map_err(|e| bad(format!("state.json: {e}")))?;
    let state: CheckpointState =
        serde_json::from_str(&text).map_err(|e| bad(format!("state.json: {e}")))?;
    let weights = candle_core::safetensors::load(dir.join("weights.safetensors"), device)
        .map_err(|e| bad(format!("weights.safetensors: {e}")))?;
    set_vars(varmap, &weights, bad)?;
    if let Some(opt) = opt {
        let os = candle_core::safetensors::load(dir.join("optimizer.safetensors"), device)
            .map_err(|e| bad(format!("optimizer.safetensors: {e}")))?;
        opt.load_state(state.optimizer_step, |k| os.get(k).cloned())
            .map_err(bad)?;
    }
    Ok(state)
}
