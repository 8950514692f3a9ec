//! Generalised Procrustes analysis: the mean shape of a set of faces.

use crate::error::{Error, Result};
use crate::landmarks::{Point, Shape};
use crate::transform::Affine2;
use nalgebra::Vector2;

/// Centres a shape at the origin and scales it to unit centroid size
/// (root of the summed squared distances to the centroid).
pub fn normalise(shape: &Shape) -> Result<Shape> {
    let n = shape.len().max(1) as f64;
    let c = shape
        .points
        .iter()
        .fold(Vector2::zeros(), |s, p| s + p.coords)
        / n;
    let size = shape
        .points
        .iter()
        .map(|p| (p.coords - c).norm_squared())
        .sum::<f64>()
        .sqrt();
    if !(size > 0.0 && size.is_finite()) {
        return Err(Error::Degenerate(
            "shape has zero size: all its points coincide".into(),
        ));
    }
    Ok(Shape::new(
        shape
            .points
            .iter()
            .map(|p| Point::from((p.coords - c) / size))
            .collect(),
    ))
}

/// The generalised-Procrustes mean of `shapes` (all with the same number of
/// points): every shape is aligned to the current mean by a least-squares
/// similarity, the aligned shapes are averaged and the mean renormalised,
/// until the mean moves by less than 1e-10. The result is centred, of unit
/// centroid size, and oriented like the first shape. Deterministic: it
/// depends on the order of `shapes` only through that first orientation.
pub fn gpa_mean(shapes: &[Shape]) -> Result<Shape> {
    let first = shapes
        .first()
        .ok_or_else(|| Error::Invalid("the mean template needs at least one face".into()))?;
    let n = first.len();
    if let Some(bad) = shapes.iter().find(|s| s.len() != n) {
        return Err(Error::Invalid(format!(
            "the mean template needs faces with the same number of points ({n}), found one with {}",
            bad.len()
        )));
    }
    let normed: Vec<Shape> = shapes.iter().map(normalise).collect::<Result<_>>()?;
    let mut mean = normed[0].clone();
    for _ in 0..100 {
        let mut acc = vec![Vector2::zeros(); n];
        for s in &normed {
            let t = Affine2::fit_similarity(&s.points, &mean.points)?;
            for (a, p) in acc.iter_mut().zip(&s.points) {
                *a += t.apply(*p).coords;
            }
        }
        let next = Shape::new(
            acc.into_iter()
                .map(|v| Point::from(v / normed.len() as f64))
                .collect(),
        );
        let next = normalise(&next)?;
        // Keep the orientation of the first shape, so the mean does not drift.
        let t = Affine2::fit_similarity(&next.points, &normed[0].points)?;
        let r = t.linear() / t.scale();
        let next = Shape::new(
            next.points
                .iter()
                .map(|p| Point::from(r * p.coords))
                .collect(),
        );
        let moved = next
            .points
            .iter()
            .zip(&mean.points)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        mean = next;
        if moved < 1e-10 {
            break;
        }
    }
    Ok(mean)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_of_similar_copies_is_the_shape() {
        let base = Shape::new(vec![
            Point::new(0.0, 0.0),
            Point::new(4.0, 0.0),
            Point::new(2.0, 3.0),
            Point::new(1.0, 5.0),
        ]);
        let copies: Vec<Shape> = (0..5)
            .map(|k| {
                let a = 0.3 * k as f64;
                let s = 1.0 + k as f64;
                Shape::new(
                    base.points
                        .iter()
                        .map(|p| {
                            Point::new(
                                s * (a.cos() * p.x - a.sin() * p.y) + 10.0 * k as f64,
                                s * (a.sin() * p.x + a.cos() * p.y) - 3.0,
                            )
                        })
                        .collect(),
                )
            })
            .collect();
        let mean = gpa_mean(&copies).unwrap();
        let want = normalise(&base).unwrap();
        for (a, b) in mean.points.iter().zip(&want.points) {
            assert!((a - b).norm() < 1e-9, "{a} vs {b}");
        }
    }

    #[test]
    fn rejects_mixed_counts_and_empty() {
        let a = Shape::new(vec![
            Point::new(0.0, 0.0),
            Point::new(1.0, 0.0),
            Point::new(0.0, 1.0),
        ]);
        let b = Shape::new(vec![Point::new(0.0, 0.0), Point::new(1.0, 0.0)]);
        assert!(gpa_mean(&[a, b]).is_err());
        assert!(gpa_mean(&[]).is_err());
    }
}
