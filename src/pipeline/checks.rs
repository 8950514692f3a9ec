//! Checks on the inputs and the fitted maps, beyond what the readers and
//! the solver already refuse: landmarks far outside their image, EXIF
//! orientation mismatches, outlier shapes, and folds in the map.

use crate::landmarks::{Point, Shape};
use crate::template::procrustes;
use crate::transform::{Affine2, Transform};

/// A landmark may lie outside its image (a chin below the frame), but one
/// more than this fraction of the image's larger side beyond an edge is
/// taken for an error in the landmark file.
pub const FAR_OUTSIDE: f64 = 0.5;

/// The first landmark far outside a `w × h` image (see [`FAR_OUTSIDE`]).
pub fn far_outside(shape: &Shape, w: u32, h: u32) -> Option<(usize, Point)> {
    let m = FAR_OUTSIDE * w.max(h) as f64;
    shape.points.iter().copied().enumerate().find(|(_, p)| {
        !(p.x >= -m && p.y >= -m && p.x <= w as f64 - 1.0 + m && p.y <= h as f64 - 1.0 + m)
    })
}

/// Why `shape` cannot hold the landmarks of a `w × h` image, as a message:
/// its first landmark far outside it ([`far_outside`]), or not one of them
/// on it (within the margin of a long, thin image); `None` if it can.
pub fn far_outside_message(shape: &Shape, w: u32, h: u32) -> Option<String> {
    if let Some((i, p)) = far_outside(shape, w, h) {
        return Some(format!(
            "landmark {i} at {} lies far outside the {w}x{h} image (more than {}% of its size beyond an edge)",
            crate::error::At(p.x, p.y, 1),
            FAR_OUTSIDE * 100.0
        ));
    }
    (!shape.is_empty() && fraction_inside(shape, w, h) == 0.0).then(|| {
        format!(
            "none of the {} landmarks falls inside the {w}x{h} image: are they this image's?",
            shape.len()
        )
    })
}

/// Fraction of points inside a `w × h` image.
pub fn fraction_inside(shape: &Shape, w: u32, h: u32) -> f64 {
    if shape.is_empty() {
        return 1.0;
    }
    let inside = shape
        .points
        .iter()
        .filter(|p| p.x >= -0.5 && p.y >= -0.5 && p.x <= w as f64 - 0.5 && p.y <= h as f64 - 0.5)
        .count();
    inside as f64 / shape.len() as f64
}

/// The linear part of the map from stored to displayed pixel coordinates
/// that an EXIF orientation applies (x right, y down; translations do not
/// matter to the fits below).
pub fn orientation_linear(o: image::metadata::Orientation) -> [[f64; 2]; 2] {
    use image::metadata::Orientation as O;
    match o {
        O::NoTransforms => [[1.0, 0.0], [0.0, 1.0]],
        O::Rotate90 => [[0.0, -1.0], [1.0, 0.0]],
        O::Rotate180 => [[-1.0, 0.0], [0.0, -1.0]],
        O::Rotate270 => [[0.0, 1.0], [-1.0, 0.0]],
        O::FlipHorizontal => [[-1.0, 0.0], [0.0, 1.0]],
        O::FlipVertical => [[1.0, 0.0], [0.0, -1.0]],
        O::Rotate90FlipH => [[0.0, 1.0], [1.0, 0.0]],
        O::Rotate270FlipH => [[0.0, -1.0], [-1.0, 0.0]],
    }
}

/// How a face's points sit against the template's: the least-squares
/// similarity from `template` to `face`, its rms residual in template
/// units (so that frames of any scale compare) and its roll in degrees.
pub fn similarity_fit(template: &[Point], face: &[Point]) -> Option<(f64, f64)> {
    let t = Affine2::fit_similarity(template, face).ok()?;
    let (a, b) = (t.m[0][0], t.m[1][0]);
    let scale = (a * a + b * b).sqrt();
    let rms = (template
        .iter()
        .zip(face)
        .map(|(p, q)| (t.apply(*p) - q).norm_squared())
        .sum::<f64>()
        / template.len().max(1) as f64)
        .sqrt();
    Some((rms / scale, b.atan2(a).to_degrees()))
}

/// Why landmarks fit another frame of their image better than the one they
/// are used in (see [`other_frame_fits_better`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BetterFrame {
    /// A residual less than half as large (a mirrored frame).
    Residual,
    /// A face lying on its side that stands upright there (a rotation
    /// keeps the residual).
    Upright,
}

/// Whether landmarks fit another frame of their image much better than the
/// one they are used in, and by which test: a residual less than half as
/// large, or, with `by_roll`, a face lying on its side (roll over 45°) that
/// stands upright (under 20°) in the other frame. `used` and `other` are
/// [`similarity_fit`]s.
pub fn other_frame_fits_better(
    used: (f64, f64),
    other: (f64, f64),
    by_roll: bool,
) -> Option<BetterFrame> {
    if other.0 < 0.5 * used.0 {
        Some(BetterFrame::Residual)
    } else if by_roll && used.1.abs() > 45.0 && other.1.abs() < 20.0 {
        Some(BetterFrame::Upright)
    } else {
        None
    }
}

/// Radial-basis systems whose reciprocal condition estimate is below this
/// get a warning (an error under `--strict`); the solver itself refuses
/// systems below [`crate::transform::rbf::RCOND_MIN`].
pub const RCOND_WARN: f64 = 1e-10;

/// Robust z-scores above this flag a face as an outlier. Conservative on
/// purpose (Iglewicz & Hoaglin suggest 3.5): natural variation among the
/// 102 clean London faces reaches z = 4.1, while a detector's gross error
/// (a mouth put on the chin) scores far higher.
pub const OUTLIER_Z: f64 = 5.0;

/// Fewer faces than this get no outlier scores: a median absolute
/// deviation of so few residuals is itself noise (a clean 5-face subset of
/// the London set scores z = 5.2), while clean subsets of 10, 15 and 20
/// London faces stay below z = 2.5.
pub const OUTLIER_MIN_FACES: usize = 10;

/// Outlier scores of each shape's Procrustes residual: the rms distance
/// between the shape, normalised and aligned by a least-squares similarity,
/// and the generalised-Procrustes mean of all `shapes`;
/// `z = 0.6745 (r − median) / MAD`. `None` for shapes that could not be
/// measured, and for every shape when fewer than [`OUTLIER_MIN_FACES`]
/// share the point count of the first or the residuals do not vary.
pub fn outlier_scores(shapes: &[Shape]) -> Vec<Option<OutlierScore>> {
    let mut out = vec![None; shapes.len()];
    let Some(n) = shapes.first().map(|s| s.len()) else {
        return out;
    };
    // Shapes that cannot be normalised (all points coincident) have no
    // score; they must not spoil the mean of the others (the alignment
    // reports them as errors).
    let idx: Vec<(usize, Shape)> = (0..shapes.len())
        .filter(|&i| shapes[i].len() == n)
        .filter_map(|i| procrustes::normalise(&shapes[i]).ok().map(|s| (i, s)))
        .collect();
    if idx.len() < OUTLIER_MIN_FACES {
        return out;
    }
    let subset: Vec<Shape> = idx.iter().map(|(_, s)| s.clone()).collect();
    let Ok(mean) = procrustes::gpa_mean(&subset) else {
        return out;
    };
    let mut res: Vec<(usize, f64)> = Vec::new();
    for (i, s) in idx {
        let Ok(t) = Affine2::fit_similarity(&s.points, &mean.points) else {
            continue;
        };
        let r = (s
            .points
            .iter()
            .zip(&mean.points)
            .map(|(p, q)| (t.apply(*p) - q).norm_squared())
            .sum::<f64>()
            / n as f64)
            .sqrt();
        res.push((i, r));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let m = v.len() / 2;
        if v.len() % 2 == 1 {
            v[m]
        } else {
            0.5 * (v[m - 1] + v[m])
        }
    };
    let mut rs: Vec<f64> = res.iter().map(|r| r.1).collect();
    if rs.is_empty() {
        return out;
    }
    let med = median(&mut rs);
    let mut dev: Vec<f64> = res.iter().map(|r| (r.1 - med).abs()).collect();
    let mad = median(&mut dev);
    if mad.is_nan() || mad <= 0.0 {
        return out;
    }
    for (i, r) in res {
        out[i] = Some(OutlierScore {
            z: 0.6745 * (r - med) / mad,
            ratio: if med > 0.0 { r / med } else { f64::INFINITY },
        });
    }
    out
}

/// How far one face's Procrustes residual stands out from the set's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutlierScore {
    /// Robust z-score, `0.6745 (r − median) / MAD`.
    pub z: f64,
    /// The residual over the median residual.
    pub ratio: f64,
}

/// A residual must also be this many times the median to count as an
/// outlier, so that a set of near-identical faces (a tiny MAD) does not
/// flag ordinary variation.
pub const OUTLIER_RATIO: f64 = 2.0;

impl OutlierScore {
    /// Both criteria: `z >` [`OUTLIER_Z`] and `ratio >` [`OUTLIER_RATIO`].
    pub fn is_outlier(&self) -> bool {
        self.z > OUTLIER_Z && self.ratio > OUTLIER_RATIO
    }
}

/// Why a JPEG file is incomplete, or `None` when its marker structure runs
/// from the start-of-image to the end-of-image marker (bytes after it are
/// allowed). The decoder fills a truncated scan with grey without an
/// error, so a cut-off download would otherwise be averaged in silently.
/// Files that do not start with a JPEG signature give `None`.
pub fn jpeg_incomplete(bytes: &[u8]) -> Option<String> {
    if !bytes.starts_with(&[0xFF, 0xD8]) {
        return None;
    }
    let n = bytes.len();
    let cut = |at: usize, what: &str| {
        Some(format!(
            "truncated JPEG: the file ends at byte {n} {what} (at byte {at}), before the end-of-image marker"
        ))
    };
    let mut i = 2;
    loop {
        // Markers are 0xFF (fill bytes allowed) then a code; skip stray
        // bytes between segments as decoders do.
        i = memchr::memchr(0xFF, &bytes[i.min(n)..]).map_or(n, |k| i + k);
        while i < n && bytes[i] == 0xFF {
            i += 1;
        }
        let Some(&code) = bytes.get(i) else {
            return cut(i, "looking for a marker");
        };
        i += 1;
        match code {
            0xD9 => return None,
            0x01 | 0xD0..=0xD7 => continue,
            _ => {}
        }
        let Some(len) = bytes
            .get(i..i + 2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]) as usize)
        else {
            return cut(i, "inside a segment header");
        };
        if len < 2 {
            return Some(format!("corrupt JPEG: segment of length {len} at byte {i}"));
        }
        i += len;
        if i > n {
            return cut(i - len, "inside a segment");
        }
        if code == 0xDA {
            // Entropy-coded data runs to the next marker that is not a
            // stuffed 0xFF00 or a restart marker.
            match entropy_end(bytes, i) {
                Ok(end) => i = end,
                Err(at) => return cut(at, "inside the compressed image data"),
            }
        }
    }
}

/// Whether bytes `a`, `n` start a marker that ends entropy-coded data: a
/// 0xFF followed by neither a stuffed 0x00, a restart code nor a fill 0xFF.
#[inline(always)]
fn ends_scan(a: u8, n: u8) -> bool {
    (a == 0xFF) & (n != 0x00) & (n != 0xFF) & (n & 0xF8 != 0xD0)
}

/// Where the entropy-coded data from `i` ends (the 0xFF of the marker that
/// follows it), or `Err(at)` when the file ends first (`at`: the last 0xFF,
/// else `i`). In blocks of 64 bytes, which the compiler vectorises: 0xFF
/// bytes are stuffed about every 256 bytes of a scan, so stopping at each
/// (as a search for 0xFF does) made this check 1.5% of a pipeline run.
fn entropy_end(bytes: &[u8], from: usize) -> std::result::Result<usize, usize> {
    const B: usize = 64;
    let mut i = from;
    while let (Some(a), Some(n)) = (bytes.get(i..i + B), bytes.get(i + 1..i + B + 1)) {
        let mut hit = false;
        for k in 0..B {
            hit |= ends_scan(a[k], n[k]);
        }
        if hit {
            break;
        }
        i += B;
    }
    for j in i..bytes.len() {
        match bytes.get(j + 1) {
            Some(&n) if ends_scan(bytes[j], n) => return Ok(j),
            Some(_) => {}
            None => {
                return Err(if bytes[j] == 0xFF {
                    j
                } else {
                    last_ff(bytes, from)
                })
            }
        }
    }
    Err(from)
}

/// The position of the last 0xFF of `bytes[from..]`, else `from`.
fn last_ff(bytes: &[u8], from: usize) -> usize {
    bytes[from..]
        .iter()
        .rposition(|&b| b == 0xFF)
        .map_or(from, |k| from + k + 1)
}

/// The fraction of the `w × h` canvas where the map folds (its Jacobian
/// determinant is not positive), sampled on a grid of about 64 × 64 points.
/// Similarities never fold; an affine map folds everywhere or nowhere.
pub fn folded_fraction(map: &Transform, w: u32, h: u32) -> f64 {
    if let Transform::Affine(a) = map {
        return if a.det() > 0.0 { 0.0 } else { 1.0 };
    }
    let step = (w.max(h) as f64 / 64.0).max(1.0);
    let (nx, ny) = (
        (w as f64 / step).ceil() as usize,
        (h as f64 / step).ceil() as usize,
    );
    let (mut px, mut py) = (Vec::with_capacity(nx * ny), Vec::with_capacity(nx * ny));
    for j in 0..ny {
        for i in 0..nx {
            px.push((i as f64 + 0.5) * step - 0.5);
            py.push((j as f64 + 0.5) * step - 0.5);
        }
    }
    let folded = match crate::warp::jacobian_determinants(map, &px, &py) {
        Ok(d) => d.iter().filter(|&&d| d <= 0.0).count(),
        // A map the batched evaluator refuses (non-finite parts): point by point.
        Err(_) => px
            .iter()
            .zip(&py)
            .filter(|&(&x, &y)| map.jacobian(Point::new(x, y)).determinant() <= 0.0)
            .count(),
    };
    folded as f64 / (nx * ny) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn far_outside_threshold() {
        let s = Shape::new(vec![Point::new(10.0, 10.0), Point::new(-40.0, 50.0)]);
        assert_eq!(far_outside(&s, 100, 100), None);
        let s = Shape::new(vec![Point::new(10.0, 10.0), Point::new(170.0, 50.0)]);
        assert_eq!(far_outside(&s, 100, 100).map(|x| x.0), Some(1));
        let s = Shape::new(vec![Point::new(f64::NAN, 10.0)]);
        assert!(far_outside(&s, 100, 100).is_some());
    }

    #[test]
    fn no_landmark_on_a_thin_image_cannot_be_its_landmarks() {
        // Within the margin of a 400 × 10 image (200 px), none on it.
        let s = Shape::new(vec![Point::new(50.0, 30.0), Point::new(60.0, 120.0)]);
        assert_eq!(far_outside(&s, 400, 10), None);
        let m = far_outside_message(&s, 400, 10).unwrap();
        assert!(
            m.contains("none of the 2 landmarks") && m.contains("400x10"),
            "{m}"
        );
        // One on it is enough.
        let s = Shape::new(vec![Point::new(50.0, 5.0), Point::new(60.0, 120.0)]);
        assert_eq!(far_outside_message(&s, 400, 10), None);
    }

    #[test]
    fn outlier_is_flagged() {
        let base = [
            (0.0, 0.0),
            (10.0, 0.0),
            (5.0, 8.0),
            (2.0, 12.0),
            (8.0, 12.0),
            (5.0, 16.0),
        ];
        let mut shapes = Vec::new();
        for k in 0..12 {
            let j = 0.05 * ((k * 7 % 5) as f64 - 2.0);
            shapes.push(Shape::new(
                base.iter()
                    .enumerate()
                    .map(|(i, &(x, y))| Point::new(x + j * i as f64, y - j))
                    .collect(),
            ));
        }
        // Mouth on the chin.
        let mut bad = shapes[0].clone();
        bad.points[5] = Point::new(5.0, 30.0);
        shapes.push(bad);
        let z = outlier_scores(&shapes);
        assert!(z[12].unwrap().is_outlier(), "{z:?}");
        assert!(z[..12].iter().all(|v| !v.unwrap().is_outlier()), "{z:?}");
    }

    #[test]
    fn other_frame_by_roll_and_mirror() {
        let t = [
            Point::new(0.0, 0.0),
            Point::new(10.0, 0.0),
            Point::new(5.0, 8.0),
            Point::new(2.0, 12.0),
        ];
        let turn = |m: [[f64; 2]; 2], p: &Point| {
            Point::new(m[0][0] * p.x + m[0][1] * p.y, m[1][0] * p.x + m[1][1] * p.y)
        };
        let o = orientation_linear(image::metadata::Orientation::Rotate90);
        // Landmarks of a face on its side; upright once turned.
        let side: Vec<Point> = t
            .iter()
            .map(|p| {
                turn(
                    orientation_linear(image::metadata::Orientation::Rotate270),
                    p,
                )
            })
            .collect();
        let used = similarity_fit(&t, &side).unwrap();
        assert!((used.1.abs() - 90.0).abs() < 1e-9, "{used:?}");
        let other: Vec<Point> = side.iter().map(|p| turn(o, p)).collect();
        let other = similarity_fit(&t, &other).unwrap();
        assert!(other.1.abs() < 1e-9 && other.0 < 1e-12, "{other:?}");
        assert_eq!(
            other_frame_fits_better(used, other, true),
            Some(BetterFrame::Upright)
        );
        assert_eq!(other_frame_fits_better(used, other, false), None);
        assert_eq!(other_frame_fits_better(other, used, true), None);
        // A mirrored face fits no similarity until it is flipped back.
        let m = orientation_linear(image::metadata::Orientation::FlipHorizontal);
        let mirrored: Vec<Point> = t.iter().map(|p| turn(m, p)).collect();
        let used = similarity_fit(&t, &mirrored).unwrap();
        let back: Vec<Point> = mirrored.iter().map(|p| turn(m, p)).collect();
        let other = similarity_fit(&t, &back).unwrap();
        assert!(
            used.0 > 0.1
                && other_frame_fits_better(used, other, false) == Some(BetterFrame::Residual),
            "{used:?}"
        );
    }

    #[test]
    fn jpeg_structure() {
        // SOI, an APP0 of length 4, SOS of length 3 with data, EOI.
        let ok = [
            0xFF, 0xD8, 0xFF, 0xE0, 0, 4, 1, 2, 0xFF, 0xDA, 0, 3, 9, 1, 0xFF, 0, 0xFF, 0xD3, 2,
            0xFF, 0xD9,
        ];
        assert_eq!(jpeg_incomplete(&ok), None);
        let mut trailing = ok.to_vec();
        trailing.extend_from_slice(b"trailer");
        assert_eq!(jpeg_incomplete(&trailing), None);
        for cut in 2..ok.len() - 1 {
            let m = jpeg_incomplete(&ok[..cut]);
            assert!(
                m.as_deref().is_some_and(|m| m.contains("truncated")),
                "{cut}: {m:?}"
            );
        }
        assert_eq!(jpeg_incomplete(b"\x89PNG"), None);
        assert!(jpeg_incomplete(&[0xFF, 0xD8, 0xFF, 0xE0, 0, 1]).is_some());
    }

    #[test]
    fn blocked_scan_finds_what_a_byte_by_byte_scan_finds() {
        // The search this check used before its blocks: stop at each 0xFF.
        fn reference(bytes: &[u8], mut i: usize) -> std::result::Result<usize, usize> {
            loop {
                let Some(k) = memchr::memchr(0xFF, &bytes[i..]) else {
                    return Err(i);
                };
                i += k;
                match bytes.get(i + 1) {
                    None => return Err(i),
                    Some(0x00 | 0xD0..=0xD7 | 0xFF) => i += 1,
                    Some(_) => return Ok(i),
                }
            }
        }
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as u32
        };
        for case in 0..300 {
            // Scan-like data: stuffed 0xFF00, restart markers, fill bytes,
            // then sometimes a marker, at any place relative to the blocks.
            let len = 1 + next() as usize % 700;
            let mut v: Vec<u8> = (0..len)
                .map(|_| match next() % 64 {
                    0 => 0xFF,
                    _ => (next() % 255) as u8,
                })
                .collect();
            for k in 0..len - 1 {
                if v[k] == 0xFF {
                    v[k + 1] = [0x00, 0xD3, 0xFF, 0x00][next() as usize % 4];
                }
            }
            if case % 3 == 0 {
                let at = next() as usize % len;
                v.splice(at..at, [0xFF, 0xC4 + (case % 20) as u8]);
            }
            for from in [0, 1, 63, 64, 65, 130] {
                if from <= v.len() {
                    assert_eq!(
                        entropy_end(&v, from),
                        reference(&v, from),
                        "case {case}, from {from}"
                    );
                }
            }
        }
    }

    #[test]
    fn coincident_shape_does_not_hide_outliers() {
        let base = [
            (0.0, 0.0),
            (10.0, 0.0),
            (5.0, 8.0),
            (2.0, 12.0),
            (8.0, 12.0),
        ];
        let mut shapes = vec![Shape::new(vec![Point::new(3.0, 3.0); 5])];
        for k in 0..12 {
            let j = 0.05 * ((k * 3 % 4) as f64 - 1.5);
            shapes.push(Shape::new(
                base.iter()
                    .map(|&(x, y)| Point::new(x + j, y - j * x / 10.0))
                    .collect(),
            ));
        }
        let mut line = shapes[1].clone();
        for p in &mut line.points {
            p.y = 0.5 * p.x;
        }
        shapes.push(line);
        let z = outlier_scores(&shapes);
        assert_eq!(z[0], None);
        assert!(z[13].is_some_and(|z| z.is_outlier()), "{z:?}");
        // Too few faces: no scores at all.
        assert!(outlier_scores(&shapes[..9]).iter().all(Option::is_none));
    }

    #[test]
    fn affine_fold() {
        let flip = Transform::Affine(Affine2 {
            m: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        });
        assert_eq!(folded_fraction(&flip, 10, 10), 1.0);
        assert_eq!(
            folded_fraction(&Transform::Affine(Affine2::identity()), 10, 10),
            0.0
        );
    }
}
