//! Score a predicted lane graph against the ground truth, from your own crate (issue 20):
//!
//!     cargo run --release -p dagmap-metrics --example score -- pred.geojson gt.geojson
//!
//! Both GeoJSON lane graphs in the same world frame (metres), as `dagmap map` and `dagmap demo`
//! write them; the paper's precision, recall, F1, topology and events at 5 cm/px.

use dagmap_graph::{AttachOptions, LaneGraph};
use dagmap_metrics::{Evaluator, MetricsConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [pred, gt] = args.as_slice() else {
        return Err("usage: score PRED.geojson GT.geojson".into());
    };
    let read = |p: &str| LaneGraph::read_geojson(p.as_ref(), &AttachOptions::default());
    let mut ev = Evaluator::new(MetricsConfig::default())?;
    ev.add(&read(pred)?, &read(gt)?)?;
    println!("{}", ev.report().to_markdown(pred));
    Ok(())
}
