//! The binary as an installed tool (issue 23): the embedded default model, the version that
//! names it, provenance in the outputs, shell completions and the man page.

mod common;

use common::{dagmap, skip, small_dataset, text};
use std::path::Path;
use std::process::Command;

fn repo_model() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/cpu-roi-events-ens")
}

/// `dagmap` run in `cwd` with `$DAGMAP_MODEL` set to `env_model` (or removed).
fn dagmap_in(cwd: &Path, env_model: Option<&Path>, args: &[&str]) -> std::process::Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dagmap"));
    c.current_dir(cwd).args(args);
    match env_model {
        Some(m) => c.env("DAGMAP_MODEL", m),
        None => c.env_remove("DAGMAP_MODEL"),
    };
    c.output().expect("run dagmap")
}

#[test]
fn version_names_the_commit_and_the_default_models_hash() {
    let o = dagmap(&["--version"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let said = text(&o.stdout);
    let hash = dagmap_nn::ModelFiles::read_dir(&repo_model())
        .expect("models/cpu-roi-events-ens")
        .sha256();
    assert_eq!(hash.len(), 64);
    assert!(
        said.starts_with(&format!("dagmap {} (commit ", env!("CARGO_PKG_VERSION"))),
        "{said}"
    );
    assert!(
        said.contains(&format!("default model cpu-roi-events-ens, sha256 {hash}")),
        "{said}"
    );
}

#[test]
fn the_embedded_model_maps_from_any_folder_like_the_folder_model() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = small_dataset(dir.path(), 3);
    let crop = std::fs::read_dir(data.join("crops"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "png"))
        .expect("a crop");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let run = |out: &str, env_model: Option<&Path>, extra: &[&str]| {
        let mut args = vec!["map", crop.to_str().unwrap(), "-o", out, "--lanelet2"];
        let osm = format!("{out}.osm");
        args.push(&osm);
        args.extend_from_slice(extra);
        let o = dagmap_in(&empty, env_model, &args);
        assert!(o.status.success(), "{}", text(&o.stderr));
        (
            std::fs::read(empty.join(out)).unwrap(),
            std::fs::read(empty.join(&osm)).unwrap(),
        )
    };
    let model = repo_model();
    let embedded = run("embedded.geojson", None, &[]);
    let folder = run(
        "folder.geojson",
        None,
        &["--model", model.to_str().unwrap()],
    );
    let by_env = run("env.geojson", Some(&model), &[]);
    assert_eq!(embedded, folder, "the embedded and the folder model differ");
    assert_eq!(embedded, by_env, "$DAGMAP_MODEL's model differs");
    // The outputs name the model and its hash.
    let fc: serde_json::Value = serde_json::from_slice(&embedded.0).unwrap();
    let hash = dagmap_nn::ModelFiles::read_dir(&model).unwrap().sha256();
    assert_eq!(
        fc["dagmap"]["model"], "cpu-roi-events-ens",
        "{}",
        fc["dagmap"]
    );
    assert_eq!(fc["dagmap"]["model_sha256"], hash.as_str());
    assert_eq!(fc["dagmap"]["frame"], "local_metric");
    assert!(text(&embedded.1).contains(&format!("model cpu-roi-events-ens sha256 {hash}")));
    // A $DAGMAP_MODEL that names no model is an error naming the variable, not a fallback.
    let o = dagmap_in(
        &empty,
        Some(&dir.path().join("nowhere")),
        &["map", crop.to_str().unwrap(), "-o", "x.geojson"],
    );
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains("DAGMAP_MODEL") && err.contains("nowhere"),
        "{err}"
    );
    assert!(!empty.join("x.geojson").exists());
}

#[test]
fn completions_and_the_man_page_parse() {
    for shell in ["bash", "zsh", "fish"] {
        let o = dagmap(&["completions", shell]);
        assert!(o.status.success(), "{shell}: {}", text(&o.stderr));
        let script = text(&o.stdout);
        assert!(script.contains("dagmap"), "{shell}");
        assert!(script.contains("demo") && script.contains("map"), "{shell}");
    }
    // bash -n: the bash script parses (bash is on every machine CI runs on).
    let o = dagmap(&["completions", "bash"]);
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("dagmap.bash");
    std::fs::write(&script, &o.stdout).unwrap();
    let check = Command::new("bash")
        .arg("-n")
        .arg(&script)
        .output()
        .expect("bash");
    assert!(check.status.success(), "{}", text(&check.stderr));
    // The man page: roff with a title and the subcommands, and groff reads it without a
    // warning (.ci/run installs groff; without it only the structure is checked).
    let page = dir.path().join("dagmap.1");
    let o = dagmap(&["man", "-o", page.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let roff = std::fs::read_to_string(&page).unwrap();
    assert!(
        roff.starts_with(".ie") || roff.contains("\n.TH dagmap"),
        "{roff}"
    );
    assert!(roff.contains("demo") && roff.contains("completions"));
    match Command::new("groff")
        .args(["-man", "-Tutf8", "-ww", "-z"])
        .arg(&page)
        .output()
    {
        Ok(g) => {
            assert!(g.status.success(), "{}", text(&g.stderr));
            assert!(g.stderr.is_empty(), "groff warns: {}", text(&g.stderr));
        }
        Err(e) => skip(&format!(
            "groff ({e}): the man page's structure was checked, groff did not read it"
        )),
    }
}
