#![no_main]
//! Fuzz target `experiment`: see `kirchhoff::fuzz::experiment_toml`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kirchhoff::fuzz::experiment_toml(data));
