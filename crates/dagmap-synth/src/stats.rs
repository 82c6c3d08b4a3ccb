//! Intensity statistics of paint and road, measured the same way on synthetic and real rasters.

use crate::Surface;
use dagmap_cloud::BevImage;
use dagmap_geom::{Polyline, Raster, distance_transform, draw_polyline};
use dagmap_graph::{LaneGraph, Marking};
use serde::{Deserialize, Serialize};

/// What [`paint_statistics`] measures (intensity on 0-255).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PaintStats {
    /// Median over covered pixels within 3 px (15 cm at 5 cm/px) of a painted boundary segment.
    pub paint_median: u16,
    /// 90th percentile of the same pixels.
    pub paint_p90: u16,
    /// Median over other road pixels: covered, over 10 px from paint, within 60 px of a
    /// boundary.
    pub road_median: u16,
    /// Number of paint pixels.
    pub paint_pixels: usize,
    /// Number of road pixels.
    pub road_pixels: usize,
}

/// Paint against road intensity of `image` for the lane graph `graph` (in the image grid's
/// world frame). The definitions are those of the Argoverse 2 real-data test, so synthetic and
/// real numbers compare. `None` when either set is empty.
pub fn paint_statistics(image: &BevImage, graph: &LaneGraph) -> Option<PaintStats> {
    let grid = *image.intensity.grid();
    let mut painted = Raster::new(grid, false).ok()?;
    let mut any = Raster::new(grid, false).ok()?;
    for b in graph.to_boundaries() {
        draw_polyline(&mut any, &b.polyline, true);
        for (k, (p, q)) in b.polyline.segments().enumerate() {
            if matches!(
                b.segment_marking(k),
                Marking::Solid | Marking::Dashed | Marking::Unknown
            ) && let Ok(seg) = Polyline::new(vec![p, q])
            {
                draw_polyline(&mut painted, &seg, true);
            }
        }
    }
    let d_paint = distance_transform(&painted);
    let d_any = distance_transform(&any);
    let (mut near, mut road) = (Vec::new(), Vec::new());
    for k in 0..grid.num_cells() {
        if image.min_z.data()[k].is_nan() {
            continue;
        }
        let i = image.intensity.data()[k];
        if d_paint.data()[k] <= 3.0 {
            near.push(i);
        } else if d_paint.data()[k] > 10.0 && d_any.data()[k] <= 60.0 {
            road.push(i);
        }
    }
    if near.is_empty() || road.is_empty() {
        return None;
    }
    near.sort_unstable();
    road.sort_unstable();
    Some(PaintStats {
        paint_median: quantile(&near, 0.5),
        paint_p90: quantile(&near, 0.9),
        road_median: quantile(&road, 0.5),
        paint_pixels: near.len(),
        road_pixels: road.len(),
    })
}

/// Intensity of what is really painted against bare asphalt, from the simulator's own masks.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SurfaceStats {
    /// Median over covered pixels at least half covered by paint.
    pub paint_median: u16,
    /// 90th percentile of the same.
    pub paint_p90: u16,
    /// Median over covered paved pixels with no paint.
    pub asphalt_median: u16,
    /// Number of paint pixels.
    pub paint_pixels: usize,
    /// Number of asphalt pixels.
    pub asphalt_pixels: usize,
}

/// Paint and asphalt intensity of a synthetic `image`, using the `surface` it was scanned from
/// to know which pixels are painted. `None` when either set is empty.
pub fn surface_statistics(image: &BevImage, surface: &Surface) -> Option<SurfaceStats> {
    let grid = *image.intensity.grid();
    let (mut paint, mut asphalt) = (Vec::new(), Vec::new());
    for r in 0..grid.height {
        for c in 0..grid.width {
            let k = r * grid.width + c;
            if image.min_z.data()[k].is_nan() {
                continue;
            }
            let p = grid.world_from_pixel_centre(c, r);
            let (Some(cov), Some((_, paved))) = (surface.paint_at(p), surface.material_at(p))
            else {
                continue;
            };
            let i = image.intensity.data()[k];
            if cov >= 0.5 {
                paint.push(i);
            } else if cov == 0.0 && paved {
                asphalt.push(i);
            }
        }
    }
    if paint.is_empty() || asphalt.is_empty() {
        return None;
    }
    paint.sort_unstable();
    asphalt.sort_unstable();
    Some(SurfaceStats {
        paint_median: quantile(&paint, 0.5),
        paint_p90: quantile(&paint, 0.9),
        asphalt_median: quantile(&asphalt, 0.5),
        paint_pixels: paint.len(),
        asphalt_pixels: asphalt.len(),
    })
}

/// The `f` quantile (0-1) of sorted, non-empty `v` (nearest rank).
fn quantile(v: &[u16], f: f64) -> u16 {
    v[((v.len() - 1) as f64 * f).round() as usize]
}
