#![no_main]
//! Fuzz target `csv`: see `kirchhoff::fuzz::csv_table`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kirchhoff::fuzz::csv_table(data));
