//! `dagmap train`: checkpoints, exact resume, devices.

use crate::common::{dagmap, small_dataset, text};
use crate::support::{TINY_NET, tiny_model};
use std::path::Path;

#[test]
fn train_checkpoints_and_resumes_exactly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = small_dataset(dir.path(), 2);
    let net = dir.path().join("tiny.toml");
    std::fs::write(&net, TINY_NET).expect("write");
    let train = |out: &Path, extra: &[&str]| {
        let mut a = vec![
            "train",
            "--config",
            net.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        dagmap(&a)
    };
    // Straight through: 6 steps, then calibrated on the training crops (a model this young
    // may trace nothing near the ground truth: then it says so and keeps the defaults).
    let a = dir.path().join("a");
    let o = train(&a, &[]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    if a.join("checkpoint/map.json").exists() {
        assert!(
            text(&o.stdout).contains("ridge weight"),
            "{}",
            text(&o.stdout)
        );
    } else {
        assert!(
            text(&o.stderr).contains("not calibrated"),
            "{}",
            text(&o.stderr)
        );
    }
    // 3 steps, then resumed to 6.
    let b = dir.path().join("b");
    assert!(
        train(&b, &["--steps", "3", "--no-calibrate"])
            .status
            .success()
    );
    assert!(!b.join("checkpoint/map.json").exists());
    let o = train(&b, &[]);
    assert!(
        !o.status.success(),
        "a second run without --resume must refuse the checkpoint"
    );
    assert!(text(&o.stderr).contains("--resume"), "{}", text(&o.stderr));
    let o = train(&b, &["--resume"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("resuming at step 3"),
        "{}",
        text(&o.stdout)
    );
    let losses = |d: &Path| -> Vec<String> {
        std::fs::read_to_string(d.join("losses.csv"))
            .unwrap()
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string()) // without the seconds column
            .collect()
    };
    let (la, lb) = (losses(&a), losses(&b));
    assert_eq!(la.len(), 7);
    assert_eq!(la, lb, "a resumed run must continue exactly");
    for f in [
        "weights.safetensors",
        "optimizer.safetensors",
        "config.toml",
        "state.json",
    ] {
        assert!(a.join("checkpoint").join(f).exists(), "{f}");
    }
    assert!(a.join("losses.png").exists());
    // A checkpoint for another network is refused, naming it.
    let other = dir.path().join("other.toml");
    std::fs::write(&other, TINY_NET.replace("width = 4", "width = 8")).expect("write");
    let o = dagmap(&[
        "train",
        "--config",
        other.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        b.to_str().unwrap(),
        "--resume",
    ]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("checkpoint") && e.contains("another network configuration"),
        "{e}"
    );
}

/// `[train] keep_every_steps`: a copy of the weights every N steps, beside the checkpoint that
/// each save replaces; copies of different steps differ, and each is a whole checkpoint.
#[test]
fn train_keeps_a_snapshot_every_n_steps() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = small_dataset(dir.path(), 2);
    let net = dir.path().join("tiny.toml");
    std::fs::write(&net, format!("{TINY_NET}keep_every_steps = 2\n")).expect("write");
    let out = dir.path().join("run");
    let o = dagmap(&[
        "train",
        "--config",
        net.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--steps",
        "5",
        "--no-calibrate",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let mut kept: Vec<String> = std::fs::read_dir(out.join("snapshots"))
        .expect("snapshots/")
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    kept.sort();
    assert_eq!(kept, ["step-000002", "step-000004"]);
    let weights = |d: &Path| std::fs::read(d.join("weights.safetensors")).expect("weights");
    let snap = |name: &str| out.join("snapshots").join(name);
    assert_ne!(weights(&snap("step-000002")), weights(&snap("step-000004")));
    // A snapshot is a whole checkpoint: it names its own step and loads as a model.
    let state = std::fs::read_to_string(snap("step-000004").join("state.json")).expect("state");
    let state: serde_json::Value = serde_json::from_str(&state).expect("state.json");
    assert_eq!(state["step"], 4, "{state}");
    let o = dagmap(&[
        "eval",
        "--model",
        snap("step-000004").to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--part",
        "all",
        "--limit",
        "1",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
}

/// `--device`: a CPU build refuses `cuda` with a one-line error saying how to get it, and an
/// unknown name with the accepted ones; neither starts a run.
#[test]
fn train_and_map_refuse_devices_they_cannot_open() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = small_dataset(dir.path(), 2);
    let net = dir.path().join("tiny.toml");
    std::fs::write(&net, TINY_NET).expect("write");
    let out = dir.path().join("run");
    let cuda_built = cfg!(feature = "cuda");
    for (device, expect) in [
        ("tpu", "expected cpu, cuda or cuda:N"),
        ("cuda:0", "without CUDA"),
    ] {
        if cuda_built && device.starts_with("cuda") {
            continue;
        }
        let o = dagmap(&[
            "train",
            "--config",
            net.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--device",
            device,
        ]);
        assert!(!o.status.success());
        let e = text(&o.stderr);
        assert!(
            e.contains(expect) && e.lines().count() == 1,
            "{device}: {e}"
        );
        assert!(!out.exists(), "{device}: a run directory was made");
        let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/cpu-s0");
        let o = dagmap(&[
            "map",
            "--model",
            models.to_str().unwrap(),
            "missing.png",
            "-o",
            dir.path().join("m.geojson").to_str().unwrap(),
            "--device",
            device,
        ]);
        assert!(!o.status.success());
        assert!(text(&o.stderr).contains(expect), "{}", text(&o.stderr));
    }
}

#[test]
fn the_event_header_trains_alone_on_a_frozen_model() {
    use dagmap::nn::candle_core::{Device, safetensors};
    let dir = tempfile::tempdir().expect("tempdir");
    let (data, base) = tiny_model(dir.path());
    let cfg = dir.path().join("events.toml");
    std::fs::write(
        &cfg,
        TINY_NET
            .replace("[net]\n", "[net]\nevents = true\n")
            .replace("[train]\n", "[train]\nevents_only = true\n"),
    )
    .unwrap();
    let run = dir.path().join("events");
    let train = |init: Option<&Path>| {
        let mut a = vec![
            "train".to_string(),
            "--config".into(),
            cfg.display().to_string(),
            "--data".into(),
            data.display().to_string(),
            "--out".into(),
            run.display().to_string(),
            "--steps".into(),
            "3".into(),
            "--no-calibrate".into(),
        ];
        if let Some(i) = init {
            a.extend(["--init".into(), i.display().to_string()]);
        }
        dagmap(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    // Without a model to start from there is nothing to freeze.
    let o = train(None);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("--init"), "{}", text(&o.stderr));
    let o = train(Some(&base));
    assert!(o.status.success(), "{}", text(&o.stderr));
    // Every weight of the base model is unchanged; the event header's are new and trained.
    let load = |d: &Path| safetensors::load(d.join("weights.safetensors"), &Device::Cpu).unwrap();
    let (before, after) = (load(&base), load(&run.join("checkpoint")));
    assert_eq!(
        after.len() - before.len(),
        after.keys().filter(|k| k.starts_with("event.")).count()
    );
    for (name, t) in &before {
        let diff = (t - &after[name])
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap();
        assert_eq!(diff.to_scalar::<f32>().unwrap(), 0.0, "{name} moved");
    }
    let csv = std::fs::read_to_string(run.join("losses.csv")).unwrap();
    assert!(
        csv.starts_with("step,total,chamfer,direction,state,dt,roi,rollout_steps,event,seconds")
    );
    let last: Vec<f64> = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(last[8] > 0.0 && last[1] == last[8], "{last:?}");

    // The events overlay: drawn for this model, refused (before any work) for one without.
    let crop = data.join("crops/area0000_0.png");
    let png = dir.path().join("events.png");
    let map = |model: &Path| {
        dagmap(&[
            "map",
            "--model",
            model.to_str().unwrap(),
            crop.to_str().unwrap(),
            "-o",
            dir.path().join("out.geojson").to_str().unwrap(),
            "--events-overlay",
            png.to_str().unwrap(),
        ])
    };
    let o = map(&base);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("no event header"),
        "{}",
        text(&o.stderr)
    );
    assert!(!png.exists());
    let o = map(&run.join("checkpoint"));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let img = image::open(&png).expect("events overlay written");
    let input = image::open(&crop).unwrap();
    assert_eq!((img.width(), img.height()), (input.width(), input.height()));

    // eval ranks the decoded steps by the event header too, and `--predictions` lists the
    // event map's peaks beside each crop's GeoJSON (none of that for a model without it).
    let eval = |model: &Path, out: &Path| {
        let o = dagmap(&[
            "eval",
            "--model",
            model.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--part",
            "all",
            "--limit",
            "1",
            "--predictions",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        text(&o.stdout)
    };
    let line = "Event header, its larger map value in each step's RoI (Ours)";
    let (with, without) = (dir.path().join("pred-events"), dir.path().join("pred-base"));
    let said = eval(&run.join("checkpoint"), &with);
    assert!(
        said.contains("State header (Ours)") && said.contains(line),
        "{said}"
    );
    let peaks: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(with.join("area0000_0_event_peaks.json")).unwrap(),
    )
    .unwrap();
    for p in peaks.as_array().expect("a list of peaks") {
        assert!(p["kind"] == "fork" || p["kind"] == "merge", "{p}");
        assert!(
            (0.0..=1.0).contains(&p["probability"].as_f64().unwrap()),
            "{p}"
        );
    }
    let said = eval(&base, &without);
    assert!(
        said.contains("State header (Ours)") && !said.contains(line),
        "{said}"
    );
    assert!(!without.join("area0000_0_event_peaks.json").exists());

    state_header_reads_the_event_maps(dir.path(), &data, &cfg, &run.join("checkpoint"));
}

/// The third stage on the event model `events` (trained with `events_cfg`): `[net]
/// state_events` widens the state header's input by the two event maps, starting at zero, and
/// `[train] state_only` trains `state.*` alone.
fn state_header_reads_the_event_maps(dir: &Path, data: &Path, events_cfg: &Path, events: &Path) {
    use dagmap::nn::candle_core::{Device, IndexOp, Tensor, safetensors};
    let base = std::fs::read_to_string(events_cfg).unwrap();
    let stage = |name: &str, lr: &str| {
        let cfg = dir.join(format!("{name}.toml"));
        std::fs::write(
            &cfg,
            base.replace("[net]\n", "[net]\nstate_events = true\n")
                .replace(
                    "events_only = true\n",
                    &format!("state_only = true\nlr = {lr}\n"),
                ),
        )
        .unwrap();
        let out = dir.join(name);
        let o = dagmap(&[
            "train",
            "--config",
            cfg.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--init",
            events.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--steps",
            "3",
            "--no-calibrate",
        ]);
        assert!(o.status.success(), "{name}: {}", text(&o.stderr));
        out.join("checkpoint")
    };
    let load = |d: &Path| safetensors::load(d.join("weights.safetensors"), &Device::Cpu).unwrap();
    let zero = |t: Tensor| {
        t.abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
            == 0.0
    };
    let before = load(events);
    let (still, trained) = (
        load(&stage("state-lr0", "0.0")),
        load(&stage("state", "1e-2")),
    );
    // Without a model to start from there is nothing to freeze.
    let o = dagmap(&[
        "train",
        "--config",
        dir.join("state.toml").to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        dir.join("state-alone").to_str().unwrap(),
        "--steps",
        "1",
    ]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("--init"), "{}", text(&o.stderr));
    // Only state.* may move, and only when trained.
    for (name, t) in &before {
        for (after, moves) in [(&still, false), (&trained, name.starts_with("state."))] {
            if !moves && name != "state.rnn.wx.weight" {
                assert!(zero((t - &after[name]).unwrap()), "{name} moved");
            }
        }
    }
    assert_eq!((still.len(), trained.len()), (before.len(), before.len()));
    // Two input channels more: the event model's first, then zeros.
    let (old, new) = (
        &before["state.rnn.wx.weight"],
        &still["state.rnn.wx.weight"],
    );
    let c = old.dim(1).unwrap();
    assert_eq!(new.dim(1).unwrap(), c + 2);
    assert!(zero((new.i((.., ..c)).unwrap() - old).unwrap()));
    assert!(zero(new.i((.., c..)).unwrap()));
    // Trained, the state header moves.
    assert!(!zero(
        (&before["state.out.weight"] - &trained["state.out.weight"]).unwrap()
    ));
}
