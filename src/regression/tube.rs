//! The tube comparison of a result with its reference, in the manner of the Modelica
//! Association's csv-compare: around the reference curve lies a band that is the curve swept
//! by a rectangle `2 δt` wide and `2 δy` high, and a result passes where every sample lies in
//! that band. Because the rectangle reaches `δt` to either side in time, a step of the
//! reference (an event) that the result takes up to `δt` earlier or later stays inside it.

/// The size of a tube. `rel` is relative to the reference's range (maximum minus minimum over
/// the run), so a temperature near 300 K gets a band from how much it moves, not from its
/// distance to absolute zero; `abs` (in the variable's SI unit) is the floor, which governs a
/// variable that never moves; `time` (s) is the half-width in time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    pub rel: f64,
    pub abs: f64,
    pub time: f64,
}

/// One sample outside the tube.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Violation {
    pub time: f64,
    pub value: f64,
    /// The tube's bounds at that time.
    pub low: f64,
    pub high: f64,
    /// How far the sample lies outside the tube, in the variable's unit (infinite for NaN).
    pub excess: f64,
}

/// The comparison of one variable.
#[derive(Clone, Debug, PartialEq)]
pub struct TubeResult {
    /// The tube's half-height `δy = max(abs, rel · range)`.
    pub value_tol: f64,
    /// Samples of the result outside the tube.
    pub outside: usize,
    /// The earliest sample outside the tube.
    pub first: Option<Violation>,
    /// The sample farthest outside the tube.
    pub worst: Option<Violation>,
}

impl TubeResult {
    pub fn passed(&self) -> bool {
        self.outside == 0
    }

    /// The worst sample's distance from the reference's band (the tube without its value
    /// tolerance) in multiples of that tolerance: above 1 outside the tube, 0 if it passed.
    pub fn worst_ratio(&self) -> f64 {
        self.worst.map_or(0.0, |w| {
            (w.excess + self.value_tol) / self.value_tol.max(f64::MIN_POSITIVE)
        })
    }
}

/// A sampled curve: times ascending (an instant may repeat, for both sides of an event).
#[derive(Clone, Copy, Debug)]
pub struct Curve<'a> {
    pub time: &'a [f64],
    pub values: &'a [f64],
}

impl Curve<'_> {
    /// The linear interpolant at `t` inside the time range; at a repeated instant, the value
    /// after it.
    fn at(&self, t: f64) -> f64 {
        let n = self.time.len();
        let i = self.time.partition_point(|&x| x <= t);
        if i == 0 {
            return self.values[0];
        }
        if i >= n {
            return self.values[n - 1];
        }
        let (t0, t1) = (self.time[i - 1], self.time[i]);
        let (v0, v1) = (self.values[i - 1], self.values[i]);
        if t1 <= t0 {
            return v0;
        }
        v0 + (v1 - v0) * (t - t0) / (t1 - t0)
    }

    /// Minimum and maximum of the interpolant over `[a, b]` (clipped to the time range): the
    /// ends and every sample inside, so both sides of a step within the window count.
    fn extrema(&self, a: f64, b: f64) -> (f64, f64) {
        let (first, last) = (self.time[0], self.time[self.time.len() - 1]);
        let (a, b) = (a.max(first), b.min(last));
        let (a, b) = if a > b { (b, a) } else { (a, b) };
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in [self.at(a), self.at(b)] {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        let start = self.time.partition_point(|&x| x < a);
        for (t, v) in self.time[start..].iter().zip(&self.values[start..]) {
            if *t > b {
                break;
            }
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
        (lo, hi)
    }
}

/// The value half-height of a tube around `reference`.
pub fn value_tolerance(reference: &[f64], tol: &Tolerance) -> f64 {
    let (lo, hi) = reference
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(*v), h.max(*v)));
    let range = if hi >= lo { hi - lo } else { 0.0 };
    tol.abs.max(tol.rel * range)
}

/// The reference's linear interpolant at `t` (the value after an event at that instant).
pub fn at(reference: Curve<'_>, t: f64) -> f64 {
    reference.at(t)
}

/// The tube's lower and upper bounds at time `t`.
pub fn bounds(reference: Curve<'_>, value_tol: f64, time_tol: f64, t: f64) -> (f64, f64) {
    let (lo, hi) = reference.extrema(t - time_tol, t + time_tol);
    (lo - value_tol, hi + value_tol)
}

/// Compares `actual` with the tube around `reference`, sample by sample of `actual`. Both
/// curves must be non-empty.
pub fn compare(reference: Curve<'_>, actual: Curve<'_>, tol: &Tolerance) -> TubeResult {
    let value_tol = value_tolerance(reference.values, tol);
    let mut r = TubeResult {
        value_tol,
        outside: 0,
        first: None,
        worst: None,
    };
    for (&t, &v) in actual.time.iter().zip(actual.values) {
        let (low, high) = bounds(reference, value_tol, tol.time, t);
        let excess = if v.is_nan() {
            f64::INFINITY
        } else {
            (low - v).max(v - high)
        };
        if excess <= 0.0 {
            continue;
        }
        let here = Violation {
            time: t,
            value: v,
            low,
            high,
            excess,
        };
        r.outside += 1;
        r.first.get_or_insert(here);
        if r.worst.is_none_or(|w| excess > w.excess) {
            r.worst = Some(here);
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, t_end: f64) -> Vec<f64> {
        (0..=n).map(|k| t_end * k as f64 / n as f64).collect()
    }

    /// A unit step at `te`, sampled on `t` with both sides of the step recorded.
    fn step(t: &[f64], te: f64) -> (Vec<f64>, Vec<f64>) {
        let (mut tt, mut vv) = (Vec::new(), Vec::new());
        for &x in t {
            if x > te && tt.last().is_none_or(|&l| l < te) {
                tt.extend([te, te]);
                vv.extend([0.0, 1.0]);
            }
            tt.push(x);
            vv.push(if x < te { 0.0 } else { 1.0 });
        }
        (tt, vv)
    }

    const TOL: Tolerance = Tolerance {
        rel: 1e-3,
        abs: 1e-9,
        time: 0.5,
    };

    #[test]
    fn a_curve_passes_its_own_tube_and_fails_a_shifted_one() {
        let t = grid(100, 10.0);
        let v: Vec<f64> = t.iter().map(|x| x.sin()).collect();
        let c = Curve { time: &t, values: &v };
        assert!(compare(c, c, &TOL).passed());
        let moved: Vec<f64> = v.iter().map(|x| x + 0.01).collect();
        let r = compare(
            c,
            Curve {
                time: &t,
                values: &moved,
            },
            &Tolerance { time: 0.0, ..TOL },
        );
        assert!(!r.passed());
        // The range is 2, so δy = 2e-3 and the excess is 0.01 - 2e-3 where the curve is flat.
        assert!((r.value_tol - 2e-3).abs() < 1e-4, "{}", r.value_tol);
        assert!((r.worst.unwrap().excess - 8e-3).abs() < 1e-4, "{:?}", r.worst);
    }

    #[test]
    fn an_event_shifted_within_the_tube_passes_and_beyond_it_fails() {
        let t = grid(100, 10.0);
        let (rt, rv) = step(&t, 5.0);
        let reference = Curve { time: &rt, values: &rv };
        for (shift, passes) in [(0.3, true), (-0.45, true), (0.7, false), (-0.8, false)] {
            let (at, av) = step(&t, 5.0 + shift);
            let r = compare(reference, Curve { time: &at, values: &av }, &TOL);
            assert_eq!(r.passed(), passes, "shift {shift}: {r:?}");
            if !passes {
                let first = r.first.unwrap();
                // The first sample outside lies past the tube's reach of δt from the step.
                let te = 5.0 + shift;
                assert!(
                    (first.time - te).abs() <= shift.abs() - TOL.time + 0.1 + 1e-9,
                    "{first:?}"
                );
                assert!((first.excess - (1.0 - 1e-3)).abs() < 1e-6, "{first:?}");
            }
        }
    }

    #[test]
    fn the_first_violation_is_the_earliest_and_the_worst_the_largest() {
        let t = grid(10, 10.0);
        let v = vec![0.0; t.len()];
        let mut a = v.clone();
        a[3] = 0.5;
        a[7] = 2.0;
        let r = compare(Curve { time: &t, values: &v }, Curve { time: &t, values: &a }, &TOL);
        assert_eq!(r.outside, 2);
        assert_eq!(r.first.unwrap().time, 3.0);
        assert_eq!(r.worst.unwrap().time, 7.0);
        assert!((r.worst.unwrap().excess - 2.0).abs() < 1e-8);
        a[5] = f64::NAN;
        let r = compare(Curve { time: &t, values: &v }, Curve { time: &t, values: &a }, &TOL);
        assert_eq!(r.worst.unwrap().time, 5.0, "a NaN is the worst violation");
    }

    #[test]
    fn the_tube_is_the_curve_swept_by_a_rectangle() {
        let t = [0.0, 1.0, 2.0];
        let v = [0.0, 1.0, 0.0];
        let c = Curve { time: &t, values: &v };
        // At t = 0.2 the window [0, 0.7] reaches up to 0.7 on the rising ramp.
        let (lo, hi) = bounds(c, 0.1, 0.5, 0.2);
        assert!((lo - -0.1).abs() < 1e-12 && (hi - 0.8).abs() < 1e-12, "{lo} {hi}");
        // Around the peak both ramps lie in the window and the peak is its maximum.
        let (lo, hi) = bounds(c, 0.1, 0.5, 1.1);
        assert!((lo - 0.3).abs() < 1e-12 && (hi - 1.1).abs() < 1e-12, "{lo} {hi}");
    }
}
