//! A generic trajectory file (CSV: `t, x, y, z, qw, qx, qy, qz`), for clouds recorded in the
//! sensor frame: each point is moved into the world frame with the pose at its GPS time.

use crate::error::{CloudError, Result};
use crate::las_io::PointBatch;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// One timed pose: `p_world = rotation * p_sensor + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimedPose {
    /// Time (the unit of the cloud's GPS time, usually seconds).
    pub t: f64,
    /// Rotation sensor -> world.
    pub rotation: UnitQuaternion<f64>,
    /// Translation sensor -> world (metres).
    pub translation: Vector3<f64>,
}

/// Poses sorted by time.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// The file it came from.
    pub path: PathBuf,
    /// Poses, strictly increasing in time.
    pub poses: Vec<TimedPose>,
}

impl Trajectory {
    /// Read a CSV trajectory: one pose per line, `t,x,y,z,qw,qx,qy,qz` (scalar-first
    /// quaternion); a first line that does not parse as numbers is a header; `#` starts a comment.
    pub fn read_csv(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| CloudError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse_csv(&text, path)
    }

    /// Parse CSV text (see [`Trajectory::read_csv`]); `path` names the source in errors.
    pub fn parse_csv(text: &str, path: &Path) -> Result<Self> {
        let bad = |line: usize, reason: String| CloudError::Format {
            path: path.to_path_buf(),
            what: "reading the trajectory",
            reason: format!("line {line}: {reason}"),
        };
        let mut poses: Vec<TimedPose> = Vec::new();
        for (k, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            let nums: std::result::Result<Vec<f64>, _> =
                fields.iter().map(|f| f.parse::<f64>()).collect();
            let nums = match nums {
                Ok(n) => n,
                Err(_) if poses.is_empty() && k == 0 => continue, // header
                Err(_) => return Err(bad(k + 1, format!("not numbers: {line:?}"))),
            };
            if nums.len() != 8 {
                return Err(bad(
                    k + 1,
                    format!(
                        "expected 8 fields t,x,y,z,qw,qx,qy,qz, found {}",
                        nums.len()
                    ),
                ));
            }
            if nums.iter().any(|v| !v.is_finite()) {
                return Err(bad(k + 1, "a value is not finite".into()));
            }
            let q = Quaternion::new(nums[4], nums[5], nums[6], nums[7]);
            if q.norm() < 1e-6 {
                return Err(bad(k + 1, "the quaternion is zero".into()));
            }
            if poses.last().is_some_and(|p| p.t >= nums[0]) {
                return Err(bad(k + 1, format!("time {} does not increase", nums[0])));
            }
            poses.push(TimedPose {
                t: nums[0],
                rotation: UnitQuaternion::from_quaternion(q),
                translation: Vector3::new(nums[1], nums[2], nums[3]),
            });
        }
        if poses.is_empty() {
            return Err(CloudError::Empty {
                path: path.to_path_buf(),
                reason: "the trajectory has no poses".into(),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            poses,
        })
    }

    /// The pose at time `t`: slerp between the poses around it; `None` outside the trajectory's
    /// time span (no extrapolation).
    pub fn pose_at(&self, t: f64) -> Option<TimedPose> {
        let k = self.poses.partition_point(|p| p.t <= t);
        if k == 0 {
            return None;
        }
        let a = &self.poses[k - 1];
        if a.t == t || k == self.poses.len() {
            return (a.t == t).then_some(*a);
        }
        let b = &self.poses[k];
        let s = (t - a.t) / (b.t - a.t);
        Some(TimedPose {
            t,
            rotation: a.rotation.slerp(&b.rotation, s),
            translation: a.translation + (b.translation - a.translation) * s,
        })
    }

    /// Move a batch from the sensor frame to the world frame, point by point at its GPS time.
    /// Errors when the batch has no GPS time or a point lies outside the trajectory's span.
    pub fn apply(&self, batch: &mut PointBatch, cloud: &Path, first_index: u64) -> Result<()> {
        let Some(times) = batch.gps_time.as_ref() else {
            return Err(CloudError::Format {
                path: cloud.to_path_buf(),
                what: "applying a trajectory",
                reason: "the point format has no GPS time, so points cannot be matched to poses"
                    .into(),
            });
        };
        let points = batch
            .x
            .iter_mut()
            .zip(batch.y.iter_mut())
            .zip(batch.z.iter_mut());
        for (k, (((x, y), z), &t)) in points.zip(times).enumerate() {
            let pose = self.pose_at(t).ok_or_else(|| CloudError::Format {
                path: cloud.to_path_buf(),
                what: "applying a trajectory",
                reason: format!(
                    "point {} has GPS time {t} outside the trajectory {} ({} .. {})",
                    first_index + k as u64,
                    self.path.display(),
                    self.poses[0].t,
                    self.poses[self.poses.len() - 1].t
                ),
            })?;
            let p = pose.rotation * Vector3::new(*x, *y, *z) + pose.translation;
            (*x, *y, *z) = (p.x, p.y, p.z);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CSV: &str = "t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n1,10,0,0,0.7071067811865476,0,0,0.7071067811865476\n";

    #[test]
    fn interpolates_position_and_rotation() {
        let t = Trajectory::parse_csv(CSV, Path::new("t.csv")).expect("parse");
        let mid = t.pose_at(0.5).expect("inside");
        assert!((mid.translation - Vector3::new(5.0, 0.0, 0.0)).norm() < 1e-12);
        // Halfway between 0 and 90 degrees about z.
        let (_, _, yaw) = mid.rotation.euler_angles();
        assert!((yaw - std::f64::consts::FRAC_PI_4).abs() < 1e-9, "{yaw}");
        assert!(t.pose_at(-0.1).is_none() && t.pose_at(1.1).is_none());
        assert!(t.pose_at(1.0).is_some());
        let mut b = PointBatch {
            x: vec![1.0],
            y: vec![0.0],
            z: vec![0.0],
            intensity: vec![1],
            gps_time: Some(vec![1.0]),
            return_number: vec![1],
            classification: vec![0],
        };
        t.apply(&mut b, Path::new("c.las"), 0).expect("apply");
        assert!(
            (b.x[0] - 10.0).abs() < 1e-9 && (b.y[0] - 1.0).abs() < 1e-9,
            "{b:?}"
        );
        b.gps_time = Some(vec![7.0]);
        let e = t
            .apply(&mut b, Path::new("c.las"), 41)
            .expect_err("outside");
        assert!(
            e.to_string().contains("point 41") && e.to_string().contains("t.csv"),
            "{e}"
        );
        b.gps_time = None;
        assert!(
            t.apply(&mut b, Path::new("c.las"), 0)
                .expect_err("no time")
                .to_string()
                .contains("no GPS time")
        );
    }

    #[test]
    fn bad_files_name_the_line() {
        for (text, want) in [
            (
                "0,0,0,0,1,0,0,0\n0,1,0,0,1,0,0,0\n",
                "line 2: time 0 does not increase",
            ),
            ("0,0,0,0,1,0,0\n", "line 1: expected 8 fields"),
            ("0,0,0,0,1,0,0,0\n1,x,0,0,1,0,0,0\n", "line 2: not numbers"),
            ("0,0,0,0,0,0,0,0\n", "line 1: the quaternion is zero"),
            ("0,NaN,0,0,1,0,0,0\n", "line 1: a value is not finite"),
            ("t,x\n", "no poses"),
        ] {
            let e = Trajectory::parse_csv(text, Path::new("bad.csv")).expect_err(want);
            assert!(
                e.to_string().contains(want) && e.to_string().contains("bad.csv"),
                "{e} (wanted {want})"
            );
        }
    }
}
