//! Point selections: which landmarks drive an alignment.
//!
//! A selection is a list of items; each item is one landmark or the mean of
//! several (`mean(36-41)` is the centre of an iBUG eye). The same selection is
//! applied to the template and to every face, so derived points such as a
//! mouth centre need no extra landmark. Syntax, items separated by commas or
//! spaces: `5` (one point), `2-9` (a range, expanded to single points),
//! `mean(36-41)` or `36+37+38` (the mean of those points).

use crate::error::{Error, Result};
use crate::landmarks::{Point, Shape};

/// One selected point: the mean of the listed landmark indices.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Item(pub Vec<usize>);

/// An ordered list of selected (possibly derived) points.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Selection {
    /// The items, in order.
    pub items: Vec<Item>,
}

impl Selection {
    /// Every point of an `n`-point shape, in order.
    pub fn all(n: usize) -> Self {
        Selection {
            items: (0..n).map(|i| Item(vec![i])).collect(),
        }
    }

    /// Number of selected points.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when nothing is selected.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Parses the selection syntax described in the module docs.
    pub fn parse(text: &str) -> Result<Self> {
        // A comma with nothing before or after it (`0,,1`, `,5`, `5,`) is
        // a mistake to report, not a separator to skip.
        let empty = || Error::Invalid(format!("point selection '{text}': an empty item"));
        let mut items = Vec::new();
        let mut rest = text.trim();
        let mut first = true;
        loop {
            let sep = rest
                .find(|c: char| c != ',' && !c.is_whitespace())
                .unwrap_or(rest.len());
            let commas = rest[..sep].matches(',').count();
            rest = &rest[sep..];
            if commas > 1 || (commas == 1 && (first || rest.is_empty())) {
                return Err(empty());
            }
            if rest.is_empty() {
                break;
            }
            first = false;
            if let Some(inner) = rest.strip_prefix("mean(") {
                let end = inner.find(')').ok_or_else(|| {
                    Error::Invalid(format!("point selection '{text}': unclosed 'mean('"))
                })?;
                let mut idx = Vec::new();
                let parts: Vec<&str> = inner[..end].split([',', '+']).collect();
                for part in &parts {
                    if part.trim().is_empty() && parts.len() > 1 {
                        return Err(empty());
                    }
                    for tok in part.split_whitespace() {
                        idx.extend(parse_range(tok, text)?);
                    }
                }
                if idx.is_empty() {
                    return Err(Error::Invalid(format!(
                        "point selection '{text}': empty 'mean()'"
                    )));
                }
                items.push(Item(idx));
                rest = &inner[end + 1..];
            } else {
                let end = rest
                    .find(|c: char| c == ',' || c.is_whitespace())
                    .unwrap_or(rest.len());
                let tok = &rest[..end];
                if tok.contains('+') {
                    let mut idx = Vec::new();
                    for t in tok.split('+') {
                        idx.extend(parse_range(t, text)?);
                    }
                    items.push(Item(idx));
                } else {
                    items.extend(parse_range(tok, text)?.into_iter().map(|i| Item(vec![i])));
                }
                rest = &rest[end..];
            }
        }
        if items.is_empty() {
            return Err(Error::Invalid(format!(
                "point selection '{text}' selects no points"
            )));
        }
        Ok(Selection { items })
    }

    /// The largest landmark index used, if any.
    pub fn max_index(&self) -> Option<usize> {
        self.items.iter().flat_map(|i| i.0.iter().copied()).max()
    }

    /// Checks that every index exists in an `n`-point shape.
    pub fn check(&self, n: usize, what: &str) -> Result<()> {
        match self.max_index() {
            Some(m) if m >= n => Err(Error::Invalid(format!(
                "point selection uses landmark {m}, but {what} has only {n} points (0..{})",
                n.saturating_sub(1)
            ))),
            _ => Ok(()),
        }
    }

    /// Applies the selection to a shape. The shape must have enough points
    /// (see [`Selection::check`]).
    pub fn apply(&self, shape: &Shape) -> Result<Vec<Point>> {
        self.check(shape.len(), "the shape")?;
        Ok(self
            .items
            .iter()
            .map(|item| {
                let mut s = nalgebra::Vector2::zeros();
                for &i in &item.0 {
                    s += shape.points[i].coords;
                }
                Point::from(s / item.0.len() as f64)
            })
            .collect())
    }

    /// Writes the selection back in its own syntax.
    pub fn to_text(&self) -> String {
        self.items
            .iter()
            .map(|it| match it.0.as_slice() {
                [i] => i.to_string(),
                many => format!(
                    "mean({})",
                    many.iter()
                        .map(|i| i.to_string())
                        .collect::<Vec<_>>()
                        .join(" ")
                ),
            })
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// Most points one range of a selection may name.
const MAX_RANGE: usize = 100_000;

fn parse_range(tok: &str, whole: &str) -> Result<Vec<usize>> {
    let bad = || {
        Error::Invalid(format!(
            "point selection '{whole}': '{tok}' is not an index or a range like 2-9"
        ))
    };
    if let Some((a, b)) = tok.split_once('-') {
        let a: usize = a.trim().parse().map_err(|_| bad())?;
        let b: usize = b.trim().parse().map_err(|_| bad())?;
        if b < a {
            return Err(bad());
        }
        // Checked here, before the range is built: the point count is
        // checked later, and `0-99999999999` would exhaust memory first.
        if b - a >= MAX_RANGE {
            return Err(Error::Invalid(format!(
                "point selection '{whole}': the range '{tok}' has {} points; \
                 no landmark scheme has more than {MAX_RANGE}",
                (b - a).saturating_add(1)
            )));
        }
        Ok((a..=b).collect())
    } else {
        Ok(vec![tok.trim().parse().map_err(|_| bad())?])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_indices_ranges_and_means() {
        let s = Selection::parse("0, 1 5-7 mean(36-38) 48+54").unwrap();
        assert_eq!(
            s.items,
            vec![
                Item(vec![0]),
                Item(vec![1]),
                Item(vec![5]),
                Item(vec![6]),
                Item(vec![7]),
                Item(vec![36, 37, 38]),
                Item(vec![48, 54])
            ]
        );
        assert_eq!(Selection::parse(&s.to_text()).unwrap(), s);
    }

    #[test]
    fn huge_ranges_are_refused_before_they_are_built() {
        let e = Selection::parse("0-99999999999").unwrap_err().to_string();
        assert!(e.contains("'0-99999999999' has 100000000000 points"), "{e}");
        assert!(Selection::parse("0-99999").is_ok());
    }

    #[test]
    fn rejects_garbage() {
        assert!(Selection::parse("eyes").is_err());
        assert!(Selection::parse("9-3").is_err());
        assert!(Selection::parse("mean(1 2").is_err());
        assert!(Selection::parse("").is_err());
        // Empty items between, before or after commas (or pluses).
        for bad in [
            "0,,1",
            "0, ,1",
            ",5",
            "5,",
            "mean(1,,2)",
            "mean(1+)",
            "3++4",
        ] {
            let e = Selection::parse(bad).unwrap_err().to_string();
            assert!(e.contains(bad), "{bad}: {e}");
        }
        assert_eq!(Selection::parse(" 0 ,1 ").unwrap().len(), 2);
    }

    #[test]
    fn applies_means() {
        let shape = Shape::new(vec![
            Point::new(0.0, 0.0),
            Point::new(2.0, 4.0),
            Point::new(10.0, 10.0),
        ]);
        let s = Selection::parse("mean(0-1) 2").unwrap();
        assert_eq!(
            s.apply(&shape).unwrap(),
            vec![Point::new(1.0, 2.0), Point::new(10.0, 10.0)]
        );
        assert!(Selection::parse("3").unwrap().apply(&shape).is_err());
    }
}
