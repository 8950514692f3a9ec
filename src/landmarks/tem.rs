//! WebMorph / Psychomorph `.tem`: the point count, that many `x y` lines
//! (tab or space), then the line definitions: their count and, per line, a
//! type-flag line, a point-count line and a line of point indices. Blank
//! lines are skipped; anything after the last line definition is ignored
//! (Psychomorph appends extra data there). A file that ends right after the
//! points has no line definitions.

use super::{parse_coord, Point, Shape, TemLine};
use crate::error::{Error, Location, Result};
use crate::fsutil::write_atomic_with;
use std::io::Write;
use std::path::Path;

/// Non-blank lines with their 1-based line numbers.
struct Lines<'a> {
    inner: std::iter::Enumerate<std::str::Lines<'a>>,
    path: &'a Path,
    /// The last line number seen, for "ends early" messages.
    last: usize,
}

impl<'a> Lines<'a> {
    fn next_line(&mut self) -> Option<(usize, &'a str)> {
        for (i, l) in self.inner.by_ref() {
            self.last = i + 1;
            let t = l.trim();
            if !t.is_empty() {
                return Some((i + 1, t));
            }
        }
        None
    }

    /// The next non-blank line, or an error saying what was expected.
    fn expect(&mut self, what: &str) -> Result<(usize, &'a str)> {
        self.next_line().ok_or_else(|| {
            Error::parse(
                Location::line(self.path, self.last.max(1)),
                format!("file ends early (truncated?): expected {what}"),
            )
        })
    }
}

/// Parses a count line: one non-negative integer.
fn parse_count(text: &str, at: &Location, what: &str) -> Result<usize> {
    text.parse::<usize>().map_err(|_| {
        Error::parse(
            at.clone(),
            format!("expected {what} (a whole number), found {text:?}"),
        )
    })
}

/// Parses the text of a `.tem` file read from `path`.
pub(crate) fn parse(text: &str, path: &Path) -> Result<(Shape, Vec<TemLine>)> {
    let mut it = Lines {
        inner: text.lines().enumerate(),
        path,
        last: 0,
    };
    let (ln, head) = it.expect("the point count on the first line")?;
    let n = parse_count(head, &Location::line(path, ln), "the point count")?;
    let mut points = Vec::with_capacity(n.min(1 << 16));
    for i in 0..n {
        let (ln, line) = it.expect(&format!("point {i} of the {n} the header announces"))?;
        let at = Location::line(path, ln);
        let mut tok = line.split_whitespace();
        let (Some(x), Some(y), None) = (tok.next(), tok.next(), tok.next()) else {
            return Err(Error::parse(
                at,
                format!(
                    "expected point {i} as `x y`, found {line:?} (the header announces {n} points)"
                ),
            ));
        };
        points.push(Point::new(
            parse_coord(x, &at, &format!("x of point {i}"))?,
            parse_coord(y, &at, &format!("y of point {i}"))?,
        ));
    }
    let mut lines = Vec::new();
    if let Some((ln, count)) = it.next_line() {
        let at = Location::line(path, ln);
        if count.split_whitespace().count() > 1 {
            return Err(Error::parse(
                at,
                format!("expected the line count after {n} points, found {count:?}: more points than the header's {n}?"),
            ));
        }
        let n_lines = parse_count(count, &at, "the number of line definitions")?;
        lines.reserve(n_lines.min(1 << 12));
        for l in 0..n_lines {
            let (ln, flag) = it.expect(&format!(
                "the type flag of line definition {l} of {n_lines}"
            ))?;
            let flag = flag.parse::<u32>().map_err(|_| {
                Error::parse(
                    Location::line(path, ln),
                    format!("line definition {l}: flag {flag:?} is not a whole number"),
                )
            })?;
            let (ln, k) = it.expect(&format!("the point count of line definition {l}"))?;
            let k = parse_count(
                k,
                &Location::line(path, ln),
                &format!("the point count of line definition {l}"),
            )?;
            let mut idx = Vec::with_capacity(k.min(n));
            if k > 0 {
                let (ln, list) =
                    it.expect(&format!("the {k} point indices of line definition {l}"))?;
                let at = Location::line(path, ln);
                for t in list.split_whitespace() {
                    let j = t.parse::<usize>().map_err(|_| {
                        Error::parse(
                            at.clone(),
                            format!("line definition {l}: point index {t:?} is not a whole number"),
                        )
                    })?;
                    if j >= n {
                        return Err(Error::parse(
                            at,
                            format!("line definition {l}: point index {j} is past the {n} points"),
                        ));
                    }
                    idx.push(j);
                }
                if idx.len() != k {
                    return Err(Error::parse(
                        at,
                        format!(
                            "line definition {l}: {} point indices, but its count line says {k}",
                            idx.len()
                        ),
                    ));
                }
            }
            lines.push(TemLine { flag, points: idx });
        }
    }
    Ok((Shape::new(points), lines))
}

/// Writes `shape` and its line definitions as a `.tem` file, atomically.
pub(crate) fn write(path: &Path, shape: &Shape, lines: &[TemLine]) -> Result<()> {
    let n = shape.len();
    if let Some((l, j)) = lines
        .iter()
        .enumerate()
        .find_map(|(l, line)| line.points.iter().find(|&&j| j >= n).map(|&j| (l, j)))
    {
        return Err(Error::Invalid(format!(
            "{}: line definition {l} uses point {j}, but the shape has {n} points",
            path.display()
        )));
    }
    write_atomic_with(path, |w| {
        writeln!(w, "{n}")?;
        for p in &shape.points {
            // `{}` on f64 prints the shortest text that parses back exactly.
            writeln!(w, "{}\t{}", p.x, p.y)?;
        }
        writeln!(w, "{}", lines.len())?;
        for line in lines {
            writeln!(w, "{}\n{}", line.flag, line.points.len())?;
            let mut first = true;
            for j in &line.points {
                if !first {
                    w.write_all(b" ")?;
                }
                write!(w, "{j}")?;
                first = false;
            }
            writeln!(w)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("t.tem")
    }

    fn line_of(e: Error) -> Option<usize> {
        match e {
            Error::Parse { at, .. } => at.line,
            _ => None,
        }
    }

    #[test]
    fn parses_points_and_lines() {
        let (s, l) = parse("3\n1\t2\n3 4\n5.5\t-6\n2\n0\n2\n0 1\n1\n3\n0 1 2\n", p()).unwrap();
        assert_eq!(
            s.points,
            vec![
                Point::new(1.0, 2.0),
                Point::new(3.0, 4.0),
                Point::new(5.5, -6.0)
            ]
        );
        assert_eq!(
            l,
            vec![
                TemLine {
                    flag: 0,
                    points: vec![0, 1]
                },
                TemLine {
                    flag: 1,
                    points: vec![0, 1, 2]
                }
            ]
        );
    }

    #[test]
    fn tolerates_blank_and_trailing_lines_and_no_line_section() {
        let (s, l) = parse("\n2\n1 2\n\n3 4\n1\n0\n1\n1\n\nextra stuff\n9 9 9\n", p()).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(
            l,
            vec![TemLine {
                flag: 0,
                points: vec![1]
            }]
        );
        let (s, l) = parse("2\n1 2\n3 4\n", p()).unwrap();
        assert_eq!((s.len(), l.len()), (2, 0));
    }

    #[test]
    fn truncated_points_name_the_last_line() {
        let e = parse("3\n1 2\n3 4\n", p()).unwrap_err();
        assert_eq!(line_of(e), Some(3));
    }

    #[test]
    fn header_count_too_high_or_low_is_an_error_at_the_line() {
        // Header says 3 but only 2 points: the line count "1" is read as point 2.
        let e = parse("3\n1 2\n3 4\n1\n0\n1\n0\n", p()).unwrap_err();
        assert_eq!(line_of(e), Some(4));
        // Header says 1 but 2 points: the second point is read as the line count.
        let e = parse("1\n1 2\n3 4\n0\n", p()).unwrap_err();
        assert!(e.to_string().contains("more points"), "{e}");
        assert_eq!(line_of(e), Some(3));
    }

    #[test]
    fn bad_values_are_errors_at_the_line() {
        for (text, line) in [
            ("2\n1 2\nx 4\n0\n", 3),
            ("2\n1 2\nNaN 4\n0\n", 3),
            ("2\n1 inf\n3 4\n0\n", 2),
            ("2\n1 2 3\n3 4\n0\n", 2),
            ("two\n1 2\n3 4\n", 1),
            ("2\n1 2\n3 4\n1\n0\n2\n0 5\n", 7),
            ("2\n1 2\n3 4\n1\n0\n3\n0 1\n", 7),
            ("2\n1 2\n3 4\n2\n0\n2\n0 1\n", 7),
        ] {
            let e = parse(text, p()).unwrap_err();
            assert_eq!(line_of(e), Some(line), "{text:?}");
        }
    }
}
