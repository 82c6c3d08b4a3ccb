use crate::error::{GeomError, Result};
use crate::{BevGrid, Polyline, Raster, draw_polyline};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Value of DAGMapper's distance-transform target on a lane boundary (appendix "Distance
/// Transform Header": "The GT places the value of 8 on the lane boundaries and decreases as we
/// move away").
pub const PAPER_DT_PEAK: f32 = 8.0;

/// Distance (pixels of the DT map) at which the target reaches zero.
///
/// The paper does not print it. We read "value 8 on the boundaries, decreasing" as the inverted
/// distance `8 - min(d, 8)` on the DT header's H/4 map, which is 32 px at full resolution: the
/// same 32 px the paper's DT baseline thresholds at ("We threshold the distance transform at 32
/// pixels on each side of the lane boundary"). [`InverseDtConfig`] makes both settable.
pub const PAPER_DT_THRESHOLD_PX: f32 = 8.0;

/// The DT baseline's threshold at full resolution (section "Experimental Evaluation").
pub const PAPER_DT_BASELINE_THRESHOLD_PX: f32 = 32.0;

/// The DT header's output is clipped to `[0, PAPER_DT_CLIP_MAX]` (appendix).
pub const PAPER_DT_CLIP_MAX: f32 = 10.0;

/// The thresholded inverse distance transform: `peak * max(0, 1 - d / threshold_px)`.
///
/// With the defaults (`peak = threshold_px = 8`) this is `8 - min(d, 8)`: 8 on a boundary,
/// falling by one per pixel, 0 from 8 px away.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct InverseDtConfig {
    /// Value on the boundary.
    pub peak: f32,
    /// Distance in pixels at which the value reaches 0.
    pub threshold_px: f32,
}

impl Default for InverseDtConfig {
    fn default() -> Self {
        Self {
            peak: PAPER_DT_PEAK,
            threshold_px: PAPER_DT_THRESHOLD_PX,
        }
    }
}

/// One-dimensional squared distance transform of a sampled function (Felzenszwalb &
/// Huttenlocher, "Distance Transforms of Sampled Functions", 2012, Algorithm 1):
/// `d[q] = min_p (q - p)^2 + f[p]`, in O(n).
///
/// Infinite entries of `f` are no sites; when every entry is infinite, so is every output.
/// `d` must be as long as `f`.
pub fn squared_distance_transform_1d(f: &[f64], d: &mut [f64]) {
    let mut v = Vec::with_capacity(f.len());
    let mut z = Vec::with_capacity(f.len() + 1);
    sdt_1d(f, d, &mut v, &mut z);
}

fn sdt_1d(f: &[f64], d: &mut [f64], v: &mut Vec<usize>, z: &mut Vec<f64>) {
    debug_assert_eq!(f.len(), d.len());
    v.clear();
    z.clear();
    // Lower envelope of the parabolas rooted at the finite sites.
    for (q, &fq) in f.iter().enumerate() {
        if !fq.is_finite() {
            continue;
        }
        let qf = q as f64;
        let mut s = f64::NEG_INFINITY;
        while let Some(&p) = v.last() {
            let pf = p as f64;
            s = ((fq + qf * qf) - (f[p] + pf * pf)) / (2.0 * (qf - pf));
            if s <= z[z.len() - 1] {
                v.pop();
                z.pop();
                s = f64::NEG_INFINITY;
            } else {
                break;
            }
        }
        v.push(q);
        z.push(s);
    }
    if v.is_empty() {
        d.fill(f64::INFINITY);
        return;
    }
    // z[k] is where parabola k starts to be lowest; walk the envelope.
    let mut k = 0;
    for (q, out) in d.iter_mut().enumerate() {
        let qf = q as f64;
        while k + 1 < v.len() && z[k + 1] < qf {
            k += 1;
        }
        let p = v[k];
        let dq = qf - p as f64;
        *out = dq * dq + f[p];
    }
}

/// Width of the column strips processed in parallel by the first pass.
const STRIP: usize = 256;

/// Exact Euclidean distance transform: for every pixel the distance, in pixels, to the nearest
/// `true` pixel (infinity if there is none).
///
/// Linear time, after Meijster, Roerdink & Hesselink (2002), which computes the same lower
/// envelope of parabolas as Felzenszwalb & Huttenlocher ([`squared_distance_transform_1d`]) in
/// integer arithmetic: a per-column distance scan (column strips in parallel), then the envelope
/// along every row (rows in parallel). Rasters up to about 30 000 px on a side use 32-bit
/// arithmetic, larger ones 64-bit.
pub fn distance_transform(features: &Raster<bool>) -> Raster<f32> {
    let (w, h) = (features.width(), features.height());
    let none = (w + h + 1) as u64;
    // Largest value the envelope computes: (w - 1)^2 + none^2, and Sep's numerator.
    let fits_i32 = 2 * (none * none + (w as u64) * (w as u64)) < i32::MAX as u64;
    if fits_i32 {
        edt_with::<i32>(features, none as i32)
    } else {
        edt_with::<i64>(features, none as i64)
    }
}

/// The integer type of the envelope computation.
trait EnvInt:
    Copy
    + Ord
    + Send
    + Sync
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
{
    const ZERO: Self;
    const ONE: Self;
    fn from_usize(v: usize) -> Self;
    fn to_f32(self) -> f32;
}

macro_rules! env_int {
    ($t:ty) => {
        impl EnvInt for $t {
            const ZERO: Self = 0;
            const ONE: Self = 1;
            fn from_usize(v: usize) -> Self {
                v as $t
            }
            fn to_f32(self) -> f32 {
                self as f32
            }
        }
    };
}
env_int!(i32);
env_int!(i64);

fn edt_with<T: EnvInt>(features: &Raster<bool>, none: T) -> Raster<f32> {
    let (w, h) = (features.width(), features.height());
    let mask = features.data();
    // Phase 1: vertical distance to the nearest feature in each column, per strip of columns.
    let strips: Vec<Vec<T>> = (0..w.div_ceil(STRIP))
        .into_par_iter()
        .map(|s| {
            let c0 = s * STRIP;
            let sw = STRIP.min(w - c0);
            let mut g = vec![none; sw * h];
            for r in 0..h {
                let m = &mask[r * w + c0..r * w + c0 + sw];
                if r == 0 {
                    for (gv, &f) in g[..sw].iter_mut().zip(m) {
                        *gv = if f { T::ZERO } else { none };
                    }
                } else {
                    let (above, row) = g.split_at_mut(r * sw);
                    let prev = &above[(r - 1) * sw..];
                    for ((gv, &f), &p) in row[..sw].iter_mut().zip(m).zip(prev) {
                        *gv = if f { T::ZERO } else { (p + T::ONE).min(none) };
                    }
                }
            }
            for r in (0..h.saturating_sub(1)).rev() {
                let (head, below) = g.split_at_mut((r + 1) * sw);
                for (gv, &b) in head[r * sw..].iter_mut().zip(&below[..sw]) {
                    *gv = (*gv).min(b + T::ONE);
                }
            }
            g
        })
        .collect();
    // Phase 2: the lower envelope along every row.
    let mut out = vec![0.0f32; w * h];
    if w > 0 {
        out.par_chunks_mut(w).enumerate().for_each_init(
            || (vec![T::ZERO; w], vec![0u32; w], vec![T::ZERO; w]),
            |(g, s, t), (r, out_row)| {
                for (k, strip) in strips.iter().enumerate() {
                    let sw = strip.len() / h;
                    g[k * STRIP..k * STRIP + sw].copy_from_slice(&strip[r * sw..(r + 1) * sw]);
                }
                meijster_row(g, s, t, out_row, none);
            },
        );
    }
    Raster::from_vec(*features.grid(), out).expect("same grid, same size")
}

/// Phase 2 of Meijster et al. on one row: `g` are the column distances (`none` for no site),
/// `s`, `t` scratch of the same length; writes Euclidean distances to `out`.
fn meijster_row<T: EnvInt>(g: &[T], s: &mut [u32], t: &mut [T], out: &mut [f32], none: T) {
    let m = g.len();
    let f = |x: T, i: usize| -> T {
        let d = x - T::from_usize(i);
        d * d + g[i] * g[i]
    };
    // First column from which parabola u (> i) is lower than parabola i, minus one. The
    // numerator is non-negative whenever it matters (u > i and ties go to the right), so
    // truncating division is floor division here.
    let sep = |i: usize, u: usize| -> T {
        let (ii, uu) = (T::from_usize(i), T::from_usize(u));
        let num = uu * uu - ii * ii + g[u] * g[u] - g[i] * g[i];
        let den = (uu - ii) + (uu - ii);
        if num < T::ZERO {
            // Floor division for a negative numerator.
            (num - den + T::ONE) / den
        } else {
            num / den
        }
    };
    let mut q: isize = 0;
    s[0] = 0;
    t[0] = T::ZERO;
    let m_t = T::from_usize(m);
    for u in 1..m {
        while q >= 0 && f(t[q as usize], s[q as usize] as usize) > f(t[q as usize], u) {
            q -= 1;
        }
        if q < 0 {
            q = 0;
            s[0] = u as u32;
        } else {
            let w = T::ONE + sep(s[q as usize] as usize, u);
            if w < m_t {
                q += 1;
                s[q as usize] = u as u32;
                t[q as usize] = w;
            }
        }
    }
    for u in (0..m).rev() {
        let qi = q as usize;
        let sq = s[qi] as usize;
        let ut = T::from_usize(u);
        out[u] = if g[sq] >= none {
            f32::INFINITY
        } else {
            f(ut, sq).to_f32().sqrt()
        };
        if ut == t[qi] {
            q -= 1;
        }
    }
}

/// `peak * max(0, 1 - d / threshold_px)` of a distance raster (pixels).
pub fn inverse_thresholded_dt(
    distance_px: &Raster<f32>,
    config: &InverseDtConfig,
) -> Result<Raster<f32>> {
    if !(config.threshold_px.is_finite() && config.threshold_px > 0.0) {
        return Err(GeomError::InvalidParameter {
            what: "threshold_px",
            value: config.threshold_px as f64,
        });
    }
    let (peak, t) = (config.peak, config.threshold_px);
    Ok(distance_px.map(|&d| peak * (1.0 - d.min(t) / t)))
}

/// The DAGMapper DT target on `grid`: burn the world-frame boundaries into a mask, take the exact
/// EDT, invert and threshold it.
pub fn lane_boundary_dt_target(
    grid: &BevGrid,
    boundaries_in_world: &[Polyline],
    config: &InverseDtConfig,
) -> Result<Raster<f32>> {
    let mut mask = Raster::new(*grid, false)?;
    for line in boundaries_in_world {
        draw_polyline(&mut mask, line, true);
    }
    inverse_thresholded_dt(&distance_transform(&mask), config)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Point2;

    fn brute_force(mask: &Raster<bool>) -> Vec<f32> {
        let (w, h) = (mask.width(), mask.height());
        let sites: Vec<(usize, usize)> = (0..h)
            .flat_map(|r| (0..w).map(move |c| (c, r)))
            .filter(|&(c, r)| mask[(c, r)])
            .collect();
        (0..h)
            .flat_map(|r| (0..w).map(move |c| (c, r)))
            .map(|(c, r)| {
                sites
                    .iter()
                    .map(|&(sc, sr)| {
                        let (dx, dy) = (sc as f64 - c as f64, sr as f64 - r as f64);
                        (dx * dx + dy * dy).sqrt()
                    })
                    .fold(f64::INFINITY, f64::min) as f32
            })
            .collect()
    }

    fn grid(w: usize, h: usize) -> BevGrid {
        BevGrid::new(Point2::origin(), 1.0, w, h).expect("grid")
    }

    #[test]
    fn matches_brute_force_on_a_pseudo_random_mask() {
        let (w, h) = (37, 23);
        let mut state = 12345u64;
        let data: Vec<bool> = (0..w * h)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (state >> 33).is_multiple_of(29)
            })
            .collect();
        let mask = Raster::from_vec(grid(w, h), data).expect("raster");
        let fast = distance_transform(&mask);
        for (a, b) in fast.data().iter().zip(brute_force(&mask)) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
    }

    #[test]
    fn empty_mask_is_infinite_and_inverse_dt_is_zero() {
        let mask = Raster::new(grid(4, 3), false).expect("raster");
        let d = distance_transform(&mask);
        assert!(d.data().iter().all(|v| v.is_infinite()));
        let inv = inverse_thresholded_dt(&d, &InverseDtConfig::default()).expect("inv");
        assert!(inv.data().iter().all(|&v| v == 0.0));
    }

    #[test]
    fn inverse_dt_profile_across_a_boundary() {
        // A vertical boundary in column 10: 8 on it, 7 one pixel away, 0 from 8 px away.
        let g = grid(30, 5);
        let line = Polyline::from_xy(&[(10.5, 0.0), (10.5, -5.0)]).expect("line");
        let target =
            lane_boundary_dt_target(&g, &[line], &InverseDtConfig::default()).expect("target");
        let row = target.row(2);
        assert_eq!(row[10], 8.0);
        assert_eq!(row[11], 7.0);
        assert_eq!(row[3], 1.0);
        assert_eq!(row[2], 0.0);
        assert_eq!(row[25], 0.0);
        assert!(
            inverse_thresholded_dt(
                &target,
                &InverseDtConfig {
                    peak: 8.0,
                    threshold_px: 0.0
                }
            )
            .is_err()
        );
    }

    #[test]
    fn one_dimensional_transform() {
        let inf = f64::INFINITY;
        let f = [inf, 0.0, inf, inf, 4.0, inf];
        let mut d = [0.0; 6];
        squared_distance_transform_1d(&f, &mut d);
        assert_eq!(d, [1.0, 0.0, 1.0, 4.0, 4.0, 5.0]);
    }
}
