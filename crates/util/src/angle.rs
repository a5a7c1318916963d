//! Angles.

use std::f64::consts::PI;

/// Wraps an angle to (-pi, pi].
///
/// The remainder is exact (`%` on floats is), so the result differs from `a` by a whole
/// number of turns up to one rounding of the final `+-2 pi`.
///
/// ```
/// use planguard_util::wrap_angle;
/// assert!((wrap_angle(3.5) - (3.5 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
/// assert_eq!(wrap_angle(std::f64::consts::PI), std::f64::consts::PI);
/// assert_eq!(wrap_angle(-std::f64::consts::PI), std::f64::consts::PI);
/// ```
pub fn wrap_angle(a: f64) -> f64 {
    let mut x = a % (2.0 * PI);
    if x > PI {
        x -= 2.0 * PI;
    } else if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stays_in_range_and_keeps_the_direction() {
        for i in -2000..2000 {
            let a = f64::from(i) * 0.0137;
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            assert!((w.sin() - a.sin()).abs() < 1e-9 && (w.cos() - a.cos()).abs() < 1e-9);
        }
    }

    /// dmp wrapped by `a - 2 pi round(a / 2 pi)`; the two agree bit for bit on every angle
    /// within five half-turns (the products `k 2 pi` for k = 1, 2 are exact, and the differences
    /// are exact by Sterbenz's lemma), which covers every heading difference the pipeline takes.
    #[test]
    fn agrees_bit_for_bit_with_the_rounding_form_within_five_half_turns() {
        let rounding = |a: f64| {
            let mut w = a - 2.0 * PI * (a / (2.0 * PI)).round();
            if w <= -PI {
                w += 2.0 * PI;
            } else if w > PI {
                w -= 2.0 * PI;
            }
            w
        };
        let mut a = -4.99 * PI;
        while a < 4.99 * PI {
            assert_eq!(wrap_angle(a).to_bits(), rounding(a).to_bits(), "{a}");
            a += 0.000_731;
        }
    }
}
