//! Event-header ensembles (ours; issue 19, session 29): one model whose event maps are the
//! pixelwise maximum of several event headers, each trained on its own data on the same frozen
//! tracer (`[train] events_only`).
//!
//! Session 28 found that one header trained on both kinds of exit (40-60 m gore tapers, and
//! sharp ones whose lines part at once) trades one for the other. Two headers, each trained on
//! its own mix, are put side by side here instead ([`write_event_ensemble`]); the network reads them
//! through `[net] extra_event_heads` ([`crate::DagMapperNet::features`]).

use crate::checkpoint::{ModelFiles, io, write_folder_atomically};
use crate::config::NetKind;
use crate::error::{NnError, Result};
use crate::model::event_header_prefix;
use candle_core::{Device, Tensor};
use std::collections::HashMap;
use std::path::Path;

/// The tensors of a model's `weights.safetensors`, on the CPU.
fn tensors(files: &ModelFiles) -> Result<HashMap<String, Tensor>> {
    candle_core::safetensors::load_buffer(&files.weights, &Device::Cpu).map_err(|e| {
        NnError::Checkpoint {
            path: files.origin.clone().into(),
            reason: format!("weights.safetensors: {e}"),
        }
    })
}

/// Whether two tensors hold the same shape and the same values, bit for bit.
fn same(a: &Tensor, b: &Tensor) -> Result<bool> {
    if a.dims() != b.dims() || a.dtype() != b.dtype() {
        return Ok(false);
    }
    let a = a.flatten_all()?.to_dtype(candle_core::DType::F32)?;
    let b = b.flatten_all()?.to_dtype(candle_core::DType::F32)?;
    let (a, b) = (a.to_vec1::<f32>()?, b.to_vec1::<f32>()?);
    Ok(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()))
}

/// Write to the new folder `out` a model whose event maps are the pixelwise maximum of
/// `base`'s event header and those of `others`: `base`'s files with `[net]
/// extra_event_heads = others.len()` in its `config.toml` and each other's `event.*` tensors as `event2.*`, `event3.*`, ... in its
/// weights. `state.json` and `map.json` are `base`'s; `ensemble.json` names every source
/// with its content hash ([`ModelFiles::sha256`]). Written into a temporary folder beside
/// `out` and renamed, so a failure leaves no model half written; an existing `out` is refused.
///
/// Every model must be a DAGMapper network with one event header and the same network
/// configuration, and every tensor outside the event header must be `base`'s bit for bit
/// (each event header trained on the same frozen tracer): an error names the first that is
/// not, and the model it came from.
pub fn write_event_ensemble(base: &ModelFiles, others: &[ModelFiles], out: &Path) -> Result<()> {
    let bad = |files: &ModelFiles, reason: String| NnError::Checkpoint {
        path: files.origin.clone().into(),
        reason,
    };
    let mut config = base.config()?;
    if config.net.kind != NetKind::Dagmapper
        || !config.net.events
        || config.net.extra_event_heads != 0
    {
        return Err(bad(
            base,
            "the base of an event ensemble is a DAGMapper model with one event header ([net] events = true, no extra_event_heads)".into(),
        ));
    }
    if others.is_empty() {
        return Err(bad(base, "an ensemble needs a second event header".into()));
    }
    let base_tensors = tensors(base)?;
    let mut out_tensors = base_tensors.clone();
    let mut names: Vec<&String> = base_tensors.keys().collect();
    names.sort();
    for (i, other) in others.iter().enumerate() {
        let net = other.config()?.net;
        if net != config.net {
            return Err(bad(
                other,
                format!(
                    "another network configuration ({net:?}) than the base's ({:?}): an ensemble's event headers share one tracer",
                    config.net
                ),
            ));
        }
        let theirs = tensors(other)?;
        for &name in &names {
            let mine = &base_tensors[name];
            match (name.strip_prefix("event."), theirs.get(name)) {
                (_, None) => {
                    return Err(bad(
                        other,
                        format!("weights.safetensors has no tensor {name}"),
                    ));
                }
                (Some(rest), Some(t)) => {
                    out_tensors.insert(format!("{}.{rest}", event_header_prefix(i + 1)), t.clone());
                }
                (None, Some(t)) => {
                    if !same(mine, t)? {
                        return Err(bad(
                            other,
                            format!(
                                "tensor {name} differs from the base's: an ensemble's event headers must be trained on the same frozen tracer ([train] events_only from one model)"
                            ),
                        ));
                    }
                }
            }
        }
    }
    config.net.extra_event_heads = others.len();
    let config_toml = toml::to_string_pretty(&config).map_err(|e| NnError::Config {
        field: "config",
        reason: e.to_string(),
    })?;
    let sources = serde_json::json!({
        "what": "an event-header ensemble (dagmap ensemble): the event maps are the pixelwise maximum of these models' event headers, on the base's tracer",
        "base": { "model": base.origin, "sha256": base.sha256() },
        "event_headers": others
            .iter()
            .enumerate()
            .map(|(i, o)| serde_json::json!({
                "prefix": event_header_prefix(i + 1),
                "model": o.origin,
                "sha256": o.sha256(),
            }))
            .collect::<Vec<_>>(),
    });
    if out.exists() {
        return Err(NnError::Checkpoint {
            path: out.to_path_buf(),
            reason: "already exists: an ensemble is written to a new folder".into(),
        });
    }
    write_folder_atomically(out, |tmp| {
        let weights = tmp.join("weights.safetensors");
        candle_core::safetensors::save(&out_tensors, &weights).map_err(|e| {
            NnError::Checkpoint {
                path: weights.clone(),
                reason: format!("writing failed: {e}"),
            }
        })?;
        let mut files = vec![
            ("config.toml", config_toml.clone()),
            ("state.json", base.state_json.clone()),
            (
                "ensemble.json",
                serde_json::to_string_pretty(&sources).map_err(|e| NnError::Config {
                    field: "ensemble",
                    reason: e.to_string(),
                })?,
            ),
        ];
        if let Some(m) = &base.map_json {
            files.push(("map.json", m.clone()));
        }
        for (f, text) in files {
            let path = tmp.join(f);
            std::fs::write(&path, text).map_err(io(&path))?;
        }
        Ok(())
    })
}
