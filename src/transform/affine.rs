//! Similarity and affine maps: `[u, v] = M · [x, y, 1]`.

use crate::error::{Error, Result};
use crate::landmarks::Point;
use nalgebra::Matrix2;

/// A 2×3 affine matrix `M`, `dst = M · [x, y, 1]`. Similarities are the
/// affine maps whose linear part is a scaled rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine2 {
    /// Row-major 2×3 matrix: `[[a, b, tx], [c, d, ty]]`.
    pub m: [[f64; 3]; 2],
}

/// Relative size below which a point set's spread counts as zero
/// (all points coincident) or as one-dimensional (collinear): the ratio of
/// the smallest to the largest singular value of the centred coordinates.
/// At 1e-10 the least-squares fit would lose about 6 of its 16 digits.
const SPREAD_RTOL: f64 = 1e-10;

impl Affine2 {
    /// The identity map.
    pub fn identity() -> Self {
        Affine2 {
            m: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        }
    }

    /// The translation by `(dx, dy)`.
    pub fn translation(dx: f64, dy: f64) -> Self {
        Affine2 {
            m: [[1.0, 0.0, dx], [0.0, 1.0, dy]],
        }
    }

    /// Uniform scaling by `s` about the origin.
    pub fn scaling(s: f64) -> Self {
        Affine2 {
            m: [[s, 0.0, 0.0], [0.0, s, 0.0]],
        }
    }

    /// Rotation by `theta` radians about the origin. With y pointing down
    /// (DESIGN.md §2) a positive angle turns clockwise on screen.
    pub fn rotation_by(theta: f64) -> Self {
        let (s, c) = theta.sin_cos();
        Affine2 {
            m: [[c, -s, 0.0], [s, c, 0.0]],
        }
    }

    /// Maps a point.
    #[inline]
    pub fn apply(&self, p: Point) -> Point {
        let m = &self.m;
        Point::new(
            m[0][0] * p.x + m[0][1] * p.y + m[0][2],
            m[1][0] * p.x + m[1][1] * p.y + m[1][2],
        )
    }

    /// The linear part.
    pub fn linear(&self) -> Matrix2<f64> {
        Matrix2::new(self.m[0][0], self.m[0][1], self.m[1][0], self.m[1][1])
    }

    /// The determinant of the linear part (negative for a reflection).
    pub fn det(&self) -> f64 {
        self.m[0][0] * self.m[1][1] - self.m[0][1] * self.m[1][0]
    }

    /// The scale of a similarity, `√|det|`. For a general affine map this is
    /// its area scale factor's square root.
    pub fn scale(&self) -> f64 {
        self.det().abs().sqrt()
    }

    /// The rotation angle of a similarity in radians, in `(−π, π]`:
    /// `atan2(c − b, a + d)` for `M = [[a, b, ·], [c, d, ·]]`. For a general
    /// affine map this is the angle of the closest similarity.
    pub fn rotation(&self) -> f64 {
        let m = &self.m;
        (m[1][0] - m[0][1]).atan2(m[0][0] + m[1][1])
    }

    /// `self ∘ first`: the map `x ↦ self(first(x))` (apply `first`, then `self`).
    pub fn compose(&self, first: &Affine2) -> Affine2 {
        let a = &self.m;
        let b = &first.m;
        let mut m = [[0.0; 3]; 2];
        for (mi, ai) in m.iter_mut().zip(a) {
            for j in 0..2 {
                mi[j] = ai[0] * b[0][j] + ai[1] * b[1][j];
            }
            mi[2] = ai[0] * b[0][2] + ai[1] * b[1][2] + ai[2];
        }
        Affine2 { m }
    }

    /// `self` first, then `next`: `x ↦ next(self(x))` (the order of
    /// [`super::Transform::then`]).
    pub fn then(&self, next: &Affine2) -> Affine2 {
        next.compose(self)
    }

    /// The inverse map. Fails with [`Error::Degenerate`] when the linear part
    /// is singular: `|det| ≤ ε · ‖L‖²_F` (ε the f64 machine epsilon), or not finite.
    pub fn inverse(&self) -> Result<Affine2> {
        let m = &self.m;
        let det = self.det();
        let norm2 = m[0][0] * m[0][0] + m[0][1] * m[0][1] + m[1][0] * m[1][0] + m[1][1] * m[1][1];
        if !det.is_finite() || det.abs() <= f64::EPSILON * norm2 || norm2 == 0.0 {
            return Err(Error::Degenerate(format!(
                "affine map {:?} is not invertible (determinant {det:e})",
                self.m
            )));
        }
        let (a, b, c, d) = (m[1][1] / det, -m[0][1] / det, -m[1][0] / det, m[0][0] / det);
        Ok(Affine2 {
            m: [
                [a, b, -(a * m[0][2] + b * m[1][2])],
                [c, d, -(c * m[0][2] + d * m[1][2])],
            ],
        })
    }

    /// Root-mean-square residual `√(mean |M·src_i − dst_i|²)` in pixels.
    /// Fails on mismatched lengths or empty input.
    pub fn rms(&self, src: &[Point], dst: &[Point]) -> Result<f64> {
        check_pairs(src, dst, 1, "an rms residual")?;
        let ss: f64 = src
            .iter()
            .zip(dst)
            .map(|(s, d)| (self.apply(*s) - d).norm_squared())
            .sum();
        Ok((ss / src.len() as f64).sqrt())
    }

    /// Least-squares similarity (Umeyama, never a reflection); exact from 2 points.
    ///
    /// In 2-D the scaled rotations `[[a, −b], [b, a]]` form a linear space, so
    /// the least-squares fit over them has a closed form on centred points:
    /// `a = Σ(x·u + y·v)/Σ|x|²`, `b = Σ(x·v − y·u)/Σ|x|²`; this equals
    /// Umeyama's solution with its reflection correction.
    ///
    /// Errors ([`Error::Degenerate`]): fewer than 2 points, mismatched
    /// lengths, non-finite coordinates, all source points coincident, a
    /// fit of zero scale (all targets coincident), or coordinates so large
    /// that the fit overflows.
    pub fn fit_similarity(src: &[Point], dst: &[Point]) -> Result<Self> {
        check_pairs(src, dst, 2, "a similarity")?;
        let (ms, md) = (mean(src), mean(dst));
        let (mut sxx, mut sa, mut sb, mut dyy) = (0.0, 0.0, 0.0, 0.0);
        for (s, d) in src.iter().zip(dst) {
            let (x, y) = (s.x - ms.x, s.y - ms.y);
            let (u, v) = (d.x - md.x, d.y - md.y);
            sxx += x * x + y * y;
            dyy += u * u + v * v;
            sa += x * u + y * v;
            sb += x * v - y * u;
        }
        if ![sxx, dyy, sa, sb].iter().all(|v| v.is_finite()) {
            return Err(Error::Degenerate(format!(
                "least-squares similarity overflows: coordinates too large (sums of squares {sxx:e} and {dyy:e})"
            )));
        }
        if sxx <= coincident_threshold(src, ms) {
            return Err(Error::Degenerate(format!(
                "all {} source points coincide at ({:.2}, {:.2}): a similarity needs two distinct points",
                src.len(),
                ms.x,
                ms.y
            )));
        }
        if dyy <= coincident_threshold(dst, md) {
            return Err(Error::Degenerate(format!(
                "all {} target points coincide at ({:.2}, {:.2}): the similarity would have zero scale",
                dst.len(),
                md.x,
                md.y
            )));
        }
        let (a, b) = (sa / sxx, sb / sxx);
        // The fitted part of the targets' spread is (a² + b²)·Σ|x|² ≤ Σ|u|²;
        // essentially none of it means the best similarity collapses.
        if (a * a + b * b) * sxx <= 1e-20 * dyy {
            return Err(Error::Degenerate(format!(
                "least-squares similarity has zero scale: the targets' spread is uncorrelated with the sources' (a = {a:e}, b = {b:e})"
            )));
        }
        let tx = md.x - (a * ms.x - b * ms.y);
        let ty = md.y - (b * ms.x + a * ms.y);
        let fit = Affine2 {
            m: [[a, -b, tx], [b, a, ty]],
        };
        fit.check_finite_on(src, "least-squares similarity")?;
        Ok(fit)
    }

    /// Least-squares affine (ordinary least squares on the targets); exact
    /// from 3 points in general position. Solved by a column-pivoted QR
    /// factorisation of the centred source coordinates (no normal equations,
    /// so near-collinear input loses no more accuracy than it must).
    ///
    /// Errors ([`Error::Degenerate`]): fewer than 3 points, mismatched
    /// lengths, non-finite coordinates, all source points coincident, or all
    /// source points on one line (collinear: smallest singular value of the
    /// centred coordinates below 1e-10 of the largest), or coordinates so
    /// large that the fit overflows.
    pub fn fit_affine(src: &[Point], dst: &[Point]) -> Result<Self> {
        check_pairs(src, dst, 3, "an affine map")?;
        let n = src.len();
        let qr = CentredQr::new(src);
        let ms = qr.mean;
        if !qr.r11.is_finite() {
            return Err(Error::Degenerate(format!(
                "affine least squares overflows: source coordinates too large (spread {:e})",
                qr.r11
            )));
        }
        match qr.spread(src) {
            Spread::General => {}
            Spread::Coincident(_) => {
                return Err(Error::Degenerate(format!(
                    "all {n} source points coincide at ({:.2}, {:.2}): an affine map needs three points not on one line",
                    ms.x, ms.y
                )));
            }
            Spread::Collinear((i, j)) => {
                return Err(Error::Degenerate(format!(
                    "all {n} source points are collinear (on the line through points {i} ({:.2}, {:.2}) and {j} ({:.2}, {:.2})): an affine map needs three points not on one line",
                    src[i].x, src[i].y, src[j].x, src[j].y
                )));
            }
        }
        let md = mean(dst);
        let (a, b) = qr.solve(dst.iter().map(|d| d.x - md.x));
        let (c, d) = qr.solve(dst.iter().map(|d| d.y - md.y));
        let m = [
            [a, b, md.x - (a * ms.x + b * ms.y)],
            [c, d, md.y - (c * ms.x + d * ms.y)],
        ];
        let fit = Affine2 { m };
        fit.check_finite_on(src, "affine least squares")?;
        Ok(fit)
    }

    /// A fit from finite points can still overflow (sums of squares of
    /// coordinates near f64::MAX): the matrix, and the map at every source
    /// point, must be finite.
    fn check_finite_on(&self, src: &[Point], what: &str) -> Result<()> {
        if self.m.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::Degenerate(format!(
                "{what} gave a non-finite matrix (coordinates too large?)"
            )));
        }
        if let Some((i, p)) = src.iter().enumerate().find(|(_, p)| {
            let q = self.apply(**p);
            !(q.x.is_finite() && q.y.is_finite())
        }) {
            return Err(Error::Degenerate(format!(
                "{what} overflows at source point {i} ({:e}, {:e}): coordinates too large",
                p.x, p.y
            )));
        }
        Ok(())
    }
}

/// Common checks of a point correspondence: equal lengths, at least `min`
/// points, all coordinates finite.
pub(crate) fn check_pairs(src: &[Point], dst: &[Point], min: usize, what: &str) -> Result<()> {
    if src.len() != dst.len() {
        return Err(Error::Degenerate(format!(
            "{what} needs as many targets as sources: got {} source and {} target points",
            src.len(),
            dst.len()
        )));
    }
    if src.len() < min {
        return Err(Error::Degenerate(format!(
            "{what} needs at least {min} point pairs, got {}",
            src.len()
        )));
    }
    check_finite(src, "source point")?;
    check_finite(dst, "target point")
}

/// Fails on the first point of `pts` (called `name` in the message) that
/// is not finite.
pub(crate) fn check_finite(pts: &[Point], name: &str) -> Result<()> {
    match pts
        .iter()
        .position(|p| !(p.x.is_finite() && p.y.is_finite()))
    {
        Some(i) => Err(Error::Degenerate(format!(
            "{name} {i} is not finite: ({}, {})",
            pts[i].x, pts[i].y
        ))),
        None => Ok(()),
    }
}

/// Thin QR factorisation `X P = Q R` of the centred n×2 coordinates `X`,
/// with column pivoting (`P` puts the longer column first), by Gram–Schmidt
/// with one re-orthogonalisation: accurate for two columns.
struct CentredQr {
    /// The centroid that was subtracted.
    mean: Point,
    /// Rows of Q (q2 is 0 where r22 = 0).
    q: Vec<[f64; 2]>,
    r11: f64,
    r12: f64,
    r22: f64,
    /// Whether the columns were swapped (y first).
    swap: bool,
}

impl CentredQr {
    fn new(pts: &[Point]) -> Self {
        let mean = mean(pts);
        let (mut sxx, mut syy) = (0.0, 0.0);
        for p in pts {
            sxx += (p.x - mean.x) * (p.x - mean.x);
            syy += (p.y - mean.y) * (p.y - mean.y);
        }
        let swap = syy > sxx;
        let col = |p: &Point| {
            let (x, y) = (p.x - mean.x, p.y - mean.y);
            if swap {
                (y, x)
            } else {
                (x, y)
            }
        };
        let r11 = if swap { syy } else { sxx }.sqrt();
        let mut q: Vec<[f64; 2]> = Vec::with_capacity(pts.len());
        let (mut r12, mut r22) = (0.0, 0.0);
        if r11 > 0.0 {
            for p in pts {
                q.push([col(p).0 / r11, col(p).1]);
            }
            // Twice-is-enough orthogonalisation of the second column.
            for _ in 0..2 {
                let s: f64 = q.iter().map(|r| r[0] * r[1]).sum();
                r12 += s;
                for r in &mut q {
                    r[1] -= s * r[0];
                }
            }
            r22 = q.iter().map(|r| r[1] * r[1]).sum::<f64>().sqrt();
            for r in &mut q {
                r[1] = if r22 > 0.0 { r[1] / r22 } else { 0.0 };
            }
        }
        CentredQr {
            mean,
            q,
            r11,
            r12,
            r22,
            swap,
        }
    }

    /// The two singular values of the centred coordinates, largest first
    /// (those of the 2×2 R).
    fn singular_values(&self) -> (f64, f64) {
        let f = self.r11 * self.r11 + self.r12 * self.r12 + self.r22 * self.r22;
        let det = (self.r11 * self.r22).abs();
        let smax = (0.5 * (f + (f * f - 4.0 * det * det).max(0.0).sqrt())).sqrt();
        // σmin from the determinant: accurate even when tiny.
        let smin = if smax > 0.0 { det / smax } else { 0.0 };
        (smax, smin)
    }

    fn spread(&self, pts: &[Point]) -> Spread {
        let (smax, smin) = self.singular_values();
        if smax * smax <= coincident_threshold(pts, self.mean) {
            Spread::Coincident(self.mean)
        } else if smin <= SPREAD_RTOL * smax {
            Spread::Collinear(extreme_pair(pts))
        } else {
            Spread::General
        }
    }

    /// Least-squares `(lx, ly)` with `y_i ≈ lx·(x_i − mx) + ly·(y_i − my)`
    /// for a (centred) column `y`. Only for a `General` spread.
    fn solve(&self, y: impl Iterator<Item = f64>) -> (f64, f64) {
        let (mut z1, mut z2) = (0.0, 0.0);
        for (r, v) in self.q.iter().zip(y) {
            z1 += r[0] * v;
            z2 += r[1] * v;
        }
        let l2 = z2 / self.r22;
        let l1 = (z1 - self.r12 * l2) / self.r11;
        if self.swap {
            (l2, l1)
        } else {
            (l1, l2)
        }
    }
}

/// Classifies the spread of a point set (n ≥ 1, finite) for messages:
/// `Coincident` when all points coincide to rounding, `Collinear` when the
/// smallest singular value of the centred coordinates is below 1e-10 of the
/// largest, `General` otherwise.
pub(crate) fn spread(pts: &[Point]) -> Spread {
    CentredQr::new(pts).spread(pts)
}

/// See [`spread`].
pub(crate) enum Spread {
    /// All points at this mean position.
    Coincident(Point),
    /// On one line; the two given points are far apart on it.
    Collinear((usize, usize)),
    /// Spanning the plane.
    General,
}

/// The centroid (assumes a non-empty slice).
pub(crate) fn mean(pts: &[Point]) -> Point {
    let (sx, sy) = pts
        .iter()
        .fold((0.0, 0.0), |(sx, sy), p| (sx + p.x, sy + p.y));
    let n = pts.len().max(1) as f64;
    Point::new(sx / n, sy / n)
}

/// Sum of squared centred norms below which points count as coincident:
/// relative to the coordinates' magnitude (rounding in the centring itself).
fn coincident_threshold(pts: &[Point], m: Point) -> f64 {
    let scale = m.x.abs().max(m.y.abs()).max(1.0);
    let e = 64.0 * f64::EPSILON * scale;
    e * e * pts.len() as f64
}

/// The two points furthest apart along the principal axis (for messages).
pub(crate) fn extreme_pair(pts: &[Point]) -> (usize, usize) {
    // A cheap stand-in for the diameter: extremes of x + y or x − y,
    // whichever spans more.
    let key = |f: &dyn Fn(&Point) -> f64| {
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in pts.iter().enumerate() {
            if f(p) < f(&pts[lo]) {
                lo = i;
            }
            if f(p) > f(&pts[hi]) {
                hi = i;
            }
        }
        (lo, hi, f(&pts[hi]) - f(&pts[lo]))
    };
    let a = key(&|p| p.x + p.y);
    let b = key(&|p| p.x - p.y);
    let (lo, hi, _) = if a.2 >= b.2 { a } else { b };
    (lo.min(hi), lo.max(hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(v: &[(f64, f64)]) -> Vec<Point> {
        v.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    fn close(a: &Affine2, b: &Affine2, tol: f64) -> bool {
        a.m.iter()
            .flatten()
            .zip(b.m.iter().flatten())
            .all(|(x, y)| (x - y).abs() <= tol)
    }

    fn degenerate_msg(r: Result<Affine2>) -> String {
        match r {
            Err(Error::Degenerate(m)) => m,
            other => panic!("expected Degenerate, got {other:?}"),
        }
    }

    #[test]
    fn similarity_from_two_points_is_exact() {
        let truth = Affine2::translation(5.0, -3.0)
            .compose(&Affine2::rotation_by(0.3))
            .compose(&Affine2::scaling(1.7));
        let src = pts(&[(10.0, 20.0), (50.0, 80.0)]);
        let dst: Vec<Point> = src.iter().map(|p| truth.apply(*p)).collect();
        let fit = Affine2::fit_similarity(&src, &dst).unwrap();
        assert!(close(&fit, &truth, 1e-12), "{fit:?} vs {truth:?}");
        assert!((fit.scale() - 1.7).abs() < 1e-12);
        assert!((fit.rotation() - 0.3).abs() < 1e-12);
        assert!(fit.rms(&src, &dst).unwrap() < 1e-12);
    }

    #[test]
    fn similarity_never_reflects() {
        let src = pts(&[(0.0, 0.0), (10.0, 0.0), (0.0, 5.0), (7.0, 9.0)]);
        let dst: Vec<Point> = src.iter().map(|p| Point::new(p.x, -p.y + 3.0)).collect();
        let fit = Affine2::fit_similarity(&src, &dst).unwrap();
        assert!(fit.det() > 0.0, "{fit:?}");
    }

    #[test]
    fn similarity_errors() {
        let two = pts(&[(1.0, 1.0), (2.0, 2.0)]);
        let msg = degenerate_msg(Affine2::fit_similarity(&two[..1], &two[..1]));
        assert!(msg.contains("at least 2"), "{msg}");
        let msg = degenerate_msg(Affine2::fit_similarity(&two, &two[..1]));
        assert!(msg.contains("2 source and 1 target"), "{msg}");
        let same = pts(&[(3.0, 4.0), (3.0, 4.0), (3.0, 4.0)]);
        let msg = degenerate_msg(Affine2::fit_similarity(&same, &two_plus(&two)));
        assert!(msg.contains("coincide at (3.00, 4.00)"), "{msg}");
        let msg = degenerate_msg(Affine2::fit_similarity(
            &two,
            &pts(&[(5.0, 5.0), (5.0, 5.0)]),
        ));
        assert!(
            msg.contains("zero scale") && msg.contains("coincide at (5.00, 5.00)"),
            "{msg}"
        );
        // Targets a reflection-symmetric arrangement cancels: a = b = 0.
        let cross = pts(&[(-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)]);
        let flip = pts(&[(-1.0, 0.0), (1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]);
        let msg = degenerate_msg(Affine2::fit_similarity(&cross, &flip));
        assert!(msg.contains("zero scale"), "{msg}");
        let nan = pts(&[(1.0, f64::NAN), (2.0, 2.0)]);
        let msg = degenerate_msg(Affine2::fit_similarity(&nan, &two));
        assert!(msg.contains("source point 0 is not finite"), "{msg}");
    }

    fn two_plus(two: &[Point]) -> Vec<Point> {
        let mut v = two.to_vec();
        v.push(Point::new(9.0, 1.0));
        v
    }

    #[test]
    fn affine_from_three_points_is_exact() {
        let truth = Affine2 {
            m: [[1.2, 0.3, -4.0], [-0.2, 0.9, 7.0]],
        };
        let src = pts(&[(0.0, 0.0), (100.0, 10.0), (30.0, 90.0)]);
        let dst: Vec<Point> = src.iter().map(|p| truth.apply(*p)).collect();
        let fit = Affine2::fit_affine(&src, &dst).unwrap();
        assert!(close(&fit, &truth, 1e-12), "{fit:?}");
    }

    #[test]
    fn affine_errors() {
        let line = pts(&[(0.0, 100.0), (40.0, 125.0), (80.0, 150.0), (200.0, 225.0)]);
        let msg = degenerate_msg(Affine2::fit_affine(&line, &line));
        assert!(
            msg.contains("collinear") && msg.contains("points 0 (0.00, 100.00) and 3"),
            "{msg}"
        );
        let msg = degenerate_msg(Affine2::fit_affine(&line[..2], &line[..2]));
        assert!(msg.contains("at least 3"), "{msg}");
        let same = pts(&[(3.0, 4.0); 4]);
        let msg = degenerate_msg(Affine2::fit_affine(&same, &line));
        assert!(msg.contains("coincide"), "{msg}");
        let msg = degenerate_msg(Affine2::fit_affine(&line, &line[..3]));
        assert!(msg.contains("4 source and 3 target"), "{msg}");
        let mut inf = line.clone();
        inf[2].x = f64::INFINITY;
        let msg = degenerate_msg(Affine2::fit_affine(&line, &inf));
        assert!(msg.contains("target point 2 is not finite"), "{msg}");
    }

    #[test]
    fn inverse_and_compose() {
        let a = Affine2 {
            m: [[1.2, 0.3, -4.0], [-0.2, 0.9, 7.0]],
        };
        let b = Affine2 {
            m: [[0.5, -1.0, 2.0], [2.0, 0.1, -3.0]],
        };
        let p = Point::new(3.0, -8.0);
        let ab = a.compose(&b);
        assert!((ab.apply(p) - a.apply(b.apply(p))).norm() < 1e-12);
        assert!((b.then(&a).apply(p) - ab.apply(p)).norm() < 1e-12);
        let ai = a.inverse().unwrap();
        assert!(close(&ai.compose(&a), &Affine2::identity(), 1e-12));
        assert!(close(&a.compose(&ai), &Affine2::identity(), 1e-12));
        let flat = Affine2 {
            m: [[1.0, 2.0, 0.0], [2.0, 4.0, 1.0]],
        };
        let msg = degenerate_msg(flat.inverse());
        assert!(msg.contains("not invertible"), "{msg}");
        assert!(Affine2::scaling(0.0).inverse().is_err());
    }

    #[test]
    fn rms_errors_on_mismatch() {
        let p = pts(&[(0.0, 0.0)]);
        assert!(Affine2::identity().rms(&p, &[]).is_err());
        assert!(Affine2::identity().rms(&[], &[]).is_err());
        let q = pts(&[(3.0, 4.0)]);
        assert!((Affine2::identity().rms(&p, &q).unwrap() - 5.0).abs() < 1e-15);
    }
}
