//! Sampling a source image at runs of source coordinates, writing colour
//! plus coverage-times-alpha, monomorphised per channel type, channel count
//! and sampler so that the per-pixel loop has no dynamic dispatch.
//!
//! Coverage of a sample at source position `(sx, sy)` on a `w × h` source:
//! `c(sx, w) · c(sy, h)` with `c(s, n) = clamp(2 · min(s + ½, n − ½ − s), 0, 1)`.
//! It is 1 wherever `s` lies between the outermost pixel centres
//! (`0 ≤ s ≤ n − 1`), falls linearly to 0 across the outer half pixel, and is
//! 0 outside the pixel area `[−½, n − ½]` (and for NaN). Samples are taken
//! with edge clamping: taps beyond the border repeat the border pixel.

use super::Sampling;

/// A channel value type: `u8` or `u16`.
pub(crate) trait Px: Copy + Default + Send + Sync + 'static {
    /// The type's full-scale value.
    const MAX: f32;
    /// Bilinear weights prepared once per pixel.
    type W: Copy;
    /// Weights for fractions `fx, fy` in `[0, 1]`.
    fn bilinear_weights(fx: f64, fy: f64) -> Self::W;
    /// `p00·(1−fx)(1−fy) + p01·fx(1−fy) + p10·(1−fx)fy + p11·fx·fy`, rounded.
    fn bilerp(p00: Self, p01: Self, p10: Self, p11: Self, w: Self::W) -> Self;
    /// The value as a float.
    fn to_f32(self) -> f32;
    /// Rounds a float to the type, clamping to its range (NaN gives 0).
    fn from_f32(v: f32) -> Self;
}

impl Px for u8 {
    const MAX: f32 = 255.0;
    /// 8-bit fixed-point weights: `wx, wy` in `0..=256`.
    type W = (u32, u32);
    #[inline(always)]
    fn bilinear_weights(fx: f64, fy: f64) -> (u32, u32) {
        ((fx * 256.0 + 0.5) as u32, (fy * 256.0 + 0.5) as u32)
    }
    #[inline(always)]
    fn bilerp(p00: u8, p01: u8, p10: u8, p11: u8, (wx, wy): (u32, u32)) -> u8 {
        // Integer arithmetic: 255·256·256 + 2¹⁵ < 2³², and the result ≤ 255.
        let top = p00 as u32 * (256 - wx) + p01 as u32 * wx;
        let bot = p10 as u32 * (256 - wx) + p11 as u32 * wx;
        ((top * (256 - wy) + bot * wy + (1 << 15)) >> 16) as u8
    }
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self as f32
    }
    #[inline(always)]
    fn from_f32(v: f32) -> u8 {
        (v.clamp(0.0, 255.0) + 0.5) as u8
    }
}

impl Px for u16 {
    const MAX: f32 = 65535.0;
    type W = (f32, f32);
    #[inline(always)]
    fn bilinear_weights(fx: f64, fy: f64) -> (f32, f32) {
        (fx as f32, fy as f32)
    }
    #[inline(always)]
    fn bilerp(p00: u16, p01: u16, p10: u16, p11: u16, (wx, wy): (f32, f32)) -> u16 {
        let top = p00 as f32 + (p01 as f32 - p00 as f32) * wx;
        let bot = p10 as f32 + (p11 as f32 - p10 as f32) * wx;
        (top + (bot - top) * wy + 0.5) as u16
    }
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self as f32
    }
    #[inline(always)]
    fn from_f32(v: f32) -> u16 {
        (v.clamp(0.0, 65535.0) + 0.5) as u16
    }
}

/// A source image: `C` interleaved channels of type `T`, at least 2 × 2
/// pixels in memory (smaller images are padded by repetition, see
/// [`Src::new`]) so that a bilinear tap pair always exists.
pub(crate) struct Src<'a, T: Clone, const C: usize> {
    data: std::borrow::Cow<'a, [T]>,
    /// Samples per row in `data`.
    stride: usize,
    /// Columns and rows in `data` (≥ 2).
    pw: usize,
    ph: usize,
    /// The image's own size, for coverage and clamping.
    w: usize,
    h: usize,
}

impl<'a, T: Px, const C: usize> Src<'a, T, C> {
    /// Wraps `data` (`w × h` pixels of `C` channels, `w, h ≥ 1`, exact length
    /// checked by the caller), padding images narrower or shorter than 2 px.
    pub(crate) fn new(data: &'a [T], w: usize, h: usize) -> Self {
        if w >= 2 && h >= 2 {
            return Src {
                data: data.into(),
                stride: w * C,
                pw: w,
                ph: h,
                w,
                h,
            };
        }
        let (pw, ph) = (w.max(2), h.max(2));
        let mut v = Vec::with_capacity(pw * ph * C);
        for y in 0..ph {
            let sy = y.min(h - 1);
            for x in 0..pw {
                let i = (sy * w + x.min(w - 1)) * C;
                v.extend_from_slice(&data[i..i + C]);
            }
        }
        Src {
            data: v.into(),
            stride: pw * C,
            pw,
            ph,
            w,
            h,
        }
    }

    /// Width of the image in px.
    pub(crate) fn width(&self) -> usize {
        self.w
    }

    /// Height of the image in px.
    pub(crate) fn height(&self) -> usize {
        self.h
    }

    #[inline(always)]
    fn nearest(&self, sx: f64, sy: f64) -> [T; C] {
        let x = ((sx.clamp(0.0, (self.w - 1) as f64) + 0.5) as usize).min(self.w - 1);
        let y = ((sy.clamp(0.0, (self.h - 1) as f64) + 0.5) as usize).min(self.h - 1);
        let i = y * self.stride + x * C;
        let mut o = [T::default(); C];
        o.copy_from_slice(&self.data[i..i + C]);
        o
    }

    #[inline(always)]
    fn bilinear(&self, sx: f64, sy: f64) -> [T; C] {
        let cx = sx.clamp(0.0, (self.w - 1) as f64);
        let cy = sy.clamp(0.0, (self.h - 1) as f64);
        // x0 ≤ pw − 2 so the pair (x0, x0 + 1) exists; at the last column
        // the fraction is then 1.
        let x0 = (cx as usize).min(self.pw - 2);
        let y0 = (cy as usize).min(self.ph - 2);
        let w = T::bilinear_weights(cx - x0 as f64, cy - y0 as f64);
        let i = y0 * self.stride + x0 * C;
        // One range check per tap row; the channel loop then indexes
        // slices of known length.
        let r0 = &self.data[i..i + 2 * C];
        let r1 = &self.data[i + self.stride..i + self.stride + 2 * C];
        let mut o = [T::default(); C];
        for (c, oc) in o.iter_mut().enumerate() {
            *oc = T::bilerp(r0[c], r0[C + c], r1[c], r1[C + c], w);
        }
        o
    }

    #[inline(always)]
    fn bicubic(&self, sx: f64, sy: f64) -> [T; C] {
        let cx = sx.clamp(0.0, (self.w - 1) as f64);
        let cy = sy.clamp(0.0, (self.h - 1) as f64);
        let (x0, y0) = (cx as usize, cy as usize);
        let wx = catmull_rom_f32((cx - x0 as f64) as f32);
        let wy = catmull_rom_f32((cy - y0 as f64) as f32);
        let (wm, hm) = (self.w - 1, self.h - 1);
        let xi = [
            x0.saturating_sub(1) * C,
            x0 * C,
            (x0 + 1).min(wm) * C,
            (x0 + 2).min(wm) * C,
        ];
        let yi = [y0.saturating_sub(1), y0, (y0 + 1).min(hm), (y0 + 2).min(hm)];
        let mut acc = [0.0f32; C];
        for (&yk, &wyk) in yi.iter().zip(&wy) {
            let row = &self.data[yk * self.stride..yk * self.stride + self.w * C];
            for (&xj, &wxj) in xi.iter().zip(&wx) {
                let p = &row[xj..xj + C];
                let w = wxj * wyk;
                for (a, &v) in acc.iter_mut().zip(p) {
                    *a += w * v.to_f32();
                }
            }
        }
        let mut o = [T::default(); C];
        for (oc, a) in o.iter_mut().zip(acc) {
            *oc = T::from_f32(a);
        }
        o
    }
}

/// Catmull-Rom weights of the taps at −1, 0, 1, 2 for a fraction `t`.
#[inline(always)]
fn catmull_rom_f32(t: f32) -> [f32; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    ]
}

/// Coverage along one axis of a sample at `s` on an `n`-pixel axis (see the
/// module documentation); assumes `−½ ≤ s ≤ n − ½`.
#[inline(always)]
fn ramp(s: f64, n: usize) -> f32 {
    (2.0 * (s + 0.5)).min(2.0 * (n as f64 - 0.5 - s)).min(1.0) as f32
}

/// The coverage of a sample at `(sx, sy)` on a `w × h` source, in `[0, 1]`.
#[cfg(test)]
pub(crate) fn coverage(sx: f64, sy: f64, w: usize, h: usize) -> f32 {
    if !(sx >= -0.5 && sx <= w as f64 - 0.5 && sy >= -0.5 && sy <= h as f64 - 0.5) {
        return 0.0;
    }
    ramp(sx, w) * ramp(sy, h)
}

/// Samples `src` at `(xs[i], ys[i])` and writes pixel `i` of `out` (`CO`
/// channels: the colour channels, then coverage × source alpha). `CO` is the
/// colour channel count plus one; the source has alpha exactly when `C == CO`.
pub(crate) fn sample_run<T: Px, const C: usize, const CO: usize>(
    src: &Src<'_, T, C>,
    sampling: Sampling,
    xs: &[f64],
    ys: &[f64],
    out: &mut [T],
) {
    debug_assert!(CO == C || CO == C + 1);
    debug_assert!(out.len() == xs.len() * CO && xs.len() == ys.len());
    match sampling {
        Sampling::Nearest => run::<T, C, CO, 0>(src, xs, ys, out),
        Sampling::Bilinear => run::<T, C, CO, 1>(src, xs, ys, out),
        Sampling::Bicubic => run::<T, C, CO, 2>(src, xs, ys, out),
    }
}

/// The per-pixel loop for one sampler `S` (0 nearest, 1 bilinear, 2 bicubic).
#[inline(always)]
fn run<T: Px, const C: usize, const CO: usize, const S: u8>(
    src: &Src<'_, T, C>,
    xs: &[f64],
    ys: &[f64],
    out: &mut [T],
) {
    let (wl, hl) = (src.w as f64 - 0.5, src.h as f64 - 0.5);
    for ((o, &sx), &sy) in out.chunks_exact_mut(CO).zip(xs).zip(ys) {
        // Written so that NaN fails the test and counts as outside.
        if !(sx >= -0.5 && sx <= wl && sy >= -0.5 && sy <= hl) {
            o.fill(T::default());
            continue;
        }
        let cov = ramp(sx, src.w) * ramp(sy, src.h);
        let v = match S {
            0 => src.nearest(sx, sy),
            1 => src.bilinear(sx, sy),
            _ => src.bicubic(sx, sy),
        };
        let a = if C == CO { v[C - 1].to_f32() } else { T::MAX };
        let alpha = T::from_f32(cov * a);
        if alpha.to_f32() == 0.0 {
            // Uncovered pixels are all zero, whatever the sample.
            o.fill(T::default());
            continue;
        }
        o[..CO - 1].copy_from_slice(&v[..CO - 1]);
        o[CO - 1] = alpha;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_point_bilinear_is_exact_at_corners_and_rounds_midpoints() {
        let w = u8::bilinear_weights(0.0, 0.0);
        assert_eq!(u8::bilerp(10, 200, 30, 40, w), 10);
        let w = u8::bilinear_weights(1.0, 1.0);
        assert_eq!(u8::bilerp(10, 200, 30, 40, w), 40);
        let w = u8::bilinear_weights(0.5, 0.0);
        assert_eq!(u8::bilerp(10, 21, 0, 0, w), 16); // 15.5 rounds up
        assert_eq!(
            u8::bilerp(255, 255, 255, 255, u8::bilinear_weights(0.3, 0.7)),
            255
        );
        let w = u16::bilinear_weights(0.25, 0.5);
        // (0·0.75 + 1000·0.25)·0.5 + (2000·0.75 + 3000·0.25)·0.5 = 1250
        assert_eq!(u16::bilerp(0, 1000, 2000, 3000, w), 1250);
    }

    #[test]
    fn coverage_ramp() {
        assert_eq!(coverage(0.0, 0.0, 10, 10), 1.0);
        assert_eq!(coverage(9.0, 5.0, 10, 10), 1.0);
        assert_eq!(coverage(-0.25, 5.0, 10, 10), 0.5);
        assert_eq!(coverage(9.25, 9.25, 10, 10), 0.25);
        assert_eq!(coverage(-0.5, 5.0, 10, 10), 0.0);
        assert_eq!(coverage(-0.6, 5.0, 10, 10), 0.0);
        assert_eq!(coverage(f64::NAN, 5.0, 10, 10), 0.0);
    }

    #[test]
    fn one_pixel_source_is_padded() {
        let data = [7u8, 9];
        let s = Src::<u8, 2>::new(&data, 1, 1);
        assert_eq!(s.bilinear(0.3, -0.2), [7, 9]);
        assert_eq!(s.bicubic(0.0, 0.0), [7, 9]);
        let mut out = [0u8; 2];
        sample_run::<u8, 2, 2>(&s, Sampling::Bilinear, &[0.0], &[0.0], &mut out);
        assert_eq!(out, [7, 9]); // alpha 9 × coverage 1
    }

    #[test]
    fn bicubic_clamps_overshoot() {
        // A step edge: Catmull-Rom overshoots below 0 and above 255.
        let data = [0u8, 0, 255, 255, 0, 0, 255, 255];
        let s = Src::<u8, 1>::new(&data, 4, 2);
        let v: Vec<u8> = (0..=30)
            .map(|i| s.bicubic(i as f64 * 0.1, 0.0)[0])
            .collect();
        assert_eq!(v[0], 0);
        assert_eq!(v[30], 255);
        assert!(v.windows(2).all(|p| p[0] <= p[1]), "{v:?}");
        let s16 = Src::<u16, 1>::new(&[0, 0, 65535, 65535, 0, 0, 65535, 65535], 4, 2);
        assert_eq!(s16.bicubic(2.7, 0.0)[0], 65535);
    }
}
