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

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> NnError + '_ {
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
    let parent = dir.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(io(parent))?;
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "checkpoint".into());
    let tmp = parent.join(format!(".{name}.tmp"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    varmap.save(tmp.join("weights.safetensors"))?;
    let state: HashMap<String, Tensor> = opt.state().into_iter().collect();
    candle_core::safetensors::save(&state, tmp.join("optimizer.safetensors"))?;
    let toml = toml::to_string_pretty(config).map_err(|e| NnError::Config {
        field: "config",
        reason: e.to_string(),
    })?;
    std::fs::write(tmp.join("config.toml"), toml).map_err(io(&tmp))?;
    let st = serde_json::to_string_pretty(&CheckpointState {
        step,
        optimizer_step: opt.t,
    })
    .map_err(|e| NnError::Config {
        field: "state",
        reason: e.to_string(),
    })?;
    std::fs::write(tmp.join("state.json"), st).map_err(io(&tmp))?;
    let old = parent.join(format!(".{name}.old"));
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(io(dir))?;
    }
    std::fs::rename(&tmp, dir).map_err(io(dir))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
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
    {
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
            var.set(t)?;
        }
    }
    if let Some(opt) = opt {
        let os = candle_core::safetensors::load(dir.join("optimizer.safetensors"), device)
            .map_err(|e| bad(format!("optimizer.safetensors: {e}")))?;
        opt.load_state(state.optimizer_step, |k| os.get(k).cloned())
            .map_err(bad)?;
    }
    Ok(state)
}
