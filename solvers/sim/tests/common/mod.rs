#![allow(dead_code)]
//! Shared helpers for the validation tests.

/// Mixed error significant correct digits (Bari test set):
/// `-log10 max_i |y_i - ref_i| / (atol/rtol + |ref_i|)`.
pub fn mescd(y: &[f64], reference: &[f64], atol: f64, rtol: f64) -> f64 {
    let m = y
        .iter()
        .zip(reference)
        .map(|(a, r)| (a - r).abs() / (atol / rtol + r.abs()))
        .fold(0.0, f64::max);
    -m.log10()
}
