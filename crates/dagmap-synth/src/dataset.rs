//! Datasets: many areas, cut into crops, with a manifest and area-disjoint splits.

use crate::area::{make_area, trajectory_csv};
use crate::config::SynthConfig;
use crate::error::{Result, SynthError, config_err};
use crate::rng::Rng;
use crate::{World, WorldSource};
use dagmap_geom::{BevGrid, RasterSidecar, write_atomically};
use dagmap_graph::LaneGraph;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Format tag of [`Manifest`].
pub const MANIFEST_FORMAT: &str = "dagmap-synth/1";

/// What to write.
#[derive(Clone, Debug)]
pub struct DatasetOptions {
    /// Output directory.
    pub out: PathBuf,
    /// Procedural areas.
    pub areas: usize,
    /// Seed of everything.
    pub seed: u64,
    /// Real maps, each one more area: (name, lane graph in metres).
    pub maps: Vec<(String, LaneGraph)>,
    /// Also write each area's aggregated cloud (LAZ) and trajectory (CSV).
    pub clouds: bool,
    /// Skip areas whose files are already complete (their `areas/<id>.json` exists).
    pub resume: bool,
    /// The configuration.
    pub config: SynthConfig,
}

/// One crop in the manifest (paths relative to the dataset directory).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ManifestCrop {
    /// `area0003_0`.
    pub id: String,
    /// The area it belongs to.
    pub area: String,
    /// The 8-bit lowest-return intensity PNG (0-255, not rescaled), with a `.json` sidecar.
    pub raster: String,
    /// The visible ground truth in the crop's pixel frame (`LaneGraph` JSON).
    pub ground_truth: String,
    /// Where the area comes from.
    pub source: WorldSource,
    /// The crop's grid in the world frame.
    pub grid: BevGrid,
    /// Boundaries, forks and merges of the ground truth.
    pub boundaries: usize,
    /// Fork vertices.
    pub forks: usize,
    /// Merge vertices.
    pub merges: usize,
}

/// One cross-validation split: area ids.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Split {
    /// 0, 1, 2.
    pub index: usize,
    /// Training areas (70 %).
    pub train: Vec<String>,
    /// Validation areas (15 %).
    pub val: Vec<String>,
    /// Test areas (15 %).
    pub test: Vec<String>,
}

/// `DIR/manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`].
    pub format: String,
    /// The seed.
    pub seed: u64,
    /// The configuration used.
    pub config: SynthConfig,
    /// Every crop.
    pub crops: Vec<ManifestCrop>,
    /// Three splits by area (the paper's three cross-validation splits).
    pub splits: Vec<Split>,
    /// What wrote it: `dagmap-synth <version>` ([`SIMULATOR`]); empty in older manifests.
    #[serde(default)]
    pub simulator: String,
    /// SHA-256 of the crops' contents ([`content_sha256`]): what a model records it was
    /// trained on; empty in older manifests.
    #[serde(default)]
    pub content_sha256: String,
}

/// The simulator's name and version, recorded in every manifest.
pub const SIMULATOR: &str = concat!("dagmap-synth ", env!("CARGO_PKG_VERSION"));

/// SHA-256 over every crop's id, raster PNG, sidecar and ground truth, in manifest order (lower
/// -case hex): two datasets hash the same exactly when their crops are the same bytes.
pub fn content_sha256(dir: &Path, crops: &[ManifestCrop]) -> Result<String> {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    for c in crops {
        h.update(c.id.as_bytes());
        let sidecar = format!("{}.json", c.raster);
        for rel in [&c.raster, &sidecar, &c.ground_truth] {
            let path = dir.join(rel);
            let bytes = std::fs::read(&path).map_err(io(&path))?;
            h.update((bytes.len() as u64).to_le_bytes());
            h.update(&bytes);
        }
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

impl Manifest {
    /// Read `DIR/manifest.json`.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join("manifest.json");
        let text = std::fs::read_to_string(&path).map_err(|source| SynthError::Io {
            path: path.clone(),
            source,
        })?;
        Self::parse(&text, &path)
    }

    /// Parse and check a manifest's text (`path` names it in errors), as [`read`].
    ///
    /// [`read`]: Self::read
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let manifest: Manifest = serde_json::from_str(text).map_err(|e| SynthError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
        })?;
        manifest.validate(path)?;
        Ok(manifest)
    }

    /// Refuse what would make readers misread the dataset or write outside their folders: an
    /// unknown format version, crop ids and area names that are not plain file names (they
    /// name output files), file paths that are absolute or climb out of the dataset.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let bad = |place: String, reason: String| SynthError::Manifest {
            path: path.to_path_buf(),
            place,
            reason,
        };
        if self.format != MANIFEST_FORMAT {
            return Err(bad(
                "format".into(),
                format!(
                    "unknown manifest format {:?} (this build reads {MANIFEST_FORMAT:?})",
                    self.format
                ),
            ));
        }
        for (k, c) in self.crops.iter().enumerate() {
            for (field, name) in [("id", &c.id), ("area", &c.area)] {
                if !dagmap_geom::is_plain_file_name(name) {
                    return Err(bad(
                        format!("crops[{k}].{field}"),
                        format!(
                            "{name:?} is not a plain file name (no separators, `..` or absolute paths)"
                        ),
                    ));
                }
            }
            for (field, rel) in [("raster", &c.raster), ("ground_truth", &c.ground_truth)] {
                if !is_inside_relative(rel) {
                    return Err(bad(
                        format!("crops[{k}].{field}"),
                        format!("{rel:?} must be a relative path inside the dataset"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The crops of one split's part (`"train"`, `"val"` or `"test"`).
    pub fn crops_in(&self, split: usize, part: &str) -> Vec<&ManifestCrop> {
        let Some(s) = self.splits.get(split) else {
            return Vec::new();
        };
        let areas = match part {
            "train" => &s.train,
            "val" => &s.val,
            "test" => &s.test,
            _ => return Vec::new(),
        };
        self.crops
            .iter()
            .filter(|c| areas.contains(&c.area))
            .collect()
    }
}

/// A relative path with only normal components (no root, prefix, `.` or `..`).
fn is_inside_relative(rel: &str) -> bool {
    use std::path::Component;
    !rel.is_empty()
        && !rel.contains('\0')
        && Path::new(rel)
            .components()
            .all(|c| matches!(c, Component::Normal(_)))
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SynthError + '_ {
    move |source| SynthError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_vec_pretty(value).map_err(|e| SynthError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e),
    })?;
    write_atomically(path, |w| w.write_all(&text)).map_err(io(path))
}

/// Area-disjoint 70:15:15 splits, three of them, each a different shuffle.
pub fn splits(areas: &[String], seed: u64) -> Vec<Split> {
    let groups: Vec<Vec<String>> = areas.iter().map(|a| vec![a.clone()]).collect();
    splits_of_groups(&groups, seed)
}

/// Road-disjoint 70:15:15 splits: like [`splits`], but the shares count `groups` (the scans of
/// one road, `dagmap synth --scans-per-map`) and a group's areas always share a part, so a
/// model never meets, in its validation or test part, another scan of a road it trained on.
/// With one area per group this is [`splits`], to the byte.
pub fn splits_of_groups(groups: &[Vec<String>], seed: u64) -> Vec<Split> {
    (0..3)
        .map(|index| {
            let mut ids = groups.to_vec();
            let mut rng = Rng::new(seed).derive(40, index as u64);
            for i in (1..ids.len()).rev() {
                let j = (rng.next_u64() % (i as u64 + 1)) as usize;
                ids.swap(i, j);
            }
            let n = ids.len();
            let (n_test, n_val) = if n >= 3 {
                let t = ((n as f64 * 0.15).round() as usize).max(1);
                (t, t)
            } else {
                (usize::from(n >= 2), 0)
            };
            let test = ids.split_off(n - n_test);
            let val = ids.split_off(ids.len() - n_val);
            Split {
                index,
                train: ids.concat(),
                val: val.concat(),
                test: test.concat(),
            }
        })
        .collect()
}

/// Write a dataset: per area `crops/<crop>.png` (+ sidecar), `gt/<crop>.json`, with `clouds`
/// also `clouds/<area>.laz` and `clouds/<area>_trajectory.csv`; `areas/<area>.json` once an
/// area is complete (what `resume` looks for); then `manifest.json`. `progress(done, total)` is
/// called after every area. The same options give identical bytes.
pub fn write_dataset(
    options: &DatasetOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<Manifest> {
    let cfg = &options.config;
    cfg.validate()?;
    if options.areas == 0 && options.maps.is_empty() {
        return Err(config_err(
            "areas",
            "nothing to make: zero areas and no maps",
        ));
    }
    let out = &options.out;
    // A dataset is complete only once its manifest is written, last: drop an old one first, so
    // a run killed half-way never leaves an old manifest over new crops.
    let manifest_path = out.join("manifest.json");
    match std::fs::remove_file(&manifest_path) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io(&manifest_path)(e)),
    }
    for d in ["crops", "gt", "areas", "clouds"] {
        if d == "clouds" && !options.clouds {
            continue;
        }
        let p = out.join(d);
        std::fs::create_dir_all(&p).map_err(io(&p))?;
    }
    let total = options.areas + options.maps.len();
    let root = Rng::new(options.seed);
    let mut all: Vec<ManifestCrop> = Vec::new();
    // The splits' groups: a procedural area alone, every scan of one real map together.
    let mut groups: Vec<(Option<&str>, Vec<String>)> = Vec::new();
    for a in 0..total {
        let id = format!("area{a:04}");
        let road = a
            .checked_sub(options.areas)
            .map(|m| options.maps[m].0.as_str());
        match groups
            .iter_mut()
            .find(|(r, _)| road.is_some() && *r == road)
        {
            Some((_, ids)) => ids.push(id.clone()),
            None => groups.push((road, vec![id.clone()])),
        }
        let done = out.join("areas").join(format!("{id}.json"));
        if options.resume && done.exists() {
            let text = std::fs::read_to_string(&done).map_err(io(&done))?;
            let crops: Vec<ManifestCrop> =
                serde_json::from_str(&text).map_err(|e| SynthError::Io {
                    path: done.clone(),
                    source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
                })?;
            all.extend(crops);
            progress(a + 1, total);
            continue;
        }
        let seed = root.derive(50, a as u64).next_u64();
        let world = if a < options.areas {
            World::procedural(cfg, seed)?
        } else {
            let (name, graph) = &options.maps[a - options.areas];
            World::from_lane_graph(graph, name, cfg, seed)?
        };
        let laz = options
            .clouds
            .then(|| out.join("clouds").join(format!("{id}.laz")));
        let area = make_area(&world, cfg, seed, laz.as_deref())?;
        if options.clouds {
            let p = out.join("clouds").join(format!("{id}_trajectory.csv"));
            let csv = trajectory_csv(&area.trajectory);
            write_atomically(&p, |w| w.write_all(csv.as_bytes())).map_err(io(&p))?;
            // The visible ground truth in the cloud's frame, so a drive can be mapped and
            // scored like a sensor log: `dagmap map CLOUD --along TRAJECTORY --gt GT`.
            let p = out.join("clouds").join(format!("{id}_gt.geojson"));
            area.ground_truth_world.write_geojson(&p)?;
        }
        let mut crops = Vec::new();
        for (k, c) in area.crops.iter().enumerate() {
            let cid = format!("{id}_{k}");
            let raster = format!("crops/{cid}.png");
            let gt = format!("gt/{cid}.json");
            let png = out.join(&raster);
            c.image
                .intensity
                .map(|&v| v.min(255) as u8)
                .write_png(&png)?;
            RasterSidecar {
                grid: c.grid,
                crs: None,
                values: Some(
                    "synthetic: intensity of the lowest return per pixel on 0-255 (Argoverse 2 scale), not rescaled"
                        .into(),
                ),
            }
            .write_for(&png)?;
            write_json(&out.join(&gt), &c.ground_truth)?;
            crops.push(ManifestCrop {
                id: cid,
                area: id.clone(),
                raster,
                ground_truth: gt,
                source: world.source.clone(),
                grid: c.grid,
                boundaries: c.ground_truth.boundary_metas().len(),
                forks: c.ground_truth.forks().count(),
                merges: c.ground_truth.merges().count(),
            });
        }
        write_json(&done, &crops)?;
        all.extend(crops);
        progress(a + 1, total);
    }
    let content = content_sha256(out, &all)?;
    let manifest = Manifest {
        format: MANIFEST_FORMAT.into(),
        seed: options.seed,
        config: cfg.clone(),
        crops: all,
        splits: splits_of_groups(
            &groups.into_iter().map(|(_, ids)| ids).collect::<Vec<_>>(),
            options.seed,
        ),
        simulator: SIMULATOR.into(),
        content_sha256: content,
    };
    write_json(&out.join("manifest.json"), &manifest)?;
    Ok(manifest)
}
