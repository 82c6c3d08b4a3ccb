//! The default model, embedded in the binary at build time (`models/cpu-roi-events-ens`'s files), and
//! how a command picks its model: `--model DIR`, else `$DAGMAP_MODEL`, else the embedded one.
//! So an installed `dagmap` maps from any folder, and every output can name the model (and
//! its content hash) that made it.

use anyhow::{Context, Result};
use dagmap_nn::ModelFiles;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The embedded default model's name (its folder under `models/`).
pub const DEFAULT_MODEL: &str = "cpu-roi-events-ens";

/// The environment variable naming a model folder to use instead of the embedded default.
pub const MODEL_ENV: &str = "DAGMAP_MODEL";

/// The git commit the binary was built from (`build.rs`).
pub const GIT_COMMIT: &str = env!("DAGMAP_GIT_COMMIT");

macro_rules! model_file {
    ($f:literal) => {
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../models/cpu-roi-events-ens/",
            $f
        )
    };
}

/// The embedded default model's files.
pub fn embedded() -> ModelFiles {
    ModelFiles {
        name: DEFAULT_MODEL.into(),
        origin: format!("embedded:{DEFAULT_MODEL}"),
        config_toml: include_str!(model_file!("config.toml")).into(),
        state_json: include_str!(model_file!("state.json")).into(),
        weights: std::borrow::Cow::Borrowed(include_bytes!(model_file!("weights.safetensors"))),
        map_json: Some(include_str!(model_file!("map.json")).into()),
    }
}

/// The embedded model's content hash (computed once).
pub fn embedded_sha256() -> &'static str {
    static HASH: OnceLock<String> = OnceLock::new();
    HASH.get_or_init(|| embedded().sha256())
}

/// Where a command's model comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ModelChoice {
    /// A folder given with `--model`.
    Flag(PathBuf),
    /// A folder named by `$DAGMAP_MODEL`.
    Env(PathBuf),
    /// The embedded default.
    Embedded,
}

impl ModelChoice {
    /// `--model` if given, else `$DAGMAP_MODEL` if set and not empty, else the embedded model.
    pub fn resolve(flag: Option<&Path>) -> Self {
        if let Some(p) = flag {
            return Self::Flag(p.to_path_buf());
        }
        match std::env::var_os(MODEL_ENV) {
            Some(v) if !v.is_empty() => Self::Env(PathBuf::from(v)),
            _ => Self::Embedded,
        }
    }

    /// Read the chosen model's files.
    pub fn files(&self) -> Result<ModelFiles> {
        match self {
            Self::Flag(dir) => Ok(ModelFiles::read_dir(dir)?),
            Self::Env(dir) => ModelFiles::read_dir(dir)
                .with_context(|| format!("the model named by ${MODEL_ENV}")),
            Self::Embedded => Ok(embedded()),
        }
    }
}

/// `dagmap --version`: the crate version, the commit, the default model and its hash.
pub fn version_text() -> &'static str {
    static TEXT: OnceLock<String> = OnceLock::new();
    TEXT.get_or_init(|| {
        format!(
            "{} (commit {GIT_COMMIT}; default model {DEFAULT_MODEL}, sha256 {})",
            env!("CARGO_PKG_VERSION"),
            embedded_sha256()
        )
    })
}

/// What made an output: written into GeoJSON (`"dagmap"` member), Lanelet2 (`generator`) and
/// score reports, for map audits.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Provenance {
    /// `dagmap <version> (<commit>)`.
    pub generator: String,
    /// The model's name.
    pub model: String,
    /// The model's content hash ([`ModelFiles::sha256`]).
    pub model_sha256: String,
}

impl Provenance {
    /// For outputs made with `files`.
    pub fn of(files: &ModelFiles) -> Self {
        Self {
            generator: format!("dagmap {} ({GIT_COMMIT})", env!("CARGO_PKG_VERSION")),
            model: files.name.clone(),
            model_sha256: files.sha256(),
        }
    }

    /// As GeoJSON properties.
    pub fn json(&self) -> serde_json::Map<String, serde_json::Value> {
        match serde_json::to_value(self) {
            Ok(serde_json::Value::Object(m)) => m,
            _ => serde_json::Map::new(),
        }
    }

    /// The Lanelet2 `generator` attribute.
    pub fn generator_attr(&self) -> String {
        format!(
            "{}; model {} sha256 {}",
            self.generator, self.model, self.model_sha256
        )
    }
}
