#![no_main]
//! Fuzz target `saved`: see `kirchhoff::fuzz::saved_model`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kirchhoff::fuzz::saved_model(data));
