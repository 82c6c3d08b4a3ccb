use crate::{Point2, Polyline, Raster};

/// Burn a world-frame polyline into a raster: every pixel the line passes through gets `value`.
///
/// The line is walked in steps of a quarter pixel, so no pixel it crosses is skipped (a
/// 4-connected-thick line); this is the ground-truth mask of the distance transform target.
pub fn draw_polyline<T: Clone>(raster: &mut Raster<T>, line_in_world: &Polyline, value: T) {
    draw_polyline_with(raster, line_in_world, 0.0, |cell| *cell = value.clone());
}

/// Visit every pixel whose centre lies within `radius_px` of the polyline (or, for
/// `radius_px = 0`, that the line passes through) and apply `paint` to it once per visit.
///
/// Pixels may be visited more than once where the line bends back; `paint` should be idempotent
/// (set a colour, take a maximum).
pub fn draw_polyline_with<T>(
    raster: &mut Raster<T>,
    line_in_world: &Polyline,
    radius_px: f64,
    mut paint: impl FnMut(&mut T),
) {
    let grid = *raster.grid();
    let (w, h) = (grid.width as i64, grid.height as i64);
    let r = radius_px.max(0.0);
    let reach = r.ceil() as i64;
    let mut last: Option<(i64, i64)> = None;
    for (a, b) in line_in_world.segments() {
        let (pa, pb) = (grid.pixel_from_world(a), grid.pixel_from_world(b));
        let n = (((pb - pa).norm() * 4.0).ceil() as usize).max(1);
        for k in 0..=n {
            let p: Point2 = pa + (pb - pa) * (k as f64 / n as f64);
            let (cx, cy) = (p.x.floor() as i64, p.y.floor() as i64);
            if last == Some((cx, cy)) {
                continue;
            }
            last = Some((cx, cy));
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    let (c, rw) = (cx + dx, cy + dy);
                    if c < 0 || rw < 0 || c >= w || rw >= h {
                        continue;
                    }
                    if reach > 0 {
                        let centre = Point2::new(c as f64 + 0.5, rw as f64 + 0.5);
                        if (centre - p).norm() > r {
                            continue;
                        }
                    }
                    if let Some(cell) = raster.get_mut(c as usize, rw as usize) {
                        paint(cell);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BevGrid;

    #[test]
    fn diagonal_line_is_connected_and_clipped() {
        let g = BevGrid::new(Point2::new(0.0, 10.0), 1.0, 10, 10).expect("grid");
        let mut r = Raster::new(g, false).expect("raster");
        // From the top-left corner to beyond the bottom-right: clipped, no panic.
        let line = Polyline::from_xy(&[(0.5, 9.5), (12.5, -2.5)]).expect("line");
        draw_polyline(&mut r, &line, true);
        for i in 0..10 {
            assert!(r[(i, i)], "diagonal pixel {i}");
        }
        let count = r.data().iter().filter(|&&b| b).count();
        assert!((10..=30).contains(&count), "{count}");
    }

    #[test]
    fn radius_paints_a_band() {
        let g = BevGrid::new(Point2::new(0.0, 10.0), 1.0, 10, 10).expect("grid");
        let mut r = Raster::new(g, 0u8).expect("raster");
        let line = Polyline::from_xy(&[(0.0, 5.0), (10.0, 5.0)]).expect("line");
        draw_polyline_with(&mut r, &line, 1.0, |v| *v = 1);
        // Row 4 and 5 straddle y = 5 (row 4 covers y in (5, 6], row 5 covers (4, 5]).
        assert!(r.row(4).iter().all(|&v| v == 1));
        assert!(r.row(5).iter().all(|&v| v == 1));
        assert!(r.row(2).iter().all(|&v| v == 0));
    }
}
