//! Drives cut into crops: a trajectory split into passes, each pass cut into the paper's
//! crops along it (400 m by 60 m at 5 cm/px, oriented along the drive, as the model was
//! trained), consecutive crops overlapping, and each crop's *core*, the part of it whose
//! mapping is kept when the crops are joined (`dagmap_graph::CoreJoin`).
//!
//! Consecutive crops of a pass overlap by [`DriveConfig::overlap_m`]; each keeps what lies
//! between the middles of its overlaps with its neighbours. A pass that repeats an earlier one
//! (another lane of the same road) is dropped: the cloud aggregates both, and the earlier
//! pass's crops already hold the road around the later one.

use crate::{CloudError, Result, Trajectory};
use dagmap_geom::{
    BevGrid, CropConfig, DEFAULT_METRES_PER_PIXEL, Point2, Polyline, Vector2, crops_along,
};
use serde::{Deserialize, Serialize};

/// Settings of [`plan_drive`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DriveConfig {
    /// Crop length along the drive (metres; the paper's 400).
    pub crop_length_m: f64,
    /// Crop width across the drive (metres; the paper's 60 at most).
    pub crop_width_m: f64,
    /// Overlap of consecutive crops (metres): a boundary near a crop's end is traced from
    /// context on both sides in one of the two. At most half the crop length.
    pub overlap_m: f64,
    /// Resolution of the crops (metres per pixel).
    pub metres_per_pixel: f64,
    /// Poses closer than this to the previous kept one are skipped (a vehicle standing still).
    pub min_pose_spacing_m: f64,
    /// A jump of more than this between consecutive poses starts a new pass.
    pub pass_jump_m: f64,
    /// A turn of more than this (degrees) from one step to the next starts a new pass: the
    /// drive reverses at once, as a log that goes on with the return on the other carriageway
    /// does (or a pose glitch). Without it a crop straddling the reversal is cut along the
    /// chord between the two carriageways, askew to both. A U-turn driven through, a few
    /// degrees a step, stays one pass.
    pub pass_turn_deg: f64,
    /// A pass with at least this share of its poses within a third of the crop width of an
    /// earlier kept pass repeats it and is dropped.
    pub repeat_share: f64,
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            crop_length_m: 400.0,
            crop_width_m: 60.0,
            overlap_m: 50.0,
            metres_per_pixel: DEFAULT_METRES_PER_PIXEL,
            min_pose_spacing_m: 0.5,
            pass_jump_m: 20.0,
            pass_turn_deg: 90.0,
            repeat_share: 0.9,
        }
    }
}

impl DriveConfig {
    fn validate(&self) -> Result<()> {
        for (what, v) in [
            ("crop_length_m", self.crop_length_m),
            ("crop_width_m", self.crop_width_m),
            ("metres_per_pixel", self.metres_per_pixel),
            ("pass_jump_m", self.pass_jump_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(CloudError::Config {
                    reason: format!("drive {what} = {v}: must be a finite number > 0"),
                });
            }
        }
        for (what, v) in [
            ("overlap_m", self.overlap_m),
            ("min_pose_spacing_m", self.min_pose_spacing_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(CloudError::Config {
                    reason: format!("drive {what} = {v}: must be a finite number >= 0"),
                });
            }
        }
        if !(self.pass_turn_deg > 0.0 && self.pass_turn_deg <= 180.0) {
            return Err(CloudError::Config {
                reason: format!(
                    "drive pass_turn_deg = {}: must be in (0, 180]",
                    self.pass_turn_deg
                ),
            });
        }
        if !(0.0..=1.0).contains(&self.repeat_share) {
            return Err(CloudError::Config {
                reason: format!(
                    "drive repeat_share = {}: must be in [0, 1]",
                    self.repeat_share
                ),
            });
        }
        Ok(())
    }
}

/// One crop of a drive.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DriveCrop {
    /// The crop's oriented grid (columns along the drive).
    pub grid: BevGrid,
    /// The columns of `grid` whose mapping is kept (a sub-grid of it).
    pub core: BevGrid,
    /// The pass it belongs to (index into [`DrivePlan::passes`]).
    pub pass: usize,
}

/// A drive cut into crops ([`plan_drive`]).
#[derive(Clone, Debug, PartialEq)]
pub struct DrivePlan {
    /// The kept passes, in the world frame, in trajectory order.
    pub passes: Vec<Polyline>,
    /// The crops of every kept pass, pass by pass, in driving order.
    pub crops: Vec<DriveCrop>,
}

impl DrivePlan {
    /// Total length of the kept passes (metres).
    pub fn length_m(&self) -> f64 {
        self.passes.iter().map(Polyline::length).sum()
    }
}

/// A trajectory's positions in the plane split into passes where it jumps more than
/// [`DriveConfig::pass_jump_m`] or turns more than [`DriveConfig::pass_turn_deg`] from one
/// step to the next, standing still skipped; passes of fewer than two points go.
pub fn split_passes(traj: &Trajectory, cfg: &DriveConfig) -> Result<Vec<Polyline>> {
    cfg.validate()?;
    let min_cos = cfg.pass_turn_deg.to_radians().cos();
    let mut passes: Vec<Vec<Point2>> = vec![Vec::new()];
    for p in &traj.poses {
        let q = Point2::new(p.translation.x, p.translation.y);
        let cur = passes.last_mut().expect("never empty");
        let turns = |step: Vector2| match cur.as_slice() {
            [.., a, b] => {
                let before = b - a;
                before.dot(&step) < min_cos * before.norm() * step.norm()
            }
            _ => false,
        };
        match cur.last() {
            Some(l) if (q - l).norm() > cfg.pass_jump_m => passes.push(vec![q]),
            Some(l) if (q - l).norm() < cfg.min_pose_spacing_m => {}
            Some(&l) if turns(q - l) => passes.push(vec![q]),
            _ => cur.push(q),
        }
    }
    passes
        .into_iter()
        .filter(|p| p.len() >= 2)
        .map(|p| Ok(Polyline::new(p)?))
        .collect()
}

/// `passes` without those that repeat an earlier kept one (at least
/// [`DriveConfig::repeat_share`] of its points within a third of the crop width of it), each
/// kept one with its index in `passes`.
pub fn drop_repeats(passes: Vec<Polyline>, cfg: &DriveConfig) -> Result<Vec<(usize, Polyline)>> {
    cfg.validate()?;
    let mut kept: Vec<(usize, Polyline)> = Vec::new();
    for (k, line) in passes.into_iter().enumerate() {
        let near = line
            .points()
            .iter()
            .filter(|&&q| {
                kept.iter()
                    .any(|(_, l)| l.nearest(q).distance <= cfg.crop_width_m / 3.0)
            })
            .count();
        if (near as f64) < cfg.repeat_share * line.num_points() as f64 {
            kept.push((k, line));
        }
    }
    Ok(kept)
}

/// The drive's passes: [`split_passes`], then [`drop_repeats`]. A trajectory that never moves
/// is an error naming it.
pub fn drive_passes(traj: &Trajectory, cfg: &DriveConfig) -> Result<Vec<Polyline>> {
    let kept = drop_repeats(split_passes(traj, cfg)?, cfg)?;
    if kept.is_empty() {
        return Err(CloudError::Empty {
            path: traj.path.clone(),
            reason: format!(
                "the trajectory moves less than {} m: no drive to cut crops along",
                cfg.min_pose_spacing_m
            ),
        });
    }
    Ok(kept.into_iter().map(|(_, l)| l).collect())
}

/// Columns `[lo, hi)` of `grid` between the points of `path` at arc lengths `a` and `b`.
fn core_columns(grid: &BevGrid, path: &Polyline, a: f64, b: f64) -> (usize, usize) {
    let col = |s: f64| {
        grid.pixel_from_world(path.point_at(s))
            .x
            .round()
            .clamp(0.0, grid.width as f64) as usize
    };
    let (lo, hi) = (col(a), col(b));
    (lo.min(hi), lo.max(hi).max(lo.min(hi) + 1).min(grid.width))
}

/// The crops of `passes`, each with its core: from the middle of its overlap with the previous
/// crop of its pass to the middle of its overlap with the next (a pass's first and last crops
/// keep their outer ends).
pub fn plan_passes(passes: Vec<Polyline>, cfg: &DriveConfig) -> Result<DrivePlan> {
    cfg.validate()?;
    let mut crops = Vec::new();
    for (pass, path) in passes.iter().enumerate() {
        let along = crops_along(
            path,
            &[],
            &CropConfig {
                length_m: cfg.crop_length_m,
                max_width_m: cfg.crop_width_m,
                min_width_m: cfg.crop_width_m,
                margin_m: 0.0,
                overlap_m: cfg.overlap_m.min(cfg.crop_length_m / 2.0),
                metres_per_pixel: cfg.metres_per_pixel,
            },
        )?;
        for (k, crop) in along.iter().enumerate() {
            let a = match k {
                0 => crop.start_arc_m,
                _ => (along[k - 1].end_arc_m + crop.start_arc_m) / 2.0,
            };
            let b = match along.get(k + 1) {
                Some(next) => (crop.end_arc_m + next.start_arc_m) / 2.0,
                None => crop.end_arc_m,
            };
            let (lo, hi) = core_columns(&crop.grid, path, a, b);
            let lo = if k == 0 { 0 } else { lo };
            let hi = if k + 1 == along.len() {
                crop.grid.width
            } else {
                hi
            };
            crops.push(DriveCrop {
                grid: crop.grid,
                core: crop.grid.sub_grid(lo, 0, hi - lo, crop.grid.height),
                pass,
            });
        }
    }
    Ok(DrivePlan { passes, crops })
}

/// Cut a drive into crops: [`drive_passes`], then [`plan_passes`].
pub fn plan_drive(traj: &Trajectory, cfg: &DriveConfig) -> Result<DrivePlan> {
    plan_passes(drive_passes(traj, cfg)?, cfg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn traj(xy: &[(f64, f64)]) -> Trajectory {
        let mut csv = String::from("t,x,y,z,qw,qx,qy,qz\n");
        for (k, (x, y)) in xy.iter().enumerate() {
            csv.push_str(&format!("{k},{x},{y},0,1,0,0,0\n"));
        }
        Trajectory::parse_csv(&csv, Path::new("t.csv")).unwrap()
    }

    #[test]
    fn passes_split_at_jumps_and_repeats_are_dropped() {
        // Pass 1 along y = 0; a jump back; pass 2 one lane over (3.5 m): a repeat. A jump to
        // another road (y = 100): kept. A standing vehicle adds nothing.
        let mut xy: Vec<(f64, f64)> = (0..=50).map(|k| (k as f64 * 4.0, 0.0)).collect();
        xy.push((200.0, 0.1));
        xy.extend((0..=50).map(|k| (k as f64 * 4.0, 3.5)));
        xy.extend((0..=20).map(|k| (k as f64 * 4.0, 100.0)));
        let cfg = DriveConfig::default();
        let paths = drive_passes(&traj(&xy), &cfg).unwrap();
        assert_eq!(paths.len(), 2);
        assert_eq!(paths[0].num_points(), 51);
        assert!((paths[0].length() - 200.0).abs() < 1e-9);
        assert!((paths[1].start().y - 100.0).abs() < 1e-9);
        // A narrow crop does not hold the lane over: then it is a pass of its own.
        let narrow = DriveConfig {
            crop_width_m: 6.0,
            ..cfg
        };
        assert_eq!(drive_passes(&traj(&xy), &narrow).unwrap().len(), 3);
        // Standing still is no drive.
        let e = drive_passes(&traj(&[(1.0, 1.0), (1.1, 1.0)]), &cfg).unwrap_err();
        assert!(e.to_string().contains("moves less than"), "{e}");
        assert!(e.to_string().contains("t.csv"), "{e}");
    }

    #[test]
    fn a_drive_that_reverses_at_once_is_two_passes() {
        // East along y = 0 for 200 m, then at once back west on the other carriageway, 10.5 m
        // over (a step shorter than the jump limit): two passes, the second a repeat of the
        // first in a 60 m crop. A U-turn driven through, 10 degrees a step, stays one pass.
        let mut xy: Vec<(f64, f64)> = (0..=50).map(|k| (k as f64 * 4.0, 0.0)).collect();
        xy.extend((0..=50).map(|k| (200.0 - k as f64 * 4.0, 10.5)));
        let cfg = DriveConfig::default();
        let passes = split_passes(&traj(&xy), &cfg).unwrap();
        assert_eq!(passes.len(), 2);
        assert!((passes[0].length() - 200.0).abs() < 1e-9);
        assert!((passes[1].start().y - 10.5).abs() < 1e-9);
        assert_eq!(drive_passes(&traj(&xy), &cfg).unwrap().len(), 1);
        // Every crop of the plan lies along the road (yaw 0 or 180 degrees), none askew.
        let plan = plan_drive(&traj(&xy), &cfg).unwrap();
        for c in &plan.crops {
            assert!(c.grid.yaw.sin().abs() < 1e-6, "yaw {}", c.grid.yaw);
        }
        let mut u_turn: Vec<(f64, f64)> = (0..=50).map(|k| (k as f64 * 4.0, 0.0)).collect();
        u_turn.extend((1..18).map(|k| {
            let a = (k as f64 * 10.0).to_radians();
            (200.0 + 5.25 * a.sin(), 5.25 - 5.25 * a.cos())
        }));
        u_turn.extend((0..=50).map(|k| (200.0 - k as f64 * 4.0, 10.5)));
        assert_eq!(split_passes(&traj(&u_turn), &cfg).unwrap().len(), 1);
        // The setting is checked.
        let bad = DriveConfig {
            pass_turn_deg: 0.0,
            ..cfg
        };
        assert!(split_passes(&traj(&xy), &bad).is_err());
    }

    #[test]
    fn core_columns_follow_the_path() {
        let path = Polyline::from_xy(&[(0.0, 0.0), (100.0, 0.0)]).unwrap();
        let grid = BevGrid::oriented(Point2::new(50.0, 0.0), 0.0, 100.0, 20.0, 0.5).unwrap();
        assert_eq!(core_columns(&grid, &path, 25.0, 75.0), (50, 150));
        assert_eq!(core_columns(&grid, &path, 0.0, 100.0), (0, 200));
    }

    /// The cores of a pass tile it: they meet edge to edge and cover the pass end to end.
    #[test]
    fn cores_tile_a_pass_without_gaps_or_overlaps() {
        let xy: Vec<(f64, f64)> = (0..=250).map(|k| (k as f64 * 4.0, 0.0)).collect();
        let cfg = DriveConfig {
            metres_per_pixel: 0.5,
            ..DriveConfig::default()
        };
        let plan = plan_drive(&traj(&xy), &cfg).unwrap();
        assert_eq!(plan.passes.len(), 1);
        assert!(plan.crops.len() >= 3, "{}", plan.crops.len());
        assert!((plan.length_m() - 1000.0).abs() < 1e-9);
        // Along x: each core's west edge is the previous core's east edge.
        let span = |g: &BevGrid| {
            let a = g.world_from_pixel(Point2::new(0.0, 0.0)).x;
            let b = g.world_from_pixel(Point2::new(g.width as f64, 0.0)).x;
            (a.min(b), a.max(b))
        };
        let spans: Vec<(f64, f64)> = plan.crops.iter().map(|c| span(&c.core)).collect();
        assert!(spans[0].0 <= 0.0 + 1e-6 && spans.last().unwrap().1 >= 1000.0 - 1e-6);
        for w in spans.windows(2) {
            assert!((w[0].1 - w[1].0).abs() <= 0.5 + 1e-6, "{spans:?}");
        }
    }
}
