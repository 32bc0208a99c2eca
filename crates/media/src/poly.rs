//! Polynomials in x = (T − 273.15 K)/100 K, coefficients in increasing
//! powers.

/// Value and d/dT at temperature `t` (K).
#[inline]
pub fn eval_t(c: &[f64], t: f64) -> (f64, f64) {
    let x = (t - 273.15) / 100.0;
    let mut v = 0.0;
    let mut d = 0.0;
    for &a in c.iter().rev() {
        d = d * x + v;
        v = v * x + a;
    }
    (v, d / 100.0)
}
