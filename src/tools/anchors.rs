//! Anchor sets: where points start (SRC) and where they should go (DST),
//! read from two point files or from one `x,y,u,v` pairs CSV.

use crate::error::{Error, Location, Result};
use crate::landmarks::{read_shape, Point};
use std::path::Path;

/// Anchors `src[i]` and their destinations `dst[i]`, in pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Anchors {
    /// Where the anchors are in the input image.
    pub src: Vec<Point>,
    /// Where they should be in the output.
    pub dst: Vec<Point>,
}

/// What a pairs file is, for its errors: a landmark file given as one
/// (a `.tem` starts with a bare point count) read as a short first row.
const PAIRS_FILE: &str = "a pairs file is a CSV with columns x,y,u,v, one anchor a row, (x, y) moving to (u, v); for two point files (.tem, .pts, CSV x,y) give --from SRC --to DST";

impl Anchors {
    /// Pairs `src[i] → dst[i]`. Fails with [`Error::Invalid`] when the
    /// lengths differ, the set is empty, or a coordinate is not finite.
    pub fn new(src: Vec<Point>, dst: Vec<Point>) -> Result<Self> {
        if src.len() != dst.len() {
            return Err(Error::Invalid(format!(
                "{} source anchors but {} destinations: they must correspond one to one",
                src.len(),
                dst.len()
            )));
        }
        if src.is_empty() {
            return Err(Error::Invalid("no anchors given".into()));
        }
        for (i, (s, d)) in src.iter().zip(&dst).enumerate() {
            if !(s.x.is_finite() && s.y.is_finite() && d.x.is_finite() && d.y.is_finite()) {
                return Err(Error::Invalid(format!(
                    "anchor {i} has a non-finite coordinate"
                )));
            }
        }
        Ok(Anchors { src, dst })
    }

    /// Reads SRC and DST from two point files (CSV `x,y`, `.tem`, `.pts`,
    /// or a one-face CSV), as `facenorm map` does.
    pub fn from_files(from: &Path, to: &Path) -> Result<Self> {
        let s = read_shape(from)?;
        let d = read_shape(to)?;
        if s.len() != d.len() {
            return Err(Error::Invalid(format!(
                "{} has {} points but {} has {}: they must correspond one to one",
                from.display(),
                s.len(),
                to.display(),
                d.len()
            )));
        }
        Anchors::new(s.points, d.points)
    }

    /// Reads a pairs CSV: a header naming `x,y,u,v` (any order, other
    /// columns ignored; without a header the first four columns are taken
    /// as `x,y,u,v`), one anchor per row: `(x, y)` moves to `(u, v)`.
    /// Errors name the file and line.
    pub fn read_pairs(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::parse_pairs(&text, path)
    }

    /// Parses the text of a pairs CSV (see [`Anchors::read_pairs`]);
    /// `path` names it in errors.
    pub fn parse_pairs(text: &str, path: &Path) -> Result<Self> {
        let mut cols: Option<[usize; 4]> = None;
        let (mut src, mut dst) = (Vec::new(), Vec::new());
        for (i, line) in text.lines().enumerate() {
            let at = || Location::line(path, i + 1);
            let t = line.trim();
            if t.is_empty() || t.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = t.split(',').map(str::trim).collect();
            if cols.is_none() {
                if fields.first().is_some_and(|f| f.parse::<f64>().is_err()) {
                    let find = |name: &str| {
                        fields
                            .iter()
                            .position(|f| f.eq_ignore_ascii_case(name))
                            .ok_or_else(|| {
                                Error::parse(
                                    at(),
                                    format!("pairs header has no '{name}' column: {PAIRS_FILE}"),
                                )
                            })
                    };
                    cols = Some([find("x")?, find("y")?, find("u")?, find("v")?]);
                    continue;
                }
                cols = Some([0, 1, 2, 3]);
            }
            let c = cols.unwrap_or([0, 1, 2, 3]);
            let mut v = [0.0; 4];
            for (k, &j) in c.iter().enumerate() {
                let name = ["x", "y", "u", "v"][k];
                let f = fields.get(j).ok_or_else(|| {
                    Error::parse(
                        at(),
                        format!(
                            "missing column {name} (the line has {} field(s)): {PAIRS_FILE}",
                            fields.len()
                        ),
                    )
                })?;
                v[k] = match f.parse::<f64>() {
                    Ok(x) if x.is_finite() => x,
                    _ => {
                        return Err(Error::parse(
                            at(),
                            format!("{name} '{f}' is not a finite number"),
                        ))
                    }
                };
            }
            src.push(Point::new(v[0], v[1]));
            dst.push(Point::new(v[2], v[3]));
        }
        if src.is_empty() {
            return Err(Error::parse(Location::file(path), "no anchor pairs"));
        }
        Anchors::new(src, dst)
    }

    /// Number of anchors.
    pub fn len(&self) -> usize {
        self.src.len()
    }

    /// True when there are no anchors (never for a constructed set).
    pub fn is_empty(&self) -> bool {
        self.src.is_empty()
    }

    /// The anchors moved a fraction `t` of the way: `dst_t = src + t·(dst − src)`.
    pub fn partway(&self, t: f64) -> Anchors {
        Anchors {
            src: self.src.clone(),
            dst: self
                .src
                .iter()
                .zip(&self.dst)
                .map(|(s, d)| s + (d - s) * t)
                .collect(),
        }
    }

    /// Largest distance an anchor moves.
    pub fn max_move(&self) -> f64 {
        self.src
            .iter()
            .zip(&self.dst)
            .map(|(s, d)| (d - s).norm())
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_with_header_in_any_order() {
        let a = Anchors::parse_pairs("u,v,x,y\n1,2,3,4\n5,6,7,8\n", Path::new("p.csv")).unwrap();
        assert_eq!(a.src, vec![Point::new(3.0, 4.0), Point::new(7.0, 8.0)]);
        assert_eq!(a.dst, vec![Point::new(1.0, 2.0), Point::new(5.0, 6.0)]);
    }

    #[test]
    fn pairs_without_header() {
        let a = Anchors::parse_pairs("1,2,3,4\n", Path::new("p.csv")).unwrap();
        assert_eq!(a.dst[0], Point::new(3.0, 4.0));
    }

    #[test]
    fn pairs_errors_name_the_line() {
        let e = Anchors::parse_pairs("x,y,u,v\n1,2,3,4\n1,2,nan,4\n", Path::new("p.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("p.csv:3") && e.contains("u 'nan'"), "{e}");
        let e = Anchors::parse_pairs("x,y,u\n", Path::new("p.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("p.csv:1") && e.contains("'v'"), "{e}");
        // A .tem given as a pairs file: its first line is a point count.
        let e = Anchors::parse_pairs("189\n1 2\n", Path::new("f.tem"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("f.tem:1") && e.contains("columns x,y,u,v") && e.contains("--from"),
            "{e}"
        );
        assert!(Anchors::parse_pairs("x,y,u,v\n", Path::new("p.csv")).is_err());
    }

    #[test]
    fn partway_interpolates() {
        let a = Anchors::new(vec![Point::new(0.0, 0.0)], vec![Point::new(10.0, -4.0)]).unwrap();
        assert_eq!(a.partway(0.25).dst[0], Point::new(2.5, -1.0));
        assert_eq!(a.partway(0.0).dst, a.src);
        assert!((a.max_move() - (116.0f64).sqrt()).abs() < 1e-12);
        assert!(Anchors::new(vec![], vec![]).is_err());
        assert!(Anchors::new(vec![Point::new(0.0, 0.0)], vec![]).is_err());
    }
}
