#![no_main]
//! Fuzz target `saved_binary`: see `kirchhoff::fuzz::saved_binary_body`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kirchhoff::fuzz::saved_binary_body(data));
