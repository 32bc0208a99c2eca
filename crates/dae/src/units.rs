//! SI dimensions. Parsing unit text belongs to the front end; the DAE only
//! carries the resulting dimension (values are always SI).

use serde::{Deserialize, Serialize};
use std::fmt;

/// Exponents of the seven SI base units, in the order
/// m, kg, s, A, K, mol, cd.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Dimension(pub [i8; 7]);

const BASE: [&str; 7] = ["m", "kg", "s", "A", "K", "mol", "cd"];

impl Dimension {
    pub const NONE: Dimension = Dimension([0; 7]);
    pub const LENGTH: Dimension = Dimension([1, 0, 0, 0, 0, 0, 0]);
    pub const MASS: Dimension = Dimension([0, 1, 0, 0, 0, 0, 0]);
    pub const TIME: Dimension = Dimension([0, 0, 1, 0, 0, 0, 0]);
    pub const CURRENT: Dimension = Dimension([0, 0, 0, 1, 0, 0, 0]);
    pub const TEMPERATURE: Dimension = Dimension([0, 0, 0, 0, 1, 0, 0]);
    pub const AMOUNT: Dimension = Dimension([0, 0, 0, 0, 0, 1, 0]);
    pub const LUMINOUS: Dimension = Dimension([0, 0, 0, 0, 0, 0, 1]);

    pub fn is_none(&self) -> bool {
        *self == Dimension::NONE
    }

    /// The largest exponent magnitude of a base unit; arithmetic that would leave the range
    /// returns `None` (a unit such as `m^200` is a typing mistake, not a quantity), so that no
    /// dimension ever wraps or saturates into a wrong one.
    pub const MAX_EXPONENT: i32 = 127;

    fn from_exponents(e: [i32; 7]) -> Option<Dimension> {
        let mut r = [0i8; 7];
        for (x, &v) in r.iter_mut().zip(&e) {
            if !(-Self::MAX_EXPONENT..=Self::MAX_EXPONENT).contains(&v) {
                return None;
            }
            *x = v as i8;
        }
        Some(Dimension(r))
    }

    /// The product's dimension; `None` if an exponent leaves ±[`Self::MAX_EXPONENT`].
    pub fn checked_mul(self, o: Dimension) -> Option<Dimension> {
        Self::from_exponents(std::array::from_fn(|i| self.0[i] as i32 + o.0[i] as i32))
    }

    /// The quotient's dimension; `None` if an exponent leaves ±[`Self::MAX_EXPONENT`].
    pub fn checked_div(self, o: Dimension) -> Option<Dimension> {
        Self::from_exponents(std::array::from_fn(|i| self.0[i] as i32 - o.0[i] as i32))
    }

    /// `self^n`; `None` if an exponent leaves ±[`Self::MAX_EXPONENT`].
    pub fn checked_powi(self, n: i32) -> Option<Dimension> {
        Self::from_exponents(std::array::from_fn(|i| (self.0[i] as i32).saturating_mul(n)))
    }

    /// `self^(num/den)` when every exponent divides exactly (a square root of
    /// m² is m) and stays within ±[`Self::MAX_EXPONENT`]; `None` otherwise.
    pub fn pow_ratio(self, num: i32, den: i32) -> Option<Dimension> {
        let mut e = [0i32; 7];
        for (x, &v) in e.iter_mut().zip(&self.0) {
            let p = (v as i32).checked_mul(num)?;
            if p.checked_rem(den)? != 0 {
                return None;
            }
            *x = p / den;
        }
        Self::from_exponents(e)
    }
}

impl fmt::Display for Dimension {
    /// Prints as SI base units, for example `kg·m²·s⁻³` is written `kg*m^2/s^3`;
    /// dimensionless prints as `1`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_none() {
            return write!(f, "1");
        }
        // kg first reads more naturally for derived units (kg*m^2/s^3).
        let order = [1usize, 0, 2, 3, 4, 5, 6];
        let mut num = Vec::new();
        let mut den = Vec::new();
        for &i in &order {
            // Widened: the field is public and deserialized, so -128 can arrive here and
            // must print rather than overflow when negated.
            let e = self.0[i] as i16;
            let term = |e: i16| {
                if e == 1 {
                    BASE[i].to_string()
                } else {
                    format!("{}^{}", BASE[i], e)
                }
            };
            if e > 0 {
                num.push(term(e));
            } else if e < 0 {
                den.push(term(-e));
            }
        }
        let n = if num.is_empty() { "1".to_string() } else { num.join("*") };
        if den.is_empty() {
            write!(f, "{n}")
        } else {
            write!(f, "{n}/{}", den.join("/"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic_out_of_range_is_none() {
        let m = Dimension::LENGTH;
        assert_eq!(m.checked_powi(127), Some(Dimension([127, 0, 0, 0, 0, 0, 0])));
        assert_eq!(m.checked_powi(128), None);
        assert_eq!(m.checked_powi(-128), None);
        assert_eq!(m.checked_powi(i32::MIN), None);
        let big = m.checked_powi(-100).unwrap();
        assert_eq!(big.checked_mul(big), None);
        assert_eq!(big.checked_div(m.checked_powi(100).unwrap()), None);
        assert_eq!(big.checked_div(big), Some(Dimension::NONE));
        // No wrapping: m^256 was once taken for dimensionless.
        assert_eq!(m.pow_ratio(256, 1), None);
        assert_eq!(m.checked_powi(2).unwrap().pow_ratio(1, 2), Some(m));
        assert_eq!(m.pow_ratio(1, 2), None);
        assert_eq!(m.pow_ratio(1, 0), None);
    }

    #[test]
    fn every_exponent_prints() {
        assert_eq!(Dimension([-128, 0, 0, 0, 0, 0, 0]).to_string(), "1/m^128");
        assert_eq!(Dimension([0, 127, -2, 0, 0, 0, 0]).to_string(), "kg^127/s^2");
    }
}
