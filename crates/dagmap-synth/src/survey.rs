//! A synthetic survey (issue 21): one long procedural highway with forks and merges every few
//! hundred metres, scanned in several drives, delivered the way mobile-mapping surveys are: LAZ
//! tiles in UTM with their CRS, one trajectory per drive, and the ground truth of the whole
//! region. Synthetic data, made by our simulator: no real survey is reachable from here.

use crate::config::SynthConfig;
use crate::error::{Result, SynthError};
use crate::scan::{plan_passes, scan_world};
use crate::{Surface, World, trajectory_csv};
use dagmap_cloud::{PointBatch, TileWriter, TimedPose};
use dagmap_geom::Vector2;
use dagmap_graph::VisibilityOptions;
use dagmap_maps::GeoFrame;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Settings of [`write_survey`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SurveyConfig {
    /// Length of the surveyed highway (km).
    pub length_km: f64,
    /// Drives (passes along different lanes).
    pub drives: u32,
    /// A fork or a merge every this many metres, in turn.
    pub event_spacing_m: f64,
    /// Tile edge (metres).
    pub tile_m: f64,
    /// UTM zone of the region (northern hemisphere).
    pub utm_zone: u8,
    /// Where the simulator's origin lands in UTM (metres).
    pub origin_easting: f64,
    /// See `origin_easting`.
    pub origin_northing: f64,
}

impl Default for SurveyConfig {
    fn default() -> Self {
        Self {
            length_km: 5.0,
            drives: 2,
            event_spacing_m: 700.0,
            tile_m: 500.0,
            utm_zone: 32,
            origin_easting: 500_000.0,
            origin_northing: 5_600_000.0,
        }
    }
}

/// What [`write_survey`] wrote.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SurveyOutput {
    /// The LAZ tiles.
    pub tiles: Vec<PathBuf>,
    /// One trajectory CSV per drive (UTM metres).
    pub trajectories: Vec<PathBuf>,
    /// The ground truth of the whole region, WGS84 GeoJSON.
    pub ground_truth: PathBuf,
    /// Points written.
    pub points: u64,
    /// Forks and merges in the ground truth.
    pub forks: usize,
    /// See `forks`.
    pub merges: usize,
    /// The CRS, as OGC WKT.
    pub crs_wkt: String,
}

/// The poses split into drives where they jump back more than 20 m.
fn drives_of(poses: &[TimedPose]) -> Vec<Vec<TimedPose>> {
    let mut out: Vec<Vec<TimedPose>> = Vec::new();
    for p in poses {
        let jump = out
            .last()
            .and_then(|d| d.last())
            .is_some_and(|q| (p.translation - q.translation).norm() > 20.0);
        if out.is_empty() || jump {
            out.push(Vec::new());
        }
        out.last_mut().expect("pushed").push(*p);
    }
    out
}

/// Make a survey in `out`: `tiles/tile_E_N.laz`, `trajectory_K.csv` per drive,
/// `ground_truth.geojson`, `survey.json` (this output, to be read back). `base` gives
/// everything but the highway's length, events and passes; the road's curves are kept gentle
/// (radius at least 20 km) so one simulated surface along it holds it.
pub fn write_survey(
    base: &SynthConfig,
    survey: &SurveyConfig,
    seed: u64,
    out: &Path,
) -> Result<SurveyOutput> {
    let bad = |field: &'static str, reason: String| SynthError::Config { field, reason };
    if !(survey.length_km.is_finite() && (0.5..=20.0).contains(&survey.length_km)) {
        return Err(bad(
            "length_km",
            format!("{} must be 0.5 to 20 km", survey.length_km),
        ));
    }
    if survey.drives == 0 {
        return Err(bad("drives", "a survey needs at least one drive".into()));
    }
    let mut cfg = base.clone();
    cfg.crop.length_m = survey.length_km * 1000.0;
    cfg.highway.length_m = cfg.crop.length_m + 120.0;
    cfg.highway.event_spacing_m = Some(survey.event_spacing_m);
    cfg.highway.min_radius_m = cfg.highway.min_radius_m.max(20_000.0);
    cfg.drive.min_passes = survey.drives;
    cfg.drive.max_passes = survey.drives;
    let world = World::procedural(&cfg, seed)?;
    let surface = Surface::build(&world, &cfg, seed)?;
    let passes = plan_passes(&world, &cfg, seed);
    let frame = GeoFrame {
        zone: survey.utm_zone,
        north: true,
        origin_easting: 0.0,
        origin_northing: 0.0,
    };
    let wkt = frame.utm_wkt();
    let by = Vector2::new(survey.origin_easting, survey.origin_northing);
    let tiles_dir = out.join("tiles");
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| SynthError::Cloud(dagmap_cloud::CloudError::Io { path, source })
    };
    std::fs::create_dir_all(&tiles_dir).map_err(io(&tiles_dir))?;
    let mut tiles = TileWriter::new(survey.tile_m, &tiles_dir, "tile", Some(&wkt))?;
    let mut points = 0u64;
    let mut moved = PointBatch::default();
    let (trajectory, _) = scan_world(&world, &surface, &passes, &cfg, seed, |batch| {
        moved.clone_from(batch);
        for (x, y) in moved.x.iter_mut().zip(&mut moved.y) {
            *x += by.x;
            *y += by.y;
        }
        points += moved.len() as u64;
        tiles.write(&moved)?;
        Ok(())
    })?;
    let tiles = tiles.finish()?;
    let mut trajectories = Vec::new();
    for (k, mut drive) in drives_of(&trajectory).into_iter().enumerate() {
        for p in &mut drive {
            p.translation.x += by.x;
            p.translation.y += by.y;
        }
        let path = out.join(format!("trajectory_{k}.csv"));
        let csv = trajectory_csv(&drive);
        dagmap_geom::write_atomically(&path, |w| std::io::Write::write_all(w, csv.as_bytes()))
            .map_err(io(&path))?;
        trajectories.push(path);
    }
    let gt = world
        .graph()?
        .visible(&VisibilityOptions::default())?
        .translated(by)?;
    let ground_truth = out.join("ground_truth.geojson");
    dagmap_maps::write_wgs84_geojson(&gt, &frame, &ground_truth)?;
    let output = SurveyOutput {
        tiles,
        trajectories,
        ground_truth,
        points,
        forks: gt.forks().count(),
        merges: gt.merges().count(),
        crs_wkt: wkt,
    };
    let json = serde_json::to_vec_pretty(&output).map_err(|e| bad("survey.json", e.to_string()))?;
    let path = out.join("survey.json");
    dagmap_geom::write_atomically(&path, |w| std::io::Write::write_all(w, &json))
        .map_err(io(&path))?;
    Ok(output)
}
