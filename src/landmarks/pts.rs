//! iBUG / 300-W `.pts`: `version: 1`, `n_points: N`, `{`, N lines `x y`,
//! `}`. Coordinates are 1-based on disk: 1 is subtracted on read and added
//! on write (DESIGN.md §2).
//!
//! The shift is done on the decimal text, not in f64: `x - 1.0` in f64
//! rounds (0.1 cannot come back from 1.1 − 1), so read(write(p)) would not
//! give p back. Shifting the decimal and parsing once gives the f64 nearest
//! to the file's value minus 1, and makes the round trip exact.

use super::{Point, Shape};
use crate::error::{Error, Location, Result};
use crate::fsutil::write_atomic_with;
use std::io::Write;
use std::path::Path;

/// Largest decimal exponent shifted exactly; past it f64 arithmetic is
/// already exact or the value is not finite (and the digits would be huge).
const MAX_EXP: i64 = 400;

/// `text` (a decimal number, optionally with an exponent) plus `delta`
/// (+1 or −1), as plain decimal text. `None` when `text` is not a plain
/// decimal (nan, inf, hex, ...).
fn shift_decimal(text: &str, delta: i32) -> Option<String> {
    let (neg, body) = match text.as_bytes().first()? {
        b'-' => (true, &text[1..]),
        b'+' => (false, &text[1..]),
        _ => (false, text),
    };
    let (mant, exp) = match body.find(['e', 'E']) {
        Some(i) => (&body[..i], body[i + 1..].parse::<i64>().ok()?),
        None => (body, 0),
    };
    let (int, frac) = mant.split_once('.').unwrap_or((mant, ""));
    if int.is_empty() && frac.is_empty()
        || !int.bytes().all(|b| b.is_ascii_digit())
        || !frac.bytes().all(|b| b.is_ascii_digit())
    {
        return None;
    }
    // `unsigned_abs`: `i64::MIN.abs()` overflows (an exponent of
    // -9223372036854775808 in a file).
    if exp.unsigned_abs() > MAX_EXP as u64 {
        let v: f64 = text.parse().ok()?;
        return Some(format!("{}", v + f64::from(delta)));
    }
    // value = (-1)^neg * digits * 10^-scale, digits big-endian decimal.
    let mut digits: Vec<u8> = int.bytes().chain(frac.bytes()).map(|b| b - b'0').collect();
    let mut scale = frac.len() as i64 - exp;
    if scale < 0 {
        digits.extend(std::iter::repeat_n(0, (-scale) as usize));
        scale = 0;
    }
    let scale = scale as usize;
    // Pad so there is at least one integer digit, plus one for a carry (in
    // one splice: inserting a digit at a time was quadratic in the length).
    let pad = (scale + 2).saturating_sub(digits.len()) + 1;
    digits.splice(0..0, std::iter::repeat_n(0, pad));
    let unit = digits.len() - 1 - scale; // position of the ones digit
                                         // sign(value) * |value| + delta: add |delta| when the signs agree, else subtract.
    let same_sign = neg == (delta < 0);
    let mut neg_out = neg;
    if same_sign {
        let mut i = unit;
        loop {
            digits[i] += 1;
            if digits[i] < 10 {
                break;
            }
            digits[i] = 0;
            i -= 1; // never underflows: digits[0] is a 0 pad
        }
    } else {
        // |value| - 1: if |value| < 1 the result is 1 - |value| with the sign flipped.
        let ge_one = digits[..=unit].iter().any(|&d| d > 0);
        if ge_one {
            let mut i = unit;
            loop {
                if digits[i] > 0 {
                    digits[i] -= 1;
                    break;
                }
                digits[i] = 9;
                i -= 1;
            }
        } else {
            // 1 - 0.f: ten's complement of the fraction digits.
            let frac_digits = &mut digits[unit + 1..];
            let nonzero = frac_digits.iter().any(|&d| d > 0);
            if nonzero {
                let mut borrow = 0u8;
                for d in frac_digits.iter_mut().rev() {
                    let v = 10 - *d - borrow;
                    if v == 10 {
                        *d = 0;
                    } else {
                        *d = v;
                        borrow = 1;
                    }
                }
                // the complement only borrows once the first nonzero digit is met
                // ones digit stays 0 because 1 - 0.f < 1
            } else {
                digits[unit] = 1;
            }
            neg_out = !neg;
        }
    }
    let mut s = String::with_capacity(digits.len() + 2);
    if neg_out {
        s.push('-');
    }
    let first = digits[..unit].iter().position(|&d| d != 0).unwrap_or(unit);
    s.extend(digits[first..=unit].iter().map(|&d| char::from(b'0' + d)));
    if scale > 0 {
        s.push('.');
        s.extend(digits[unit + 1..].iter().map(|&d| char::from(b'0' + d)));
    }
    Some(s)
}

/// Parses one 1-based coordinate and returns it 0-based.
fn parse_shifted(text: &str, at: &Location, what: &str) -> Result<f64> {
    let bad = |kind: &str| Error::parse(at.clone(), format!("{what} is {text:?}, not a {kind}"));
    let shifted = shift_decimal(text, -1).ok_or_else(|| bad("decimal number"))?;
    match shifted.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(bad("finite number")),
    }
}

/// Parses the text of a `.pts` file read from `path`.
pub(crate) fn parse(text: &str, path: &Path) -> Result<Shape> {
    let mut n_points: Option<(usize, usize)> = None; // (count, line)
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim()));
    let mut open = None;
    for (ln, line) in lines.by_ref() {
        if line.is_empty() {
            continue;
        }
        if line == "{" {
            open = Some(ln);
            break;
        }
        let at = Location::line(path, ln);
        let Some((key, value)) = line.split_once(':') else {
            return Err(Error::parse(
                at,
                format!("expected a `key: value` header line or `{{`, found {line:?}"),
            ));
        };
        if key.trim() == "n_points" {
            let v = value.trim();
            let n = v
                .parse::<usize>()
                .map_err(|_| Error::parse(at, format!("n_points {v:?} is not a whole number")))?;
            n_points = Some((n, ln));
        }
    }
    let Some(open) = open else {
        return Err(Error::parse(
            Location::file(path),
            "no `{` opening the point list",
        ));
    };
    let Some((n, n_line)) = n_points else {
        return Err(Error::parse(
            Location::line(path, open),
            "no `n_points:` line before `{`",
        ));
    };
    let mut points = Vec::with_capacity(n.min(1 << 16));
    let mut last = open;
    for (ln, line) in lines {
        last = ln;
        if line.is_empty() {
            continue;
        }
        let at = Location::line(path, ln);
        if line == "}" {
            if points.len() != n {
                return Err(Error::parse(
                    at,
                    format!(
                        "{} points, but n_points on line {n_line} says {n}",
                        points.len()
                    ),
                ));
            }
            return Ok(Shape::new(points));
        }
        let i = points.len();
        let mut tok = line.split_whitespace();
        let (Some(x), Some(y), None) = (tok.next(), tok.next(), tok.next()) else {
            return Err(Error::parse(
                at,
                format!("expected point {i} as `x y`, found {line:?}"),
            ));
        };
        points.push(Point::new(
            parse_shifted(x, &at, &format!("x of point {i}"))?,
            parse_shifted(y, &at, &format!("y of point {i}"))?,
        ));
    }
    Err(Error::parse(
        Location::line(path, last),
        format!(
            "file ends before the closing `}}` (truncated?): {} of {n} points read",
            points.len()
        ),
    ))
}

/// Writes `shape` as a 1-based `.pts` file, atomically.
pub(crate) fn write(path: &Path, shape: &Shape) -> Result<()> {
    let mut body = String::new();
    for p in &shape.points {
        // Display gives the shortest exact decimal; shifting it keeps it exact.
        let (x, y) = (format!("{}", p.x), format!("{}", p.y));
        let (Some(x), Some(y)) = (shift_decimal(&x, 1), shift_decimal(&y, 1)) else {
            return Err(Error::Invalid(format!(
                "{}: point ({x}, {y}) is not finite",
                path.display()
            )));
        };
        body.push_str(&x);
        body.push(' ');
        body.push_str(&y);
        body.push('\n');
    }
    write_atomic_with(path, |w| {
        write!(w, "version: 1\nn_points: {}\n{{\n{body}}}\n", shape.len())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn shift(s: &str, d: i32) -> String {
        shift_decimal(s, d).unwrap()
    }

    #[test]
    fn shifts_decimals_exactly() {
        assert_eq!(shift("357.417253", -1), "356.417253");
        assert_eq!(shift("1.1", -1), "0.1");
        assert_eq!(shift("0.1", 1), "1.1");
        assert_eq!(shift("0.25", -1), "-0.75");
        assert_eq!(shift("-0.25", 1), "0.75");
        assert_eq!(shift("-0.25", -1), "-1.25");
        assert_eq!(shift("1", -1), "0");
        assert_eq!(shift("0", -1), "-1");
        assert_eq!(shift("-0", 1), "1");
        assert_eq!(shift("9.99", 1), "10.99");
        assert_eq!(shift("-10", 1), "-9");
        assert_eq!(shift("1000", -1), "999");
        assert_eq!(shift("1.5e2", -1), "149");
        assert_eq!(shift("25E-2", 1), "1.25");
        assert_eq!(shift(".5", 1), "1.5");
        assert_eq!(shift("+3.", -1), "2");
        for bad in ["", "-", ".", "nan", "inf", "1e", "0x10", "1.2.3", "1,5"] {
            assert!(shift_decimal(bad, 1).is_none(), "{bad:?}");
        }
        // Exponents at the ends of i64 take the f64 path, no overflow.
        assert_eq!(shift("1e-9223372036854775808", -1), "-1");
        assert_eq!(shift("1e9223372036854775807", -1), "inf");
        assert_eq!(shift("5e-401", 1), "1");
    }

    #[test]
    fn parses_and_checks_count() {
        let path = Path::new("a.pts");
        let s = parse("version: 1\nn_points:  2\n{\n1 1\n10.5 2\n}\n", path).unwrap();
        assert_eq!(s.points, vec![Point::new(0.0, 0.0), Point::new(9.5, 1.0)]);
        let line = |t: &str| match parse(t, path).unwrap_err() {
            Error::Parse { at, .. } => at.line,
            _ => None,
        };
        assert_eq!(line("version: 1\nn_points: 3\n{\n1 1\n2 2\n}\n"), Some(6));
        assert_eq!(
            line("version: 1\nn_points: 2\n{\n1 1\n2 2\n3 3\n}\n"),
            Some(7)
        );
        assert_eq!(line("version: 1\nn_points: 2\n{\n1 1\n2 nan\n}\n"), Some(5));
        assert_eq!(line("version: 1\nn_points: 2\n{\n1 1\n2\n}\n"), Some(5));
        assert_eq!(line("version: 1\nn_points: 2\n{\n1 1\n2 2\n"), Some(5));
        assert_eq!(line("version: 1\nn_points: two\n{\n}\n"), Some(2));
        assert_eq!(line("version: 1\n{\n}\n"), Some(2));
        assert_eq!(line("version: 1\nn_points: 1\n"), None);
    }

    proptest! {
        #[test]
        fn shift_round_trips_every_finite_f64(v in proptest::num::f64::NORMAL | proptest::num::f64::SUBNORMAL | proptest::num::f64::ZERO) {
            let up = shift(&format!("{v}"), 1);
            let back: f64 = shift(&up, -1).parse().unwrap();
            prop_assert_eq!(back, v);
            // The shifted text is the value plus one, to f64 precision.
            let up_f: f64 = up.parse().unwrap();
            prop_assert!((up_f - (v + 1.0)).abs() <= (v + 1.0).abs() * 1e-15 + 1e-300);
        }
    }
}
