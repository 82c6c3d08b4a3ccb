//! `dagmap map-region REGION --jobs J`: every crop of a planned region not done yet, mapped by
//! J worker processes (`dagmap map-crop` each, its output in `REGION/logs/NNNNN.log`), with a
//! progress bar and a summary. A crop already done is skipped, so a run killed half way and
//! started again maps only what was left.

use crate::region::Region;
use anyhow::{Context, Result, bail};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

/// Flags of `dagmap map-region`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The region folder (`dagmap plan --out`).
    pub region: PathBuf,
    /// Worker processes at once (default: one per CPU, each with one thread).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Map every crop again, done or not.
    #[arg(long)]
    pub force: bool,
    /// The model folder, passed to every `map-crop`.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Inference settings as JSON, passed to every `map-crop`.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// A worker's `map-crop` command for crop `k`, its output into `log`.
fn worker(args: &Args, k: usize, threads: usize, log: &std::path::Path) -> Result<Child> {
    let exe = std::env::current_exe().context("finding the dagmap executable")?;
    let out = std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
    let mut cmd = Command::new(exe);
    cmd.arg("map-crop")
        .arg(&args.region)
        .arg("--index")
        .arg(k.to_string())
        .env("RAYON_NUM_THREADS", threads.to_string())
        .stdin(Stdio::null())
        .stdout(out.try_clone()?)
        .stderr(out);
    if args.force {
        cmd.arg("--force");
    }
    if let Some(m) = &args.model {
        cmd.arg("--model").arg(m);
    }
    if let Some(c) = &args.config {
        cmd.arg("--config").arg(c);
    }
    cmd.spawn().context("starting a map-crop worker")
}

/// The last line of a worker's log that says `error:` (or its last line).
fn failure_line(log: &std::path::Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    text.lines()
        .rev()
        .find(|l| l.starts_with("error:"))
        .or_else(|| text.lines().last())
        .unwrap_or("(no output)")
        .to_string()
}

/// Run `dagmap map-region`.
pub fn run(args: &Args) -> Result<()> {
    let region = Region::new(&args.region);
    let plan = region.plan()?;
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = args.jobs.unwrap_or(cpus);
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let threads = (cpus / jobs).max(1);
    let todo: Vec<usize> = (0..plan.crops.len())
        .filter(|&k| args.force || region.status(k).is_none())
        .collect();
    let skipped = plan.crops.len() - todo.len();
    let logs = region.dir.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let bar = crate::progress_bar(todo.len(), "crops");
    let mut queue = todo.iter().copied();
    let mut running: Vec<(usize, Child)> = Vec::new();
    let (mut done, mut failed) = (0usize, Vec::<(usize, String)>::new());
    loop {
        while running.len() < jobs
            && let Some(k) = queue.next()
        {
            let log = logs.join(format!("{k:05}.log"));
            running.push((k, worker(args, k, threads, &log)?));
        }
        if running.is_empty() {
            break;
        }
        let mut still = Vec::with_capacity(running.len());
        for (k, mut child) in running {
            match child.try_wait()? {
                None => still.push((k, child)),
                Some(status) => {
                    if status.success() {
                        done += 1;
                    } else {
                        failed.push((k, failure_line(&logs.join(format!("{k:05}.log")))));
                    }
                    bar.inc(1);
                }
            }
        }
        running = still;
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    bar.finish_and_clear();
    println!(
        "{}: {done} crops mapped, {skipped} done already, {} failed (of {}); logs in {}",
        region.dir.display(),
        failed.len(),
        plan.crops.len(),
        logs.display()
    );
    for (k, line) in &failed {
        println!("  crop {k}: {line}");
    }
    if !failed.is_empty() {
        bail!(
            "{} crops failed; run `dagmap map-region {}` again to retry them",
            failed.len(),
            region.dir.display()
        );
    }
    Ok(())
}
