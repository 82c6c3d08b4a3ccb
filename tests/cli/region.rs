//! `dagmap tile`, `plan`, `map-crop`, `map-region`, `merge`: a survey of tiles mapped crop by
//! crop and joined, rerun after an interruption, and what they refuse.

use crate::common::{dagmap, small_dataset_with, text};
use crate::support::tiny_model;
use std::path::Path;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn a_tiled_survey_is_planned_mapped_crop_by_crop_and_merged() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (_, model) = tiny_model(dir.path());
    let data = small_dataset_with(dir.path(), "clouds-ds", 5, &["--clouds"]);
    let laz = data.join("clouds/area0000.laz");
    let traj = data.join("clouds/area0000_trajectory.csv");
    let tiles = dir.path().join("tiles");
    let o = dagmap(&[
        "tile",
        s(&laz),
        "--size",
        "60",
        "--out",
        s(&tiles),
        "--crs",
        "EPSG:32632",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let n_tiles = std::fs::read_dir(&tiles).unwrap().count();
    assert!(n_tiles >= 3, "{n_tiles} tiles");
    // Tiling twice into the same folder would mix two cuts: refused.
    let o = dagmap(&["tile", s(&laz), "--size", "60", "--out", s(&tiles)]);
    assert!(!o.status.success() && text(&o.stderr).contains("already holds"));

    let region = dir.path().join("region");
    let pattern = format!("{}/*.laz", tiles.display());
    let plan = |extra: &[&str]| {
        let mut a = vec!["plan", "--clouds", &pattern, "--trajectory", s(&traj)];
        a.extend_from_slice(&[
            "--out",
            s(&region),
            "--crop-length",
            "80",
            "--crop-width",
            "40",
        ]);
        a.extend_from_slice(extra);
        dagmap(&a)
    };
    let o = plan(&[]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let said = text(&o.stdout);
    assert!(
        said.contains(&format!("{n_tiles} tiles")) && said.contains("UTM zone 32N"),
        "{said}"
    );
    let plan_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(region.join("plan.json")).unwrap()).unwrap();
    let crops = plan_json["crops"].as_array().unwrap().len();
    assert!(crops >= 3, "{crops} crops");
    // deploy/slurm/submit.sh sizes its job array by the plan's `"index":` lines.
    let plan_text = std::fs::read_to_string(region.join("plan.json")).unwrap();
    assert_eq!(plan_text.matches("\"index\":").count(), crops);
    // Every crop names only tiles it meets, not all of them.
    assert!(
        plan_json["crops"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c["tiles"].as_array().unwrap().len() < n_tiles)
    );
    // A second plan over the first is refused without --force.
    let o = plan(&[]);
    assert!(!o.status.success() && text(&o.stderr).contains("--force"));

    // Merging before the crops are mapped says which are missing.
    let merged = dir.path().join("merged.geojson");
    let o = dagmap(&["merge", s(&region), "-o", s(&merged)]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains(&format!("{crops} of {crops} crops are not mapped")));
    assert!(!merged.exists());

    // One crop by index, then one from a scheduler's variable; an index past the plan fails.
    let o = dagmap(&["map-crop", s(&region), "--index", "0", "--model", s(&model)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let first = std::fs::read(region.join("crops/00000.geojson")).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_dagmap"))
        .args(["map-crop", s(&region), "--model", s(&model)])
        .env("SLURM_ARRAY_TASK_ID", "1")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(region.join("crops/00001.json").exists());
    let o = dagmap(&[
        "map-crop",
        s(&region),
        "--index",
        "999",
        "--model",
        s(&model),
    ]);
    assert!(!o.status.success() && text(&o.stderr).contains("crop 999"));
    // Done is done: a second run skips it and leaves the file alone.
    let o = dagmap(&["map-crop", s(&region), "--index", "0", "--model", s(&model)]);
    assert!(
        text(&o.stdout).contains("done already"),
        "{}",
        text(&o.stdout)
    );

    // The rest in parallel workers: the two done are skipped.
    let o = dagmap(&[
        "map-region",
        s(&region),
        "--jobs",
        "2",
        "--model",
        s(&model),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let said = text(&o.stdout);
    assert!(
        said.contains(&format!(
            "{} crops mapped, 2 done already, 0 failed",
            crops - 2
        )),
        "{said}"
    );
    assert_eq!(
        std::fs::read(region.join("crops/00000.geojson")).unwrap(),
        first
    );

    // A run interrupted after some crops (their status written, the rest not): the rerun maps
    // only what was left, and the merge is the same.
    let lanelet2 = dir.path().join("merged.osm");
    let o = dagmap(&[
        "merge",
        s(&region),
        "-o",
        s(&merged),
        "--lanelet2",
        s(&lanelet2),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("(WGS84)"), "{}", text(&o.stdout));
    let before = std::fs::read(&merged).unwrap();
    let fc: serde_json::Value = serde_json::from_slice(&before).unwrap();
    assert_eq!(fc["dagmap"]["frame"], "wgs84");
    let last = crops - 1;
    std::fs::remove_file(region.join(format!("crops/{last:05}.json"))).unwrap();
    std::fs::remove_file(region.join(format!("crops/{last:05}.geojson"))).unwrap();
    let o = dagmap(&["map-region", s(&region), "--model", s(&model)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains(&format!("1 crops mapped, {} done already", crops - 1)),
        "{}",
        text(&o.stdout)
    );
    let o = dagmap(&["merge", s(&region), "-o", s(&merged)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_eq!(std::fs::read(&merged).unwrap(), before);

    // Scored against the ground truth (the dataset's crop, back in the world frame): the
    // evaluation names both F1s and the seams (the tiny model's numbers mean nothing).
    let manifest = dagmap::synth_lib::Manifest::read(&data).unwrap();
    let c = &manifest.crops[0];
    let text_gt = std::fs::read_to_string(data.join(&c.ground_truth)).unwrap();
    let gt: dagmap::graph::LaneGraph = serde_json::from_str(&text_gt).unwrap();
    let gt_path = dir.path().join("gt.geojson");
    gt.world_from_grid_pixels(&c.grid)
        .unwrap()
        .write_geojson(&gt_path)
        .unwrap();
    let eval = dir.path().join("eval.json");
    let o = dagmap(&[
        "merge",
        s(&region),
        "-o",
        s(&merged),
        "--gt",
        s(&gt_path),
        "--json",
        s(&eval),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let said = text(&o.stdout);
    assert!(
        said.contains("crop by crop") && said.contains("seams (merged)"),
        "{said}"
    );
    let e: serde_json::Value = serde_json::from_slice(&std::fs::read(&eval).unwrap()).unwrap();
    assert_eq!(e["seams"].as_u64(), Some(crops as u64 - 1), "{e}");
    assert!(e["merged"]["thresholds"].is_array() && e["crop_by_crop"]["thresholds"].is_array());
    let merged_seams = &e["seams_merged"];
    assert!(merged_seams["one_boundary"].as_u64() <= merged_seams["covered"].as_u64());
    // --json without --gt is refused before any work.
    let o = dagmap(&["merge", s(&region), "-o", s(&merged), "--json", s(&eval)]);
    assert!(!o.status.success() && text(&o.stderr).contains("--gt"));
}

#[test]
fn plan_refuses_what_it_cannot_plan() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("region");
    let traj = dir.path().join("t.csv");
    std::fs::write(
        &traj,
        "t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n1,100,0,0,1,0,0,0\n",
    )
    .unwrap();
    let nothing = format!("{}/*.laz", dir.path().display());
    let o = dagmap(&[
        "plan",
        "--clouds",
        &nothing,
        "--trajectory",
        s(&traj),
        "--out",
        s(&out),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("no such file"),
        "{}",
        text(&o.stderr)
    );
    let o = dagmap(&["map-crop", s(&out), "--index", "0"]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("no region plan"),
        "{}",
        text(&o.stderr)
    );
    // No index anywhere.
    std::fs::create_dir_all(&out).unwrap();
    let o = dagmap(&["merge", s(&out), "-o", s(&dir.path().join("m.geojson"))]);
    assert!(!o.status.success() && text(&o.stderr).contains("no region plan"));
}
