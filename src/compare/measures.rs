//! The numbers of a comparison: composite sharpness inside the face
//! region, per-landmark spread, and the smoothness of a map.

use crate::landmarks::{Point, Shape};
use crate::transform::Transform;
use image::DynamicImage;

/// Sharpness of a composite inside a region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sharpness {
    /// Mean gradient magnitude (central differences) of the luma, 0–255 scale.
    pub gradient: f64,
    /// Variance of the 4-neighbour Laplacian of the luma, 0–255 scale.
    pub laplacian_var: f64,
    /// Pixels measured.
    pub pixels: usize,
}

/// Rec. 709 luma of an image on the 0–255 scale, row-major.
pub fn luma(img: &DynamicImage) -> Vec<f64> {
    let rgb = img.to_rgb8();
    rgb.as_raw()
        .chunks_exact(3)
        .map(|p| 0.2126 * p[0] as f64 + 0.7152 * p[1] as f64 + 0.0722 * p[2] as f64)
        .collect()
}

/// The convex hull of `points` (Andrew's monotone chain), counter-clockwise
/// with y up (clockwise on screen); duplicates and collinear points dropped.
pub fn convex_hull(points: &[Point]) -> Vec<Point> {
    let mut p: Vec<Point> = points
        .iter()
        .copied()
        .filter(|q| q.x.is_finite() && q.y.is_finite())
        .collect();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross =
        |o: Point, a: Point, b: Point| (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
    let mut h: Vec<Point> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = h.len();
        let it: Box<dyn Iterator<Item = &Point>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in it {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
    }
    h
}

/// The pixels of a `w × h` canvas whose centres lie inside the convex hull
/// of `points`, row-major. Filled row by row from the hull's x-interval.
pub fn hull_mask(points: &[Point], w: u32, h: u32) -> Vec<bool> {
    let (w, h) = (w as usize, h as usize);
    let mut mask = vec![false; w * h];
    let hull = convex_hull(points);
    if hull.len() < 3 {
        return mask;
    }
    let n = hull.len();
    for (y, row) in mask.chunks_exact_mut(w).enumerate() {
        let yf = y as f64;
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for k in 0..n {
            let (a, b) = (hull[k], hull[(k + 1) % n]);
            if (a.y <= yf && yf <= b.y) || (b.y <= yf && yf <= a.y) {
                let x = if a.y == b.y {
                    lo = lo.min(a.x.min(b.x));
                    a.x.max(b.x)
                } else {
                    a.x + (yf - a.y) * (b.x - a.x) / (b.y - a.y)
                };
                lo = lo.min(x);
                hi = hi.max(x);
            }
        }
        if lo > hi {
            continue;
        }
        let x0 = lo.ceil().max(0.0) as usize;
        let x1 = (hi.floor() + 1.0).clamp(0.0, w as f64) as usize;
        if x0 < x1 {
            row[x0..x1].fill(true);
        }
    }
    mask
}

/// Mean gradient magnitude and Laplacian variance of `img`'s luma over the
/// pixels of `mask` whose four neighbours are inside the canvas and the mask.
pub fn sharpness(img: &DynamicImage, mask: &[bool]) -> Sharpness {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let l = luma(img);
    let (mut g, mut s, mut s2, mut n) = (0.0, 0.0, 0.0, 0usize);
    if w < 3 || h < 3 || mask.len() != w * h {
        return Sharpness {
            gradient: 0.0,
            laplacian_var: 0.0,
            pixels: 0,
        };
    }
    for y in 1..h - 1 {
        let (up, row, down) = (
            &l[(y - 1) * w..y * w],
            &l[y * w..(y + 1) * w],
            &l[(y + 1) * w..(y + 2) * w],
        );
        let (mu, mr, md) = (
            &mask[(y - 1) * w..y * w],
            &mask[y * w..(y + 1) * w],
            &mask[(y + 1) * w..(y + 2) * w],
        );
        for x in 1..w - 1 {
            if !(mr[x] && mr[x - 1] && mr[x + 1] && mu[x] && md[x]) {
                continue;
            }
            let gx = 0.5 * (row[x + 1] - row[x - 1]);
            let gy = 0.5 * (down[x] - up[x]);
            g += gx.hypot(gy);
            let lap = row[x + 1] + row[x - 1] + up[x] + down[x] - 4.0 * row[x];
            s += lap;
            s2 += lap * lap;
            n += 1;
        }
    }
    if n == 0 {
        return Sharpness {
            gradient: 0.0,
            laplacian_var: 0.0,
            pixels: 0,
        };
    }
    let nf = n as f64;
    let mean = s / nf;
    Sharpness {
        gradient: g / nf,
        laplacian_var: (s2 / nf - mean * mean).max(0.0),
        pixels: n,
    }
}

/// Per-point standard deviation (px) of the same landmark across shapes:
/// `sqrt(mean |p_i − mean(p)|²)` over the shapes where it is finite
/// (NaN where none is). Shapes with another point count are skipped.
pub fn spread(shapes: &[Shape]) -> Vec<f64> {
    let Some(first) = shapes.first() else {
        return Vec::new();
    };
    let n = first.len();
    let same: Vec<&Shape> = shapes.iter().filter(|s| s.len() == n).collect();
    (0..n)
        .map(|i| {
            let pts: Vec<nalgebra::Vector2<f64>> = same
                .iter()
                .map(|s| s.points[i].coords)
                .filter(|c| c.x.is_finite() && c.y.is_finite())
                .collect();
            if pts.is_empty() {
                return f64::NAN;
            }
            let k = pts.len() as f64;
            let m = pts.iter().sum::<nalgebra::Vector2<f64>>() / k;
            (pts.iter().map(|c| (c - m).norm_squared()).sum::<f64>() / k).sqrt()
        })
        .collect()
}

/// Smoothness of a map over a `w × h` canvas.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Smoothness {
    /// Bending energy `∬ u_xx² + 2u_xy² + u_yy² + (same for v)` over the
    /// canvas, of the map divided by `scale` (so that it is in canvas units
    /// and does not grow with the source's resolution).
    pub bending: f64,
    /// Fraction of the sample nodes where the Jacobian determinant is ≤ 0.
    pub folded: f64,
}

/// Bending energy and folded fraction of `map` on a `w × h` canvas, from
/// the analytic Jacobian at nodes `step` px apart; second derivatives are
/// central differences of the Jacobian. For piecewise-affine maps the true
/// bending energy is infinite (kinks at edges); this estimate grows as
/// 1/`step`.
pub fn smoothness(map: &Transform, w: u32, h: u32, step: f64, scale: f64) -> Smoothness {
    let nx = ((w.max(1) - 1) as f64 / step).floor() as usize + 1;
    let ny = ((h.max(1) - 1) as f64 / step).floor() as usize + 1;
    let mut jac = Vec::with_capacity(nx * ny);
    let mut folded = 0usize;
    for j in 0..ny {
        for i in 0..nx {
            let m = map.jacobian(Point::new(i as f64 * step, j as f64 * step));
            if m.determinant() <= 0.0 || !m.determinant().is_finite() {
                folded += 1;
            }
            jac.push([m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]]);
        }
    }
    let inv2h = 1.0 / (2.0 * step);
    let mut e = 0.0;
    for j in 1..ny.saturating_sub(1) {
        for i in 1..nx.saturating_sub(1) {
            let (l, r) = (jac[j * nx + i - 1], jac[j * nx + i + 1]);
            let (u, d) = (jac[(j - 1) * nx + i], jac[(j + 1) * nx + i]);
            for (cx, cy) in [(0, 1), (2, 3)] {
                let fxx = (r[cx] - l[cx]) * inv2h;
                let fyy = (d[cy] - u[cy]) * inv2h;
                let fxy = 0.5 * ((d[cx] - u[cx]) + (r[cy] - l[cy])) * inv2h;
                e += fxx * fxx + 2.0 * fxy * fxy + fyy * fyy;
            }
        }
    }
    let s2 = if scale > 0.0 && scale.is_finite() {
        scale * scale
    } else {
        1.0
    };
    Smoothness {
        bending: e * step * step / s2,
        folded: folded as f64 / (nx * ny) as f64,
    }
}

/// Root mean square of distances between paired points, over the pairs
/// where both are finite (0 for none).
pub fn rms(a: &[Point], b: &[Point]) -> f64 {
    let d: Vec<f64> = a
        .iter()
        .zip(b)
        .map(|(p, q)| (p - q).norm_squared())
        .filter(|d| d.is_finite())
        .collect();
    if d.is_empty() {
        return 0.0;
    }
    (d.iter().sum::<f64>() / d.len() as f64).sqrt()
}

/// Median of finite values (NaN for none).
pub fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// Mean of finite values (NaN for none).
pub fn mean(v: &[f64]) -> f64 {
    let s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        f64::NAN
    } else {
        s.iter().sum::<f64>() / s.len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transform::{Affine2, Kernel, PerAnchor, RbfMap, RbfParams, Units};
    use image::{Rgb, RgbImage};

    #[test]
    fn hull_mask_fills_a_square() {
        let sq = [
            Point::new(2.0, 2.0),
            Point::new(7.0, 2.0),
            Point::new(7.0, 7.0),
            Point::new(2.0, 7.0),
            Point::new(4.0, 4.0),
        ];
        assert_eq!(convex_hull(&sq).len(), 4);
        let m = hull_mask(&sq, 10, 10);
        assert_eq!(m.iter().filter(|&&b| b).count(), 36);
        assert!(m[2 * 10 + 2] && m[7 * 10 + 7] && !m[10 + 2] && !m[2 * 10 + 8]);
    }

    #[test]
    fn sharp_edges_score_higher_than_blurred_ones() {
        // A step edge, sharp or blurred, plus fine texture whose contrast
        // blurring would reduce: the sharp image scores higher on both.
        let edge = |blur: f64, texture: f64| {
            DynamicImage::ImageRgb8(RgbImage::from_fn(40, 40, |x, y| {
                let t = ((x as f64 - 20.0) / blur).tanh();
                let v = 127.5 + 100.0 * t + texture * ((x + 2 * y) as f64 * 1.3).sin();
                Rgb([v as u8, v as u8, v as u8])
            }))
        };
        let mask = vec![true; 1600];
        let (a, b) = (
            sharpness(&edge(0.5, 20.0), &mask),
            sharpness(&edge(4.0, 5.0), &mask),
        );
        assert!(a.gradient > b.gradient * 1.5, "{a:?} {b:?}");
        assert!(a.laplacian_var > b.laplacian_var * 4.0, "{a:?} {b:?}");
        assert_eq!(a.pixels, 38 * 38);
        let flat = DynamicImage::ImageRgb8(RgbImage::from_pixel(10, 10, Rgb([9, 9, 9])));
        let f = sharpness(&flat, &[true; 100]);
        assert_eq!((f.gradient, f.laplacian_var), (0.0, 0.0));
    }

    #[test]
    fn spread_is_the_rms_deviation() {
        let s = |x: f64| Shape::new(vec![Point::new(x, 0.0), Point::new(5.0, 5.0)]);
        let v = spread(&[s(-1.0), s(1.0), s(f64::NAN)]);
        assert!((v[0] - 1.0).abs() < 1e-12 && v[1] == 0.0, "{v:?}");
        assert!(
            (rms(
                &[Point::new(3.0, 4.0), Point::new(f64::NAN, 0.0)],
                &[Point::origin(); 2]
            ) - 5.0)
                .abs()
                < 1e-12
        );
    }

    #[test]
    fn affine_maps_have_no_bending_and_reflections_fold() {
        let a = Transform::Affine(Affine2 {
            m: [[2.0, 0.3, 1.0], [0.1, 1.5, 0.0]],
        });
        let s = smoothness(&a, 64, 64, 8.0, 1.0);
        assert!(s.bending.abs() < 1e-20 && s.folded == 0.0, "{s:?}");
        let r = Transform::Affine(Affine2 {
            m: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        });
        assert_eq!(smoothness(&r, 64, 64, 8.0, 1.0).folded, 1.0);
        // A thin-plate map: positive, and the estimate matches the closed form.
        let src: Vec<Point> = (0..9)
            .map(|i| {
                Point::new(
                    100.0 + 150.0 * (i % 3) as f64,
                    100.0 + 150.0 * (i / 3) as f64,
                )
            })
            .collect();
        let mut dst = src.clone();
        dst[4] = Point::new(260.0, 240.0);
        let p = RbfParams {
            kernel: Kernel::ThinPlate,
            sigma: PerAnchor::Global(1.0),
            lambda: PerAnchor::Global(0.0),
            units: Units::Raw,
        };
        let m = RbfMap::fit(&src, &dst, &p).unwrap();
        let exact = m.bending_energy().unwrap();
        // Over a large canvas the estimate approaches the energy over R².
        let t = Transform::Rbf(m);
        let est = smoothness(&t, 2000, 2000, 4.0, 1.0).bending;
        let shifted = Transform::Affine(Affine2::translation(-800.0, -800.0)).then(t);
        let est2 = smoothness(&shifted, 2200, 2200, 4.0, 1.0).bending;
        assert!(est > 0.0);
        assert!((est2 - exact).abs() < 0.1 * exact, "{est2} vs {exact}");
    }
}
