//! Unit text such as `kJ/(kg*K)` or `km/h`: parsed into an SI dimension, a
//! scale and an offset (value in SI = value × scale + offset).

use kirchhoff_dae::Dimension;

/// A parsed unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnitDef {
    pub dimension: Dimension,
    pub scale: f64,
    /// Non-zero only for `degC`, which cannot be combined with anything.
    pub offset: f64,
}

impl UnitDef {
    pub const ONE: UnitDef = UnitDef {
        dimension: Dimension::NONE,
        scale: 1.0,
        offset: 0.0,
    };

    /// Converts a value given in this unit to SI.
    pub fn to_si(&self, v: f64) -> f64 {
        v * self.scale + self.offset
    }

    /// `None` if a base-unit exponent leaves ±[`Dimension::MAX_EXPONENT`].
    fn mul(self, o: UnitDef) -> Option<UnitDef> {
        Some(UnitDef {
            dimension: self.dimension.checked_mul(o.dimension)?,
            scale: self.scale * o.scale,
            offset: 0.0,
        })
    }

    /// `None` if a base-unit exponent leaves ±[`Dimension::MAX_EXPONENT`].
    fn powi(self, n: i32) -> Option<UnitDef> {
        Some(UnitDef {
            dimension: self.dimension.checked_powi(n)?,
            scale: self.scale.powi(n),
            offset: 0.0,
        })
    }
}

/// Why unit text was rejected; `at` is a byte offset inside the text.
#[derive(Clone, Debug, PartialEq)]
pub struct UnitError {
    pub message: String,
    pub at: usize,
    pub len: usize,
}

const fn d(e: [i8; 7]) -> Dimension {
    Dimension(e)
}

/// Unit symbols without prefix: (symbol, dimension, scale).
const SYMBOLS: &[(&str, Dimension, f64)] = &[
    ("m", d([1, 0, 0, 0, 0, 0, 0]), 1.0),
    ("g", d([0, 1, 0, 0, 0, 0, 0]), 1e-3),
    ("s", d([0, 0, 1, 0, 0, 0, 0]), 1.0),
    ("A", d([0, 0, 0, 1, 0, 0, 0]), 1.0),
    ("K", d([0, 0, 0, 0, 1, 0, 0]), 1.0),
    ("mol", d([0, 0, 0, 0, 0, 1, 0]), 1.0),
    ("cd", d([0, 0, 0, 0, 0, 0, 1]), 1.0),
    ("N", d([1, 1, -2, 0, 0, 0, 0]), 1.0),
    ("J", d([2, 1, -2, 0, 0, 0, 0]), 1.0),
    ("W", d([2, 1, -3, 0, 0, 0, 0]), 1.0),
    ("Pa", d([-1, 1, -2, 0, 0, 0, 0]), 1.0),
    ("V", d([2, 1, -3, -1, 0, 0, 0]), 1.0),
    ("Ohm", d([2, 1, -3, -2, 0, 0, 0]), 1.0),
    ("S", d([-2, -1, 3, 2, 0, 0, 0]), 1.0),
    ("C", d([0, 0, 1, 1, 0, 0, 0]), 1.0),
    ("F", d([-2, -1, 4, 2, 0, 0, 0]), 1.0),
    ("H", d([2, 1, -2, -2, 0, 0, 0]), 1.0),
    ("Hz", d([0, 0, -1, 0, 0, 0, 0]), 1.0),
    ("L", d([3, 0, 0, 0, 0, 0, 0]), 1e-3),
    ("l", d([3, 0, 0, 0, 0, 0, 0]), 1e-3),
    ("h", d([0, 0, 1, 0, 0, 0, 0]), 3600.0),
    ("min", d([0, 0, 1, 0, 0, 0, 0]), 60.0),
    ("d", d([0, 0, 1, 0, 0, 0, 0]), 86400.0),
    ("bar", d([-1, 1, -2, 0, 0, 0, 0]), 1e5),
    ("Wh", d([2, 1, -2, 0, 0, 0, 0]), 3600.0),
    ("Ah", d([0, 0, 1, 1, 0, 0, 0]), 3600.0),
    ("rad", d([0, 0, 0, 0, 0, 0, 0]), 1.0),
    ("deg", d([0, 0, 0, 0, 0, 0, 0]), std::f64::consts::PI / 180.0),
    ("rpm", d([0, 0, -1, 0, 0, 0, 0]), 1.0 / 60.0),
    ("t", d([0, 1, 0, 0, 0, 0, 0]), 1e3),
];

const PREFIXES: &[(&str, f64)] = &[
    ("da", 1e1),
    ("Y", 1e24),
    ("Z", 1e21),
    ("E", 1e18),
    ("P", 1e15),
    ("T", 1e12),
    ("G", 1e9),
    ("M", 1e6),
    ("k", 1e3),
    ("h", 1e2),
    ("d", 1e-1),
    ("c", 1e-2),
    ("m", 1e-3),
    ("u", 1e-6),
    ("µ", 1e-6),
    ("n", 1e-9),
    ("p", 1e-12),
    ("f", 1e-15),
    ("a", 1e-18),
];

fn symbol(s: &str) -> Option<UnitDef> {
    let find = |s: &str| {
        SYMBOLS
            .iter()
            .find(|(n, _, _)| *n == s)
            .map(|&(_, dim, scale)| (dim, scale))
    };
    if let Some((dim, scale)) = find(s) {
        return Some(UnitDef {
            dimension: dim,
            scale,
            offset: 0.0,
        });
    }
    for (p, f) in PREFIXES {
        if let Some(rest) = s.strip_prefix(p) {
            // Only prefix real units, not time units like `h` or `min`.
            if let Some((dim, scale)) = find(rest) {
                if matches!(rest, "min" | "h" | "d" | "rpm" | "deg" | "t") {
                    continue;
                }
                return Some(UnitDef {
                    dimension: dim,
                    scale: scale * f,
                    offset: 0.0,
                });
            }
        }
    }
    None
}

/// Parses unit text. `degC` is accepted only alone (it has an offset).
pub fn parse_unit(text: &str) -> Result<UnitDef, UnitError> {
    let t = text.trim();
    let lead = text.len() - text.trim_start().len();
    if t.is_empty() || t == "1" {
        return Ok(UnitDef::ONE);
    }
    if t == "degC" || t == "°C" {
        return Ok(UnitDef {
            dimension: Dimension::TEMPERATURE,
            scale: 1.0,
            offset: 273.15,
        });
    }
    let mut p = UnitParser {
        b: text.as_bytes(),
        s: text,
        i: lead,
    };
    let u = p.product()?;
    p.ws();
    if p.i < p.b.len() {
        return Err(UnitError {
            message: format!("unexpected `{}` in unit", &text[p.i..]),
            at: p.i,
            len: text.len() - p.i,
        });
    }
    Ok(u)
}

struct UnitParser<'a> {
    b: &'a [u8],
    s: &'a str,
    i: usize,
}

impl UnitParser<'_> {
    fn ws(&mut self) {
        while self.i < self.b.len() && self.b[self.i] == b' ' {
            self.i += 1;
        }
    }

    fn product(&mut self) -> Result<UnitDef, UnitError> {
        let start = self.i;
        let mut u = self.power()?;
        loop {
            self.ws();
            let op = self.i;
            let next = match self.b.get(self.i) {
                Some(b'*') | Some(b'.') => {
                    self.i += 1;
                    let v = self.power()?;
                    u.mul(v)
                }
                Some(b'/') => {
                    self.i += 1;
                    let v = self.power()?;
                    v.powi(-1).and_then(|v| u.mul(v))
                }
                _ => return Ok(u),
            };
            u = next.ok_or_else(|| self.out_of_range(start, op))?;
        }
    }

    /// A product or power whose base-unit exponents left the range a dimension holds.
    fn out_of_range(&self, start: usize, at: usize) -> UnitError {
        UnitError {
            message: format!(
                "exponent too large: `{}` has a base-unit exponent beyond ±{}",
                self.s[start..self.i].trim(),
                Dimension::MAX_EXPONENT
            ),
            at,
            len: (self.i - at).max(1),
        }
    }

    fn power(&mut self) -> Result<UnitDef, UnitError> {
        self.ws();
        let base_start = self.i;
        let base = self.atom()?;
        self.ws();
        if self.b.get(self.i) == Some(&b'^') {
            self.i += 1;
            self.ws();
            let start = self.i;
            let paren = self.b.get(self.i) == Some(&b'(');
            if paren {
                self.i += 1;
            }
            let ns = self.i;
            if matches!(self.b.get(self.i), Some(b'-') | Some(b'+')) {
                self.i += 1;
            }
            while self.i < self.b.len() && self.b[self.i].is_ascii_digit() {
                self.i += 1;
            }
            let n: i32 = self.s[ns..self.i].parse().map_err(|_| UnitError {
                message: "expected an integer exponent".into(),
                at: start,
                len: (self.i - start).max(1),
            })?;
            if paren {
                if self.b.get(self.i) != Some(&b')') {
                    return Err(UnitError {
                        message: "expected `)`".into(),
                        at: self.i,
                        len: 1,
                    });
                }
                self.i += 1;
            }
            if n.abs() > 12 {
                return Err(UnitError {
                    message: "exponent too large".into(),
                    at: start,
                    len: self.i - start,
                });
            }
            // |n| <= 12 and every exponent of `base` is in range, but a parenthesized base
            // can already be large: `(m^12*m^12)^12`.
            return base.powi(n).ok_or_else(|| self.out_of_range(base_start, start));
        }
        Ok(base)
    }

    fn atom(&mut self) -> Result<UnitDef, UnitError> {
        self.ws();
        let start = self.i;
        match self.b.get(self.i) {
            Some(b'(') => {
                self.i += 1;
                let u = self.product()?;
                self.ws();
                if self.b.get(self.i) != Some(&b')') {
                    return Err(UnitError {
                        message: "expected `)`".into(),
                        at: self.i,
                        len: 1,
                    });
                }
                self.i += 1;
                Ok(u)
            }
            Some(b'1') => {
                self.i += 1;
                Ok(UnitDef::ONE)
            }
            Some(b'%') => {
                self.i += 1;
                Ok(UnitDef {
                    dimension: Dimension::NONE,
                    scale: 0.01,
                    offset: 0.0,
                })
            }
            Some(c) if c.is_ascii_alphabetic() || *c >= 0x80 => {
                while self.i < self.b.len() && (self.b[self.i].is_ascii_alphabetic() || self.b[self.i] >= 0x80) {
                    self.i += 1;
                }
                while !self.s.is_char_boundary(self.i) {
                    self.i += 1;
                }
                let sym = &self.s[start..self.i];
                if sym == "degC" {
                    return Err(UnitError {
                        message: "`degC` has an offset and cannot be combined with other units".into(),
                        at: start,
                        len: sym.len(),
                    });
                }
                symbol(sym).ok_or_else(|| UnitError {
                    message: format!("unknown unit `{sym}`"),
                    at: start,
                    len: sym.len(),
                })
            }
            _ => Err(UnitError {
                message: "expected a unit".into(),
                at: start,
                len: 1,
            }),
        }
    }
}

/// A dimension for messages: its SI text, or "dimensionless".
pub fn dimension_text(dim: Dimension) -> String {
    if dim.is_none() {
        "dimensionless".to_string()
    } else {
        si_text(dim)
    }
}

/// Canonical SI text for a dimension, preferring common derived names
/// (`W/K`, `J/(kg*K)`) over base-unit products.
pub fn si_text(dim: Dimension) -> String {
    if dim.is_none() {
        return String::new();
    }
    const NAMED: &[&str] = &[
        "m", "kg", "s", "A", "K", "mol", "cd", "N", "J", "W", "Pa", "V", "Ohm", "S", "C", "F", "H",
    ];
    const DIVISORS: &[&str] = &[
        "s", "K", "m", "kg", "m^2", "m^3", "mol", "A", "V", "s^2", "(kg*K)", "(m^2*K)", "(m*K)", "(mol*K)", "(m^3*K)",
        "(m^2*s)", "(kg*m)", "(m*s)",
    ];
    let dim_of = |s: &str| parse_unit(s).ok().filter(|u| u.scale == 1.0).map(|u| u.dimension);
    for n in NAMED {
        if dim_of(n) == Some(dim) {
            return (*n).to_string();
        }
    }
    for n in NAMED.iter().chain(["1"].iter()) {
        for d in DIVISORS {
            let s = format!("{n}/{d}");
            if dim_of(&s) == Some(dim) {
                return s;
            }
        }
    }
    for a in NAMED {
        for b in NAMED {
            let s = format!("{a}*{b}");
            if dim_of(&s) == Some(dim) {
                return s;
            }
        }
    }
    dim.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1.0)
    }

    #[test]
    fn derived_and_prefixed() {
        let u = parse_unit("kJ/(kg*K)").unwrap();
        assert_eq!(u.dimension, Dimension([2, 0, -2, 0, -1, 0, 0]));
        assert!(close(u.scale, 1000.0));
        let u = parse_unit("km/h").unwrap();
        assert!(close(u.scale, 1000.0 / 3600.0));
        assert_eq!(u.dimension, Dimension([1, 0, -1, 0, 0, 0, 0]));
        assert!(close(parse_unit("kWh").unwrap().scale, 3.6e6));
        assert!(close(parse_unit("bar").unwrap().scale, 1e5));
        assert!(close(parse_unit("g").unwrap().scale, 1e-3));
        assert!(close(parse_unit("%").unwrap().scale, 0.01));
        assert!(close(parse_unit("min").unwrap().scale, 60.0));
        assert!(close(parse_unit("mm^2").unwrap().scale, 1e-6));
        assert_eq!(
            parse_unit("W/(m^2*K)").unwrap().dimension,
            Dimension([0, 1, -3, 0, -1, 0, 0])
        );
        assert_eq!(
            parse_unit("m.s^-2").unwrap().dimension,
            Dimension([1, 0, -2, 0, 0, 0, 0])
        );
        assert_eq!(parse_unit("1/s").unwrap().dimension, Dimension([0, 0, -1, 0, 0, 0, 0]));
        assert!(close(parse_unit("mAh").unwrap().scale, 3.6));
    }

    #[test]
    fn degc_only_alone() {
        let u = parse_unit("degC").unwrap();
        assert!(close(u.to_si(20.0), 293.15));
        assert!(parse_unit("degC/s").is_err());
    }

    #[test]
    fn unknown_unit_points_at_symbol() {
        let e = parse_unit("kg/furlong").unwrap_err();
        assert_eq!((e.at, e.len), (3, 7));
    }

    #[test]
    fn si_names() {
        assert_eq!(si_text(parse_unit("kW").unwrap().dimension), "W");
        assert_eq!(si_text(Dimension::NONE), "");
        assert_eq!(si_text(parse_unit("kJ/(kg*K)").unwrap().dimension), "J/(kg*K)");
        assert_eq!(si_text(parse_unit("uF").unwrap().dimension), "F");
        assert_eq!(si_text(parse_unit("km/h").unwrap().dimension), "m/s");
    }

    /// Found by the `csv` fuzz target: exponents used to saturate at the ends of `i8`, so a
    /// long product such as `H*H*…` gave a wrong dimension, and printing one at -128
    /// overflowed. They are now refused with a position.
    #[test]
    fn exponents_beyond_the_range_are_refused() {
        let long = vec!["H"; 64].join("*");
        let e = parse_unit(&long).unwrap_err();
        assert!(e.message.starts_with("exponent too large"), "{e:?}");
        assert_eq!(e.at, 125, "{e:?}");
        assert!(parse_unit(&vec!["H"; 63].join("*")).is_ok());
        let e = parse_unit("(m^12*m^12)^12").unwrap_err();
        assert!(e.message.contains("`(m^12*m^12)^12`"), "{e:?}");
        assert!(parse_unit(&format!("1/{}", vec!["s^12"; 11].join("/"))).is_err());
        assert_eq!(parse_unit("m^12/m^12").unwrap().dimension, Dimension::NONE);
    }
}
