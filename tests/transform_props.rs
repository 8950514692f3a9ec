//! Property tests of the facts in DESIGN.md §1, for every kernel, plus the
//! similarity / affine fits, composition and inversion.
//!
//! Anchors sit on a jittered 5×5 grid of 100 px cells (at least 50 px apart),
//! so every system is well posed and a failure means a wrong map, not an
//! unlucky draw.

use facenorm::transform::{Affine2, Kernel, PerAnchor, RbfMap, RbfParams, Transform, Units};
use facenorm::Point;
use proptest::prelude::*;

/// Cells per side of the anchor grid, and the cell size in px.
const CELLS: usize = 5;
const CELL: f64 = 100.0;

fn cfg() -> ProptestConfig {
    // No regression files: the tests live outside src/, where proptest
    // cannot place them.
    // 48 cases each; PROPTEST_CASES overrides this for stress runs.
    ProptestConfig {
        cases: 48,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// `n` anchors in distinct cells, jittered within the middle half of each
/// cell, spanning the plane (not close to one line).
fn anchors(nmin: usize, nmax: usize) -> impl Strategy<Value = Vec<Point>> {
    (nmin..=nmax)
        .prop_flat_map(|n| {
            (
                prop::sample::subsequence((0..CELLS * CELLS).collect::<Vec<_>>(), n),
                prop::collection::vec((0.25..0.75_f64, 0.25..0.75_f64), n),
            )
        })
        .prop_map(|(cells, jit)| {
            cells
                .iter()
                .zip(jit)
                .map(|(&c, (jx, jy))| {
                    Point::new(
                        ((c % CELLS) as f64 + jx) * CELL,
                        ((c / CELLS) as f64 + jy) * CELL,
                    )
                })
                .collect()
        })
        .prop_filter("anchors must span the plane", |p: &Vec<Point>| {
            p.len() < 3 || spans_plane(p)
        })
}

/// Smallest over largest principal spread of the points is at least 0.1.
fn spans_plane(p: &[Point]) -> bool {
    let n = p.len() as f64;
    let (mx, my) = (
        p.iter().map(|q| q.x).sum::<f64>() / n,
        p.iter().map(|q| q.y).sum::<f64>() / n,
    );
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for q in p {
        let (x, y) = (q.x - mx, q.y - my);
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
    }
    let tr = sxx + syy;
    let disc = ((sxx - syy) * (sxx - syy) + 4.0 * sxy * sxy).sqrt();
    let (lmax, lmin) = (0.5 * (tr + disc), 0.5 * (tr - disc));
    lmin >= 0.01 * lmax
}

/// Displacements up to `amp` px per anchor (room for the largest grid).
fn displacements(amp: f64) -> impl Strategy<Value = Vec<(f64, f64)>> {
    prop::collection::vec((-amp..amp, -amp..amp), CELLS * CELLS)
}

/// A well-conditioned random affine map (det ≥ 0.16, no reflection).
fn affine() -> impl Strategy<Value = Affine2> {
    (
        0.5..1.5_f64,
        -0.3..0.3_f64,
        -50.0..50.0_f64,
        -0.3..0.3_f64,
        0.5..1.5_f64,
        -50.0..50.0_f64,
    )
        .prop_map(|(a, b, tx, c, d, ty)| Affine2 {
            m: [[a, b, tx], [c, d, ty]],
        })
}

fn queries() -> impl Strategy<Value = Vec<Point>> {
    prop::collection::vec(
        (0.0..500.0_f64, 0.0..500.0_f64).prop_map(|(x, y)| Point::new(x, y)),
        8,
    )
}

fn params(k: Kernel, sigma: f64, sigma_jitter: &[f64], n: usize, lambda: f64) -> RbfParams {
    // Gaussians get a different σ per anchor (G is then not symmetric).
    let sigma = PerAnchor::Each(
        (0..n)
            .map(|i| sigma * (1.0 + 0.3 * sigma_jitter[i]))
            .collect(),
    );
    RbfParams {
        kernel: k,
        sigma,
        lambda: PerAnchor::Global(lambda),
        units: Units::Raw,
    }
}

fn sigma_jitter() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-1.0..1.0_f64, CELLS * CELLS)
}

fn dist(a: Point, b: Point) -> f64 {
    (a - b).norm()
}

/// The DESIGN.md §1 facts for one kernel family, whose parameters come
/// from `$kernel` as a strategy of `(Kernel, σ)`.
macro_rules! kernel_facts {
    ($name:ident, $kernel:expr) => {
        mod $name {
            use super::*;

            proptest! {
                #![proptest_config(cfg())]

                #[test]
                fn zero_lambda_interpolates(src in anchors(3, 25), d in displacements(30.0),
                                            (k, s) in $kernel, sj in sigma_jitter()) {
                    let dst: Vec<Point> = src.iter().zip(&d).map(|(p, (dx, dy))| Point::new(p.x + dx, p.y + dy)).collect();
                    let m = RbfMap::fit(&src, &dst, &params(k, s, &sj, src.len(), 0.0)).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    for (i, (p, q)) in src.iter().zip(&dst).enumerate() {
                        let e = dist(m.apply(*p), *q);
                        prop_assert!(e <= 1e-6, "anchor {}: error {:e} px", i, e);
                    }
                }

                #[test]
                fn three_anchors_give_the_affine_map_through_them(src in anchors(3, 3), d in displacements(40.0),
                                                                 (k, s) in $kernel, sj in sigma_jitter(),
                                                                 lambda in prop_oneof![Just(0.0), 0.0..100.0_f64],
                                                                 qs in queries()) {
                    let dst: Vec<Point> = src.iter().zip(&d).map(|(p, (dx, dy))| Point::new(p.x + dx, p.y + dy)).collect();
                    let m = RbfMap::fit(&src, &dst, &params(k, s, &sj, 3, lambda)).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    let a = Affine2::fit_affine(&src, &dst).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    for q in qs {
                        let e = dist(m.apply(q), a.apply(q));
                        prop_assert!(e <= 1e-6, "at {}: {} vs affine {} ({:e} px)", q, m.apply(q), a.apply(q), e);
                    }
                }

                #[test]
                fn affine_data_is_reproduced(src in anchors(3, 25), a in affine(), (k, s) in $kernel,
                                             sj in sigma_jitter(), lambda in prop_oneof![Just(0.0), 0.0..1000.0_f64],
                                             qs in queries()) {
                    let dst: Vec<Point> = src.iter().map(|p| a.apply(*p)).collect();
                    let (m, rep) = RbfMap::fit_report(&src, &dst, &params(k, s, &sj, src.len(), lambda)).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    for q in qs {
                        let e = dist(m.apply(q), a.apply(q));
                        prop_assert!(e <= 1e-6, "at {}: {} vs {} ({:e} px), rcond {:e}", q, m.apply(q), a.apply(q), e, rep.rcond);
                    }
                }

                #[test]
                fn huge_lambda_tends_to_least_squares_affine(src in anchors(4, 25), d in displacements(30.0),
                                                             (k, s) in $kernel, sj in sigma_jitter(), qs in queries()) {
                    let dst: Vec<Point> = src.iter().zip(&d).map(|(p, (dx, dy))| Point::new(p.x + dx, p.y + dy)).collect();
                    let m = RbfMap::fit(&src, &dst, &params(k, s, &sj, src.len(), 1e12)).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    let a = Affine2::fit_affine(&src, &dst).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    // The radial part is O(residual · g / λ): below 1e-2 px
                    // even for thin-plate g ~ 3e6 on this 500 px field.
                    for q in qs {
                        let e = dist(m.apply(q), a.apply(q));
                        prop_assert!(e <= 1e-2, "at {}: {} vs least-squares affine {} ({:e} px)", q, m.apply(q), a.apply(q), e);
                    }
                    for (x, y) in m.affine.iter().zip(&[[a.m[0][2], a.m[0][0], a.m[0][1]], [a.m[1][2], a.m[1][0], a.m[1][1]]]) {
                        prop_assert!((x[1] - y[1]).abs() < 1e-5 && (x[2] - y[2]).abs() < 1e-5, "{:?} vs {:?}", x, y);
                    }
                }
            }
        }
    };
}

kernel_facts!(thin_plate, Just((Kernel::ThinPlate, 1.0)));
kernel_facts!(
    gaussian,
    (40.0..100.0_f64).prop_map(|s| (Kernel::Gaussian, s))
);
kernel_facts!(
    multiquadric,
    (0.1..0.9_f64, 10.0..150.0_f64).prop_map(|(alpha, c)| (Kernel::Multiquadric { alpha, c }, 1.0))
);
kernel_facts!(
    shifted_log,
    (1.0..100.0_f64).prop_map(|c| (Kernel::ShiftedLog { c }, 1.0))
);
kernel_facts!(
    power,
    (1.05..1.95_f64).prop_map(|alpha| (Kernel::Power { alpha }, 1.0))
);

fn similarity() -> impl Strategy<Value = Affine2> {
    (
        0.2..5.0_f64,
        -3.1..3.1_f64,
        -200.0..200.0_f64,
        -200.0..200.0_f64,
    )
        .prop_map(|(s, th, tx, ty)| {
            Affine2::translation(tx, ty)
                .compose(&Affine2::rotation_by(th))
                .compose(&Affine2::scaling(s))
        })
}

fn rms(a: &Affine2, src: &[Point], dst: &[Point]) -> f64 {
    a.rms(src, dst).unwrap_or(f64::NAN)
}

proptest! {
    #![proptest_config(cfg())]

    #[test]
    fn similarity_is_exact_on_similar_data(src in anchors(2, 20), s in similarity()) {
        let dst: Vec<Point> = src.iter().map(|p| s.apply(*p)).collect();
        let f = Affine2::fit_similarity(&src, &dst).map_err(|e| TestCaseError::fail(e.to_string()))?;
        for (x, y) in f.m.iter().flatten().zip(s.m.iter().flatten()) {
            prop_assert!((x - y).abs() <= 1e-9 * (1.0 + y.abs()), "{:?} vs {:?}", f.m, s.m);
        }
        prop_assert!((f.scale() - s.scale()).abs() <= 1e-12 * s.scale());
        prop_assert!((f.rotation() - s.rotation()).abs() <= 1e-12);
        prop_assert!(rms(&f, &src, &dst) <= 1e-9);
    }

    #[test]
    fn similarity_from_two_points_is_exact(src in anchors(2, 2), d in displacements(80.0)) {
        let dst: Vec<Point> = src.iter().zip(&d).map(|(p, (dx, dy))| Point::new(p.x + dx, p.y + dy)).collect();
        let f = Affine2::fit_similarity(&src, &dst).map_err(|e| TestCaseError::fail(e.to_string()))?;
        for (p, q) in src.iter().zip(&dst) {
            prop_assert!(dist(f.apply(*p), *q) <= 1e-9);
        }
    }

    #[test]
    fn similarity_never_reflects_and_is_least_squares(src in anchors(3, 20), d in displacements(10.0),
                                                      s in similarity(), dp in prop::collection::vec(-1.0..1.0_f64, 4)) {
        // Mirror image of a similarity, plus noise: the best linear fit is a
        // reflection, which the similarity fit must refuse.
        let dst: Vec<Point> = src.iter().zip(&d).map(|(p, (dx, dy))| {
            let q = s.apply(Point::new(p.x, -p.y));
            Point::new(q.x + dx, q.y + dy)
        }).collect();
        let f = Affine2::fit_similarity(&src, &dst).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert!(f.det() > 0.0, "{:?}", f.m);
        prop_assert!((f.m[0][0] - f.m[1][1]).abs() < 1e-12 && (f.m[0][1] + f.m[1][0]).abs() < 1e-12, "{:?}", f.m);
        // No nearby similarity does better.
        let e0 = rms(&f, &src, &dst);
        let (a, b) = (f.m[0][0], f.m[1][0]);
        let h = 1e-3;
        let g = Affine2 { m: [[a + h * dp[0], -(b + h * dp[1]), f.m[0][2] + dp[2]], [b + h * dp[1], a + h * dp[0], f.m[1][2] + dp[3]]] };
        prop_assert!(rms(&g, &src, &dst) >= e0 - 1e-12, "{} < {}", rms(&g, &src, &dst), e0);
    }

    #[test]
    fn affine_is_exact_on_affine_data(src in anchors(3, 20), a in affine()) {
        let dst: Vec<Point> = src.iter().map(|p| a.apply(*p)).collect();
        let f = Affine2::fit_affine(&src, &dst).map_err(|e| TestCaseError::fail(e.to_string()))?;
        for (x, y) in f.m.iter().flatten().zip(a.m.iter().flatten()) {
            prop_assert!((x - y).abs() <= 1e-9 * (1.0 + y.abs()), "{:?} vs {:?}", f.m, a.m);
        }
    }

    #[test]
    fn affine_from_three_points_is_exact(src in anchors(3, 3), d in displacements(60.0)) {
        let dst: Vec<Point> = src.iter().zip(&d).map(|(p, (dx, dy))| Point::new(p.x + dx, p.y + dy)).collect();
        let f = Affine2::fit_affine(&src, &dst).map_err(|e| TestCaseError::fail(e.to_string()))?;
        for (p, q) in src.iter().zip(&dst) {
            prop_assert!(dist(f.apply(*p), *q) <= 1e-9);
        }
    }

    #[test]
    fn affine_residuals_satisfy_the_normal_equations(src in anchors(4, 25), d in displacements(30.0)) {
        let dst: Vec<Point> = src.iter().zip(&d).map(|(p, (dx, dy))| Point::new(p.x + dx, p.y + dy)).collect();
        let f = Affine2::fit_affine(&src, &dst).map_err(|e| TestCaseError::fail(e.to_string()))?;
        // Residuals orthogonal to 1, x and y (each coordinate).
        let mut sums = [[0.0; 3]; 2];
        for (p, q) in src.iter().zip(&dst) {
            let r = f.apply(*p) - q;
            for (k, rk) in [r.x, r.y].into_iter().enumerate() {
                sums[k][0] += rk;
                sums[k][1] += rk * p.x / 500.0;
                sums[k][2] += rk * p.y / 500.0;
            }
        }
        for s in sums.iter().flatten() {
            prop_assert!(s.abs() < 1e-9, "{:?}", sums);
        }
    }

    #[test]
    fn newton_inverts_a_smooth_thin_plate_warp(src in anchors(6, 25), d in displacements(8.0),
                                              a in affine(), qs in queries()) {
        // Mild displacements (≤ 8 px on ≥ 50 px spacing) keep the warp one-to-one.
        let dst: Vec<Point> = src.iter().zip(&d).map(|(p, (dx, dy))| {
            let q = a.apply(*p);
            Point::new(q.x + dx, q.y + dy)
        }).collect();
        let p = RbfParams { kernel: Kernel::ThinPlate, sigma: PerAnchor::Global(1.0), lambda: PerAnchor::Global(0.0), units: Units::Raw };
        let t = Transform::Rbf(RbfMap::fit(&src, &dst, &p).map_err(|e| TestCaseError::fail(e.to_string()))?);
        for q in qs {
            let image = t.apply(q);
            let back = t.invert_point(image).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert!(dist(back, q) <= 1e-6, "{} -> {} -> {}", q, image, back);
            prop_assert!(dist(t.apply(back), image) <= 1e-9);
        }
    }

    #[test]
    fn affine_compose_and_inverse(a in affine(), b in affine(), flip in any::<bool>(), qs in queries()) {
        let b = if flip { Affine2 { m: [[-b.m[0][0], b.m[0][1], b.m[0][2]], [-b.m[1][0], b.m[1][1], b.m[1][2]]] } } else { b };
        let ab = a.compose(&b);
        let ai = a.inverse().map_err(|e| TestCaseError::fail(e.to_string()))?;
        let t = Transform::Affine(b).then(Transform::Affine(a));
        let ti = t.inverse().map_err(|e| TestCaseError::fail(e.to_string()))?;
        for q in qs {
            prop_assert!(dist(ab.apply(q), a.apply(b.apply(q))) <= 1e-9);
            prop_assert!(dist(t.apply(q), ab.apply(q)) <= 1e-9);
            prop_assert!(dist(ai.apply(a.apply(q)), q) <= 1e-9);
            prop_assert!(dist(ti.apply(t.apply(q)), q) <= 1e-9);
            let back = t.invert_point(t.apply(q)).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert!(dist(back, q) <= 1e-9);
        }
        let j = t.jacobian(Point::new(1.0, 2.0));
        prop_assert!((j - ab.linear()).abs().max() <= 1e-12);
    }
}
