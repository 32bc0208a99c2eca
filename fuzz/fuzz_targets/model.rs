#![no_main]
//! Fuzz target `model`: see `kirchhoff::fuzz::model_toml`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kirchhoff::fuzz::model_toml(data));
