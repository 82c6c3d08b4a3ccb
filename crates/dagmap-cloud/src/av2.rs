//! Argoverse 2 sensor logs: LiDAR sweeps (Arrow IPC files, LZ4-compressed, x/y/z float16 in the
//! ego-vehicle frame, intensity u8) and the ego poses in the city frame.

use crate::error::{CloudError, Result};
use crate::las_io::PointBatch;
use arrow_array::{
    Array, ArrayRef, Float16Array, Float32Array, Float64Array, Int64Array, RecordBatch, UInt8Array,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// The pose of the ego vehicle in the city frame at one time: `p_city = rotation * p_ego + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Av2Pose {
    /// Time stamp in nanoseconds.
    pub timestamp_ns: i64,
    /// Rotation ego -> city.
    pub rotation: UnitQuaternion<f64>,
    /// Translation ego -> city (metres).
    pub translation: Vector3<f64>,
}

/// An Argoverse 2 sensor log: its sweeps (sorted by time) and poses.
#[derive(Clone, Debug)]
pub struct Av2Log {
    /// The log directory.
    pub dir: PathBuf,
    /// `(timestamp_ns, file)` of every sweep in `sensors/lidar`, by time.
    pub sweeps: Vec<(i64, PathBuf)>,
    /// Poses from `city_SE3_egovehicle.feather`, by time.
    pub poses: Vec<Av2Pose>,
}

fn arrow_err<'a>(
    path: &'a Path,
    what: &'static str,
) -> impl FnOnce(arrow_schema::ArrowError) -> CloudError + 'a {
    move |e| CloudError::Format {
        path: path.to_path_buf(),
        what,
        reason: e.to_string(),
    }
}

/// All record batches of an Arrow IPC (feather v2) file.
fn read_ipc(path: &Path) -> Result<Vec<RecordBatch>> {
    let file = std::fs::File::open(path).map_err(|source| CloudError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let reader = arrow_ipc::reader::FileReader::try_new(std::io::BufReader::new(file), None)
        .map_err(arrow_err(path, "opening the Arrow IPC file"))?;
    reader
        .map(|b| b.map_err(arrow_err(path, "reading a record batch")))
        .collect()
}

fn column<'a>(path: &Path, batch: &'a RecordBatch, name: &str) -> Result<&'a ArrayRef> {
    batch
        .column_by_name(name)
        .ok_or_else(|| CloudError::Format {
            path: path.to_path_buf(),
            what: "reading columns",
            reason: format!(
                "no column `{name}` (columns: {:?})",
                batch
                    .schema()
                    .fields()
                    .iter()
                    .map(|f| f.name().clone())
                    .collect::<Vec<_>>()
            ),
        })
}

/// A numeric column as f64, whatever its float width.
fn floats(path: &Path, batch: &RecordBatch, name: &str) -> Result<Vec<f64>> {
    let c = column(path, batch, name)?;
    if let Some(a) = c.as_any().downcast_ref::<Float16Array>() {
        Ok(a.values().iter().map(|v| f64::from(v.to_f32())).collect())
    } else if let Some(a) = c.as_any().downcast_ref::<Float32Array>() {
        Ok(a.values().iter().map(|&v| f64::from(v)).collect())
    } else if let Some(a) = c.as_any().downcast_ref::<Float64Array>() {
        Ok(a.values().to_vec())
    } else {
        Err(CloudError::Format {
            path: path.to_path_buf(),
            what: "reading columns",
            reason: format!("column `{name}` is {}, not a float", c.data_type()),
        })
    }
}

impl Av2Log {
    /// Open a log directory: list its sweeps and read its poses.
    pub fn open(dir: &Path) -> Result<Self> {
        let lidar = dir.join("sensors").join("lidar");
        let entries = std::fs::read_dir(&lidar).map_err(|source| CloudError::Io {
            path: lidar.clone(),
            source,
        })?;
        let mut sweeps: Vec<(i64, PathBuf)> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e == "feather"))
            .filter_map(|p| Some((p.file_stem()?.to_str()?.parse::<i64>().ok()?, p)))
            .collect();
        sweeps.sort();
        if sweeps.is_empty() {
            return Err(CloudError::Empty {
                path: lidar,
                reason: "no <timestamp_ns>.feather sweeps".into(),
            });
        }
        let pose_path = dir.join("city_SE3_egovehicle.feather");
        let mut poses = Vec::new();
        for b in read_ipc(&pose_path)? {
            let t = column(&pose_path, &b, "timestamp_ns")?;
            let t = t
                .as_any()
                .downcast_ref::<Int64Array>()
                .ok_or_else(|| CloudError::Format {
                    path: pose_path.clone(),
                    what: "reading columns",
                    reason: "timestamp_ns is not int64".into(),
                })?;
            let [qw, qx, qy, qz, tx, ty, tz] =
                ["qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m"].map(|n| floats(&pose_path, &b, n));
            let (qw, qx, qy, qz, tx, ty, tz) = (qw?, qx?, qy?, qz?, tx?, ty?, tz?);
            for k in 0..t.len() {
                let q = Quaternion::new(qw[k], qx[k], qy[k], qz[k]);
                if !(q.norm() > 0.5
                    && q.coords.iter().all(|v| v.is_finite())
                    && tx[k].is_finite()
                    && ty[k].is_finite()
                    && tz[k].is_finite())
                {
                    return Err(CloudError::Format {
                        path: pose_path.clone(),
                        what: "reading poses",
                        reason: format!("pose {k} is not a valid rotation and translation"),
                    });
                }
                poses.push(Av2Pose {
                    timestamp_ns: t.value(k),
                    rotation: UnitQuaternion::from_quaternion(q),
                    translation: Vector3::new(tx[k], ty[k], tz[k]),
                });
            }
        }
        poses.sort_by_key(|p| p.timestamp_ns);
        if poses.is_empty() {
            return Err(CloudError::Empty {
                path: pose_path,
                reason: "no poses".into(),
            });
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            sweeps,
            poses,
        })
    }

    /// The ego pose at `t_ns`: interpolated between the two poses around it (slerp for the
    /// rotation), the nearest end pose outside their span.
    pub fn pose_at(&self, t_ns: i64) -> Av2Pose {
        let k = self.poses.partition_point(|p| p.timestamp_ns <= t_ns);
        if k == 0 {
            return self.poses[0];
        }
        if k == self.poses.len() {
            return self.poses[k - 1];
        }
        let (a, b) = (&self.poses[k - 1], &self.poses[k]);
        let span = (b.timestamp_ns - a.timestamp_ns) as f64;
        let s = if span > 0.0 {
            (t_ns - a.timestamp_ns) as f64 / span
        } else {
            0.0
        };
        Av2Pose {
            timestamp_ns: t_ns,
            rotation: a.rotation.slerp(&b.rotation, s),
            translation: a.translation + (b.translation - a.translation) * s,
        }
    }

    /// Read sweep `index` into `batch`, transformed into the city frame with the pose at the
    /// sweep's time stamp (sweeps are already motion-compensated to it). Intensity 0-255.
    pub fn read_sweep(&self, index: usize, batch: &mut PointBatch) -> Result<()> {
        let (t, path) = &self.sweeps[index];
        let pose = self.pose_at(*t);
        *batch = PointBatch::default();
        for b in read_ipc(path)? {
            let (x, y, z) = (
                floats(path, &b, "x")?,
                floats(path, &b, "y")?,
                floats(path, &b, "z")?,
            );
            let c = column(path, &b, "intensity")?;
            let i = c
                .as_any()
                .downcast_ref::<UInt8Array>()
                .ok_or_else(|| CloudError::Format {
                    path: path.clone(),
                    what: "reading columns",
                    reason: format!("intensity is {}, not uint8", c.data_type()),
                })?;
            for k in 0..x.len() {
                if !(x[k].is_finite() && y[k].is_finite() && z[k].is_finite()) {
                    return Err(CloudError::NonFinite {
                        path: path.clone(),
                        index: k as u64,
                        x: x[k],
                        y: y[k],
                        z: z[k],
                    });
                }
                let p = pose.rotation * Vector3::new(x[k], y[k], z[k]) + pose.translation;
                batch.x.push(p.x);
                batch.y.push(p.y);
                batch.z.push(p.z);
                batch.intensity.push(u16::from(i.value(k)));
                batch.return_number.push(1);
                batch.classification.push(0);
            }
        }
        Ok(())
    }
}
