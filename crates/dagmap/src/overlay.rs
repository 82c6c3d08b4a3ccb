//! PNG overlays: lane graphs drawn over a raster, so people can look at every stage.

use anyhow::Result;
use dagmap_geom::{BevGrid, Point2, Polyline, Raster, draw_polyline_with};
use dagmap_graph::LaneGraph;
use std::path::Path;

/// An RGB canvas on a BEV grid.
pub struct Overlay {
    canvas: Raster<[u8; 3]>,
}

/// How to draw one lane graph.
#[derive(Clone, Copy, Debug)]
pub struct GraphStyle {
    /// Line colour.
    pub colour: [u8; 3],
    /// Line half-width in pixels.
    pub radius_px: f64,
}

/// Ground truth: green, thick.
pub const GROUND_TRUTH: GraphStyle = GraphStyle {
    colour: [40, 200, 80],
    radius_px: 2.5,
};
/// Prediction: magenta, thin, drawn on top.
pub const PREDICTION: GraphStyle = GraphStyle {
    colour: [240, 60, 220],
    radius_px: 1.0,
};
/// Fork vertices.
pub const FORK_COLOUR: [u8; 3] = [60, 140, 255];
/// Merge (Terminate) vertices.
pub const MERGE_COLOUR: [u8; 3] = [255, 160, 30];

impl Overlay {
    /// A dark canvas covering every graph given, with `margin_m` around, at `metres_per_pixel`.
    pub fn covering(graphs: &[&LaneGraph], metres_per_pixel: f64, margin_m: f64) -> Result<Self> {
        let mut lo = Point2::new(f64::MAX, f64::MAX);
        let mut hi = Point2::new(f64::MIN, f64::MIN);
        for g in graphs {
            for v in g.vertices() {
                lo = Point2::new(lo.x.min(v.position.x), lo.y.min(v.position.y));
                hi = Point2::new(hi.x.max(v.position.x), hi.y.max(v.position.y));
            }
        }
        if lo.x > hi.x {
            lo = Point2::origin();
            hi = Point2::new(1.0, 1.0);
        }
        let grid = BevGrid::covering(lo, hi, metres_per_pixel, margin_m)?;
        Ok(Self {
            canvas: Raster::new(grid, [24, 24, 28])?,
        })
    }

    /// A canvas showing an RGB raster as it is.
    pub fn on_rgb(canvas: Raster<[u8; 3]>) -> Self {
        Self { canvas }
    }

    /// A canvas showing a grayscale raster (for example the BEV intensity image).
    pub fn on_gray(image: &Raster<u8>) -> Self {
        Self {
            canvas: image.map(|&v| [v, v, v]),
        }
    }

    /// A canvas showing D, the DT header's output (`dt`, on the image's grid, 0-10), over the
    /// dimmed image: red grows with D, and cells above `threshold` (the binarized mask the
    /// initial vertices are read from) are yellow.
    pub fn on_dt(image: &Raster<u8>, dt: &Raster<f32>, threshold: f32) -> Result<Self> {
        anyhow::ensure!(
            image.grid() == dt.grid(),
            "D and the image are on different grids"
        );
        let data = image
            .data()
            .iter()
            .zip(dt.data())
            .map(|(&g, &d)| {
                let g = g / 3;
                if d > threshold {
                    [250, 220, 40]
                } else {
                    let r = (d.clamp(0.0, 10.0) * 25.0) as u8;
                    [g.saturating_add(r), g, g]
                }
            })
            .collect();
        Ok(Self {
            canvas: Raster::from_vec(*image.grid(), data)?,
        })
    }

    /// Draw a vertex as a dot with a short stroke along its direction.
    pub fn draw_vertex(&mut self, v: &dagmap_graph::Vertex, colour: [u8; 3]) {
        self.draw_dot(v.position, 4.0, colour);
        let tip =
            v.position + 2.0 * dagmap_geom::Vector2::new(v.direction.cos(), v.direction.sin());
        if let Ok(line) = Polyline::new(vec![v.position, tip]) {
            draw_polyline_with(&mut self.canvas, &line, 1.0, |px| *px = colour);
        }
    }

    /// The canvas grid.
    pub fn grid(&self) -> &BevGrid {
        self.canvas.grid()
    }

    /// Draw one polyline.
    pub fn draw_line(&mut self, line: &Polyline, style: GraphStyle) {
        draw_polyline_with(&mut self.canvas, line, style.radius_px, |px| {
            *px = style.colour
        });
    }

    /// Draw a dot of `radius_px` at a world point.
    pub fn draw_dot(&mut self, at: Point2, radius_px: f64, colour: [u8; 3]) {
        let tiny = dagmap_geom::Vector2::new(1e-6, 0.0);
        if let Ok(line) = Polyline::new(vec![at, at + tiny]) {
            draw_polyline_with(&mut self.canvas, &line, radius_px, |px| *px = colour);
        }
    }

    /// Draw a ring of `radius_px` (2 px thick) around a world point.
    pub fn draw_ring(&mut self, at: Point2, radius_px: f64, colour: [u8; 3]) {
        let r = radius_px * self.grid().metres_per_pixel;
        let pts: Vec<Point2> = (0..=32)
            .map(|k| {
                let a = std::f64::consts::TAU * f64::from(k) / 32.0;
                at + dagmap_geom::Vector2::new(r * a.cos(), r * a.sin())
            })
            .collect();
        if let Ok(line) = Polyline::new(pts) {
            draw_polyline_with(&mut self.canvas, &line, 1.0, |px| *px = colour);
        }
    }

    /// Draw every boundary of a graph and mark its forks and merges.
    pub fn draw_graph(&mut self, graph: &LaneGraph, style: GraphStyle) {
        for b in graph.to_boundaries() {
            self.draw_line(&b.polyline, style);
        }
        let r = style.radius_px + 3.0;
        for v in graph.forks() {
            self.draw_dot(graph.vertex(v).position, r, FORK_COLOUR);
        }
        for v in graph.merges() {
            self.draw_dot(graph.vertex(v).position, r, MERGE_COLOUR);
        }
    }

    /// Write the PNG (atomically).
    pub fn write_png(&self, path: &Path) -> Result<()> {
        // The error names the path already.
        Ok(self.canvas.write_png(path)?)
    }
}
