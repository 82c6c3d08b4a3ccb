//! The `dagmap` command-line tool.

use anyhow::Result;
use clap::{Parser, Subcommand};

/// dagmap: lane-boundary DAGs (forks and merges included) from aggregated BEV LiDAR.
#[derive(Debug, Parser)]
#[command(name = "dagmap", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Precision/recall/F1 at 2, 3, 5, 10 px, topology and fork/merge events between two
    /// GeoJSON lane graphs (DAGMapper, section "Experimental Evaluation").
    Score(dagmap::score::Args),
    /// Convert a lane map (CommonRoad XML, Argoverse 2 map JSON or log, GeoJSON) to GeoJSON.
    Convert(dagmap::maps::ConvertArgs),
    /// Draw a lane map's DAG: boundaries coloured by marking, forks and merges marked.
    RenderMap(dagmap::maps::RenderArgs),
    /// A LAS/LAZ point cloud to the lowest-return BEV intensity image (PNG + JSON sidecar).
    Rasterize(dagmap::rasterize::Args),
    /// Synthetic fork/merge datasets: procedural highways and real maps scanned by a simulated
    /// multi-beam LiDAR, rasterized and cut into the paper's crops, with a manifest and splits.
    Synth(dagmap::synth::Args),
    /// Train the DAGMapper network on a synthetic dataset, with checkpoints and resume.
    Train(dagmap::train::Args),
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Score(args) => dagmap::score::run(&args).map(|_| ()),
        Command::Convert(args) => dagmap::maps::convert(&args),
        Command::RenderMap(args) => dagmap::maps::render(&args),
        Command::Rasterize(args) => dagmap::rasterize::run(&args),
        Command::Synth(args) => dagmap::synth::run(&args),
        Command::Train(args) => dagmap::train::run(&args),
    }
}
