//! Records the git commit the binary is built from (`DAGMAP_GIT_COMMIT`, "unknown" outside a
//! git checkout) for `dagmap --version` and the provenance written into every output.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
        .filter(|s| !s.is_empty())
}

fn main() {
    // HEAD's commit; uncommitted changes are not marked (watching the index would rebuild
    // the crate at every `git add`).
    let commit = git(&["rev-parse", "--short=12", "HEAD"]).unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=DAGMAP_GIT_COMMIT={commit}");
    // Rebuild when HEAD moves (a commit, a checkout) or the bundled model changes.
    if let Some(dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        println!("cargo:rerun-if-changed={dir}/HEAD");
        if let Some(r) = git(&["symbolic-ref", "-q", "HEAD"]) {
            println!("cargo:rerun-if-changed={dir}/{r}");
        }
    }
    println!("cargo:rerun-if-changed=../../models/cpu-roi-events-ens");
    println!("cargo:rerun-if-changed=build.rs");
}
