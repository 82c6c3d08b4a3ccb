//! Fuzz the model config reader (`config.toml`): any text, a validated config or a typed
//! error, no panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = dagmap_nn::Config::parse(text, "fuzz/config.toml");
    }
});
