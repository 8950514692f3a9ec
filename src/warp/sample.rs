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
pub(crate) trait Px: Copy + Default + PartialEq + Send + Sync + 'static {
    /// The type's full-scale value.
    const MAX: f32;
    /// The full-scale value itself (opaque alpha).
    const FULL: Self;
    /// `round(c · a / max)`: colour `c` premultiplied by alpha `a`.
    fn premultiply(c: Self, a: Self) -> Self;
    /// `round(c · max / a)` clamped to `max`, for `a > 0`: the inverse of
    /// [`premultiply`](Self::premultiply).
    fn unpremultiply(c: Self, a: Self) -> Self;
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
    /// The bilinear loop over a run of coordinates (8-bit images have a
    /// fixed-point fast path).
    fn bilinear_run<const C: usize, const CO: usize, P: Coords>(
        src: &Src<'_, Self, C>,
        pts: &P,
        out: &mut [Self],
    );
}

/// `round(c · a / m)` for the channel types' full scale `m` (odd, so the
/// quotient never ties and adding `m / 2` rounds it).
#[inline(always)]
fn premultiply_int(c: u64, a: u64, m: u64) -> u64 {
    (c * a + m / 2) / m
}

/// `round(c · m / a)` clamped to `m`, for `a > 0`.
#[inline(always)]
fn unpremultiply_int(c: u64, a: u64, m: u64) -> u64 {
    ((c * m + a / 2) / a).min(m)
}

impl Px for u8 {
    const MAX: f32 = 255.0;
    const FULL: u8 = 255;
    #[inline(always)]
    fn premultiply(c: u8, a: u8) -> u8 {
        premultiply_int(c.into(), a.into(), 255) as u8
    }
    #[inline(always)]
    fn unpremultiply(c: u8, a: u8) -> u8 {
        unpremultiply_int(c.into(), a.into(), 255) as u8
    }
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
    #[inline(always)]
    fn bilinear_run<const C: usize, const CO: usize, P: Coords>(
        src: &Src<'_, u8, C>,
        pts: &P,
        out: &mut [u8],
    ) {
        bilinear_u8::<C, CO, P>(src, pts, out);
    }
}

impl Px for u16 {
    const MAX: f32 = 65535.0;
    const FULL: u16 = 65535;
    #[inline(always)]
    fn premultiply(c: u16, a: u16) -> u16 {
        premultiply_int(c.into(), a.into(), 65535) as u16
    }
    #[inline(always)]
    fn unpremultiply(c: u16, a: u16) -> u16 {
        unpremultiply_int(c.into(), a.into(), 65535) as u16
    }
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
    #[inline(always)]
    fn bilinear_run<const C: usize, const CO: usize, P: Coords>(
        src: &Src<'_, u16, C>,
        pts: &P,
        out: &mut [u16],
    ) {
        bilinear_generic::<u16, C, CO, P>(src, pts, out);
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
    /// The colour is premultiplied by alpha (see `super::premul`): the
    /// general sampler then writes it premultiplied by the output alpha.
    premultiplied: bool,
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
                premultiplied: false,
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
            premultiplied: false,
        }
    }

    /// Marks the colour as premultiplied by alpha.
    pub(crate) fn premultiplied(self, yes: bool) -> Self {
        Src {
            premultiplied: yes,
            ..self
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

    #[cfg(test)]
    fn bicubic(&self, sx: f64, sy: f64) -> [T; C] {
        self.bicubic_acc(sx, sy).map(T::from_f32)
    }

    /// The bicubic sums, before rounding and clamping to the type.
    #[inline(always)]
    fn bicubic_acc(&self, sx: f64, sy: f64) -> [f32; C] {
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
        acc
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
        Sampling::Bilinear => T::bilinear_run::<C, CO, _>(src, &Points { xs, ys }, out),
        Sampling::Bicubic => run::<T, C, CO, 2>(src, xs, ys, out),
    }
}

/// Samples `src` along an affine run: pixel `i` of `out` takes the source
/// value at `(u0 + i·du, v0 + i·dv)`, exactly as [`sample_run`] would from
/// those coordinates (the same expression, so the results are identical),
/// without writing the coordinates out. `xs` and `ys` are scratch space of
/// the run's length, used by the samplers that have no fused path.
#[allow(clippy::too_many_arguments)]
pub(crate) fn sample_affine_run<T: Px, const C: usize, const CO: usize>(
    src: &Src<'_, T, C>,
    sampling: Sampling,
    [u0, v0, du, dv]: [f64; 4],
    xs: &mut [f64],
    ys: &mut [f64],
    out: &mut [T],
) {
    if sampling == Sampling::Bilinear {
        let n = out.len() / CO;
        T::bilinear_run::<C, CO, _>(src, &Line { u0, v0, du, dv, n }, out);
        return;
    }
    for (i, (x, y)) in xs.iter_mut().zip(ys.iter_mut()).enumerate() {
        let fi = i as f64;
        *x = u0 + du * fi;
        *y = v0 + dv * fi;
    }
    sample_run::<T, C, CO>(src, sampling, xs, ys, out);
}

/// Source coordinates of a run of output pixels, read inside the
/// monomorphised sampling loop.
pub(crate) trait Coords {
    /// Number of pixels in the run.
    fn len(&self) -> usize;
    /// Source position of pixel `i < len()`.
    fn at(&self, i: usize) -> (f64, f64);
    /// Source positions of pixels `i..i + 8` (`i + 8 ≤ len()`).
    #[inline(always)]
    fn at8(&self, i: usize) -> ([f64; 8], [f64; 8]) {
        let (mut x, mut y) = ([0.0; 8], [0.0; 8]);
        for k in 0..8 {
            (x[k], y[k]) = self.at(i + k);
        }
        (x, y)
    }
}

/// Coordinates given per pixel.
struct Points<'a> {
    xs: &'a [f64],
    ys: &'a [f64],
}

impl Coords for Points<'_> {
    #[inline(always)]
    fn len(&self) -> usize {
        self.xs.len().min(self.ys.len())
    }
    #[inline(always)]
    fn at(&self, i: usize) -> (f64, f64) {
        (self.xs[i], self.ys[i])
    }
    /// Two 64-byte copies with one bounds check each: the default's eight
    /// checked pairs cost about 7 instructions per pixel.
    #[inline(always)]
    fn at8(&self, i: usize) -> ([f64; 8], [f64; 8]) {
        let x: [f64; 8] = self.xs[i..i + 8].try_into().expect("8 values");
        let y: [f64; 8] = self.ys[i..i + 8].try_into().expect("8 values");
        (x, y)
    }
}

/// Coordinates along a line: `start + i·step`, not a running sum, so that
/// nothing drifts and the values equal [`MapField::row`](super::MapField::row)'s.
struct Line {
    u0: f64,
    v0: f64,
    du: f64,
    dv: f64,
    n: usize,
}

impl Coords for Line {
    #[inline(always)]
    fn len(&self) -> usize {
        self.n
    }
    #[inline(always)]
    fn at(&self, i: usize) -> (f64, f64) {
        let fi = i as f64;
        (self.u0 + self.du * fi, self.v0 + self.dv * fi)
    }
    #[inline(always)]
    fn at8(&self, i: usize) -> ([f64; 8], [f64; 8]) {
        // One integer conversion, then exact small-integer additions, so
        // that the loop vectorises and each value equals `at(i + k)`.
        let fi = i as f64;
        let (mut x, mut y) = ([0.0; 8], [0.0; 8]);
        for k in 0..8 {
            let f = fi + k as f64;
            x[k] = self.u0 + self.du * f;
            y[k] = self.v0 + self.dv * f;
        }
        (x, y)
    }
}

/// The generic bilinear loop over any coordinate source (the slow path's
/// per-pixel arithmetic, border and coverage included).
#[inline(always)]
fn bilinear_generic<T: Px, const C: usize, const CO: usize, P: Coords>(
    src: &Src<'_, T, C>,
    pts: &P,
    out: &mut [T],
) {
    for (i, o) in out.chunks_exact_mut(CO).take(pts.len()).enumerate() {
        let (sx, sy) = pts.at(i);
        pixel::<T, C, CO, 1>(src, sx, sy, o);
    }
}

/// The 8-bit bilinear loop: the AVX2 kernel for 3 and 4 channels where
/// the CPU has it, else the scalar loop; both give the same values.
#[inline(always)]
fn bilinear_u8<const C: usize, const CO: usize, P: Coords>(
    src: &Src<'_, u8, C>,
    pts: &P,
    out: &mut [u8],
) {
    #[cfg(target_arch = "x86_64")]
    if (C == 3 || C == 4) && CO == 4 && crate::simd::avx512() {
        // SAFETY: the CPU has AVX-512F and BW (checked just above).
        unsafe { avx512::bilinear_rgba::<C, CO, P>(src, pts, out) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if (C == 3 || C == 4) && CO == 4 && crate::simd::avx2() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        unsafe { avx2::bilinear_rgba::<C, CO, P>(src, pts, out) };
        return;
    }
    let n = pts.len().min(out.len() / CO);
    bilinear_u8_scalar::<C, CO, P>(src, pts, 0, n, out);
}

/// The scalar 8-bit bilinear loop over pixels `from..to` of the run.
/// Pixels whose four taps lie inside the image (`0 ≤ sx`, `0 ≤ sy`, the
/// rounded fixed-point position below `w − 1`, `h − 1`: coverage 1, no
/// clamping) take a fixed-point path with no clamps and no coverage
/// arithmetic; the rest (the border ramp, outside, NaN) go through the
/// general [`pixel`]. The fixed-point position `X = ⌊256·sx + ½⌋` gives the
/// generic sampler's tap and weight (`⌊sx⌋`, `round(256·frac)`) except
/// where the weight rounds to 256, where it gives the next tap with weight
/// 0: the same value.
#[inline(always)]
fn bilinear_u8_scalar<const C: usize, const CO: usize, P: Coords>(
    src: &Src<'_, u8, C>,
    pts: &P,
    from: usize,
    to: usize,
    out: &mut [u8],
) {
    let data: &[u8] = &src.data;
    let stride = src.stride;
    let lim = Interior::new(src);
    for (i, o) in out
        .chunks_exact_mut(CO)
        .enumerate()
        .take(to.min(pts.len()))
        .skip(from)
    {
        let (sx, sy) = pts.at(i);
        let Some((x0, wx, y0, wy)) = lim.taps(sx, sy) else {
            pixel::<u8, C, CO, 1>(src, sx, sy, o);
            continue;
        };
        let k = y0 * stride + x0 * C;
        let (Some(r0), Some(r1)) = (
            data.get(k..k + 2 * C),
            data.get(k + stride..k + stride + 2 * C),
        ) else {
            // Unreachable for a consistent `Src`; the general path is safe.
            pixel::<u8, C, CO, 1>(src, sx, sy, o);
            continue;
        };
        let (ix, iy) = (256 - wx, 256 - wy);
        let mut v = [0u8; C];
        for c in 0..C {
            let top = r0[c] as u32 * ix + r0[C + c] as u32 * wx;
            let bot = r1[c] as u32 * ix + r1[C + c] as u32 * wx;
            v[c] = ((top * iy + bot * wy + (1 << 15)) >> 16) as u8;
        }
        if C == CO && v[C - 1] == 0 {
            o.fill(0);
            continue;
        }
        o[..C].copy_from_slice(&v);
        if CO > C {
            o[CO - 1] = 255;
        }
    }
}

/// The interior of a source in 8-bit fixed point: positions whose four
/// bilinear taps exist and whose coverage is 1.
#[derive(Clone, Copy)]
struct Interior {
    /// `256·(w − 1)` and `256·(h − 1)`: fixed-point positions must be below.
    xl: i64,
    yl: i64,
}

impl Interior {
    fn new<T: Px, const C: usize>(src: &Src<'_, T, C>) -> Self {
        Interior {
            xl: 256 * (src.w as i64 - 1),
            yl: 256 * (src.h as i64 - 1),
        }
    }

    /// `(x0, wx, y0, wy)` for an interior position, else `None`.
    #[inline(always)]
    fn taps(&self, sx: f64, sy: f64) -> Option<(usize, u32, usize, u32)> {
        // NaN fails the comparisons; huge values saturate in `as i64`.
        if !(sx >= 0.0 && sy >= 0.0) {
            return None;
        }
        let fx = (sx * 256.0 + 0.5) as i64;
        let fy = (sy * 256.0 + 0.5) as i64;
        if fx >= self.xl || fy >= self.yl {
            return None;
        }
        Some((
            (fx >> 8) as usize,
            (fx & 255) as u32,
            (fy >> 8) as usize,
            (fy & 255) as u32,
        ))
    }
}

/// What a vector bilinear kernel's per-group step reads for one block of
/// `N` pixels, with vectors of type `V`.
#[cfg(target_arch = "x86_64")]
struct Taps<'a, V, const N: usize> {
    /// The source's first byte and row stride.
    base: *const u8,
    stride: usize,
    /// The block's tap offsets.
    ks: &'a [i32; N],
    /// The channel pairing shuffle.
    shuf: V,
    /// `[256 − wx, wx]` as two i16 per pixel, and `wy`, per pixel.
    wxp: V,
    wy: V,
    /// 2¹⁵, per lane.
    round: V,
}

/// The largest tap offset at which the vector kernels may load 8 bytes of
/// both tap rows (`k + stride + 8 ≤ len`), with offsets in i32; `None` for
/// sources that do not fit (too large, or under 2 × 2 pixels), which take
/// the scalar loop.
#[cfg(target_arch = "x86_64")]
fn vector_kmax<const C: usize>(src: &Src<'_, u8, C>) -> Option<i32> {
    let (len, stride) = (src.data.len(), src.stride);
    (len < i32::MAX as usize && len >= stride + 8 && src.w >= 2 && src.h >= 2)
        .then(|| (len - stride - 8) as i32)
}

/// The vector kernels' channel pairing for one 128-bit lane: the two
/// pixels of a tap row interleaved channel by channel as 16-bit lanes
/// `[c(x0), c(x0 + 1)]` (−128: zero); for 3 channels the fourth pair is
/// zero (alpha is set afterwards).
#[cfg(target_arch = "x86_64")]
const fn pairing(c: usize) -> [i8; 16] {
    if c == 4 {
        [
            0, -128, 4, -128, 1, -128, 5, -128, 2, -128, 6, -128, 3, -128, 7, -128,
        ]
    } else {
        [
            0, -128, 3, -128, 1, -128, 4, -128, 2, -128, 5, -128, -128, -128, -128, -128,
        ]
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    //! The 8-bit bilinear kernel for 3- and 4-channel sources with AVX2 and
    //! FMA: eight output pixels per step, with the scalar loop's arithmetic
    //! (fixed-point position, 8-bit weights, exact rounding), so that the
    //! results are identical.
    use super::{bilinear_u8_scalar, pairing, vector_kmax, Coords, Src, Taps};
    use std::arch::x86_64::*;

    /// Samples the run `pts` into `out` (RGBA8). Blocks of eight pixels that
    /// all lie in the interior go through the vector path; any other block,
    /// and the tail, through the scalar loop.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn bilinear_rgba<const C: usize, const CO: usize, P: Coords>(
        src: &Src<'_, u8, C>,
        pts: &P,
        out: &mut [u8],
    ) {
        let n = pts.len().min(out.len() / CO);
        let data: &[u8] = &src.data;
        let stride = src.stride;
        let Some(kmax) = vector_kmax(src).filter(|_| CO == 4) else {
            bilinear_u8_scalar::<C, CO, P>(src, pts, 0, n, out);
            return;
        };
        // The largest interior fixed-point positions and tap offset.
        let xl = _mm256_set1_epi32((256 * (src.w - 1)) as i32 - 1);
        let yl = _mm256_set1_epi32((256 * (src.h - 1)) as i32 - 1);
        let kmax = _mm256_set1_epi32(kmax);
        let c256 = _mm256_set1_pd(256.0);
        let half = _mm256_set1_pd(0.5);
        let m255 = _mm256_set1_epi32(255);
        let i256 = _mm256_set1_epi32(256);
        let vstride = _mm256_set1_epi32(stride as i32);
        let round = _mm256_set1_epi32(1 << 15);
        let alpha = _mm256_set1_epi32(0xff00_0000u32 as i32);
        // SAFETY: 16 bytes.
        let shuf =
            _mm256_broadcastsi128_si256(unsafe { _mm_loadu_si128(pairing(C).as_ptr().cast()) });
        let base = data.as_ptr();
        // What every block's `pair` reads besides its own offsets and weights.
        let run = Taps {
            base,
            stride,
            ks: &[0; 8],
            shuf,
            wxp: round,
            wy: round,
            round,
        };
        // The first stage of the block at `i`: its tap offsets and weights,
        // `None` where a pixel is not in the interior (the block then takes
        // the scalar loop).
        let prepare = |i: usize| -> Option<([i32; 8], __m256i, __m256i)> {
            let (xs, ys) = pts.at8(i);
            // SAFETY: eight f64 in each.
            let (sx0, sx1, sy0, sy1) = unsafe {
                (
                    _mm256_loadu_pd(xs.as_ptr()),
                    _mm256_loadu_pd(xs.as_ptr().add(4)),
                    _mm256_loadu_pd(ys.as_ptr()),
                    _mm256_loadu_pd(ys.as_ptr().add(4)),
                )
            };
            // Sign bits of sx and sy: a block with any set (a negative
            // position, or −0.0) goes to the scalar loop, so that below the
            // positions are ≥ 0 or NaN.
            let neg = _mm256_movemask_pd(_mm256_or_pd(sx0, sy0))
                | _mm256_movemask_pd(_mm256_or_pd(sx1, sy1));
            // X = ⌊256·s + ½⌋: 256·s is exact, so the fused multiply-add
            // rounds as the scalar loop's multiply and add do, and for
            // s ≥ 0 truncation is the floor. NaN and out-of-range values
            // convert to i32::MIN, which `inside` rejects.
            let fix = |a: __m256d| _mm256_cvttpd_epi32(_mm256_fmadd_pd(a, c256, half));
            let fx = _mm256_set_m128i(fix(sx1), fix(sx0));
            let fy = _mm256_set_m128i(fix(sy1), fix(sy0));
            let x0 = _mm256_srai_epi32::<8>(fx);
            let y0 = _mm256_srai_epi32::<8>(fy);
            let k = _mm256_add_epi32(
                _mm256_mullo_epi32(y0, vstride),
                if C == 4 {
                    _mm256_slli_epi32::<2>(x0)
                } else {
                    _mm256_add_epi32(x0, _mm256_slli_epi32::<1>(x0))
                },
            );
            // 0 ≤ a ≤ lim as unsigned comparisons (max(a, lim) = lim):
            // negative values, i32::MIN included, are large as unsigned.
            let le = |a: __m256i, lim: __m256i| _mm256_cmpeq_epi32(_mm256_max_epu32(a, lim), lim);
            let inside = _mm256_and_si256(_mm256_and_si256(le(fx, xl), le(fy, yl)), le(k, kmax));
            if neg != 0 || _mm256_movemask_ps(_mm256_castsi256_ps(inside)) != 0xff {
                return None;
            }
            let mut ks = [0i32; 8];
            // SAFETY: eight i32 out.
            unsafe { _mm256_storeu_si256(ks.as_mut_ptr().cast(), k) };
            // The next output rows read the source rows below these taps.
            // Along a tilted row the taps step from source row to source
            // row, which the hardware prefetcher does not follow, so each
            // block asks for the lines four rows below its first and last
            // pixel (a hint: it never faults, and changes no value). Single-
            // thread affine warp on Zen 1: −20%; on Zen 3: −5%.
            _mm_prefetch::<_MM_HINT_T0>(base.wrapping_add(ks[0] as usize + 4 * stride).cast());
            _mm_prefetch::<_MM_HINT_T0>(base.wrapping_add(ks[7] as usize + 4 * stride).cast());
            let wx = _mm256_and_si256(fx, m255);
            let wy = _mm256_and_si256(fy, m255);
            // [256 − wx, wx] as two i16 per pixel, for madd.
            let wxp = _mm256_or_si256(_mm256_sub_epi32(i256, wx), _mm256_slli_epi32::<16>(wx));
            Some((ks, wxp, wy))
        };
        // Software-pipelined: the next block's first stage is issued beside
        // this block's taps, so that the reorder window (a block is some
        // 170 instructions) holds independent work. With the unsigned
        // interior test above, which keeps two constants fewer live, a
        // single-thread London similarity warp took 2.88 ms against 3.13
        // on Zen 3 (minima of three alternating rounds); either change
        // alone gained at most 2%.
        let mut i = 0;
        let mut cur = if n >= 8 { prepare(0) } else { None };
        while i + 8 <= n {
            let next = if i + 16 <= n { prepare(i + 8) } else { None };
            let Some((ks, wxp, wy)) = cur else {
                bilinear_u8_scalar::<C, CO, P>(src, pts, i, i + 8, out);
                cur = next;
                i += 8;
                continue;
            };
            // Pixels k and k + 4 share a vector (low and high half), so
            // their weights are broadcast within the halves (vpshufd) rather
            // than across them (vpermd: four times the throughput cost on
            // Zen 1), and the two packs leave the pixels in order.
            let taps = Taps {
                ks: &ks,
                wxp,
                wy,
                ..run
            };
            // SAFETY: 0 ≤ k ≤ kmax = len − stride − 8 for every offset
            // (checked in `inside`), so all the 8-byte loads lie in `data`.
            let mut p = _mm256_packus_epi16(
                _mm256_packus_epi32(pair::<0x00>(&taps), pair::<0x55>(&taps)),
                _mm256_packus_epi32(pair::<0xaa>(&taps), pair::<0xff>(&taps)),
            );
            if C == 3 {
                p = _mm256_or_si256(p, alpha);
            } else {
                // Pixels whose alpha is 0 are all zero.
                let transparent =
                    _mm256_cmpeq_epi32(_mm256_and_si256(p, alpha), _mm256_setzero_si256());
                p = _mm256_andnot_si256(transparent, p);
            }
            // SAFETY: i + 8 ≤ n ≤ out.len() / 4, so 32 bytes fit at 4·i.
            _mm256_storeu_si256(out.as_mut_ptr().add(4 * i).cast(), p);
            cur = next;
            i += 8;
        }
        bilinear_u8_scalar::<C, CO, P>(src, pts, i, n, out);
    }

    /// Pixels `k` (low half) and `k + 4` (high half) of a block, `k` from
    /// `S = k·0x55` (the broadcast's shuffle control), as four 32-bit
    /// channels each: `(top·256 + (bottom − top)·wy + 2¹⁵) >> 16`, which is
    /// `top·(256 − wy) + bottom·wy` rounded as the scalar loop does, with one
    /// 32-bit multiply instead of two.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA, and both 8-byte rows at each of the two
    /// offsets (`k`, `k + stride`) must lie inside the source.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn pair<const S: i32>(t: &Taps<'_, __m256i, 8>) -> __m256i {
        let Taps {
            base,
            stride,
            ks,
            shuf,
            wxp,
            wy,
            round,
        } = *t;
        let k = (S & 3) as usize;
        let (a, b) = (ks[k] as usize, ks[k + 4] as usize);
        // SAFETY: the caller's.
        let (r0, r1) = unsafe {
            (
                _mm256_set_m128i(
                    _mm_loadl_epi64(base.add(b).cast()),
                    _mm_loadl_epi64(base.add(a).cast()),
                ),
                _mm256_set_m128i(
                    _mm_loadl_epi64(base.add(b + stride).cast()),
                    _mm_loadl_epi64(base.add(a + stride).cast()),
                ),
            )
        };
        let w = _mm256_shuffle_epi32::<S>(wxp);
        let top = _mm256_madd_epi16(_mm256_shuffle_epi8(r0, shuf), w);
        let bot = _mm256_madd_epi16(_mm256_shuffle_epi8(r1, shuf), w);
        let v = _mm256_add_epi32(
            _mm256_slli_epi32::<8>(top),
            _mm256_mullo_epi32(_mm256_sub_epi32(bot, top), _mm256_shuffle_epi32::<S>(wy)),
        );
        _mm256_srli_epi32::<16>(_mm256_add_epi32(v, round))
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    //! The 8-bit bilinear kernel with AVX-512 (F + BW): sixteen output
    //! pixels per step, laid out as the AVX2 kernel's eight, with the scalar
    //! loop's arithmetic, so that the results are identical.
    use super::{bilinear_u8_scalar, pairing, vector_kmax, Coords, Src, Taps};
    use std::arch::x86_64::*;

    /// Samples the run `pts` into `out` (RGBA8), as
    /// [`super::avx2::bilinear_rgba`] does eight pixels at a time. Pixel
    /// `k + 4j` of a block sits in 128-bit lane `j` of the `k`-th vector, so
    /// that weights broadcast within lanes and the packs leave the pixels in
    /// order; the tap rows are loaded 8 bytes at a time into their lanes
    /// (gathers, which the first AVX-512 kernel used, made it 1.7× slower
    /// than the AVX2 kernel on Zen 5).
    ///
    /// # Safety
    /// The CPU must support AVX-512F, AVX-512BW, AVX2 and FMA.
    #[target_feature(enable = "avx512f,avx512bw,avx2,fma")]
    pub(super) unsafe fn bilinear_rgba<const C: usize, const CO: usize, P: Coords>(
        src: &Src<'_, u8, C>,
        pts: &P,
        out: &mut [u8],
    ) {
        let n = pts.len().min(out.len() / CO);
        let data: &[u8] = &src.data;
        let stride = src.stride;
        let Some(kmax) = vector_kmax(src).filter(|_| CO == 4) else {
            bilinear_u8_scalar::<C, CO, P>(src, pts, 0, n, out);
            return;
        };
        let xl = _mm512_set1_epi32((256 * (src.w - 1)) as i32);
        let yl = _mm512_set1_epi32((256 * (src.h - 1)) as i32);
        let kmax1 = _mm512_set1_epi32(kmax + 1);
        let minus1 = _mm512_set1_epi32(-1);
        let c256 = _mm512_set1_pd(256.0);
        let half = _mm512_set1_pd(0.5);
        let sign = _mm512_set1_epi64(i64::MIN);
        let m255 = _mm512_set1_epi32(255);
        let i256 = _mm512_set1_epi32(256);
        let vstride = _mm512_set1_epi32(stride as i32);
        let round = _mm512_set1_epi32(1 << 15);
        let alpha = _mm512_set1_epi32(0xff00_0000u32 as i32);
        // SAFETY: 16 bytes.
        let shuf = _mm512_broadcast_i32x4(unsafe { _mm_loadu_si128(pairing(C).as_ptr().cast()) });
        let fix = |a: __m512d| _mm512_cvttpd_epi32(_mm512_fmadd_pd(a, c256, half));
        let join =
            |lo: __m256i, hi: __m256i| _mm512_inserti64x4::<1>(_mm512_castsi256_si512(lo), hi);
        let base = data.as_ptr();
        // What every block's `quad` reads besides its own offsets and weights.
        let run = Taps {
            base,
            stride,
            ks: &[0; 16],
            shuf,
            wxp: round,
            wy: round,
            round,
        };
        let mut i = 0;
        while i + 16 <= n {
            let (xa, ya) = pts.at8(i);
            let (xb, yb) = pts.at8(i + 8);
            let sx0 = _mm512_loadu_pd(xa.as_ptr());
            let sx1 = _mm512_loadu_pd(xb.as_ptr());
            let sy0 = _mm512_loadu_pd(ya.as_ptr());
            let sy1 = _mm512_loadu_pd(yb.as_ptr());
            // As in the AVX2 kernel: any sign bit set sends the block to the
            // scalar loop; FMA then truncation is ⌊256·s + ½⌋ for s ≥ 0, and
            // NaN or out-of-range values convert to i32::MIN.
            let neg = _mm512_test_epi64_mask(
                _mm512_or_si512(
                    _mm512_or_si512(_mm512_castpd_si512(sx0), _mm512_castpd_si512(sy0)),
                    _mm512_or_si512(_mm512_castpd_si512(sx1), _mm512_castpd_si512(sy1)),
                ),
                sign,
            );
            let fx = join(fix(sx0), fix(sx1));
            let fy = join(fix(sy0), fix(sy1));
            let x0 = _mm512_srai_epi32::<8>(fx);
            let y0 = _mm512_srai_epi32::<8>(fy);
            let k = _mm512_add_epi32(
                _mm512_mullo_epi32(y0, vstride),
                if C == 4 {
                    _mm512_slli_epi32::<2>(x0)
                } else {
                    _mm512_add_epi32(x0, _mm512_slli_epi32::<1>(x0))
                },
            );
            let inside = _mm512_cmpgt_epi32_mask(fx, minus1)
                & _mm512_cmpgt_epi32_mask(xl, fx)
                & _mm512_cmpgt_epi32_mask(fy, minus1)
                & _mm512_cmpgt_epi32_mask(yl, fy)
                & _mm512_cmpgt_epi32_mask(kmax1, k);
            if neg != 0 || inside != 0xffff {
                bilinear_u8_scalar::<C, CO, P>(src, pts, i, i + 16, out);
                i += 16;
                continue;
            }
            let mut ks = [0i32; 16];
            _mm512_storeu_si512(ks.as_mut_ptr().cast(), k);
            let wx = _mm512_and_si512(fx, m255);
            let wy = _mm512_and_si512(fy, m255);
            let wxp = _mm512_or_si512(_mm512_sub_epi32(i256, wx), _mm512_slli_epi32::<16>(wx));
            // The AVX2 kernel's prefetch of the rows four below.
            _mm_prefetch::<_MM_HINT_T0>(base.wrapping_add(ks[0] as usize + 4 * stride).cast());
            _mm_prefetch::<_MM_HINT_T0>(base.wrapping_add(ks[15] as usize + 4 * stride).cast());
            let taps = Taps {
                ks: &ks,
                wxp,
                wy,
                ..run
            };
            // SAFETY: 0 ≤ k ≤ kmax = len − stride − 8 for every offset
            // (checked in `inside`), so all the 8-byte loads lie in `data`.
            let mut p = _mm512_packus_epi16(
                _mm512_packus_epi32(quad::<0x00>(&taps), quad::<0x55>(&taps)),
                _mm512_packus_epi32(quad::<0xaa>(&taps), quad::<0xff>(&taps)),
            );
            if C == 3 {
                p = _mm512_or_si512(p, alpha);
            } else {
                // Pixels whose alpha is 0 are all zero.
                p = _mm512_maskz_mov_epi32(_mm512_test_epi32_mask(p, alpha), p);
            }
            // SAFETY: i + 16 ≤ n ≤ out.len() / 4, so 64 bytes fit at 4·i.
            _mm512_storeu_si512(out.as_mut_ptr().add(4 * i).cast(), p);
            i += 16;
        }
        bilinear_u8_scalar::<C, CO, P>(src, pts, i, n, out);
    }

    /// Pixels `k`, `k + 4`, `k + 8`, `k + 12` of a block (128-bit lanes 0-3),
    /// `k` from `S = k·0x55`, as four 32-bit channels each, by the AVX2
    /// kernel's `pair` arithmetic.
    ///
    /// # Safety
    /// The CPU must support AVX-512F and BW, and 8 bytes at each of the
    /// offsets and at offset + stride must lie inside the source.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx2,fma")]
    unsafe fn quad<const S: i32>(t: &Taps<'_, __m512i, 16>) -> __m512i {
        let k = (S & 3) as usize;
        let at = |j: usize, d: usize| -> __m128i {
            // SAFETY: the caller's.
            unsafe { _mm_loadl_epi64(t.base.add(t.ks[k + 4 * j] as usize + d).cast()) }
        };
        let row = |d: usize| -> __m512i {
            let lo = _mm256_inserti128_si256::<1>(_mm256_castsi128_si256(at(0, d)), at(1, d));
            let hi = _mm256_inserti128_si256::<1>(_mm256_castsi128_si256(at(2, d)), at(3, d));
            _mm512_inserti64x4::<1>(_mm512_castsi256_si512(lo), hi)
        };
        let (r0, r1) = (row(0), row(t.stride));
        let w = _mm512_shuffle_epi32::<S>(t.wxp);
        let top = _mm512_madd_epi16(_mm512_shuffle_epi8(r0, t.shuf), w);
        let bot = _mm512_madd_epi16(_mm512_shuffle_epi8(r1, t.shuf), w);
        let v = _mm512_add_epi32(
            _mm512_slli_epi32::<8>(top),
            _mm512_mullo_epi32(_mm512_sub_epi32(bot, top), _mm512_shuffle_epi32::<S>(t.wy)),
        );
        _mm512_srli_epi32::<16>(_mm512_add_epi32(v, t.round))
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
    for ((o, &sx), &sy) in out.chunks_exact_mut(CO).zip(xs).zip(ys) {
        pixel::<T, C, CO, S>(src, sx, sy, o);
    }
}

/// One output pixel for sampler `S`: colour, then coverage × source alpha.
#[inline(always)]
fn pixel<T: Px, const C: usize, const CO: usize, const S: u8>(
    src: &Src<'_, T, C>,
    sx: f64,
    sy: f64,
    o: &mut [T],
) {
    let (wl, hl) = (src.w as f64 - 0.5, src.h as f64 - 0.5);
    // Written so that NaN fails the test and counts as outside.
    if !(sx >= -0.5 && sx <= wl && sy >= -0.5 && sy <= hl) {
        o.fill(T::default());
        return;
    }
    let cov = ramp(sx, src.w) * ramp(sy, src.h);
    // The sample, and as floats (bicubic: before clamping) for the
    // premultiplied path; unused values are optimised away.
    let (v, raw) = match S {
        0 => {
            let v = src.nearest(sx, sy);
            (v, v.map(T::to_f32))
        }
        1 => {
            let v = src.bilinear(sx, sy);
            (v, v.map(T::to_f32))
        }
        _ => {
            let acc = src.bicubic_acc(sx, sy);
            (acc.map(T::from_f32), acc)
        }
    };
    let a = if C == CO { v[C - 1].to_f32() } else { T::MAX };
    let alpha = T::from_f32(cov * a);
    if alpha.to_f32() == 0.0 {
        // Uncovered pixels are all zero, whatever the sample.
        o.fill(T::default());
        return;
    }
    if C == CO && src.premultiplied {
        // The colour carries the interpolated source alpha; rescale it to
        // the output alpha (coverage × source alpha), so that the one
        // division by that afterwards restores the colour on the border
        // ramp too. Bicubic divides by its unclamped alpha: where alpha
        // overshoots full scale the colour overshoots with it, and their
        // ratio is the colour. `raw[C − 1] ≥ ½` since `alpha > 0`.
        let k = alpha.to_f32() / raw[C - 1];
        for (oc, &r) in o.iter_mut().zip(&raw[..CO - 1]) {
            *oc = T::from_f32(r * k);
        }
    } else {
        o[..CO - 1].copy_from_slice(&v[..CO - 1]);
    }
    o[CO - 1] = alpha;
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
    fn fast_bilinear_paths_equal_the_generic_sampler() {
        // Positions inside, on the border ramp, outside and NaN, for 3 and
        // 4 channels (with transparent pixels), through the vector kernel
        // (where the CPU has it), the scalar fixed-point loop and the
        // generic sampler: every output byte must agree.
        let (w, h) = (37usize, 23usize);
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut xs: Vec<f64> = (0..997).map(|_| rnd() * (w as f64 + 3.0) - 1.5).collect();
        let mut ys: Vec<f64> = (0..997).map(|_| rnd() * (h as f64 + 3.0) - 1.5).collect();
        // Exact pixel centres, last row/column, and half-way weights.
        xs[..6].copy_from_slice(&[0.0, 36.0, 35.999, 17.5, f64::NAN, 1e300]);
        ys[..6].copy_from_slice(&[0.0, 22.0, 21.9999, 3.5, 1.0, 2.0]);
        let data3: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
        let data4: Vec<u8> = (0..w * h * 4)
            .map(|i| {
                if i % 4 == 3 && i % 13 < 4 {
                    0
                } else {
                    (i * 11 % 253) as u8
                }
            })
            .collect();
        let pts = Points { xs: &xs, ys: &ys };
        let s3 = Src::<u8, 3>::new(&data3, w, h);
        let mut a = vec![0u8; xs.len() * 4];
        let mut b = a.clone();
        let mut c = a.clone();
        bilinear_u8::<3, 4, _>(&s3, &pts, &mut a);
        bilinear_u8_scalar::<3, 4, _>(&s3, &pts, 0, xs.len(), &mut b);
        bilinear_generic::<u8, 3, 4, _>(&s3, &pts, &mut c);
        assert_eq!(a, c);
        assert_eq!(b, c);
        let s4 = Src::<u8, 4>::new(&data4, w, h);
        bilinear_u8::<4, 4, _>(&s4, &pts, &mut a);
        bilinear_u8_scalar::<4, 4, _>(&s4, &pts, 0, xs.len(), &mut b);
        bilinear_generic::<u8, 4, 4, _>(&s4, &pts, &mut c);
        assert_eq!(a, c);
        assert_eq!(b, c);
        // An affine line through the interior, fused and from coordinates.
        let line = Line {
            u0: 0.3,
            v0: 1.7,
            du: 0.37,
            dv: 0.21,
            n: 90,
        };
        let (lx, ly): (Vec<f64>, Vec<f64>) = (0..90).map(|i| line.at(i)).unzip();
        let mut d = vec![0u8; 90 * 4];
        let mut e = d.clone();
        bilinear_u8::<3, 4, _>(&s3, &line, &mut d);
        bilinear_generic::<u8, 3, 4, _>(&s3, &Points { xs: &lx, ys: &ly }, &mut e);
        assert_eq!(d, e);
        assert!(d.chunks(4).filter(|p| p[3] == 255).count() > 60);

        // Every vector kernel this CPU has, not only the one dispatched, on
        // points that are mostly interior (whole vector blocks) with a few
        // border and NaN points among them.
        let mut ix: Vec<f64> = (0..4001).map(|_| rnd() * (w as f64 - 1.0)).collect();
        let mut iy: Vec<f64> = (0..4001).map(|_| rnd() * (h as f64 - 1.0)).collect();
        for k in (0..4001).step_by(97) {
            ix[k] = [-0.3, f64::NAN, 36.2, 1e9, -0.0, -1e-9, 3.0][k % 7];
            iy[k] = [5.0, 3.0, 22.4, -2.0, 4.0, 2.0, -f64::NAN][k % 7];
        }
        let ipts = Points { xs: &ix, ys: &iy };
        let mut want3 = vec![0u8; ix.len() * 4];
        let mut want4 = want3.clone();
        bilinear_generic::<u8, 3, 4, _>(&s3, &ipts, &mut want3);
        bilinear_generic::<u8, 4, 4, _>(&s4, &ipts, &mut want4);
        let mut got = vec![0u8; ix.len() * 4];
        #[cfg(target_arch = "x86_64")]
        {
            if crate::simd::detected() >= crate::simd::Level::Avx2 {
                // SAFETY: the CPU has AVX2 and FMA (checked just above).
                unsafe { avx2::bilinear_rgba::<3, 4, _>(&s3, &ipts, &mut got) };
                assert!(got == want3, "avx2, 3 channels");
                // SAFETY: as above.
                unsafe { avx2::bilinear_rgba::<4, 4, _>(&s4, &ipts, &mut got) };
                assert!(got == want4, "avx2, 4 channels");
            }
            if crate::simd::detected() >= crate::simd::Level::Avx512 {
                // SAFETY: the CPU has AVX-512F and BW (checked just above).
                unsafe { avx512::bilinear_rgba::<3, 4, _>(&s3, &ipts, &mut got) };
                assert!(got == want3, "avx512, 3 channels");
                // SAFETY: as above.
                unsafe { avx512::bilinear_rgba::<4, 4, _>(&s4, &ipts, &mut got) };
                assert!(got == want4, "avx512, 4 channels");
            }
        }
        bilinear_u8::<4, 4, _>(&s4, &ipts, &mut got);
        assert!(got == want4, "dispatched, 4 channels");
        // Most of these points go through whole vector blocks.
        assert!(want4.chunks(4).filter(|p| p[3] != 0).count() > 3500);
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
