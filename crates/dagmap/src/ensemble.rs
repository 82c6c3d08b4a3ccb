//! `dagmap ensemble --base MODEL --event-header MODEL... --out DIR`: one model whose event maps
//! are the pixelwise maximum of several event headers trained on the same frozen tracer
//! (`dagmap_nn::write_event_ensemble`; issue 19, session 29, docs/training.md).

use anyhow::{Context, Result};
use dagmap_nn::{ModelFiles, write_event_ensemble};
use std::path::PathBuf;

/// Flags of `dagmap ensemble`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The model whose tracer, state, `map.json` and first event header the ensemble keeps.
    #[arg(long)]
    pub base: PathBuf,
    /// A model trained from the same tracer (`[train] events_only`), whose event header is
    /// added; repeat for more.
    #[arg(long = "event-header", required = true)]
    pub event_headers: Vec<PathBuf>,
    /// The new model folder (refused if it exists).
    #[arg(long)]
    pub out: PathBuf,
}

/// Run `dagmap ensemble`.
pub fn run(args: &Args) -> Result<()> {
    let base = ModelFiles::read_dir(&args.base)?;
    let others = args
        .event_headers
        .iter()
        .map(|d| ModelFiles::read_dir(d))
        .collect::<dagmap_nn::Result<Vec<_>>>()?;
    write_event_ensemble(&base, &others, &args.out)
        .with_context(|| format!("writing the ensemble {}", args.out.display()))?;
    eprintln!(
        "{}: {} event headers on {}'s tracer",
        args.out.display(),
        others.len() + 1,
        args.base.display()
    );
    Ok(())
}
