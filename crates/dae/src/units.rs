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

    pub fn mul(self, o: Dimension) -> Dimension {
        let mut r = [0i8; 7];
        for (i, x) in r.iter_mut().enumerate() {
            *x = self.0[i].saturating_add(o.0[i]);
        }
        Dimension(r)
    }

    pub fn div(self, o: Dimension) -> Dimension {
        self.mul(o.powi(-1))
    }

    pub fn powi(self, n: i32) -> Dimension {
        let mut r = [0i8; 7];
        for (i, x) in r.iter_mut().enumerate() {
            *x = (self.0[i] as i32 * n).clamp(-127, 127) as i8;
        }
        Dimension(r)
    }

    /// `self^(num/den)` when every exponent divides exactly (a square root of
    /// m² is m); `None` otherwise.
    pub fn pow_ratio(self, num: i32, den: i32) -> Option<Dimension> {
        let mut r = [0i8; 7];
        for (i, x) in r.iter_mut().enumerate() {
            let e = self.0[i] as i32 * num;
            if e % den != 0 {
                return None;
            }
            *x = (e / den) as i8;
        }
        Some(Dimension(r))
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
            let e = self.0[i];
            let term = |e: i8| {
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
