//! The `--device` flag: where `dagmap train` and `dagmap map` run the network.

use anyhow::{Result, bail};
use dagmap_nn::candle_core::Device;

/// Open the device named by `spec`: `cpu`, `cuda` (GPU 0) or `cuda:N`. A CUDA device needs a
/// binary built with `--features cuda`; without it the error says so.
pub fn open(spec: &str) -> Result<Device> {
    let ordinal = match spec {
        "cpu" => return Ok(Device::Cpu),
        "cuda" => 0,
        s => match s.strip_prefix("cuda:").map(str::parse::<usize>) {
            Some(Ok(n)) => n,
            _ => bail!("--device {spec}: expected cpu, cuda or cuda:N"),
        },
    };
    if !cfg!(feature = "cuda") {
        bail!(
            "--device {spec}: this dagmap was built without CUDA (rebuild with `cargo build \
             --release --features cuda`, which needs a CUDA toolkit)"
        );
    }
    // candle appends a backtrace to the message when RUST_BACKTRACE is set: keep the first line.
    Device::new_cuda(ordinal).map_err(|e| {
        let e = e.to_string();
        anyhow::anyhow!("--device {spec}: {}", e.lines().next().unwrap_or_default())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_cpu_and_refuses_the_rest_by_name() {
        assert!(open("cpu").unwrap().is_cpu());
        for bad in ["gpu", "cuda:", "cuda:x", "CPU", ""] {
            let e = open(bad).unwrap_err().to_string();
            assert!(e.contains("expected cpu, cuda or cuda:N"), "{bad}: {e}");
        }
        if !cfg!(feature = "cuda") {
            for spec in ["cuda", "cuda:1"] {
                let e = open(spec).unwrap_err().to_string();
                assert!(e.contains("built without CUDA"), "{spec}: {e}");
            }
        }
    }
}
