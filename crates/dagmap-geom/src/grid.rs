use crate::error::{Result, positive};
use crate::{Point2, Vector2, unit_from_heading};
use serde::{Deserialize, Serialize};

/// DAGMapper's input resolution: 5 cm per pixel (section "Dataset").
pub const DEFAULT_METRES_PER_PIXEL: f64 = 0.05;

/// A bird's-eye-view pixel grid placed in the world.
///
/// Pixel `(c, r)` covers continuous pixel coordinates `[c, c+1) x [r, r+1)`; its centre is
/// `(c + 0.5, r + 0.5)`. The column axis `u` points along world heading `yaw`; the row axis `v`
/// points along `yaw - 90 deg`, so with `yaw = 0` the image is north-up (rows run towards -y, as
/// in every image viewer). `origin` is the world position of the outer corner of pixel `(0, 0)`.
///
/// An oriented grid (`yaw != 0`) is one of the paper's rotated crops along the road.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BevGrid {
    /// World position (metres) of the corner of pixel `(0, 0)`.
    pub origin: Point2,
    /// Metres per pixel (default 0.05).
    pub metres_per_pixel: f64,
    /// Heading of the column axis in the world, radians counter-clockwise from +x.
    pub yaw: f64,
    /// Number of columns.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
}

impl Default for BevGrid {
    fn default() -> Self {
        Self {
            origin: Point2::origin(),
            metres_per_pixel: DEFAULT_METRES_PER_PIXEL,
            yaw: 0.0,
            width: 0,
            height: 0,
        }
    }
}

impl BevGrid {
    /// A north-up grid with the given corner, resolution and size.
    pub fn new(origin: Point2, metres_per_pixel: f64, width: usize, height: usize) -> Result<Self> {
        positive("metres_per_pixel", metres_per_pixel)?;
        Ok(Self {
            origin,
            metres_per_pixel,
            yaw: 0.0,
            width,
            height,
        })
    }

    /// The smallest north-up grid covering the world box `[min, max]` plus `margin` metres.
    pub fn covering(min: Point2, max: Point2, metres_per_pixel: f64, margin: f64) -> Result<Self> {
        positive("metres_per_pixel", metres_per_pixel)?;
        let (lo, hi) = (min - Vector2::repeat(margin), max + Vector2::repeat(margin));
        let width = (((hi.x - lo.x) / metres_per_pixel).ceil().max(1.0)) as usize;
        let height = (((hi.y - lo.y) / metres_per_pixel).ceil().max(1.0)) as usize;
        Self::new(Point2::new(lo.x, hi.y), metres_per_pixel, width, height)
    }

    /// The smallest north-up grid in which every point of the closed box `[min, max]` falls in
    /// a pixel: a point on the box's south or east edge too (pixels are half-open, so
    /// [`covering`](Self::covering) of an extent that is a whole number of pixels leaves that
    /// edge outside). For clouds whose header bounds are their points' own extremes.
    pub fn covering_points(min: Point2, max: Point2, metres_per_pixel: f64) -> Result<Self> {
        positive("metres_per_pixel", metres_per_pixel)?;
        let width = ((max.x - min.x) / metres_per_pixel).floor().max(0.0) as usize + 1;
        let height = ((max.y - min.y) / metres_per_pixel).floor().max(0.0) as usize + 1;
        // The origin sits half a pixel's slack above the top edge, so `max.y` rounds into row 0
        // and `min.y` into the last row whatever the floating-point error.
        let slack = 0.5 * (height as f64 * metres_per_pixel - (max.y - min.y));
        Self::new(
            Point2::new(
                min.x - 0.5 * (width as f64 * metres_per_pixel - (max.x - min.x)),
                max.y + slack,
            ),
            metres_per_pixel,
            width,
            height,
        )
    }

    /// An oriented crop: `length_m` along `yaw` by `width_m` across it, centred on `centre`.
    ///
    /// This is the paper's rotated crop along the trajectory (400 m by at most 60 m at 5 cm/px).
    pub fn oriented(
        centre: Point2,
        yaw: f64,
        length_m: f64,
        width_m: f64,
        metres_per_pixel: f64,
    ) -> Result<Self> {
        positive("metres_per_pixel", metres_per_pixel)?;
        positive("length_m", length_m)?;
        positive("width_m", width_m)?;
        let width = (length_m / metres_per_pixel).round().max(1.0) as usize;
        let height = (width_m / metres_per_pixel).round().max(1.0) as usize;
        let mut grid = Self {
            origin: Point2::origin(),
            metres_per_pixel,
            yaw,
            width,
            height,
        };
        // Place the grid so its centre pixel coordinate maps to `centre`.
        let centre_px = Point2::new(width as f64 / 2.0, height as f64 / 2.0);
        grid.origin = centre - (grid.world_from_pixel(centre_px) - Point2::origin());
        Ok(grid)
    }

    /// Unit vector of the column axis in the world.
    pub fn u_axis_in_world(&self) -> Vector2 {
        unit_from_heading(self.yaw)
    }

    /// Unit vector of the row axis in the world (`yaw - 90 deg`).
    pub fn v_axis_in_world(&self) -> Vector2 {
        let u = self.u_axis_in_world();
        Vector2::new(u.y, -u.x)
    }

    /// Continuous pixel coordinates `(column, row)` of a world point.
    pub fn pixel_from_world(&self, p_in_world: Point2) -> Point2 {
        let d = p_in_world - self.origin;
        Point2::new(
            d.dot(&self.u_axis_in_world()) / self.metres_per_pixel,
            d.dot(&self.v_axis_in_world()) / self.metres_per_pixel,
        )
    }

    /// World point of continuous pixel coordinates `(column, row)`.
    pub fn world_from_pixel(&self, p_in_pixel: Point2) -> Point2 {
        self.origin
            + (self.u_axis_in_world() * p_in_pixel.x + self.v_axis_in_world() * p_in_pixel.y)
                * self.metres_per_pixel
    }

    /// World position of the centre of pixel `(col, row)`.
    pub fn world_from_pixel_centre(&self, col: usize, row: usize) -> Point2 {
        self.world_from_pixel(Point2::new(col as f64 + 0.5, row as f64 + 0.5))
    }

    /// A world direction (heading) expressed in the pixel frame (which is mirrored: rows run
    /// clockwise of columns). Returns the heading of the direction in pixel coordinates.
    pub fn heading_in_pixel_from_world(&self, heading_in_world: f64) -> f64 {
        let d = unit_from_heading(heading_in_world);
        let (u, v) = (self.u_axis_in_world(), self.v_axis_in_world());
        d.dot(&v).atan2(d.dot(&u))
    }

    /// The world heading of a direction given in pixel coordinates.
    pub fn heading_in_world_from_pixel(&self, heading_in_pixel: f64) -> f64 {
        let d = unit_from_heading(heading_in_pixel);
        let w = self.u_axis_in_world() * d.x + self.v_axis_in_world() * d.y;
        w.y.atan2(w.x)
    }

    /// The pixel `(col, row)` holding continuous pixel coordinates, if inside the grid.
    pub fn cell_of_pixel(&self, p_in_pixel: Point2) -> Option<(usize, usize)> {
        if p_in_pixel.x >= 0.0
            && p_in_pixel.y >= 0.0
            && p_in_pixel.x < self.width as f64
            && p_in_pixel.y < self.height as f64
        {
            Some((p_in_pixel.x as usize, p_in_pixel.y as usize))
        } else {
            None
        }
    }

    /// The axis-aligned world box `(min, max)` of the grid's four corners (rotated grids
    /// included).
    pub fn world_box(&self) -> (Point2, Point2) {
        let (w, h) = (self.width as f64, self.height as f64);
        let corners = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)]
            .map(|(c, r)| self.world_from_pixel(Point2::new(c, r)));
        let lo = corners
            .iter()
            .fold(Point2::new(f64::MAX, f64::MAX), |a, p| {
                Point2::new(a.x.min(p.x), a.y.min(p.y))
            });
        let hi = corners
            .iter()
            .fold(Point2::new(f64::MIN, f64::MIN), |a, p| {
                Point2::new(a.x.max(p.x), a.y.max(p.y))
            });
        (lo, hi)
    }

    /// Whether a world point falls inside the grid.
    pub fn contains_world(&self, p_in_world: Point2) -> bool {
        self.cell_of_pixel(self.pixel_from_world(p_in_world))
            .is_some()
    }

    /// Number of cells.
    pub fn num_cells(&self) -> usize {
        self.width * self.height
    }

    /// Width and height in metres.
    pub fn extent_m(&self) -> (f64, f64) {
        (
            self.width as f64 * self.metres_per_pixel,
            self.height as f64 * self.metres_per_pixel,
        )
    }

    /// The sub-grid of `width x height` pixels starting at pixel `(col, row)` (same axes).
    pub fn sub_grid(&self, col: usize, row: usize, width: usize, height: usize) -> Self {
        Self {
            origin: self.world_from_pixel(Point2::new(col as f64, row as f64)),
            width,
            height,
            ..*self
        }
    }

    /// The same area at `factor` times coarser pixels (for example 4 for the network's H/4 maps).
    /// The size rounds up so the coarse grid covers the fine one.
    pub fn downsampled(&self, factor: usize) -> Self {
        let f = factor.max(1);
        Self {
            metres_per_pixel: self.metres_per_pixel * f as f64,
            width: self.width.div_ceil(f),
            height: self.height.div_ceil(f),
            ..*self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covering_points_holds_every_edge_of_the_box() {
        let (lo, hi) = (Point2::new(0.0, 0.0), Point2::new(40.0, 20.0));
        let g = BevGrid::covering_points(lo, hi, 0.05).expect("grid");
        assert_eq!((g.width, g.height), (801, 401));
        for p in [lo, hi, Point2::new(0.0, 20.0), Point2::new(40.0, 0.0)] {
            let q = g.pixel_from_world(p);
            assert!(
                q.x >= 0.0 && q.y >= 0.0 && (q.x as usize) < g.width && (q.y as usize) < g.height,
                "{p} -> {q}"
            );
        }
        let one = BevGrid::covering_points(lo, lo, 0.05).expect("grid");
        assert_eq!((one.width, one.height), (1, 1));
    }

    #[test]
    fn north_up_axes() {
        let g = BevGrid::new(Point2::new(100.0, 50.0), 0.05, 200, 100).expect("grid");
        // One pixel right is +x, one pixel down is -y.
        let p = g.world_from_pixel(Point2::new(1.0, 1.0));
        assert!((p - Point2::new(100.05, 49.95)).norm() < 1e-12);
        let back = g.pixel_from_world(p);
        assert!((back - Point2::new(1.0, 1.0)).norm() < 1e-9);
        assert_eq!(g.cell_of_pixel(Point2::new(199.9, 99.9)), Some((199, 99)));
        assert_eq!(g.cell_of_pixel(Point2::new(200.0, 0.0)), None);
        assert_eq!(g.cell_of_pixel(Point2::new(-0.1, 0.0)), None);
    }

    #[test]
    fn oriented_crop_is_centred_and_rotated() {
        let c = Point2::new(10.0, -4.0);
        let g = BevGrid::oriented(c, 0.7, 400.0, 60.0, 0.05).expect("grid");
        assert_eq!((g.width, g.height), (8000, 1200));
        let centre = g.pixel_from_world(c);
        assert!((centre - Point2::new(4000.0, 600.0)).norm() < 1e-6);
        // Moving along yaw in the world moves along columns.
        let ahead = g.pixel_from_world(c + unit_from_heading(0.7) * 1.0);
        assert!((ahead - Point2::new(4020.0, 600.0)).norm() < 1e-6);
        let h = g.heading_in_pixel_from_world(0.7);
        assert!(h.abs() < 1e-12);
        assert!((g.heading_in_world_from_pixel(h) - 0.7).abs() < 1e-12);
    }

    #[test]
    fn covering_and_downsampled() {
        let g = BevGrid::covering(Point2::new(0.0, 0.0), Point2::new(10.0, 3.0), 0.05, 1.0)
            .expect("grid");
        assert_eq!((g.width, g.height), (240, 100));
        assert!(g.contains_world(Point2::new(-0.5, 3.5)));
        assert!(!g.contains_world(Point2::new(-1.5, 0.0)));
        let q = g.downsampled(4);
        assert_eq!((q.width, q.height), (60, 25));
        assert!((q.metres_per_pixel - 0.2).abs() < 1e-12);
        assert!(BevGrid::new(Point2::origin(), 0.0, 1, 1).is_err());
    }
}
