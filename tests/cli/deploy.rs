//! The deployment files (`deploy/`, `Dockerfile`): the Kubernetes Jobs parse and say what
//! `dagmap` expects (checked without kubectl: the YAML is parsed and its fields read), the
//! Slurm scripts are valid bash that run the commands they name. `deploy/slurm/ci-test.sh`,
//! run by `.ci/run`, runs the Slurm ones on a real one-node cluster.

use std::path::{Path, PathBuf};
use yaml_rust2::{Yaml, YamlLoader};

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn one_doc(rel: &str) -> Yaml {
    let text = std::fs::read_to_string(repo(rel)).unwrap();
    let mut docs = YamlLoader::load_from_str(&text).unwrap_or_else(|e| panic!("{rel}: {e}"));
    assert_eq!(docs.len(), 1, "{rel}: one document");
    docs.remove(0)
}

/// A pod spec's single container, after checking every mount names a declared volume.
fn container(job: &Yaml, rel: &str) -> Yaml {
    assert_eq!(job["apiVersion"].as_str(), Some("batch/v1"), "{rel}");
    assert_eq!(job["kind"].as_str(), Some("Job"), "{rel}");
    let pod = &job["spec"]["template"]["spec"];
    assert_eq!(pod["restartPolicy"].as_str(), Some("Never"), "{rel}");
    let volumes: Vec<&str> = pod["volumes"]
        .as_vec()
        .unwrap()
        .iter()
        .map(|v| v["name"].as_str().unwrap())
        .collect();
    let containers = pod["containers"].as_vec().unwrap();
    assert_eq!(containers.len(), 1, "{rel}");
    for m in containers[0]["volumeMounts"].as_vec().unwrap() {
        let name = m["name"].as_str().unwrap();
        assert!(volumes.contains(&name), "{rel}: mount {name} has no volume");
    }
    containers[0].clone()
}

fn command(c: &Yaml) -> Vec<String> {
    c["command"]
        .as_vec()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect()
}

#[test]
fn the_kubernetes_jobs_are_an_indexed_map_crop_job_and_a_merge() {
    let rel = "deploy/k8s/map-region.yaml";
    let job = one_doc(rel);
    assert_eq!(job["spec"]["completionMode"].as_str(), Some("Indexed"));
    assert!(job["spec"]["completions"].as_i64().unwrap() >= 1);
    assert!(job["spec"]["parallelism"].as_i64().unwrap() >= 1);
    let c = container(&job, rel);
    // No --index: dagmap reads the pod's JOB_COMPLETION_INDEX.
    assert_eq!(command(&c), ["dagmap", "map-crop", "/region"]);
    assert!(dagmap::region::INDEX_VARIABLES.contains(&"JOB_COMPLETION_INDEX"));
    let rel = "deploy/k8s/merge.yaml";
    let c = container(&one_doc(rel), rel);
    assert_eq!(&command(&c)[..3], ["dagmap", "merge", "/region"]);
}

#[test]
fn the_dockerfile_builds_the_binary_and_carries_the_model() {
    let text = std::fs::read_to_string(repo("Dockerfile")).unwrap();
    assert!(text.contains("cargo install --path crates/dagmap --locked"));
    assert!(text.contains("COPY models "));
    assert!(repo("crates/dagmap/Cargo.toml").is_file());
    assert!(repo("models/cpu-roi-events-ens/weights.safetensors").is_file());
    let env_model = text
        .lines()
        .find_map(|l| l.strip_prefix("ENV DAGMAP_MODEL=/opt/dagmap/"))
        .expect("ENV DAGMAP_MODEL");
    assert!(repo(env_model).join("config.toml").is_file(), "{env_model}");
}

#[test]
fn the_slurm_scripts_are_valid_bash_running_map_crop_and_merge() {
    for (rel, runs) in [
        ("deploy/slurm/map-region.sbatch", "map-crop"),
        ("deploy/slurm/merge.sbatch", "merge"),
        ("deploy/slurm/submit.sh", "sbatch"),
        ("deploy/slurm/ci-test.sh", "submit.sh"),
    ] {
        let o = std::process::Command::new("bash")
            .arg("-n")
            .arg(repo(rel))
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{rel}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(
            std::fs::read_to_string(repo(rel)).unwrap().contains(runs),
            "{rel}"
        );
    }
    let conf = std::fs::read_to_string(repo("deploy/slurm/slurm.conf.in")).unwrap();
    for key in [
        "SlurmctldHost=@HOST@",
        "NodeName=@HOST@ CPUs=@CPUS@",
        "PartitionName=",
    ] {
        assert!(conf.contains(key), "slurm.conf.in: {key}");
    }
}
