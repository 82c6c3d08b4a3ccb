//! `dagmap train`: checkpoints, exact resume, devices.

use crate::common::{dagmap, small_dataset, text};
use crate::support::TINY_NET;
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
