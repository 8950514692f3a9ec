//! Synthetic faces with exactly known landmarks, for the example set in
//! `data/` and for tests where the true warp is known.
//!
//! A cartoon face is drawn on a canvas with 25 landmarks whose positions
//! are exact by construction. Each copy is the face seen through a known
//! smooth map `B` (a similarity plus a few Gaussian bumps): copy pixel `q`
//! shows the face at `B(q)`. The copy's landmarks are `B⁻¹` of the face's,
//! found by Newton inversion, so they are exact to 1e-9 px.

use crate::error::Result;
use crate::landmarks::{Point, Shape};
use crate::transform::{Kernel, RbfMap, Transform};
use crate::warp::{warp_backward, WarpOptions};
use image::{DynamicImage, Rgb, RgbImage};
use imageproc::drawing::{
    draw_filled_circle_mut, draw_filled_ellipse_mut, draw_line_segment_mut, draw_polygon_mut,
};
use imageproc::point::Point as IPoint;

/// Side of the square synthetic canvas, in pixels.
pub const SIZE: u32 = 256;

/// A small deterministic random generator (SplitMix64), so the example set
/// is the same on every machine.
#[derive(Debug, Clone)]
pub struct SplitMix(pub u64);

impl SplitMix {
    /// Next value in `[0, 1)`.
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in `[a, b)`.
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next_f64()
    }
}

/// The synthetic face and its 25 landmarks: 0/1 pupils, 2–5 eye corners
/// (outer left, inner left, inner right, outer right), 6–9 brow ends,
/// 10 nose tip, 11/12 nostrils, 13/14 mouth corners, 15/16 upper/lower lip
/// centre, 17 chin, 18–21 jaw (left upper, left lower, right lower, right
/// upper), 22 forehead, 23/24 ears.
pub fn face() -> (RgbImage, Shape) {
    let s = SIZE as f32;
    let c = s / 2.0;
    let mut img = RgbImage::from_fn(SIZE, SIZE, |x, y| {
        // A soft diagonal gradient with a faint weave, so misalignment shows.
        let g = 70.0 + 60.0 * (x as f32 + y as f32) / (2.0 * s);
        let t = if ((x / 8) + (y / 8)) % 2 == 0 {
            6.0
        } else {
            0.0
        };
        Rgb([
            (g + t) as u8,
            (g * 0.9 + t) as u8,
            (g * 1.2 + t).min(255.0) as u8,
        ])
    });
    let skin = Rgb([226u8, 188, 160]);
    let dark = Rgb([60u8, 40, 30]);
    let (hx, hy) = (c as i32, (c + 6.0) as i32);
    let (rx, ry) = (78i32, 100i32);
    draw_filled_ellipse_mut(&mut img, (hx - rx - 6, hy), 10, 20, skin); // ears
    draw_filled_ellipse_mut(&mut img, (hx + rx + 6, hy), 10, 20, skin);
    draw_filled_ellipse_mut(&mut img, (hx, hy), rx, ry, skin);
    // Hair: a dark cap with stripes.
    for k in 0..9 {
        let x0 = hx as f32 - 70.0 + 17.5 * k as f32;
        draw_line_segment_mut(
            &mut img,
            (x0, hy as f32 - 96.0),
            (x0 + 8.0, hy as f32 - 60.0),
            dark,
        );
    }
    let eye_y = hy - 18;
    for &ex in &[hx - 32, hx + 32] {
        draw_filled_ellipse_mut(&mut img, (ex, eye_y), 18, 9, Rgb([250, 250, 245]));
        draw_filled_circle_mut(&mut img, (ex, eye_y), 7, Rgb([70, 110, 60]));
        draw_filled_circle_mut(&mut img, (ex, eye_y), 3, Rgb([10, 10, 10]));
        let by = (eye_y - 20) as f32;
        draw_line_segment_mut(
            &mut img,
            (ex as f32 - 20.0, by + 3.0),
            (ex as f32 + 20.0, by - 1.0),
            dark,
        );
        draw_line_segment_mut(
            &mut img,
            (ex as f32 - 20.0, by + 4.0),
            (ex as f32 + 20.0, by),
            dark,
        );
        draw_line_segment_mut(
            &mut img,
            (ex as f32 - 20.0, by + 5.0),
            (ex as f32 + 20.0, by + 1.0),
            dark,
        );
    }
    let nose = [
        IPoint::new(hx, eye_y + 4),
        IPoint::new(hx - 12, hy + 22),
        IPoint::new(hx + 12, hy + 22),
    ];
    draw_polygon_mut(&mut img, &nose, Rgb([200, 150, 125]));
    draw_filled_circle_mut(&mut img, (hx - 7, hy + 22), 3, Rgb([120, 70, 60]));
    draw_filled_circle_mut(&mut img, (hx + 7, hy + 22), 3, Rgb([120, 70, 60]));
    let mouth_y = hy + 50;
    draw_filled_ellipse_mut(&mut img, (hx, mouth_y), 28, 9, Rgb([170, 60, 70]));
    draw_line_segment_mut(
        &mut img,
        ((hx - 28) as f32, mouth_y as f32),
        ((hx + 28) as f32, mouth_y as f32),
        Rgb([90, 20, 30]),
    );

    let (fx, fy, ey, my) = (hx as f64, hy as f64, eye_y as f64, mouth_y as f64);
    let pts = vec![
        (fx - 32.0, ey),
        (fx + 32.0, ey),
        (fx - 50.0, ey),
        (fx - 14.0, ey),
        (fx + 14.0, ey),
        (fx + 50.0, ey),
        (fx - 52.0, ey - 17.0),
        (fx - 12.0, ey - 21.0),
        (fx + 12.0, ey - 17.0),
        (fx + 52.0, ey - 21.0),
        (fx, fy + 22.0),
        (fx - 7.0, fy + 22.0),
        (fx + 7.0, fy + 22.0),
        (fx - 28.0, my),
        (fx + 28.0, my),
        (fx, my - 9.0),
        (fx, my + 9.0),
        (fx, fy + 100.0),
        (fx - 78.0, fy),
        (fx - 55.2, fy + 70.7),
        (fx + 55.2, fy + 70.7),
        (fx + 78.0, fy),
        (fx, fy - 100.0),
        (fx - 94.0, fy),
        (fx + 94.0, fy),
    ];
    (
        img,
        Shape::new(pts.into_iter().map(|(x, y)| Point::new(x, y)).collect()),
    )
}

/// A known smooth map for copy `k`: a similarity about the canvas centre
/// (rotation ±8°, scale 0.9–1.1, shift ±12 px) plus four Gaussian bumps
/// of up to 6 px (σ 40 px). It maps copy pixels to face pixels.
pub fn distortion(rng: &mut SplitMix) -> RbfMap {
    let c = SIZE as f64 / 2.0;
    let a = rng.range(-8.0, 8.0).to_radians();
    let s = rng.range(0.9, 1.1);
    let (tx, ty) = (rng.range(-12.0, 12.0), rng.range(-12.0, 12.0));
    let (sn, cs) = a.sin_cos();
    // u = c + s·R·(p − c) + t
    let affine = [
        [c + tx - s * (cs * c - sn * c), s * cs, -s * sn],
        [c + ty - s * (sn * c + cs * c), s * sn, s * cs],
    ];
    let mut centres = Vec::new();
    let mut weights = Vec::new();
    for _ in 0..4 {
        centres.push(Point::new(rng.range(70.0, 186.0), rng.range(70.0, 186.0)));
        weights.push([rng.range(-6.0, 6.0), rng.range(-6.0, 6.0)]);
    }
    RbfMap {
        kernel: Kernel::Gaussian,
        sigma: vec![40.0; 4],
        centres,
        weights,
        affine,
    }
}

/// One synthetic copy: the face seen through `map` (copy → face), on a grey
/// background where the map leaves the face canvas, and its exact landmarks.
pub fn copy(face_img: &RgbImage, face_pts: &Shape, map: &RbfMap) -> Result<(RgbImage, Shape)> {
    let t = Transform::Rbf(map.clone());
    let opts = WarpOptions {
        max_map_error: 0.0,
        ..WarpOptions::default()
    };
    let warped = warp_backward(
        &DynamicImage::ImageRgb8(face_img.clone()),
        &t,
        SIZE,
        SIZE,
        &opts,
    )?
    .to_rgba8();
    let img = RgbImage::from_fn(SIZE, SIZE, |x, y| {
        let p = warped.get_pixel(x, y).0;
        let a = p[3] as u32;
        let mix = |v: u8| ((v as u32 * a + 128 * (255 - a) + 127) / 255) as u8;
        Rgb([mix(p[0]), mix(p[1]), mix(p[2])])
    });
    let mut pts = Vec::with_capacity(face_pts.len());
    for p in &face_pts.points {
        pts.push(t.invert_point(*p)?);
    }
    Ok((img, Shape::new(pts)))
}
