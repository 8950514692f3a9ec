//! Forward warp: the source is cut into triangles that are mapped into the
//! output and rasterised there.
//!
//! The vertices are the source pixel centres plus a ring half a pixel
//! outside them (so the triangles cover the whole pixel area
//! `[−½, w − ½] × [−½, h − ½]`, as the coverage of the backward warp does);
//! the ring's images are extrapolated linearly from the two nearest rows or
//! columns of mapped centres (the map is smooth; the exact map is used for
//! images under 2 px). Every quad of four neighbouring vertices gives two
//! triangles. Inside a mapped triangle the map is inverted exactly by its
//! affine barycentric inverse, and the source is sampled there with the
//! chosen sampler; coverage follows from the source position as in the
//! backward warp. Shared edges are intersected with bit-identical
//! arithmetic from both sides and pixel centres on an edge belong to both
//! triangles, so a fold-free map leaves no holes.
//!
//! Where the map folds, the last triangle in source order (rows top to
//! bottom, quads left to right, upper triangle first) wins. Output bands are
//! rasterised in parallel, each visiting the source rows whose image meets
//! it in that same order, so the result does not depend on the threads.

use super::fastmap::MapField;
use super::sample::{sample_run, Px, Src};
use super::Sampling;
use rayon::prelude::*;

/// Output rows per parallel band: few bands, since a slanted source row
/// meets several bands and is visited once per band; at least four bands
/// per thread for balance. Results do not depend on it.
fn band_rows(oh: usize) -> usize {
    oh.div_ceil(4 * rayon::current_num_threads()).clamp(16, 256)
}

/// Source coordinate of vertex `i` along an axis of `n` pixels.
#[inline]
fn vertex_coord(i: usize, n: usize) -> f64 {
    if i == 0 {
        -0.5
    } else if i > n {
        n as f64 - 0.5
    } else {
        (i - 1) as f64
    }
}

/// Per-thread buffers.
struct Scratch {
    /// Field rows of the source (two, for the extrapolated border rows).
    fx: [Vec<f64>; 2],
    fy: [Vec<f64>; 2],
    /// Source coordinates of a span of output pixels.
    xs: Vec<f64>,
    ys: Vec<f64>,
    /// Mapped vertex rows: the top and bottom of the current quad row, and
    /// which vertex rows they hold.
    top: Vec<[f64; 2]>,
    bot: Vec<[f64; 2]>,
    top_row: Option<usize>,
    bot_row: Option<usize>,
}

impl Scratch {
    fn new(sw: usize, ow: usize) -> Self {
        Scratch {
            fx: [vec![0.0; sw], vec![0.0; sw]],
            fy: [vec![0.0; sw], vec![0.0; sw]],
            xs: vec![0.0; ow],
            ys: vec![0.0; ow],
            top: vec![[0.0; 2]; sw + 2],
            bot: vec![[0.0; 2]; sw + 2],
            top_row: None,
            bot_row: None,
        }
    }

    /// Makes `top` hold vertex row `vj` and `bot` vertex row `vj + 1`,
    /// reusing what is already there.
    fn load(&mut self, field: &MapField, vj: usize) {
        if self.top_row == Some(vj) && self.bot_row == Some(vj + 1) {
            return;
        }
        if self.bot_row == Some(vj) {
            std::mem::swap(&mut self.top, &mut self.bot);
            self.top_row = Some(vj);
        } else if self.top_row != Some(vj) {
            let mut t = std::mem::take(&mut self.top);
            self.vertex_row(field, vj, &mut t);
            self.top = t;
            self.top_row = Some(vj);
        }
        let mut b = std::mem::take(&mut self.bot);
        self.vertex_row(field, vj + 1, &mut b);
        self.bot = b;
        self.bot_row = Some(vj + 1);
    }

    /// The mapped positions of vertex row `vj` (source `y = vertex_coord(vj)`).
    fn vertex_row(&mut self, field: &MapField, vj: usize, out: &mut [[f64; 2]]) {
        let (sw, sh) = (field.width() as usize, field.height() as usize);
        if sw < 2 || sh < 2 {
            let y = vertex_coord(vj, sh);
            for (i, o) in out.iter_mut().enumerate() {
                *o = field.exact_point(vertex_coord(i, sw), y);
            }
            return;
        }
        let inner = &mut out[1..=sw];
        if (1..=sh).contains(&vj) {
            field.row((vj - 1) as u32, &mut self.fx[0], &mut self.fy[0]);
            for ((o, &u), &v) in inner.iter_mut().zip(&self.fx[0]).zip(&self.fy[0]) {
                *o = [u, v];
            }
        } else {
            // Half a pixel outside: 1.5·(border row) − 0.5·(next row in).
            let (r0, r1) = if vj == 0 { (0, 1) } else { (sh - 1, sh - 2) };
            let [fx0, fx1] = &mut self.fx;
            let [fy0, fy1] = &mut self.fy;
            field.row(r0 as u32, fx0, fy0);
            field.row(r1 as u32, fx1, fy1);
            for (i, o) in inner.iter_mut().enumerate() {
                *o = [1.5 * fx0[i] - 0.5 * fx1[i], 1.5 * fy0[i] - 0.5 * fy1[i]];
            }
        }
        let ext = |a: [f64; 2], b: [f64; 2]| [1.5 * a[0] - 0.5 * b[0], 1.5 * a[1] - 0.5 * b[1]];
        out[0] = ext(out[1], out[2]);
        out[sw + 1] = ext(out[sw], out[sw - 1]);
    }
}

/// Rasterises the forward image of `src` under `field` (a field over the
/// source canvas) into `out`, `ow` pixels wide, `CO` channels.
pub(crate) fn warp<T: Px, const C: usize, const CO: usize>(
    src: &Src<'_, T, C>,
    field: &MapField,
    sampling: Sampling,
    ow: usize,
    out: &mut [T],
) {
    let (sw, sh) = (src.width(), src.height());
    let (vw, vh) = (sw + 2, sh + 2);
    // Pass 1: the output y-range of every quad row, so that a band visits
    // only the source rows that can reach it.
    let row_range: Vec<(f64, f64)> = (0..vh)
        .into_par_iter()
        .map_init(
            || (Scratch::new(sw, 0), vec![[0.0; 2]; vw]),
            |(s, buf), vj| {
                s.vertex_row(field, vj, buf);
                buf.iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                        (lo.min(p[1]), hi.max(p[1]))
                    })
            },
        )
        .collect();
    let quad_range: Vec<(f64, f64)> = row_range
        .windows(2)
        .map(|r| (r[0].0.min(r[1].0), r[0].1.max(r[1].1)))
        .collect();

    // Pass 2: bands of output rows in parallel.
    let band_h = band_rows(out.len() / (ow * CO));
    out.par_chunks_mut(band_h * ow * CO)
        .enumerate()
        .for_each_init(
            || Scratch::new(sw, ow),
            |s, (b, chunk)| {
                let by0 = b * band_h;
                let by1 = by0 + chunk.len() / (ow * CO);
                let band = Band {
                    y0: by0,
                    y1: by1,
                    ow,
                };
                for (qj, &(lo, hi)) in quad_range.iter().enumerate() {
                    if !(hi >= by0 as f64 && lo <= (by1 - 1) as f64) {
                        continue;
                    }
                    s.load(field, qj);
                    let (sy0, sy1) = (vertex_coord(qj, sh), vertex_coord(qj + 1, sh));
                    for i in 0..vw - 1 {
                        let (sx0, sx1) = (vertex_coord(i, sw), vertex_coord(i + 1, sw));
                        let (p00, p10, p01, p11) = (s.top[i], s.top[i + 1], s.bot[i], s.bot[i + 1]);
                        // Most quads of a long source row miss this band.
                        let qlo = p00[1].min(p10[1]).min(p01[1]).min(p11[1]);
                        let qhi = p00[1].max(p10[1]).max(p01[1]).max(p11[1]);
                        if qhi < by0 as f64 || qlo > (by1 - 1) as f64 {
                            continue;
                        }
                        let (s00, s10, s01, s11) = ([sx0, sy0], [sx1, sy0], [sx0, sy1], [sx1, sy1]);
                        let (xs, ys) = (&mut s.xs, &mut s.ys);
                        band.triangle::<T, C, CO>(
                            src,
                            sampling,
                            [p00, p10, p11],
                            [s00, s10, s11],
                            chunk,
                            xs,
                            ys,
                        );
                        band.triangle::<T, C, CO>(
                            src,
                            sampling,
                            [p00, p11, p01],
                            [s00, s11, s01],
                            chunk,
                            xs,
                            ys,
                        );
                    }
                }
            },
        );
}

/// Output rows `y0..y1`, `ow` pixels wide.
struct Band {
    y0: usize,
    y1: usize,
    ow: usize,
}

impl Band {
    /// Rasterises the triangle with output vertices `v` and source vertices
    /// `s` into this band of `out`.
    #[allow(clippy::too_many_arguments)]
    fn triangle<T: Px, const C: usize, const CO: usize>(
        &self,
        src: &Src<'_, T, C>,
        sampling: Sampling,
        v: [[f64; 2]; 3],
        s: [[f64; 2]; 3],
        out: &mut [T],
        xs: &mut [f64],
        ys: &mut [f64],
    ) {
        if v.iter().flatten().any(|c| !c.is_finite()) {
            return;
        }
        let miny = v[0][1].min(v[1][1]).min(v[2][1]);
        let maxy = v[0][1].max(v[1][1]).max(v[2][1]);
        let ylo = ceil(miny).max(self.y0 as f64);
        let yhi = floor(maxy).min((self.y1 - 1) as f64);
        if ylo > yhi {
            return;
        }
        // Most triangles of a shrinking map hold no pixel centre: leave
        // before any set-up when the bounding box holds none.
        let minx = v[0][0].min(v[1][0]).min(v[2][0]);
        let maxx = v[0][0].max(v[1][0]).max(v[2][0]);
        if ceil(minx).max(0.0) > floor(maxx).min((self.ow - 1) as f64) {
            return;
        }
        // The affine map output → source of this triangle:
        // s(p) = s0 + F · E⁻¹ · (p − v0), E = [v1 − v0, v2 − v0], F = [s1 − s0, s2 − s0].
        let e1 = [v[1][0] - v[0][0], v[1][1] - v[0][1]];
        let e2 = [v[2][0] - v[0][0], v[2][1] - v[0][1]];
        let det = e1[0] * e2[1] - e1[1] * e2[0];
        if det.abs() < 1e-12 {
            return; // degenerate: covers no area
        }
        let inv = [[e2[1] / det, -e2[0] / det], [-e1[1] / det, e1[0] / det]];
        let f1 = [s[1][0] - s[0][0], s[1][1] - s[0][1]];
        let f2 = [s[2][0] - s[0][0], s[2][1] - s[0][1]];
        let m = [
            [
                f1[0] * inv[0][0] + f2[0] * inv[1][0],
                f1[0] * inv[0][1] + f2[0] * inv[1][1],
            ],
            [
                f1[1] * inv[0][0] + f2[1] * inv[1][0],
                f1[1] * inv[0][1] + f2[1] * inv[1][1],
            ],
        ];
        let edges = [edge(v[0], v[1]), edge(v[1], v[2]), edge(v[2], v[0])];
        let xmax_px = (self.ow - 1) as f64;
        for y in ylo as usize..=yhi as usize {
            let yf = y as f64;
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for &(a, b) in &edges {
                if yf < a[1] || yf > b[1] {
                    continue;
                }
                // Exact at the endpoints, so that a centre on a vertex is not
                // lost to rounding on every side of it.
                let (x0, x1) = if yf == a[1] && yf == b[1] {
                    (a[0], b[0]) // horizontal edge on this row
                } else if yf == a[1] {
                    (a[0], a[0])
                } else if yf == b[1] {
                    (b[0], b[0])
                } else {
                    let x = a[0] + (yf - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
                    (x, x)
                };
                lo = lo.min(x0.min(x1));
                hi = hi.max(x0.max(x1));
            }
            let xl = ceil(lo).max(0.0);
            let xr = floor(hi).min(xmax_px);
            if xl > xr {
                continue;
            }
            let (xl, xr) = (xl as usize, xr as usize);
            let n = xr - xl + 1;
            let (dx, dy) = (xl as f64 - v[0][0], yf - v[0][1]);
            let bx = s[0][0] + m[0][0] * dx + m[0][1] * dy;
            let by = s[0][1] + m[1][0] * dx + m[1][1] * dy;
            for (k, (ox, oy)) in xs[..n].iter_mut().zip(ys[..n].iter_mut()).enumerate() {
                let kf = k as f64;
                *ox = bx + m[0][0] * kf;
                *oy = by + m[1][0] * kf;
            }
            let o = ((y - self.y0) * self.ow + xl) * CO;
            sample_run::<T, C, CO>(src, sampling, &xs[..n], &ys[..n], &mut out[o..o + n * CO]);
        }
    }
}

/// `x.floor()` without a libm call (the baseline x86-64 target has no
/// rounding instruction); exact for |x| < 2⁶³, and larger values only ever
/// fall outside the canvas.
#[inline(always)]
fn floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// `x.ceil()`, as [`floor`].
#[inline(always)]
fn ceil(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t < x {
        t + 1.0
    } else {
        t
    }
}

/// An edge with its endpoints in a canonical order (by y, then x), so that
/// the two triangles sharing it compute bit-identical intersections.
#[inline]
fn edge(a: [f64; 2], b: [f64; 2]) -> ([f64; 2], [f64; 2]) {
    if (a[1], a[0]) <= (b[1], b[0]) {
        (a, b)
    } else {
        (b, a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vertex_coords_ring_the_pixel_centres() {
        let v: Vec<f64> = (0..6).map(|i| vertex_coord(i, 4)).collect();
        assert_eq!(v, [-0.5, 0.0, 1.0, 2.0, 3.0, 3.5]);
    }

    #[test]
    fn floor_and_ceil_match_std() {
        for x in [-2.5, -2.0, -0.3, -0.0, 0.0, 0.4, 1.0, 7.999, 1e6 + 0.5] {
            assert_eq!(floor(x), x.floor(), "{x}");
            assert_eq!(ceil(x), x.ceil(), "{x}");
        }
    }

    #[test]
    fn edges_are_canonical() {
        assert_eq!(edge([1.0, 2.0], [0.0, 1.0]), edge([0.0, 1.0], [1.0, 2.0]));
        assert_eq!(edge([3.0, 1.0], [0.0, 1.0]).0, [0.0, 1.0]);
    }
}
