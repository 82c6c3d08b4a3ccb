//! The bad-input regression corpus (issue 22; docs/reliability.md): every class of hostile input
//! and condition against the built binary. Each case asserts a non-zero exit that is not a
//! panic, an `error:` line naming the file with the case's key words, and that the working
//! folder (sentinel outputs, special files, links) is byte-identical afterwards: nothing
//! clobbered, nothing half written, nothing written outside.
//!
//! The committed inputs live in `tests/corpus/` (the LAS files are made by
//! `tests/corpus/make_las.py`); a few are derived at run time from them or from the bundled
//! model (a LAZ cut short, a model with a NaN weight).

mod common;

use common::text;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn corpus() -> PathBuf {
    repo().join("tests/corpus")
}

/// What a path in the working folder is, with its bytes.
#[derive(Debug, PartialEq)]
enum Entry {
    File(Vec<u8>),
    Dir,
    Link(PathBuf),
    Other(String),
}

fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Entry> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("read_dir") {
            let p = e.expect("entry").path();
            let meta = std::fs::symlink_metadata(&p).expect("metadata");
            let ft = meta.file_type();
            let entry = if ft.is_symlink() {
                Entry::Link(std::fs::read_link(&p).expect("read_link"))
            } else if ft.is_dir() {
                stack.push(p.clone());
                Entry::Dir
            } else if ft.is_file() {
                Entry::File(std::fs::read(&p).expect("read"))
            } else {
                Entry::Other(format!("{ft:?}"))
            };
            out.insert(p.strip_prefix(dir).expect("inside").to_path_buf(), entry);
        }
    }
    out
}

/// One hostile case.
struct Case {
    /// The issue's class (1-9) and what it does.
    name: &'static str,
    /// Arguments; `{c}` is the corpus folder, `{w}` the case's working folder, `{r}` the
    /// repository.
    args: &'static [&'static str],
    /// Prepares the working folder (sentinels, special files, derived inputs).
    setup: fn(&Path),
    /// Words the `error:` line must hold (case-insensitive), the file's name among them.
    expect: &'static [&'static str],
    /// Where stdout goes (`/dev/full` for a full disk); captured otherwise.
    stdout: Option<&'static str>,
    /// Run under a 2 GiB address-space limit (the memory caps).
    limit_memory: bool,
}

const CASE: Case = Case {
    name: "",
    args: &[],
    setup: |_| {},
    expect: &[],
    stdout: None,
    limit_memory: false,
};

fn sentinel(w: &Path, name: &str) {
    let p = w.join(name);
    if let Some(d) = p.parent() {
        std::fs::create_dir_all(d).expect("mkdir");
    }
    std::fs::write(&p, format!("sentinel {name}: must survive\n")).expect("write sentinel");
}

fn mkfifo(path: &Path) {
    let ok = Command::new("mkfifo")
        .arg(path)
        .status()
        .expect("run mkfifo")
        .success();
    assert!(ok, "mkfifo {}", path.display());
}

fn symlink_to_sentinel(w: &Path, link: &str) {
    sentinel(w, "keep.txt");
    std::os::unix::fs::symlink(w.join("keep.txt"), w.join(link)).expect("symlink");
}

/// The bundled model with one weight set to NaN.
fn nan_model(w: &Path) {
    let src = repo().join("models/cpu-roi");
    let dst = w.join("nan-model");
    std::fs::create_dir_all(&dst).expect("mkdir");
    for f in ["config.toml", "state.json", "map.json"] {
        std::fs::copy(src.join(f), dst.join(f)).expect("copy");
    }
    let mut bytes = std::fs::read(src.join("weights.safetensors")).expect("read weights");
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).expect("header");
    let (_, first) = header
        .as_object()
        .expect("object")
        .iter()
        .find(|(k, v)| *k != "__metadata__" && v["dtype"] == "F32")
        .expect("an f32 tensor");
    let at = 8 + n + first["data_offsets"][0].as_u64().expect("offset") as usize;
    bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(dst.join("weights.safetensors"), bytes).expect("write weights");
}

/// A one-area dataset and, in `run/checkpoint`, the bundled model with a NaN weight: what
/// `train --resume` must refuse instead of training on NaN losses.
fn nan_checkpoint(w: &Path) {
    common::small_dataset(w, 3);
    nan_model(w);
    std::fs::create_dir_all(w.join("run")).expect("mkdir");
    std::fs::rename(w.join("nan-model"), w.join("run/checkpoint")).expect("move");
    std::fs::remove_file(w.join("small.json")).expect("rm");
}

/// `good.las` as LAZ, cut in the middle of its points.
fn truncated_laz(w: &Path) {
    let mut src = dagmap::cloud::LasSource::open(&corpus().join("good.las")).expect("open");
    let mut all = dagmap::cloud::PointBatch::default();
    let mut one = dagmap::cloud::PointBatch::default();
    while src.next_batch(1 << 16, &mut one).expect("read") {
        all.append(&one);
    }
    let laz = w.join("inputs/good.laz");
    std::fs::create_dir_all(laz.parent().expect("parent")).expect("mkdir");
    dagmap::cloud::write_las(&laz, &all).expect("write laz");
    let bytes = std::fs::read(&laz).expect("read");
    std::fs::write(w.join("inputs/cut.laz"), &bytes[..bytes.len() / 2]).expect("write");
    std::fs::remove_file(&laz).expect("rm");
}

fn cases() -> Vec<Case> {
    vec![
        // 1. Special files are never replaced by regular files.
        Case {
            name: "1 convert -o onto a FIFO",
            args: &["convert", "{c}/line.geojson", "-o", "{w}/out.geojson"],
            setup: |w| mkfifo(&w.join("out.geojson")),
            expect: &["out.geojson", "FIFO"],
            ..CASE
        },
        Case {
            name: "1 convert -o onto a symbolic link",
            args: &["convert", "{c}/line.geojson", "-o", "{w}/link.geojson"],
            setup: |w| symlink_to_sentinel(w, "link.geojson"),
            expect: &["link.geojson", "symbolic link"],
            ..CASE
        },
        Case {
            name: "1 convert -o /dev/full (a device node)",
            args: &["convert", "{c}/line.geojson", "-o", "/dev/full"],
            expect: &["/dev/full", "device node"],
            ..CASE
        },
        Case {
            name: "1 convert -o /dev/null (a device node)",
            args: &["convert", "{c}/line.geojson", "-o", "/dev/null"],
            expect: &["/dev/null", "device node"],
            ..CASE
        },
        Case {
            name: "1 convert -o - onto a full disk",
            args: &["convert", "{c}/line.geojson", "-o", "-", "--to", "geojson"],
            expect: &["-:", "no space left"],
            stdout: Some("/dev/full"),
            ..CASE
        },
        Case {
            name: "1 render-map -o onto a symbolic link",
            args: &["render-map", "{c}/line.geojson", "-o", "{w}/link.png"],
            setup: |w| symlink_to_sentinel(w, "link.png"),
            expect: &["link.png", "symbolic link"],
            ..CASE
        },
        Case {
            name: "1 score --json onto a FIFO",
            args: &[
                "score",
                "--pred",
                "{c}/line.geojson",
                "--gt",
                "{c}/line.geojson",
                "--json",
                "{w}/s.json",
            ],
            setup: |w| mkfifo(&w.join("s.json")),
            expect: &["s.json", "FIFO"],
            ..CASE
        },
        // 2. Bounded memory: a 156-byte file must not take 24 GB.
        Case {
            name: "2 score with coordinates of 1e300",
            args: &[
                "score",
                "--pred",
                "{c}/huge_coords.geojson",
                "--gt",
                "{c}/line.geojson",
            ],
            expect: &["huge_coords.geojson", "not finite or beyond"],
            limit_memory: true,
            ..CASE
        },
        Case {
            name: "2 score --res 1e-9",
            args: &[
                "score",
                "--pred",
                "{c}/line.geojson",
                "--gt",
                "{c}/line.geojson",
                "--res",
                "1e-9",
            ],
            // Both sides are the same file here, so it is named twice.
            expect: &["over the cap", "line.geojson (prediction)"],
            limit_memory: true,
            ..CASE
        },
        // 3. Nothing written outside the output folders from names in a manifest.
        Case {
            name: "3 eval with a crop id climbing out of --predictions",
            args: &[
                "eval",
                "--model",
                "{r}/models/cpu-roi",
                "--data",
                "{c}/manifest_traversal",
                "--predictions",
                "{w}/a/b/p",
                "--overlays",
                "{w}/a/b/o",
            ],
            expect: &["manifest.json", "crops[0].id", "not a plain file name"],
            ..CASE
        },
        Case {
            name: "3 eval with an absolute raster path",
            args: &[
                "eval",
                "--model",
                "{r}/models/cpu-roi",
                "--data",
                "{c}/manifest_absolute",
                "--overlays",
                "{w}/o",
            ],
            expect: &["manifest.json", "crops[0].raster", "relative path"],
            ..CASE
        },
        // 4. A failed run leaves the good outputs of an earlier one as they were.
        Case {
            name: "4 rasterize with a bad --overlay keeps the old image and sidecar",
            args: &[
                "rasterize",
                "{c}/good.las",
                "-o",
                "{w}/r.png",
                "--overlay",
                "{c}/empty.geojson",
            ],
            setup: |w| {
                sentinel(w, "r.png");
                sentinel(w, "r.png.json");
            },
            expect: &["empty.geojson"],
            ..CASE
        },
        Case {
            name: "4 map with a bad --gt keeps the old GeoJSON",
            args: &[
                "map",
                "{c}/crop.png",
                "-o",
                "{w}/m.geojson",
                "--gt",
                "{c}/empty.geojson",
            ],
            setup: |w| sentinel(w, "m.geojson"),
            expect: &["empty.geojson"],
            ..CASE
        },
        Case {
            name: "4 map with --lanelet2 into a missing folder keeps the old GeoJSON",
            args: &[
                "map",
                "{c}/crop.png",
                "-o",
                "{w}/m.geojson",
                "--lanelet2",
                "{w}/nonexistent/m.osm",
            ],
            setup: |w| sentinel(w, "m.geojson"),
            expect: &["m.osm", "does not exist"],
            ..CASE
        },
        Case {
            name: "4 map with --json into a missing folder keeps the old GeoJSON",
            args: &[
                "map",
                "{c}/crop.png",
                "-o",
                "{w}/m.geojson",
                "--gt",
                "{c}/line.geojson",
                "--json",
                "{w}/nonexistent/s.json",
            ],
            setup: |w| sentinel(w, "m.geojson"),
            expect: &["s.json", "does not exist"],
            ..CASE
        },
        // 5. A results file that is not UTF-8 is kept, not wiped.
        Case {
            name: "5 eval --results onto a non-UTF-8 file",
            args: &[
                "eval",
                "--model",
                "{r}/models/cpu-roi",
                "--data",
                "{c}/manifest_version",
                "--results",
                "{w}/results.md",
            ],
            setup: |w| {
                std::fs::copy(corpus().join("not_utf8.md"), w.join("results.md")).expect("copy");
            },
            expect: &["results.md", "not utf-8"],
            ..CASE
        },
        // 6. synth never replaces a dataset silently.
        Case {
            name: "6 synth --out over an existing dataset",
            args: &["synth", "--out", "{w}/ds", "--areas", "1"],
            setup: |w| {
                sentinel(w, "ds/manifest.json");
                sentinel(w, "ds/crops/area0000_0.png");
            },
            expect: &["ds", "not empty", "--force"],
            ..CASE
        },
        // 7. Garbage is refused, not mapped to an empty or NaN result.
        Case {
            name: "7 map a raster whose sidecar has a negative resolution",
            args: &["map", "{c}/neg_res.png", "-o", "{w}/m.geojson"],
            setup: |w| sentinel(w, "m.geojson"),
            expect: &["neg_res.png.json", "metres_per_pixel"],
            ..CASE
        },
        Case {
            name: "7 map with a model holding a NaN weight",
            args: &[
                "map",
                "--model",
                "{w}/nan-model",
                "{c}/crop.png",
                "-o",
                "{w}/m.geojson",
            ],
            setup: nan_model,
            expect: &["nan-model", "holds NaN or infinite values"],
            ..CASE
        },
        Case {
            name: "7 train --resume from a checkpoint holding a NaN weight",
            args: &[
                "train",
                "--config",
                "{r}/models/cpu-roi/config.toml",
                "--data",
                "{w}/ds",
                "--out",
                "{w}/run",
                "--resume",
            ],
            setup: nan_checkpoint,
            expect: &["checkpoint", "holds NaN or infinite values"],
            ..CASE
        },
        Case {
            name: "7 synth --areas 4294967295",
            args: &["synth", "--out", "{w}/big", "--areas", "4294967295"],
            expect: &["--areas", "4294967295"],
            ..CASE
        },
        Case {
            name: "7 map with inference settings that would loop (evidence spacing 0)",
            args: &[
                "map",
                "{c}/crop.png",
                "-o",
                "{w}/m.geojson",
                "--config",
                "{w}/bad.json",
            ],
            setup: |w| {
                sentinel(w, "m.geojson");
                std::fs::write(w.join("bad.json"), r#"{"evidence": {"spacing_m": 0}}"#)
                    .expect("write");
            },
            expect: &["bad.json", "evidence.spacing_m"],
            ..CASE
        },
        Case {
            name: "9 synth --out onto a file",
            args: &["synth", "--out", "{w}/afile", "--areas", "1"],
            setup: |w| sentinel(w, "afile"),
            expect: &["afile", "not a folder"],
            ..CASE
        },
        Case {
            name: "7 convert --origin off the globe",
            args: &[
                "convert",
                "{c}/line.geojson",
                "-o",
                "{w}/o.osm",
                "--origin",
                "1000,1000",
            ],
            expect: &["--origin", "not on the globe"],
            ..CASE
        },
        Case {
            name: "7 map --origin at latitude 95",
            args: &[
                "map",
                "{c}/crop.png",
                "-o",
                "{w}/m.geojson",
                "--lanelet2",
                "{w}/m.osm",
                "--origin",
                "95,0",
            ],
            setup: |w| sentinel(w, "m.geojson"),
            expect: &["--origin", "lat 95"],
            ..CASE
        },
        // 8. Validation of what the readers used to take on trust.
        Case {
            name: "8 a cycle through merges_into",
            args: &["convert", "{c}/merge_cycle.geojson", "-o", "{w}/o.geojson"],
            expect: &["merge_cycle.geojson", "merges_into"],
            ..CASE
        },
        Case {
            name: "8 an unknown frame",
            args: &[
                "convert",
                "{c}/unknown_frame.geojson",
                "-o",
                "{w}/o.geojson",
            ],
            expect: &["unknown_frame.geojson", "unknown frame"],
            ..CASE
        },
        Case {
            name: "8 a file mixing longitude/latitude and metres",
            args: &["convert", "{c}/mixed_frames.geojson", "-o", "{w}/o.geojson"],
            expect: &["mixed_frames.geojson", "feature 1", "longitude/latitude"],
            ..CASE
        },
        Case {
            name: "8 a WGS84 file with metres in it",
            args: &[
                "convert",
                "{c}/wgs84_out_of_range.geojson",
                "-o",
                "{w}/o.geojson",
            ],
            expect: &["wgs84_out_of_range.geojson", "feature 0", "declares wgs84"],
            ..CASE
        },
        Case {
            name: "8 CommonRoad bounds of different lengths",
            args: &["convert", "{c}/bounds_length.xml", "-o", "{w}/o.geojson"],
            expect: &["bounds_length.xml", "lanelet 10", "rightbound"],
            ..CASE
        },
        Case {
            name: "8 a states array of the wrong length",
            args: &[
                "convert",
                "{c}/states_length.geojson",
                "-o",
                "{w}/o.geojson",
            ],
            expect: &[
                "states_length.geojson",
                "feature 0",
                "`states` has 1 entries",
            ],
            ..CASE
        },
        Case {
            name: "8 an unknown manifest format version",
            args: &[
                "eval",
                "--model",
                "{r}/models/cpu-roi",
                "--data",
                "{c}/manifest_version",
            ],
            expect: &["manifest.json", "unknown manifest format"],
            ..CASE
        },
        // 9. Messages that say what is wrong.
        Case {
            name: "9 convert -o x.txt asks for --to",
            args: &["convert", "{c}/line.geojson", "-o", "{w}/x.txt"],
            expect: &["x.txt", "--to"],
            ..CASE
        },
        Case {
            name: "9 convert -o onto a folder",
            args: &["convert", "{c}/line.geojson", "-o", "{w}/folder"],
            setup: |w| std::fs::create_dir(w.join("folder")).expect("mkdir"),
            expect: &["folder", "refusing to replace a directory"],
            ..CASE
        },
        Case {
            name: "9 a LAS cut inside its header",
            args: &["rasterize", "{c}/truncated_header.las", "-o", "{w}/r.png"],
            expect: &["truncated_header.las", "truncated", "header"],
            ..CASE
        },
        Case {
            name: "9 a LAS cut inside its points",
            args: &["rasterize", "{c}/truncated_points.las", "-o", "{w}/r.png"],
            expect: &["truncated_points.las", "truncated", "5000 points"],
            ..CASE
        },
        Case {
            name: "9 a LAZ cut in the middle",
            args: &["rasterize", "{w}/inputs/cut.laz", "-o", "{w}/r.png"],
            setup: truncated_laz,
            expect: &["cut.laz", "truncated"],
            ..CASE
        },
        Case {
            name: "9 a header announcing 2^32 - 1 points",
            args: &["rasterize", "{c}/huge_count.las", "-o", "{w}/r.png"],
            expect: &["huge_count.las", "announces 4294967295 points"],
            limit_memory: true,
            ..CASE
        },
        Case {
            name: "9 a LAS 1.4 header announcing 10^12 points",
            args: &["rasterize", "{c}/huge_count_14.las", "-o", "{w}/r.png"],
            expect: &["huge_count_14.las", "announces 1000000000000 points"],
            limit_memory: true,
            ..CASE
        },
        Case {
            name: "9 a LAS with a NaN scale",
            args: &["rasterize", "{c}/nan_scale.las", "-o", "{w}/r.png"],
            expect: &["nan_scale.las", "non-finite"],
            ..CASE
        },
        Case {
            name: "9 rasterize --batch 0",
            args: &[
                "rasterize",
                "{c}/good.las",
                "-o",
                "{w}/r.png",
                "--batch",
                "0",
            ],
            expect: &["--batch", "0 is not in 1"],
            ..CASE
        },
        Case {
            name: "9 a sidecar with resolution 0",
            args: &["map", "{c}/zero_res.png", "-o", "{w}/m.geojson"],
            expect: &["zero_res.png.json", "metres_per_pixel"],
            ..CASE
        },
        Case {
            name: "9 a GeoJSON error names its file once",
            args: &["convert", "{c}/one_point.geojson", "-o", "{w}/o.geojson"],
            expect: &["one_point.geojson", "at least 2 distinct points"],
            ..CASE
        },
    ]
}

fn substitute(arg: &str, w: &Path) -> String {
    arg.replace("{c}", corpus().to_str().expect("utf-8"))
        .replace("{w}", w.to_str().expect("utf-8"))
        .replace("{r}", repo().to_str().expect("utf-8"))
}

/// Run one case; `Err` says how it failed.
fn check(case: &Case) -> Result<(), String> {
    let dir = tempfile::tempdir().expect("tempdir");
    let w = dir.path();
    (case.setup)(w);
    let before = snapshot(w);
    let devices = [("/dev/null", true), ("/dev/full", true)]
        .map(|(p, _)| (p, std::fs::symlink_metadata(p).map(|m| m.file_type())));
    let args: Vec<String> = case.args.iter().map(|a| substitute(a, w)).collect();
    let bin = env!("CARGO_BIN_EXE_dagmap");
    let mut cmd = if case.limit_memory {
        let mut c = Command::new("sh");
        c.arg("-c")
            .arg("ulimit -v 2097152 && exec \"$0\" \"$@\"")
            .arg(bin);
        c
    } else {
        Command::new(bin)
    };
    cmd.args(&args)
        .env("RUST_LOG", "warn")
        .env_remove("DAGMAP_MODEL")
        .current_dir(w)
        .stderr(Stdio::piped());
    match case.stdout {
        Some(path) => {
            let f = std::fs::OpenOptions::new()
                .write(true)
                .open(path)
                .expect("open stdout target");
            cmd.stdout(f);
        }
        None => {
            cmd.stdout(Stdio::piped());
        }
    }
    let out = cmd.output().expect("run dagmap");
    let err = text(&out.stderr);
    let mut problems = Vec::new();
    match out.status.code() {
        Some(0) => problems.push("exited 0".to_string()),
        Some(101) => problems.push("panicked (exit 101)".to_string()),
        None => problems.push(format!("killed by a signal: {:?}", out.status)),
        Some(_) => {}
    }
    if err.contains("panicked") {
        problems.push("a panic message on stderr".into());
    }
    match err.lines().find(|l| l.starts_with("error:")) {
        None => problems.push("no `error:` line".into()),
        Some(line) => {
            let lower = line.to_lowercase();
            for word in case.expect {
                if !lower.contains(&word.to_lowercase()) {
                    problems.push(format!("the error line lacks {word:?}"));
                }
            }
            // The file is named, and named once.
            if let Some(file) = case.expect.first().filter(|f| f.contains('.')) {
                let n = line.matches(file).count();
                if n > 1 {
                    problems.push(format!("{file} is named {n} times"));
                }
            }
        }
    }
    let after = snapshot(w);
    if after != before {
        let changed: Vec<_> = before
            .keys()
            .chain(after.keys())
            .filter(|k| before.get(*k) != after.get(*k))
            .collect();
        problems.push(format!("the working folder changed: {changed:?}"));
    }
    for (path, kind) in devices {
        let now = std::fs::symlink_metadata(path).map(|m| m.file_type());
        if now.as_ref().ok() != kind.as_ref().ok() {
            problems.push(format!("{path} changed kind"));
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{}: {}\n  args: {args:?}\n  stderr: {err}",
            case.name,
            problems.join("; ")
        ))
    }
}

#[test]
fn every_corpus_case_fails_cleanly_and_leaves_everything_as_it_was() {
    let failures: Vec<String> = cases().iter().filter_map(|c| check(c).err()).collect();
    assert!(
        failures.is_empty(),
        "{} of {} corpus cases failed:\n{}",
        failures.len(),
        cases().len(),
        failures.join("\n")
    );
}

#[test]
fn the_control_cases_succeed_so_the_corpus_can_fail() {
    // The same commands on good inputs must work: otherwise every case above "passes" for the
    // wrong reason.
    let dir = tempfile::tempdir().expect("tempdir");
    let w = dir.path();
    for args in [
        vec!["convert", "{c}/line.geojson", "-o", "{w}/o.geojson"],
        vec!["rasterize", "{c}/good.las", "-o", "{w}/r.png"],
        vec![
            "score",
            "--pred",
            "{c}/line.geojson",
            "--gt",
            "{c}/line.geojson",
            "--json",
            "{w}/s.json",
        ],
        vec!["convert", "{c}/line.geojson", "-o", "-", "--to", "geojson"],
    ] {
        let args: Vec<String> = args.iter().map(|a| substitute(a, w)).collect();
        let out = Command::new(env!("CARGO_BIN_EXE_dagmap"))
            .args(&args)
            .output()
            .expect("run dagmap");
        assert!(out.status.success(), "{args:?}: {}", text(&out.stderr));
    }
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(w.join("s.json")).expect("read")).expect("json");
    assert!(s.is_object());
}
