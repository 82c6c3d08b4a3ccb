//! `dagmap eval` and `dagmap ablation`: the paper's Tables 1 and 2.

use crate::common::{dagmap, text};
use crate::support::{tiny_model, tiny_variant};

#[test]
fn eval_never_replaces_a_results_file_it_cannot_read() {
    // Fails before any model is loaded: the results file is checked when the section is
    // written, so this drives replace_section directly through the library.
    let dir = tempfile::tempdir().expect("tempdir");
    let results = dir.path().join("results.md");
    let bytes = b"# mine\n\xff\xfe not utf-8\n".to_vec();
    std::fs::write(&results, &bytes).unwrap();
    let e = dagmap::outputs::replace_section(&results, "x", "body").unwrap_err();
    assert!(format!("{e:#}").contains("not UTF-8"), "{e:#}");
    assert_eq!(std::fs::read(&results).unwrap(), bytes);
    // A readable file keeps everything outside the section.
    std::fs::write(&results, "# mine\n").unwrap();
    dagmap::outputs::replace_section(&results, "x", "body").unwrap();
    dagmap::outputs::replace_section(&results, "x", "new").unwrap();
    let t = std::fs::read_to_string(&results).unwrap();
    assert!(
        t.starts_with("# mine\n") && t.contains("new") && !t.contains("body"),
        "{t}"
    );
}

/// The paper's Table 2 and its separately trained DT baseline: a model without state and a
/// full-resolution DT network train, `ablation` gives each model a row without and with
/// recovery marked from its config, `eval --dt-model` adds the DT network's row, and each kind of
/// model is refused where the other belongs.
#[test]
fn ablation_and_dt_baseline_models_train_and_evaluate() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (data, model) = tiny_model(dir.path());
    let no_s = tiny_variant(dir.path(), &data, "no-s", "state = false");
    let dtnet = tiny_variant(dir.path(), &data, "dtnet", "kind = \"dt-baseline\"");
    let o = dagmap(&[
        "ablation",
        "--models",
        model.to_str().unwrap(),
        no_s.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let md = text(&o.stdout);
    for row in [
        "| ✓ | ✓ | - | ✓ |",
        "| ✓ | ✓ | ✓ | ✓ |",
        "| ✓ | ✓ | - | - |",
        "| ✓ | ✓ | ✓ | - |",
    ] {
        assert!(md.contains(row), "{row} missing: {md}");
    }
    let json = dir.path().join("eval.json");
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--dt-model",
        dtnet.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("DT baseline (separately trained"),
        "{}",
        text(&o.stdout)
    );
    let e: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // The DT network's row, and the same with our paint step.
    assert_eq!(e["reports"].as_array().unwrap().len(), 6);
    assert!(text(&o.stdout).contains("with our paint step"));
    // Cross-validation: a second model scored as split 1 (every crop here: `--part all`).
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--cv",
        no_s.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let md = text(&o.stdout);
    assert!(
        md.contains("Means over 2 splits") && md.contains("split 1: "),
        "{md}"
    );
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--cv",
        no_s.to_str().unwrap(),
        "--split",
        "1",
        "--data",
        data.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("--cv scores"),
        "{}",
        text(&o.stderr)
    );
    // With --cv, one DT network per split: its row is averaged too; a missing one is refused.
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--cv",
        no_s.to_str().unwrap(),
        "--dt-model",
        dtnet.to_str().unwrap(),
        dtnet.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("- DT baseline (separately trained, full resolution): split 0: "),
        "{}",
        text(&o.stdout)
    );
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--cv",
        no_s.to_str().unwrap(),
        "--dt-model",
        dtnet.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("one DT-baseline model per split"),
        "{}",
        text(&o.stderr)
    );
    // A DT network cannot map; a DAGMapper model is no DT network.
    let crop = data.join("crops/area0000_0.png");
    let never = dir.path().join("never.geojson");
    let o = dagmap(&[
        "map",
        "--model",
        dtnet.to_str().unwrap(),
        crop.to_str().unwrap(),
        "-o",
        never.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("DT-baseline model"),
        "{}",
        text(&o.stderr)
    );
    let o = dagmap(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--dt-model",
        model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("not a DT-baseline model"),
        "{}",
        text(&o.stderr)
    );
}

/// `dagmap ablation`'s rows of a full model are `dagmap eval`'s rows of ours to the digit: the
/// same decoding and the same steps after it (the evidence rule, the observed-road cut of
/// dense crops, the paint step). The bundled model draws lines on a small synthetic crop; with
/// a minimum piece longer than any line the observed-road cut drops all of them, in both.
#[test]
fn ablation_rows_of_a_full_model_are_evals_rows_of_ours() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = crate::common::small_dataset(dir.path(), 4);
    let model =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/cpu-roi-events-real");
    let cut = dir.path().join("cut.json");
    std::fs::write(&cut, r#"{"observed_road": {"min_piece_m": 1000000.0}}"#).unwrap();
    let run = |cmd: &str, config: Option<&std::path::Path>| -> serde_json::Value {
        let out = dir.path().join(format!("{cmd}-{}.json", config.is_some()));
        let flag = if cmd == "eval" { "--model" } else { "--models" };
        let mut args = vec![
            cmd,
            flag,
            model.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--part",
            "all",
            "--json",
            out.to_str().unwrap(),
        ];
        if let Some(c) = config {
            args.extend(["--config", c.to_str().unwrap()]);
        }
        let o = dagmap(&args);
        assert!(o.status.success(), "{cmd}: {}", text(&o.stderr));
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
    };
    let (e, a) = (run("eval", None), run("ablation", None));
    assert!(
        e["reports"][3][1]["pred_length_m"].as_f64().unwrap() > 50.0,
        "{e}"
    );
    for (row, method) in [(0, 2), (1, 3)] {
        assert_eq!(
            a[row]["report"], e["reports"][method][1],
            "ablation row {row} against eval's {}",
            e["reports"][method][0]
        );
    }
    let (e, a) = (run("eval", Some(&cut)), run("ablation", Some(&cut)));
    assert_eq!(e["reports"][3][1]["pred_length_m"].as_f64(), Some(0.0));
    assert_eq!(a[1]["report"], e["reports"][3][1]);
}
