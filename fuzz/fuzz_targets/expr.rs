#![no_main]
//! Fuzz target `expr`: see `kirchhoff::fuzz::expression`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kirchhoff::fuzz::expression(data));
