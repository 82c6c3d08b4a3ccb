//! `dagmap calibrate`: a model's inference settings fitted into its folder.

use crate::common::{dagmap, small_dataset, text};
use std::path::Path;
use std::process::Output;

/// `dagmap calibrate --model MODEL --data DATA --part all --write` and `extra` flags.
fn calibrate(model: &Path, data: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "calibrate",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
        "--write",
    ];
    args.extend_from_slice(extra);
    dagmap(&args)
}

#[test]
fn calibrate_fits_the_ridge_weight_into_the_model_folder_and_map_reads_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = small_dataset(dir.path(), 5);
    // The bundled model's weights in a folder of our own, without its map.json.
    let bundled = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/cpu-s0");
    let model = dir.path().join("model");
    std::fs::create_dir_all(&model).unwrap();
    for f in ["weights.safetensors", "config.toml", "state.json"] {
        std::fs::copy(bundled.join(f), model.join(f)).unwrap();
    }
    let o = calibrate(&model, &data, &[]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let said = text(&o.stdout);
    assert!(said.contains("ridge weight"), "{said}");
    let stored: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("map.json")).unwrap()).unwrap();
    let w = stored["ridge"]["weight"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&w), "{stored}");
    let cal = &stored["calibration"];
    assert!(cal["vertices"].as_u64().unwrap() > 100, "{stored}");
    // The fitted weight does at least as well as staying or moving all the way, by the
    // measure it maximises (the mean share within 2 and 3 px).
    let score = |k: usize| {
        let s = &cal["share_within_2_3_px"][k];
        s[0].as_f64().unwrap() + s[1].as_f64().unwrap()
    };
    assert!(score(1) >= score(0) && score(1) >= score(2), "{stored}");
    // A second fit over a map.json with other settings keeps them and replaces the ridge.
    std::fs::write(
        model.join("map.json"),
        r#"{"ridge": {"weight": 0.123}, "events": {"min_probability": 0.3, "suppress_m": 6.0}}"#,
    )
    .unwrap();
    let o = calibrate(&model, &data, &["--limit", "1"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("map.json")).unwrap()).unwrap();
    assert_eq!(again["events"]["min_probability"], 0.3, "{again}");
    assert_eq!(again["calibration"]["crops"], 1, "{again}");
    assert!(again["ridge"]["weight"] != 0.123, "{again}");
    assert!(again["ridge"]["search_m"].is_number(), "{again}");
    std::fs::write(
        model.join("map.json"),
        serde_json::to_string(&stored).unwrap(),
    )
    .unwrap();

    // `map` reads the model's map.json, and what it writes `score` reads back (merges end on
    // their target).
    let crop = data.join("crops/area0000_0.png");
    let out = dir.path().join("out.geojson");
    let map_with = |extra: &[&str]| {
        let mut a = vec![
            "map",
            "--model",
            model.to_str().unwrap(),
            crop.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        dagmap(&a)
    };
    let o = map_with(&[]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let o = dagmap(&[
        "score",
        "--pred",
        out.to_str().unwrap(),
        "--gt",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    std::fs::remove_file(&out).unwrap();
    // A broken map.json is refused by name, and `--config` replaces it.
    std::fs::write(model.join("map.json"), "{ not json").unwrap();
    let o = map_with(&[]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("map.json"), "{}", text(&o.stderr));
    assert!(!out.exists());
    let defaults = dir.path().join("defaults.json");
    std::fs::write(&defaults, "{}").unwrap();
    let o = map_with(&["--config", defaults.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(out.exists());
}
