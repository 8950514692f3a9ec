//! Integration tests of the warp engine and the composite accumulator.
//!
//! Radial maps are built here from `RbfMap`'s public fields (by a small
//! thin-plate solve of our own, or with random weights) and checked against
//! an evaluator written here from those fields, independent of the library's.

use crate::common;

use facenorm::composite::{Accumulator, Background};
use facenorm::transform::{Affine2, Kernel, RbfMap, Transform};
use facenorm::warp::{
    map_error, warp_backward, warp_forward, Backward, MapField, Sampling, WarpOptions,
};
use facenorm::Point;
use image::{DynamicImage, ImageBuffer, Luma, LumaA, Rgb, Rgb32FImage, Rgba};
use nalgebra::{DMatrix, DVector};
use std::path::Path;

// ---------------------------------------------------------------- helpers

/// xorshift64*: a small deterministic generator.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.unit().max(1e-300), self.unit());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

fn affine(m: [[f64; 3]; 2]) -> Transform {
    Transform::Affine(Affine2 { m })
}

/// Similarity `p → s·R(θ)·p + t`.
fn similarity(s: f64, theta: f64, tx: f64, ty: f64) -> [[f64; 3]; 2] {
    let (c, si) = (s * theta.cos(), s * theta.sin());
    [[c, -si, tx], [si, c, ty]]
}

fn invert(m: [[f64; 3]; 2]) -> [[f64; 3]; 2] {
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    let (a, b, c, d) = (m[1][1] / det, -m[0][1] / det, -m[1][0] / det, m[0][0] / det);
    [
        [a, b, -(a * m[0][2] + b * m[1][2])],
        [c, d, -(c * m[0][2] + d * m[1][2])],
    ]
}

/// Thin-plate `g` on r², written as r² ln r (not the library's ½ r² ln r²).
fn tps_g(r2: f64) -> f64 {
    if r2 > 0.0 {
        r2 * r2.sqrt().ln()
    } else {
        0.0
    }
}

/// Our own evaluator of an `RbfMap` from its documented fields.
fn ref_eval(r: &RbfMap, x: f64, y: f64) -> [f64; 2] {
    let a = &r.affine;
    let mut out = [
        a[0][0] + a[0][1] * x + a[0][2] * y,
        a[1][0] + a[1][1] * x + a[1][2] * y,
    ];
    for (i, (c, w)) in r.centres.iter().zip(&r.weights).enumerate() {
        let r2 = (x - c.x).powi(2) + (y - c.y).powi(2);
        let g = match r.kernel {
            Kernel::ThinPlate => tps_g(r2),
            Kernel::Gaussian => (-r2 / (r.sigma[i] * r.sigma[i])).exp(),
            k => k.eval_r2(r2, 0.0),
        };
        out[0] += w[0] * g;
        out[1] += w[1] * g;
    }
    out
}

/// Exact thin-plate interpolation `src[i] → dst[i]` (the (N+3) system of
/// DESIGN.md §1 with λ = 0), solved here with nalgebra.
fn tps_fit(src: &[Point], dst: &[Point]) -> RbfMap {
    let n = src.len();
    let mut k = DMatrix::<f64>::zeros(n + 3, n + 3);
    for i in 0..n {
        for j in 0..n {
            k[(i, j)] = tps_g((src[i] - src[j]).norm_squared());
        }
        for (c, v) in [1.0, src[i].x, src[i].y].into_iter().enumerate() {
            k[(i, n + c)] = v;
            k[(n + c, i)] = v;
        }
    }
    let lu = k.lu();
    let mut sol = [DVector::zeros(0), DVector::zeros(0)];
    for (d, s) in sol.iter_mut().enumerate() {
        let rhs = DVector::from_iterator(n + 3, dst.iter().map(|p| p[d]).chain([0.0; 3]));
        *s = lu.solve(&rhs).expect("thin-plate system is singular");
    }
    RbfMap {
        kernel: Kernel::ThinPlate,
        centres: src.to_vec(),
        sigma: vec![],
        weights: (0..n).map(|i| [sol[0][i], sol[1][i]]).collect(),
        affine: [
            [sol[0][n], sol[0][n + 1], sol[0][n + 2]],
            [sol[1][n], sol[1][n + 1], sol[1][n + 2]],
        ],
    }
}

/// A face-like backward map from a `canvas`² template to a `source`² photo:
/// `n` anchors spread over the face region (at least 8 px apart), sent by a
/// similarity plus a smooth displacement of up to ~15 px plus 1 px noise.
fn face_like_tps(n: usize, canvas: f64, source: f64, seed: u64) -> RbfMap {
    let mut rng = Rng(seed);
    let mut src: Vec<Point> = Vec::with_capacity(n);
    while src.len() < n {
        let p = Point::new(rng.range(0.2, 0.8) * canvas, rng.range(0.12, 0.88) * canvas);
        if src.iter().all(|q| (p - q).norm() >= 8.0) {
            src.push(p);
        }
    }
    let sim = similarity(source / canvas * 0.9, 0.05, 0.08 * source, 0.03 * source);
    let ph: [f64; 4] = [
        rng.range(0.0, 6.3),
        rng.range(0.0, 6.3),
        rng.range(0.0, 6.3),
        rng.range(0.0, 6.3),
    ];
    let dst: Vec<Point> = src
        .iter()
        .map(|p| {
            let (x, y) = (p.x / canvas, p.y / canvas);
            let dx = 10.0 * (5.0 * x + ph[0]).sin() * (3.0 * y + ph[1]).cos() + rng.normal();
            let dy = 8.0 * (4.0 * y + ph[2]).sin() * (6.0 * x + ph[3]).cos() + rng.normal();
            let s = [
                sim[0][0] * p.x + sim[0][1] * p.y + sim[0][2],
                sim[1][0] * p.x + sim[1][1] * p.y + sim[1][2],
            ];
            Point::new(s[0] + dx, s[1] + dy)
        })
        .collect();
    tps_fit(&src, &dst)
}

/// A smooth colour test pattern in [8, 248], |∇| ≤ ~11 levels/px.
fn pattern(x: u32, y: u32, k: usize) -> f64 {
    let (x, y, k) = (x as f64, y as f64, k as f64);
    128.0
        + 70.0 * (0.05 * x + 0.03 * y + k).sin()
        + 50.0 * (0.13 * x - 0.02 * y * k).cos() * (0.07 * y + k).sin()
}

fn rgb8(w: u32, h: u32) -> DynamicImage {
    DynamicImage::ImageRgb8(ImageBuffer::from_fn(w, h, |x, y| {
        Rgb([0, 1, 2].map(|k| pattern(x, y, k) as u8))
    }))
}

/// Every colour type the warp must handle, from the same pattern.
fn all_types(w: u32, h: u32) -> Vec<DynamicImage> {
    let p8 = |x, y, k| pattern(x, y, k) as u8;
    let p16 = |x, y, k| (pattern(x, y, k) * 257.0) as u16;
    vec![
        DynamicImage::ImageLuma8(ImageBuffer::from_fn(w, h, |x, y| Luma([p8(x, y, 0)]))),
        DynamicImage::ImageLumaA8(ImageBuffer::from_fn(w, h, |x, y| LumaA([p8(x, y, 0), 200]))),
        rgb8(w, h),
        DynamicImage::ImageRgba8(ImageBuffer::from_fn(w, h, |x, y| {
            Rgba([p8(x, y, 0), p8(x, y, 1), p8(x, y, 2), 255 - (x % 7) as u8])
        })),
        DynamicImage::ImageLuma16(ImageBuffer::from_fn(w, h, |x, y| Luma([p16(x, y, 0)]))),
        DynamicImage::ImageLumaA16(ImageBuffer::from_fn(w, h, |x, y| {
            LumaA([p16(x, y, 0), 40000])
        })),
        DynamicImage::ImageRgb16(ImageBuffer::from_fn(w, h, |x, y| {
            Rgb([p16(x, y, 0), p16(x, y, 1), p16(x, y, 2)])
        })),
        DynamicImage::ImageRgba16(ImageBuffer::from_fn(w, h, |x, y| {
            Rgba([p16(x, y, 0), p16(x, y, 1), p16(x, y, 2), 65535 - y as u16])
        })),
    ]
}

/// `(channels, alpha present, 16-bit)` of a colour type.
fn layout(img: &DynamicImage) -> (usize, bool, bool) {
    let c = img.color();
    (
        c.channel_count() as usize,
        c.has_alpha(),
        c.bytes_per_pixel() / c.channel_count() == 2,
    )
}

/// The image's samples as f64, per pixel `channels` long.
fn samples(img: &DynamicImage) -> Vec<f64> {
    match img {
        DynamicImage::ImageLuma8(b) => b.as_raw().iter().map(|&v| v as f64).collect(),
        DynamicImage::ImageLumaA8(b) => b.as_raw().iter().map(|&v| v as f64).collect(),
        DynamicImage::ImageRgb8(b) => b.as_raw().iter().map(|&v| v as f64).collect(),
        DynamicImage::ImageRgba8(b) => b.as_raw().iter().map(|&v| v as f64).collect(),
        DynamicImage::ImageLuma16(b) => b.as_raw().iter().map(|&v| v as f64).collect(),
        DynamicImage::ImageLumaA16(b) => b.as_raw().iter().map(|&v| v as f64).collect(),
        DynamicImage::ImageRgb16(b) => b.as_raw().iter().map(|&v| v as f64).collect(),
        DynamicImage::ImageRgba16(b) => b.as_raw().iter().map(|&v| v as f64).collect(),
        other => panic!("unexpected colour type {:?}", other.color()),
    }
}

/// Bilinear sample of an RGB8 image at `(sx, sy)` inside `[0, w−1] × [0, h−1]`.
fn bilinear_rgb(s: &image::RgbImage, sx: f64, sy: f64) -> [f64; 3] {
    let (x0, y0) = (
        (sx.floor() as u32).min(s.width() - 2),
        (sy.floor() as u32).min(s.height() - 2),
    );
    let (fx, fy) = (sx - x0 as f64, sy - y0 as f64);
    [0, 1, 2].map(|k| {
        let v = |xx, yy| s.get_pixel(xx, yy).0[k] as f64;
        (v(x0, y0) * (1.0 - fx) + v(x0 + 1, y0) * fx) * (1.0 - fy)
            + (v(x0, y0 + 1) * (1.0 - fx) + v(x0 + 1, y0 + 1) * fx) * fy
    })
}

/// Pixels inside the covered area that are uncovered but cannot be reached
/// from the canvas border through uncovered pixels: holes.
fn holes(alpha: &[bool], w: usize, h: usize) -> usize {
    let mut seen = vec![false; w * h];
    let mut stack: Vec<usize> = Vec::new();
    for y in 0..h {
        for x in 0..w {
            if (x == 0 || y == 0 || x == w - 1 || y == h - 1) && !alpha[y * w + x] {
                seen[y * w + x] = true;
                stack.push(y * w + x);
            }
        }
    }
    while let Some(i) = stack.pop() {
        let (x, y) = (i % w, i / w);
        let mut nb = Vec::with_capacity(4);
        if x > 0 {
            nb.push(i - 1);
        }
        if x + 1 < w {
            nb.push(i + 1);
        }
        if y > 0 {
            nb.push(i - w);
        }
        if y + 1 < h {
            nb.push(i + w);
        }
        for j in nb {
            if !alpha[j] && !seen[j] {
                seen[j] = true;
                stack.push(j);
            }
        }
    }
    (0..w * h).filter(|&i| !alpha[i] && !seen[i]).count()
}

fn exact() -> WarpOptions {
    WarpOptions {
        max_map_error: 0.0,
        ..Default::default()
    }
}

fn with(sampling: Sampling) -> WarpOptions {
    WarpOptions {
        sampling,
        ..Default::default()
    }
}

// ------------------------------------------------------------- backward

#[test]
fn identity_reproduces_every_colour_type_exactly() {
    let id = affine([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    for src in all_types(13, 9) {
        let (c, has_alpha, deep) = layout(&src);
        let max = if deep { 65535.0 } else { 255.0 };
        for sampling in [Sampling::Nearest, Sampling::Bilinear, Sampling::Bicubic] {
            let out = warp_backward(&src, &id, 13, 9, &with(sampling)).unwrap();
            let (co, out_alpha, out_deep) = layout(&out);
            assert!(
                out_alpha && out_deep == deep,
                "{:?} gave {:?}",
                src.color(),
                out.color()
            );
            assert_eq!(co, if has_alpha { c } else { c + 1 });
            let (s, o) = (samples(&src), samples(&out));
            for p in 0..13 * 9 {
                let sc = &s[p * c..(p + 1) * c];
                let oc = &o[p * co..(p + 1) * co];
                let colours = if has_alpha { c - 1 } else { c };
                let a = if has_alpha { sc[c - 1] } else { max };
                // Bilinear and bicubic resample alpha sources premultiplied,
                // whose colour at alpha a is exact to half a level times
                // max / a; nearest blends nothing and copies it exactly.
                let tol = if has_alpha && sampling != Sampling::Nearest {
                    0.5 * max / a + 0.5
                } else {
                    0.0
                };
                for k in 0..colours {
                    assert!(
                        (sc[k] - oc[k]).abs() <= tol,
                        "{:?} {sampling:?} pixel {p}: {:?} vs {:?}",
                        src.color(),
                        &oc[..colours],
                        &sc[..colours]
                    );
                }
                assert_eq!(
                    oc[co - 1],
                    a,
                    "{:?} {sampling:?} alpha at pixel {p}",
                    src.color()
                );
            }
        }
    }
}

#[test]
fn colour_types_map_to_documented_outputs() {
    let id = affine([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    let want = [
        "La8", "La8", "Rgba8", "Rgba8", "La16", "La16", "Rgba16", "Rgba16",
    ];
    for (src, w) in all_types(4, 3).iter().zip(want) {
        let out = warp_backward(src, &id, 5, 2, &WarpOptions::default()).unwrap();
        assert_eq!(format!("{:?}", out.color()), w, "{:?}", src.color());
        assert_eq!((out.width(), out.height()), (5, 2));
    }
    let f = DynamicImage::ImageRgb32F(Rgb32FImage::from_fn(3, 3, |x, _| {
        Rgb([x as f32 * 0.5, 0.25, 2.0])
    }));
    let out = warp_backward(&f, &id, 3, 3, &WarpOptions::default())
        .unwrap()
        .into_rgba16();
    assert_eq!(out.get_pixel(1, 1).0, [32768, 16384, 65535, 65535]); // 2.0 clamps to 1
}

#[test]
fn half_pixel_shift_averages_neighbours() {
    let shift = affine([[1.0, 0.0, 0.5], [0.0, 1.0, 0.0]]);
    for src in all_types(16, 5) {
        let (c, has_alpha, deep) = layout(&src);
        let max = if deep { 65535.0 } else { 255.0 };
        let out = warp_backward(&src, &shift, 16, 5, &WarpOptions::default()).unwrap();
        let co = layout(&out).0;
        let (s, o) = (samples(&src), samples(&out));
        let colours = if has_alpha { c - 1 } else { c };
        for y in 0..5 {
            for x in 0..15 {
                let (i, j) = ((y * 16 + x) * c, (y * 16 + x + 1) * c);
                // Alpha sources are averaged premultiplied: the colours
                // weighted by their alphas, exact to about max / alpha.
                let (wa, wb, tol) = if has_alpha {
                    let (wa, wb) = (s[i + c - 1], s[j + c - 1]);
                    (wa, wb, 0.5 + 2.0 * max / (wa + wb))
                } else {
                    (1.0, 1.0, 0.5)
                };
                for k in 0..colours {
                    let (a, b) = (s[i + k], s[j + k]);
                    let want = (wa * a + wb * b) / (wa + wb);
                    let got = o[(y * 16 + x) * co + k];
                    assert!(
                        (got - want).abs() <= tol,
                        "{:?} ({x},{y}) ch {k}: {got} vs {a},{b}",
                        src.color()
                    );
                }
            }
        }
    }
}

#[test]
fn coverage_is_one_inside_zero_outside_and_ramps_at_the_border() {
    let (sw, sh) = (40u32, 30u32);
    let src = rgb8(sw, sh);
    let (tx, ty) = (-10.25, 5.75);
    let map = affine([[1.0, 0.0, tx], [0.0, 1.0, ty]]);
    let out = warp_backward(&src, &map, 64, 40, &WarpOptions::default())
        .unwrap()
        .into_rgba8();
    let ramp = |s: f64, n: f64| (2.0 * (s + 0.5)).min(2.0 * (n - 0.5 - s)).clamp(0.0, 1.0);
    let mut seen = [0usize; 3];
    for (x, y, p) in out.enumerate_pixels() {
        let (sx, sy) = (x as f64 + tx, y as f64 + ty);
        let a = p.0[3];
        if (0.0..=(sw - 1) as f64).contains(&sx) && (0.0..=(sh - 1) as f64).contains(&sy) {
            assert_eq!(a, 255, "inside at ({x},{y})");
            seen[0] += 1;
        } else if sx <= -0.5 || sy <= -0.5 || sx >= sw as f64 - 0.5 || sy >= sh as f64 - 0.5 {
            assert_eq!(p.0, [0, 0, 0, 0], "outside at ({x},{y})");
            seen[1] += 1;
        } else {
            let want = (255.0 * ramp(sx, sw as f64) * ramp(sy, sh as f64)).round() as u8;
            assert_eq!(a, want, "ramp at ({x},{y}) src ({sx},{sy})");
            assert!(a > 0 && a < 255);
            seen[2] += 1;
        }
    }
    assert!(seen.iter().all(|&n| n > 0), "{seen:?}");
}

#[test]
fn source_alpha_multiplies_coverage() {
    let src = DynamicImage::ImageRgba16(ImageBuffer::from_fn(8, 8, |_, _| {
        Rgba([1000, 2000, 3000, 30000])
    }));
    let map = affine([[1.0, 0.0, -0.25], [0.0, 1.0, 3.0]]);
    let out = warp_backward(&src, &map, 8, 8, &WarpOptions::default())
        .unwrap()
        .into_rgba16();
    // Colour is resampled premultiplied: premultiplied at 30000, then held
    // at the output alpha, each to half a level.
    let near = |p: [u16; 4], want: [u16; 4]| {
        let tol = 0.5 * 65535.0 * (1.0 / 30000.0 + 1.0 / want[3] as f64) + 0.5;
        p[3] == want[3] && (0..3).all(|c| (p[c] as f64 - want[c] as f64).abs() <= tol)
    };
    let p = out.get_pixel(0, 0).0;
    assert!(near(p, [1000, 2000, 3000, 15000]), "{p:?}"); // ramp 0.5 × 30000
    let p = out.get_pixel(3, 2).0;
    assert!(near(p, [1000, 2000, 3000, 30000]), "{p:?}");
    assert_eq!(out.get_pixel(3, 7).0, [0, 0, 0, 0]); // y + 3 = 10 is outside
}

#[test]
fn rotation_matches_direct_bilinear_sampling() {
    let src = rgb8(50, 40);
    let m = similarity(0.8, 0.4, 12.0, -3.0);
    let out = warp_backward(&src, &affine(m), 45, 45, &WarpOptions::default())
        .unwrap()
        .into_rgba8();
    let s = src.to_rgb8();
    let mut checked = 0;
    for (x, y, p) in out.enumerate_pixels() {
        let sx = m[0][0] * x as f64 + m[0][1] * y as f64 + m[0][2];
        let sy = m[1][0] * x as f64 + m[1][1] * y as f64 + m[1][2];
        if !(0.0..49.0).contains(&sx) || !(0.0..39.0).contains(&sy) {
            continue;
        }
        let want = bilinear_rgb(&s, sx, sy);
        for (k, w) in want.iter().enumerate() {
            // 8-bit weights: ≤ 1/512 px of position error on ≤ 11 levels/px.
            assert!(
                (p.0[k] as f64 - w).abs() <= 0.6,
                "({x},{y}) ch {k}: {} vs {w}",
                p.0[k]
            );
        }
        checked += 1;
    }
    assert!(checked > 500);
}

#[test]
fn errors_name_the_problem() {
    let src = rgb8(4, 4);
    let id = affine([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    let e = warp_backward(&src, &id, 0, 4, &WarpOptions::default()).unwrap_err();
    assert!(e.to_string().contains("0×4"), "{e}");
    let e = warp_forward(
        &DynamicImage::new_rgb8(0, 3),
        &id,
        4,
        4,
        &WarpOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("0×3"), "{e}");
    let bad = WarpOptions {
        max_map_error: f64::NAN,
        ..Default::default()
    };
    assert!(warp_backward(&src, &id, 4, 4, &bad).is_err());
    // A NaN map gives an error at construction (non-finite affine), never a NaN image.
    assert!(warp_backward(
        &src,
        &affine([[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0]]),
        4,
        4,
        &WarpOptions::default()
    )
    .is_err());
}

// ------------------------------------------------------------- fast map

fn assert_field_within(t: &Transform, w: u32, h: u32, bound: f64) -> f64 {
    let opts = WarpOptions {
        max_map_error: bound,
        ..Default::default()
    };
    let e = map_error(t, w, h, &opts);
    let stats = MapField::new(t, w, h, &opts).unwrap().stats();
    eprintln!("{w}×{h}: max map error {e:.5} px (bound {bound}), {stats:?}");
    assert!(e <= bound, "max map error {e} > {bound}");
    e
}

#[test]
fn fast_thin_plate_68_on_1024_meets_the_bound_at_every_pixel() {
    let t = Transform::Rbf(face_like_tps(68, 1024.0, 1350.0, 7));
    let e = assert_field_within(&t, 1024, 1024, 0.01);
    assert!(e > 0.0, "the grid was used, so some error is expected");
}

#[test]
fn fast_thin_plate_189_meets_the_bound_at_every_pixel() {
    let t = Transform::Rbf(face_like_tps(189, 1024.0, 1350.0, 11));
    assert_field_within(&t, 1024, 1024, 0.01);
    assert_field_within(&t, 1024, 1024, 0.001);
}

#[test]
fn fast_map_with_random_weights_gaussian_and_compositions() {
    let mut rng = Rng(99);
    let centres: Vec<Point> = (0..12)
        .map(|_| Point::new(rng.range(0.0, 700.0), rng.range(0.0, 500.0)))
        .collect();
    let weights: Vec<[f64; 2]> = (0..12)
        .map(|_| [rng.range(-3e-6, 3e-6), rng.range(-3e-6, 3e-6)])
        .collect();
    let raw = RbfMap {
        kernel: Kernel::ThinPlate,
        centres: centres.clone(),
        sigma: vec![],
        weights,
        affine: [[3.0, 1.01, 0.02], [-4.0, -0.01, 0.99]],
    };
    assert_field_within(&Transform::Rbf(raw.clone()), 700, 500, 0.01);
    let gauss = RbfMap {
        kernel: Kernel::Gaussian,
        centres,
        sigma: (0..12).map(|i| 30.0 + 10.0 * i as f64).collect(),
        weights: (0..12)
            .map(|_| [rng.range(-8.0, 8.0), rng.range(-8.0, 8.0)])
            .collect(),
        affine: [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    };
    assert_field_within(&Transform::Rbf(gauss.clone()), 700, 500, 0.01);
    let comp = affine(similarity(1.1, -0.1, 20.0, 5.0))
        .then(Transform::Rbf(gauss))
        .then(affine(similarity(0.9, 0.05, 0.0, 0.0)));
    assert_field_within(&comp, 700, 500, 0.01);
    let mq = RbfMap {
        kernel: Kernel::Multiquadric {
            alpha: 0.5,
            c: 10.0,
        },
        sigma: vec![],
        ..raw
    };
    assert_field_within(&Transform::Rbf(mq), 333, 257, 0.01);
}

#[test]
fn field_agrees_with_an_independent_evaluator() {
    let r = face_like_tps(68, 600.0, 800.0, 3);
    let t = Transform::Rbf(r.clone());
    let (w, h) = (600usize, 577usize);
    let (mut xs, mut ys) = (vec![0.0; w], vec![0.0; w]);
    let fast = MapField::new(&t, w as u32, h as u32, &WarpOptions::default()).unwrap();
    let slow = MapField::new(&t, w as u32, h as u32, &exact()).unwrap();
    assert!(!fast.is_exact() && slow.is_exact());
    let (mut worst_fast, mut worst_exact) = (0.0f64, 0.0f64);
    for y in (0..h).step_by(7) {
        fast.row(y as u32, &mut xs, &mut ys);
        for x in 0..w {
            let e = ref_eval(&r, x as f64, y as f64);
            worst_fast = worst_fast.max((e[0] - xs[x]).hypot(e[1] - ys[x]));
        }
        slow.row(y as u32, &mut xs, &mut ys);
        for x in 0..w {
            let e = ref_eval(&r, x as f64, y as f64);
            worst_exact = worst_exact.max((e[0] - xs[x]).hypot(e[1] - ys[x]));
        }
    }
    assert!(worst_fast <= 0.01, "{worst_fast}");
    assert!(worst_exact < 1e-8, "{worst_exact}");
    // The map interpolates its anchors (our fit is exact).
    let c = r.centres[5];
    let p = fast.exact_point(c.x, c.y);
    let q = ref_eval(&r, c.x, c.y);
    assert!((p[0] - q[0]).abs() < 1e-8 && (p[1] - q[1]).abs() < 1e-8);
}

#[test]
fn fast_and_exact_tps_warps_agree() {
    let src = rgb8(500, 500);
    let t = Transform::Rbf(face_like_tps(68, 400.0, 500.0, 5));
    let fast = warp_backward(&src, &t, 400, 400, &WarpOptions::default())
        .unwrap()
        .into_rgba8();
    let slow = warp_backward(&src, &t, 400, 400, &exact())
        .unwrap()
        .into_rgba8();
    let mut differ = 0;
    for (a, b) in fast.pixels().zip(slow.pixels()) {
        for k in 0..4 {
            let d = (a.0[k] as i32 - b.0[k] as i32).abs();
            assert!(d <= 1, "{a:?} vs {b:?}");
            differ += (d > 0) as usize;
        }
    }
    assert!(differ < 400 * 400 / 50, "{differ} samples differ");
}

#[test]
fn bands_of_rows_equal_the_whole_warp() {
    // Every colour type, a thin-plate map and an affine one, bands of
    // uneven height (one running past the canvas, clipped).
    let (w, h) = (97, 61);
    let tps = Transform::Rbf(face_like_tps(20, 97.0, 120.0, 9));
    let aff = affine(similarity(1.1, 0.2, 5.0, -3.0));
    for src in all_types(120, 120) {
        for t in [&tps, &aff] {
            let warp = Backward::new(&src, t, w, h, &WarpOptions::default()).unwrap();
            let whole = warp.render().unwrap();
            assert!(whole == warp_backward(&src, t, w, h, &WarpOptions::default()).unwrap());
            let mut rows = 0;
            for (y0, n) in [(0, 16), (16, 1), (17, 30), (47, 100)] {
                let band = warp.render_rows(y0..y0 + n).unwrap();
                let n = n.min(h - y0);
                assert_eq!((band.width(), band.height()), (w, n));
                assert!(
                    band == whole.crop_imm(0, y0, w, n),
                    "{:?} rows {y0}+{n}",
                    src.color()
                );
                rows += n;
            }
            assert_eq!(rows, h);
        }
    }
}

#[test]
fn bands_rendered_into_old_buffers_equal_fresh_ones() {
    // A recycled band (or canvas) holds another warp's pixels; every
    // sampler must overwrite all of them. Also a previous band of another size, of the
    // other bit depth, and of another warp's shorter last band.
    let (w, h) = (97, 61);
    let tps = Transform::Rbf(face_like_tps(20, 97.0, 120.0, 9));
    let aff = affine(similarity(1.1, 0.2, 5.0, -3.0));
    let other = affine(similarity(0.5, -0.7, 40.0, 30.0));
    for sampling in [Sampling::Nearest, Sampling::Bilinear, Sampling::Bicubic] {
        let opts = WarpOptions {
            sampling,
            ..WarpOptions::default()
        };
        let types = all_types(120, 120);
        for (i, src) in types.iter().enumerate() {
            let dirty = Backward::new(src, &other, w, h, &opts).unwrap();
            let wrong_depth = Backward::new(&types[(i + 4) % types.len()], &other, w, h, &opts)
                .unwrap()
                .render_rows(0..16)
                .unwrap();
            for t in [&tps, &aff] {
                let warp = Backward::new(src, t, w, h, &opts).unwrap();
                let whole = warp.render().unwrap();
                let previous = [
                    dirty.render_rows(0..16).unwrap(),
                    dirty.render_rows(50..61).unwrap(),
                    dirty.render().unwrap(),
                    wrong_depth.clone(),
                ];
                for prev in previous {
                    let band = warp
                        .render_rows_reusing(16..32, Some(prev.clone()))
                        .unwrap();
                    assert!(
                        band == whole.crop_imm(0, 16, w, 16),
                        "{:?} {sampling:?}",
                        src.color()
                    );
                    // The whole canvas, into the same old buffers.
                    let canvas = warp.render_reusing(Some(prev)).unwrap();
                    assert!(canvas == whole, "{:?} {sampling:?}", src.color());
                }
            }
        }
    }
}

// -------------------------------------------------------------- forward

#[test]
fn forward_identity_reproduces_the_image() {
    let id = affine([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    for src in all_types(11, 7) {
        let back = warp_backward(&src, &id, 11, 7, &WarpOptions::default()).unwrap();
        let fwd = warp_forward(&src, &id, 11, 7, &WarpOptions::default()).unwrap();
        assert_eq!(samples(&back), samples(&fwd), "{:?}", src.color());
    }
}

#[test]
fn forward_agrees_with_backward_for_an_affine_map() {
    let src = rgb8(120, 90);
    let m = similarity(1.3, 0.17, 25.0, -8.0);
    let fwd = warp_forward(&src, &affine(m), 170, 150, &WarpOptions::default())
        .unwrap()
        .into_rgba8();
    let back = warp_backward(&src, &affine(invert(m)), 170, 150, &WarpOptions::default())
        .unwrap()
        .into_rgba8();
    let (mut both, mut max) = (0, 0);
    for (a, b) in fwd.pixels().zip(back.pixels()) {
        // Coverage agrees everywhere, up to rounding at the ramp.
        assert!((a.0[3] as i32 - b.0[3] as i32).abs() <= 1, "{a:?} vs {b:?}");
        if a.0[3] == 255 && b.0[3] == 255 {
            both += 1;
            for k in 0..3 {
                max = max.max((a.0[k] as i32 - b.0[k] as i32).abs());
            }
        }
    }
    assert!(both > 8000, "{both}");
    assert!(
        max <= 1,
        "forward and backward differ by {max} levels on covered pixels"
    );
}

#[test]
fn forward_stretch_leaves_no_holes() {
    let (sw, sh) = (20u32, 15u32);
    let src = rgb8(sw, sh);
    let m = [[3.0, 0.0, 5.0], [0.0, 3.0, 4.0]];
    let out = warp_forward(&src, &affine(m), 75, 60, &WarpOptions::default())
        .unwrap()
        .into_rgba8();
    for (x, y, p) in out.enumerate_pixels() {
        let (sx, sy) = ((x as f64 - 5.0) / 3.0, (y as f64 - 4.0) / 3.0);
        let a = p.0[3];
        if sx > -0.5 && sx < sw as f64 - 0.5 && sy > -0.5 && sy < sh as f64 - 0.5 {
            assert!(a > 0, "hole at ({x},{y})");
        } else {
            assert_eq!(a, 0, "({x},{y}) outside the mapped area is covered");
        }
        if (0.0..=(sw - 1) as f64).contains(&sx) && (0.0..=(sh - 1) as f64).contains(&sy) {
            assert_eq!(a, 255, "({x},{y})");
        }
    }
    // Bilinear values: the same as the backward warp through the inverse.
    let back = warp_backward(&src, &affine(invert(m)), 75, 60, &WarpOptions::default())
        .unwrap()
        .into_rgba8();
    assert_eq!(out, back);
}

#[test]
fn forward_thin_plate_leaves_no_holes_and_is_deterministic() {
    let (sw, sh) = (200u32, 160u32);
    let src = rgb8(sw, sh);
    // Source → output: enlarge 1.4× with local wiggles (stretching parts more).
    let mut rng = Rng(42);
    let anchors: Vec<Point> = (0..30)
        .map(|_| Point::new(rng.range(10.0, 190.0), rng.range(10.0, 150.0)))
        .collect();
    let targets: Vec<Point> = anchors
        .iter()
        .map(|p| {
            Point::new(
                1.4 * p.x + 20.0 + 4.0 * (p.y * 0.05).sin(),
                1.4 * p.y + 15.0 + 4.0 * (p.x * 0.04).cos(),
            )
        })
        .collect();
    let t = Transform::Rbf(tps_fit(&anchors, &targets));
    let out = warp_forward(&src, &t, 330, 270, &WarpOptions::default())
        .unwrap()
        .into_rgba8();
    let alpha: Vec<bool> = out.pixels().map(|p| p.0[3] > 0).collect();
    let covered = alpha.iter().filter(|&&a| a).count();
    assert!(covered > 50_000, "{covered}");
    assert_eq!(holes(&alpha, 330, 270), 0);
    // Same result on one thread as on the default pool.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let one = pool
        .install(|| warp_forward(&src, &t, 330, 270, &WarpOptions::default()))
        .unwrap()
        .into_rgba8();
    assert_eq!(out, one);
}

#[test]
fn forward_fold_is_deterministic_and_hole_free() {
    // x → x + 12·sin(x/6): folds where 1 + 2·cos(x/6) < 0.
    let src = rgb8(60, 20);
    let mut rng = Rng(5);
    let anchors: Vec<Point> = (0..40)
        .map(|_| Point::new(rng.range(0.0, 59.0), rng.range(0.0, 19.0)))
        .collect();
    let targets: Vec<Point> = anchors
        .iter()
        .map(|p| Point::new(p.x + 12.0 * (p.x / 6.0).sin() + 15.0, p.y + 5.0))
        .collect();
    let t = Transform::Rbf(tps_fit(&anchors, &targets));
    let a = warp_forward(&src, &t, 100, 30, &WarpOptions::default()).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = pool
        .install(|| warp_forward(&src, &t, 100, 30, &WarpOptions::default()))
        .unwrap();
    assert_eq!(a, b);
    let alpha: Vec<bool> = a.to_rgba8().pixels().map(|p| p.0[3] > 0).collect();
    assert_eq!(holes(&alpha, 100, 30), 0);
}

// ------------------------------------------------------------ composite

#[test]
fn composite_of_warped_images_is_order_independent() {
    let src = rgb8(80, 60);
    let imgs: Vec<DynamicImage> = (0..6)
        .map(|k| {
            let m = similarity(
                1.0 + 0.05 * k as f64,
                0.03 * k as f64,
                3.0 * k as f64 - 5.0,
                2.0 - k as f64,
            );
            warp_backward(&src, &affine(m), 96, 72, &WarpOptions::default()).unwrap()
        })
        .collect();
    let mut a = Accumulator::new(96, 72, 3).unwrap();
    for i in &imgs {
        a.add(i).unwrap();
    }
    let mut parts = [
        Accumulator::new(96, 72, 3).unwrap(),
        Accumulator::new(96, 72, 3).unwrap(),
    ];
    for (k, i) in imgs.iter().enumerate().rev() {
        parts[k % 2].add(i).unwrap();
    }
    let [mut p0, p1] = parts;
    p0.merge(p1).unwrap();
    assert_eq!(
        a.finish(Background::MeanBorder),
        p0.finish(Background::MeanBorder)
    );
    assert_eq!(a.count(), 6);
    // Uncovered corners take the background.
    let out = a.finish(Background::Color([1, 2, 3])).into_rgb16();
    let uncovered = a.coverage_sum().iter().filter(|&&c| c == 0).count();
    let bg = out.pixels().filter(|p| p.0 == [1, 2, 3]).count();
    assert!(uncovered > 0 && bg >= uncovered);
    assert!(a.add(&rgb8(10, 10)).is_err());
}

#[test]
fn composite_of_two_constant_half_covered_images() {
    let half =
        |v: u8| DynamicImage::ImageLumaA8(ImageBuffer::from_fn(4, 4, |_, _| LumaA([v, 128])));
    let mut a = Accumulator::new(4, 4, 1).unwrap();
    a.add(&half(100)).unwrap();
    a.add(&half(200)).unwrap();
    let out = a.finish(Background::MeanBorder).into_luma16();
    assert!(out.pixels().all(|p| p.0[0] == 150 * 257));
    assert!(a.coverage_sum().iter().all(|&c| c == 2 * 128 * 257));
}

// -------------------------------------------------------------- real data

/// Reads the points of a WebMorph `.tem` file (count, then `x y` lines).
fn read_tem(p: &Path) -> Vec<Point> {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let n: usize = lines.next().unwrap().trim().parse().unwrap();
    lines
        .take(n)
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            Point::new(v[0], v[1])
        })
        .collect()
}

/// Drops points within 2 px of an earlier one (and their partners): the FRL
/// templates have points that nearly coincide on one face and not another,
/// which an exact fit turns into a fold (a pipeline merges them first).
fn distinct(src: &[Point], dst: &[Point]) -> (Vec<Point>, Vec<Point>) {
    let mut s: Vec<Point> = Vec::new();
    let mut d = Vec::new();
    for (p, q) in src.iter().zip(dst) {
        if s.iter().all(|r| (p - r).norm() > 2.0) {
            s.push(*p);
            d.push(*q);
        }
    }
    (s, d)
}

/// A backward thin-plate map from face `b`'s shape, scaled onto a 1024
/// canvas, to face `a`'s photo (1350²), from their FRL templates.
fn real_tps(dir: &Path, a: &str, b: &str, points: usize) -> RbfMap {
    let pa = read_tem(&dir.join(format!("{a}.tem")));
    let pb = read_tem(&dir.join(format!("{b}.tem")));
    let scale = 1024.0 / 1350.0;
    let pb: Vec<Point> = pb
        .iter()
        .map(|p| Point::new(p.x * scale, p.y * scale))
        .collect();
    let (s, d) = distinct(&pb[..points], &pa[..points]);
    tps_fit(&s, &d)
}

#[test]
fn real_face_tps_warp_meets_the_map_bound() {
    let dir = common::faces("frl_london_neutral");
    let dir = require!(dir);
    let r = real_tps(&dir, "001_03", "002_03", 189);
    assert!(r.centres.len() > 150);
    let t = Transform::Rbf(r.clone());
    assert_field_within(&t, 1024, 1024, 0.01);
    let img = image::open(dir.join("001_03.jpg")).unwrap();
    let out = warp_backward(&img, &t, 1024, 1024, &WarpOptions::default()).unwrap();
    let out = out.as_rgba8().expect("an RGB8 photo gives RGBA8");
    // The landmarks lie inside the photo: their pixels are covered and carry
    // the photo's colour, sampled bilinearly where our own evaluator sends them.
    let src = img.to_rgb8();
    for c in r.centres.iter().take(60) {
        let (x, y) = (c.x.round(), c.y.round());
        let p = out.get_pixel(x as u32, y as u32);
        assert_eq!(p.0[3], 255);
        let s = ref_eval(&r, x, y);
        let want = bilinear_rgb(&src, s[0], s[1]);
        for k in 0..3 {
            assert!(
                (p.0[k] as f64 - want[k]).abs() <= 2.0,
                "anchor ({x},{y}) ch {k}: {p:?} vs {want:?}"
            );
        }
    }
}
