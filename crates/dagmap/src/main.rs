//! The `dagmap` command-line tool.

use anyhow::{Context, Result};
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use std::path::PathBuf;

/// dagmap: lane-boundary DAGs (forks and merges included) from aggregated BEV LiDAR.
#[derive(Debug, Parser)]
#[command(name = "dagmap", about, long_about = None)]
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
    /// Map a BEV raster or a point cloud to a lane graph with a trained model (GeoJSON,
    /// Lanelet2, overlay PNG; scored when a ground truth is given).
    Map(dagmap::map::Args),
    /// Evaluate a model on a synthetic dataset like the paper: ours, without recovery, the DT
    /// and HRAN-like baselines; precision/recall/F1, topology, fork/merge events.
    Eval(dagmap::eval::Args),
    /// The paper's Table 2: models trained with G, M or S switched off (configs/ablation/),
    /// each without and with recovery (R), on the same crops.
    Ablation(dagmap::ablation::Args),
    /// Fit a model's inference settings (how far vertices move towards D's ridge) on crops
    /// with ground truth, its training crops; `--write` stores them in the model's map.json.
    Calibrate(dagmap::calibrate::Args),
    /// One model from several event headers trained on the same frozen tracer: its event
    /// maps are their pixelwise maximum.
    Ensemble(dagmap::ensemble::Args),
    /// Synthesize one highway crop with a fork and a merge, map it with the bundled model, and
    /// write the overlay, GeoJSON, Lanelet2 and scores to ./dagmap-demo/.
    Demo(dagmap::demo::Args),
    /// Cut a point cloud into square LAZ tiles, as surveys are delivered.
    Tile(dagmap::tile::Args),
    /// Plan a survey (LAS/LAZ tiles and trajectories) into crops: REGION/plan.json.
    Plan(dagmap::plan::Args),
    /// Map one crop of a planned region (a job array task).
    MapCrop(dagmap::map_crop::Args),
    /// Map every crop of a planned region not done yet, in parallel worker processes.
    MapRegion(dagmap::map_region::Args),
    /// Join a region's mapped crops into one lane graph.
    Merge(dagmap::merge::Args),
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell) to stdout.
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
    /// Write the man page (roff) to stdout, or to `-o FILE`.
    Man {
        /// Write here instead of stdout.
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
}

/// The command line's definition, with the version naming the commit and the default model.
fn command() -> clap::Command {
    Cli::command().version(dagmap::bundled::version_text())
}

/// Pin the thread count candle would choose in `RAYON_NUM_THREADS`, when it is unset.
///
/// candle-core 0.11 asks `utils::get_num_threads()` for every CPU matmul; without the variable
/// that falls through to `num_cpus::get_physical()`, which reads and parses `/proc/cpuinfo`
/// each time (7% of an evaluation's samples under `perf`). Set once, the answer is the same
/// and the matmuls skip the file: `dagmap eval` on two crops 18.3/19.5 s -> 15.2/14.4 s,
/// the backbone bench 250 -> 234 ms (docs/benchmarks.md).
#[allow(unsafe_code)]
fn pin_thread_count() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        let n = dagmap_nn::candle_core::utils::get_num_threads();
        // SAFETY: the first statement of `main`: no other thread exists yet, so nothing reads
        // or writes the environment concurrently.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", n.to_string()) };
    }
}

/// Let a closed pipe end the process as it ends every Unix filter (`dagmap score ... | head`),
/// instead of Rust's default of ignoring SIGPIPE, which turns the next `println!` into a panic.
#[allow(unsafe_code)]
fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first in `main`, before any thread exists; SIG_DFL is a valid handler.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> std::process::ExitCode {
    default_sigpipe();
    pin_thread_count();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = match Cli::from_arg_matches(&command().get_matches()) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    build_pool();
    match dagmap_nn::in_rayon_pool(move || run(cli)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_text(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes, joined by ": ", each cause left out when the message before it
/// already ends with it (our error types print their source in their own message, so
/// anyhow's `{:#}` said "No such file or directory (os error 2)" twice).
fn error_text(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.ends_with(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// Give rayon's global pool, where the whole command runs ([`dagmap_nn::in_rayon_pool`]),
/// a main thread's stack (8 MiB; rayon's default is the 2 MiB of spawned threads).
fn build_pool() {
    // Fails only if the pool already exists, which it cannot before this point of `main`;
    // the command then runs on that pool's workers all the same.
    let _ = rayon::ThreadPoolBuilder::new()
        .stack_size(8 << 20)
        .build_global();
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Score(args) => dagmap::score::run(&args).map(|_| ()),
        Command::Convert(args) => dagmap::maps::convert(&args),
        Command::RenderMap(args) => dagmap::maps::render(&args),
        Command::Rasterize(args) => dagmap::rasterize::run(&args),
        Command::Synth(args) => dagmap::synth::run(&args),
        Command::Train(args) => dagmap::train::run(&args),
        Command::Map(args) => dagmap::map::run(&args),
        Command::Eval(args) => dagmap::eval::run(&args).map(|_| ()),
        Command::Ablation(args) => dagmap::ablation::run(&args).map(|_| ()),
        Command::Calibrate(args) => dagmap::calibrate::run(&args),
        Command::Ensemble(args) => dagmap::ensemble::run(&args),
        Command::Demo(args) => dagmap::demo::run(&args),
        Command::Tile(args) => dagmap::tile::run(&args),
        Command::Plan(args) => dagmap::plan::run(&args),
        Command::MapCrop(args) => dagmap::map_crop::run(&args),
        Command::MapRegion(args) => dagmap::map_region::run(&args),
        Command::Merge(args) => dagmap::merge::run(&args),
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut command(), "dagmap", &mut std::io::stdout());
            Ok(())
        }
        Command::Man { output } => {
            let mut roff = Vec::new();
            clap_mangen::Man::new(command()).render(&mut roff)?;
            match output {
                Some(path) => {
                    dagmap_geom::write_atomically(&path, |w| std::io::Write::write_all(w, &roff))
                        .with_context(|| format!("writing {}", path.display()))
                }
                None => Ok(std::io::Write::write_all(&mut std::io::stdout(), &roff)?),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_already_in_the_message_is_said_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = anyhow::Error::new(io).context("x.png: no such file");
        assert_eq!(error_text(&e), "x.png: no such file");
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = anyhow::Error::new(io).context("reading x.png");
        assert_eq!(error_text(&e), "reading x.png: no such file");
    }
}
