//! Gaussian radial maps evaluated at every pixel, row by row, through the
//! kernel's separability and local support.
//!
//! `exp(−|p − c|²/σ²) = exp(−(x − cx)²/σ²) · exp(−(y − cy)²/σ²)`, so each
//! anchor's x factor is tabulated once per canvas column and its y factor
//! once per canvas row; a pixel then costs one multiply-add per anchor and
//! coordinate and no `exp`. This is the exact map, not an interpolation,
//! which matters for Gaussian maps: their weights are large and cancel
//! (up to 10⁶–10⁷ px on face maps), so the map wiggles on the scale of σ
//! and an interpolation grid needs cells of a few px there.
//!
//! Local support: at a pixel where anchor `i`'s term has magnitude
//! `|w_i|·g ≤ eps` it is dropped. With `N` anchors the dropped terms sum to
//! at most `N·eps` px, which [`GaussRows::new`] sets to a small fraction of
//! the error bound; it also bounds the rounding difference from the
//! per-pixel reference (`std` `exp` of the summed exponent) and refuses maps
//! for which the two together would not stay well inside the bound.

use crate::warp::kernels::{accumulate, Anchors, Batch};

/// Share of the error bound that the dropped terms may use: a tenth, so
/// that at the default 0.01 px bound they move the map by at most 0.001
/// px. Until the sixteenth session it was 10⁻³, a bound a thousandth of the
/// target that nothing needed: the supports' radii were ~9% wider and the
/// London Gaussian map's rows 14% slower (single thread, min of 5
/// interleaved: 2.25 → 1.95 ms); its measured error is below 5·10⁻⁵ px
/// either way.
const DROP_SHARE: f64 = 0.1;
/// Share of the error bound that dropped terms and rounding together may
/// use; maps beyond it are left to the interpolation grid.
const MAX_SHARE: f64 = 0.25;
/// Relative rounding error per term, in units of `f64::EPSILON`, against
/// the reference `exp(−(dx² + dy²)/σ²)`: both round the exponent `a` (at
/// most about `ln(|w|/eps) ≤ 60` where a term is kept) to a few ulp, which
/// moves `g` by `a` times that, plus a few ulp from the two `exp`s, the
/// product and the sum.
const ROUNDING_ULPS: f64 = 400.0;
/// Largest table, in entries, before the map is left to the grid (σ far
/// larger than the canvas with many anchors).
const MAX_TABLE: usize = 1 << 22;

/// The x tables span whole blocks of this many columns (zero outside the
/// support), so that a row is summed block by block: every block of each
/// kernel ([`GaussRows::row`]: 4, [`AVX2_BLOCK`] and 64 columns) lies in
/// one factor's table or none.
const PAD: usize = 192;

/// An anchor that reaches the row being summed: (x table start, its
/// first column, the blocks of the row's chord, weights times the y
/// factor).
type Active = (usize, usize, usize, usize, f64, f64);

/// Columns per block of the AVX2 rows: six vectors of sums per
/// coordinate, which with the two weights and a table vector fill the
/// sixteen registers.
const AVX2_BLOCK: usize = 24;

/// Anchors summed per pass over a row's blocks.
const GROUP: usize = 128;

/// One anchor's factors over its support.
#[derive(Debug, Clone)]
struct Factor {
    cx: f64,
    cy: f64,
    wu: f64,
    wv: f64,
    is2: f64,
    /// `ln(|w|/eps)`: the term is kept where `(dx² + dy²)/σ² < log_ratio`.
    log_ratio: f64,
    /// Columns `x0..x1` where the x factor is kept; the table holds
    /// columns `bx0..bx1` (whole blocks of [`PAD`], zero outside
    /// `x0..x1`) from `table[xoff..]`.
    x0: usize,
    x1: usize,
    bx0: usize,
    bx1: usize,
    xoff: usize,
    /// Rows `y0..y1` with y factors at `table[yoff..]`.
    y0: usize,
    y1: usize,
    yoff: usize,
}

/// A Gaussian radial map prepared for exact evaluation row by row.
#[derive(Debug, Clone)]
pub(super) struct GaussRows {
    /// `[[c, cx, cy]; 2]`: the affine part, `u = c + cx·x + cy·y`.
    affine: [[f64; 3]; 2],
    factors: Vec<Factor>,
    table: Vec<f64>,
    /// Bound on the distance from the reference map, px.
    bound: f64,
}

/// The support `[lo, hi)` within `0..n` of a factor centred at `c` with
/// half-width `hw` (widened to whole pixels, so it errs on keeping terms).
fn support(c: f64, hw: f64, n: usize) -> (usize, usize) {
    let lo = (c - hw).floor();
    let hi = (c + hw).ceil() + 1.0;
    if !(hi > 0.0 && lo < n as f64) {
        return (0, 0);
    }
    (lo.max(0.0) as usize, (hi.min(n as f64)) as usize)
}

/// `out[k] = exp(−(start + k − c)²·is2)`, with the batched kernels.
fn profile(c: f64, is2: f64, start: usize, out: &mut [f64]) {
    let one = Anchors {
        x: vec![c],
        y: vec![0.0],
        wu: vec![1.0],
        wv: vec![0.0],
        is2: vec![is2],
    };
    let px: Vec<f64> = (0..out.len()).map(|k| (start + k) as f64).collect();
    let py = vec![0.0; out.len()];
    let mut unused = vec![0.0; out.len()];
    out.fill(0.0);
    accumulate(Batch::Gaussian, &one, None, &px, &py, out, &mut unused);
}

impl GaussRows {
    /// Prepares the map `u = affine · [1, x, y] + Σ w_i exp(−|p − c_i|²·is2_i)`
    /// (anchors as `(cx, cy, wu, wv, is2)`) on a `width × height` canvas
    /// within `max_error` px of the reference evaluation; `None` where the
    /// weights are so large that rounding could use a sizeable share of
    /// `max_error`, or the tables would be too large.
    pub(super) fn new(
        anchors: &[(f64, f64, f64, f64, f64)],
        affine: [[f64; 3]; 2],
        width: usize,
        height: usize,
        max_error: f64,
    ) -> Option<GaussRows> {
        let n = anchors.len().max(1) as f64;
        let eps = DROP_SHARE * max_error / n;
        let wsum: f64 = anchors.iter().map(|a| a.2.hypot(a.3)).sum();
        let bound = n * eps + ROUNDING_ULPS * (1.0 + n / 64.0) * f64::EPSILON * wsum;
        if !(eps > 0.0 && bound <= MAX_SHARE * max_error) {
            return None;
        }
        let mut factors = Vec::with_capacity(anchors.len());
        let mut size = 0;
        for &(cx, cy, wu, wv, is2) in anchors {
            let wn = wu.hypot(wv);
            let log_ratio = if wn > eps { (wn / eps).ln() } else { 0.0 };
            let hw = (log_ratio / is2).sqrt();
            let (x0, x1) = if log_ratio > 0.0 {
                support(cx, hw, width)
            } else {
                (0, 0)
            };
            let (y0, y1) = if x1 > x0 {
                support(cy, hw, height)
            } else {
                (0, 0)
            };
            if x1 <= x0 || y1 <= y0 {
                // Below eps everywhere on the canvas.
                continue;
            }
            let bx0 = x0 / PAD * PAD;
            let bx1 = x1.next_multiple_of(PAD);
            let xoff = size;
            let yoff = xoff + (bx1 - bx0);
            size = yoff + (y1 - y0);
            if size > MAX_TABLE {
                return None;
            }
            factors.push(Factor {
                cx,
                cy,
                wu,
                wv,
                is2,
                log_ratio,
                x0,
                x1,
                bx0,
                bx1,
                xoff,
                y0,
                y1,
                yoff,
            });
        }
        let mut table = vec![0.0; size];
        for f in &factors {
            let at = f.xoff + (f.x0 - f.bx0);
            profile(f.cx, f.is2, f.x0, &mut table[at..at + (f.x1 - f.x0)]);
            profile(
                f.cy,
                f.is2,
                f.y0,
                &mut table[f.yoff..f.yoff + (f.y1 - f.y0)],
            );
        }
        Some(GaussRows {
            affine,
            factors,
            table,
            bound,
        })
    }

    /// Bound on the distance from the reference per-pixel map, px.
    pub(super) fn bound(&self) -> f64 {
        self.bound
    }

    /// Row `y` into `xs`, `ys` (one entry per canvas column).
    pub(super) fn row(&self, y: usize, xs: &mut [f64], ys: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::avx512() {
            // SAFETY: the CPU has AVX-512F and FMA (checked just above).
            unsafe { self.row_avx512(y, xs, ys) };
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if crate::simd::avx2() {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            unsafe { self.row_avx2(y, xs, ys) };
            return;
        }
        self.row_body::<false, 4>(y, xs, ys);
    }

    /// [`GaussRows::row_body`] compiled for AVX-512F: eight columns per
    /// vector.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn row_avx512(&self, y: usize, xs: &mut [f64], ys: &mut [f64]) {
        self.row_body::<true, 64>(y, xs, ys);
    }

    /// [`GaussRows::row_body`] with AVX2 and FMA intrinsics, in blocks of
    /// [`AVX2_BLOCK`] columns: the same values. The per-anchor loop, most
    /// of a Gaussian warp, keeps its twelve vectors of sums, the two
    /// weights and a table vector in the sixteen registers. Compiled from
    /// `row_body`, blocks of 32 columns spilled four sums, each reloaded
    /// and stored again per anchor, and blocks of 24 were not vectorised
    /// at all (20 ms). London Gaussian rows on Zen 3 (single thread, min
    /// of 20, alternating): 4.13–4.15 ms with `row_body` and 32 columns,
    /// 3.65–3.67 here; 3.98 with 16 columns and 3.82–3.96 with 32 by
    /// hand.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn row_avx2(&self, y: usize, xs: &mut [f64], ys: &mut [f64]) {
        use std::arch::x86_64::*;
        const B: usize = AVX2_BLOCK;
        const NV: usize = B / 4;
        const { assert!(PAD.is_multiple_of(B)) };
        let a = &self.affine;
        let yf = y as f64;
        let (u0, v0) = (a[0][0] + a[0][2] * yf, a[1][0] + a[1][2] * yf);
        let (du, dv) = (_mm256_set1_pd(a[0][1]), _mm256_set1_pd(a[1][1]));
        let (u0, v0) = (_mm256_set1_pd(u0), _mm256_set1_pd(v0));
        let n = xs.len().min(ys.len());
        let iota = _mm256_set_pd(3.0, 2.0, 1.0, 0.0);
        let lanes = _mm256_set_epi64x(3, 2, 1, 0);
        let (pu, pv) = (xs.as_mut_ptr(), ys.as_mut_ptr());
        let table = &self.table;
        self.groups::<B>(y, n, |active, first| {
            for x0 in (0..n).step_by(B) {
                let mask = |k: usize| {
                    _mm256_cmpgt_epi64(_mm256_set1_epi64x(n as i64 - (x0 + 4 * k) as i64), lanes)
                };
                let (mut su, mut sv) = ([_mm256_setzero_pd(); NV], [_mm256_setzero_pd(); NV]);
                for k in 0..NV {
                    if first {
                        let fi = _mm256_add_pd(_mm256_set1_pd((x0 + 4 * k) as f64), iota);
                        su[k] = _mm256_add_pd(u0, _mm256_mul_pd(du, fi));
                        sv[k] = _mm256_add_pd(v0, _mm256_mul_pd(dv, fi));
                    } else {
                        // SAFETY: the mask keeps the lanes below n.
                        unsafe {
                            su[k] = _mm256_maskload_pd(pu.add(x0 + 4 * k), mask(k));
                            sv[k] = _mm256_maskload_pd(pv.add(x0 + 4 * k), mask(k));
                        }
                    }
                }
                for &(off, bx0, b0, b1, au, av) in active {
                    if x0 < b0 || x0 >= b1 {
                        continue;
                    }
                    let Some(t) = table[off + (x0 - bx0)..].first_chunk::<B>() else {
                        continue;
                    };
                    let (au, av) = (_mm256_set1_pd(au), _mm256_set1_pd(av));
                    for k in 0..NV {
                        // SAFETY: four f64 of the B-entry chunk.
                        let tk = unsafe { _mm256_loadu_pd(t.as_ptr().add(4 * k)) };
                        su[k] = _mm256_fmadd_pd(au, tk, su[k]);
                        sv[k] = _mm256_fmadd_pd(av, tk, sv[k]);
                    }
                }
                for k in 0..NV {
                    // SAFETY: the mask keeps the lanes below n.
                    unsafe {
                        _mm256_maskstore_pd(pu.add(x0 + 4 * k), mask(k), su[k]);
                        _mm256_maskstore_pd(pv.add(x0 + 4 * k), mask(k), sv[k]);
                    }
                }
            }
        });
    }

    /// Calls `f(group, first)` for each group of at most [`GROUP`] anchors
    /// that reach row `y` (of `n` columns), in order (once, with an empty
    /// group, when none does); `first` is true for the first group.
    #[inline(always)]
    fn groups<const B: usize>(&self, y: usize, n: usize, mut f: impl FnMut(&[Active], bool)) {
        let mut active = [(0, 0, 0, 0, 0.0, 0.0); GROUP];
        let mut factors = self.factors.iter().peekable();
        let mut first = true;
        while first || factors.peek().is_some() {
            let m = self.next_group::<B>(y, n, &mut factors, &mut active);
            f(&active[..m], first);
            first = false;
        }
    }

    /// The next group of at most [`GROUP`] anchors from `factors` that
    /// reach row `y` (of `n` columns), in order, into `active`; returns
    /// how many.
    #[inline(always)]
    fn next_group<'a, const B: usize>(
        &self,
        y: usize,
        n: usize,
        factors: &mut impl Iterator<Item = &'a Factor>,
        active: &mut [Active; GROUP],
    ) -> usize {
        let yf = y as f64;
        let mut m = 0;
        for f in factors {
            if y < f.y0 || y >= f.y1 {
                continue;
            }
            let dy = yf - f.cy;
            // Columns where (dx² + dy²)/σ² < log_ratio; elsewhere in
            // this row the term is at most eps.
            let rem = f.log_ratio - dy * dy * f.is2;
            if rem <= 0.0 {
                continue;
            }
            let ey = self.table[f.yoff + (y - f.y0)];
            // The blocks that the row's chord of the support meets:
            // the terms in the table's other blocks are below eps.
            let (lo, hi) = support(f.cx, (rem / f.is2).sqrt(), n);
            let (b0, b1) = ((lo / B * B).max(f.bx0), hi.next_multiple_of(B).min(f.bx1));
            if b0 >= b1 {
                continue;
            }
            active[m] = (f.xoff, f.bx0, b0, b1, f.wu * ey, f.wv * ey);
            m += 1;
            if m == GROUP {
                break;
            }
        }
        m
    }

    /// The arithmetic of [`GaussRows::row`]; with `FMA` (callers compiled
    /// for it) each term is one fused multiply-add, which the compiler does
    /// not contract by itself. The row is summed in blocks of `B` columns
    /// (`B` divides [`PAD`]) held in registers across the anchors: summed
    /// anchor by anchor over the whole row, each term also loaded and
    /// stored the sums, three memory operations per multiply-add pair.
    /// Per pixel the terms are added in the same order. A row takes the
    /// whole blocks of an anchor's table that the row's chord of its
    /// support circle meets: the terms beyond the chord in those blocks
    /// are below `eps` and kept (closer to the reference, not farther),
    /// which costs less than bounds per column (single-thread rows 2.5 ->
    /// 2.1 ms, min of 100, against the chord's columns); the blocks beyond
    /// the chord are skipped (about a fifth of the block terms on a circle;
    /// rows 1.82 -> 1.74 ms, min of 6 interleaved).
    #[inline(always)]
    fn row_body<const FMA: bool, const B: usize>(&self, y: usize, xs: &mut [f64], ys: &mut [f64]) {
        const { assert!(PAD.is_multiple_of(B)) };
        let madd = super::madd::<FMA>;
        let a = &self.affine;
        let yf = y as f64;
        let (u0, v0) = (a[0][0] + a[0][2] * yf, a[1][0] + a[1][2] * yf);
        let (du, dv) = (a[0][1], a[1][1]);
        let n = xs.len().min(ys.len());
        self.groups::<B>(y, n, |active, first| {
            for (b, (cx, cy)) in xs[..n].chunks_mut(B).zip(ys[..n].chunks_mut(B)).enumerate() {
                let x0 = b * B;
                let (mut su, mut sv) = ([0.0; B], [0.0; B]);
                if first {
                    for k in 0..B {
                        let fi = (x0 + k) as f64;
                        su[k] = u0 + du * fi;
                        sv[k] = v0 + dv * fi;
                    }
                } else {
                    su[..cx.len()].copy_from_slice(cx);
                    sv[..cy.len()].copy_from_slice(cy);
                }
                for &(off, bx0, b0, b1, au, av) in active {
                    if x0 < b0 || x0 >= b1 {
                        continue;
                    }
                    // bx0 ≤ x0 < bx1, all multiples of B: a whole block
                    // of the table.
                    let Some(t) = self.table[off + (x0 - bx0)..].first_chunk::<B>() else {
                        continue;
                    };
                    for k in 0..B {
                        su[k] = madd(au, t[k], su[k]);
                        sv[k] = madd(av, t[k], sv[k]);
                    }
                }
                cx.copy_from_slice(&su[..cx.len()]);
                cy.copy_from_slice(&sv[..cy.len()]);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(
        anchors: &[(f64, f64, f64, f64, f64)],
        aff: &[[f64; 3]; 2],
        x: f64,
        y: f64,
    ) -> [f64; 2] {
        let mut u = aff[0][0] + aff[0][1] * x + aff[0][2] * y;
        let mut v = aff[1][0] + aff[1][1] * x + aff[1][2] * y;
        for &(cx, cy, wu, wv, is2) in anchors {
            let g = (-((x - cx).powi(2) + (y - cy).powi(2)) * is2).exp();
            u += wu * g;
            v += wv * g;
        }
        [u, v]
    }

    #[test]
    fn rows_match_reference_within_bound_with_large_cancelling_weights() {
        // Weights of ±10⁶ as on real Gaussian face maps, anchors inside and
        // outside the canvas, σ from 5 to 80 px.
        let mut anchors = Vec::new();
        let mut s = 12345u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for k in 0..40 {
            let sigma = 5.0 + 75.0 * rnd();
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            anchors.push((
                -50.0 + 400.0 * rnd(),
                -50.0 + 300.0 * rnd(),
                sign * 1e6 * rnd(),
                -sign * 1e6 * rnd(),
                1.0 / (sigma * sigma),
            ));
        }
        let aff = [[3.0, 1.1, 0.05], [-2.0, -0.03, 0.9]];
        let (w, h) = (301, 203);
        let g = GaussRows::new(&anchors, aff, w, h, 0.01).unwrap();
        assert!(g.bound() <= 0.0025, "bound {}", g.bound());
        let (mut xs, mut ys) = (vec![0.0; w], vec![0.0; w]);
        let mut worst: f64 = 0.0;
        for y in 0..h {
            g.row(y, &mut xs, &mut ys);
            for x in 0..w {
                let e = reference(&anchors, &aff, x as f64, y as f64);
                worst = worst.max((e[0] - xs[x]).hypot(e[1] - ys[x]));
            }
        }
        assert!(
            worst <= g.bound(),
            "worst {worst:e} > bound {:e}",
            g.bound()
        );
        // The AVX2 kernel adds each pixel's terms in the same order, with
        // the same fused multiply-adds and blocks, as the portable loop:
        // the same bits, on a width (301) that ends in a partial block.
        #[cfg(target_arch = "x86_64")]
        if crate::simd::avx2() && !crate::simd::avx512() {
            let (mut px, mut py) = (vec![0.0; w], vec![0.0; w]);
            for y in 0..h {
                g.row(y, &mut xs, &mut ys);
                g.row_body::<true, AVX2_BLOCK>(y, &mut px, &mut py);
                assert!(
                    xs.iter().zip(&px).all(|(a, b)| a.to_bits() == b.to_bits())
                        && ys.iter().zip(&py).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "row {y} differs from the portable loop"
                );
            }
        }
        // Local support did drop terms: the tables are smaller than full.
        assert!(g.table.len() < anchors.len() * (w + h));
    }

    #[test]
    fn dropped_terms_are_bounded_by_eps_per_anchor() {
        // One anchor of weight 1: every column outside its support has
        // g ≤ eps, and inside the support nothing is dropped.
        let anchors = [(50.0, 40.0, 1.0, 0.0, 1.0 / 100.0)];
        let aff = [[0.0; 3]; 2];
        let g = GaussRows::new(&anchors, aff, 200, 100, 0.01).unwrap();
        let eps = DROP_SHARE * 0.01;
        let (mut xs, mut ys) = (vec![0.0; 200], vec![0.0; 200]);
        for y in 0..100 {
            g.row(y, &mut xs, &mut ys);
            for (x, &got) in xs.iter().enumerate() {
                let e = reference(&anchors, &aff, x as f64, y as f64)[0];
                let d = (e - got).abs();
                if got == 0.0 {
                    assert!(e <= eps, "dropped {e} at ({x}, {y})");
                } else {
                    assert!(d < 1e-15, "({x}, {y}): {d:e}");
                }
            }
        }
    }

    #[test]
    fn refuses_weights_whose_rounding_would_matter() {
        let anchors = [(0.0, 0.0, 1e14, 0.0, 1e-4), (5.0, 0.0, -1e14, 0.0, 1e-4)];
        assert!(GaussRows::new(&anchors, [[0.0; 3]; 2], 64, 64, 0.01).is_none());
        assert!(GaussRows::new(&anchors[..1], [[0.0; 3]; 2], 64, 64, 0.0).is_none());
    }
}
