//! Batched evaluation of radial sums `Σ_i w_i · g(|p − c_i|²)` at many
//! points, four points per step across the anchors, in branch-free lane
//! code that the compiler vectorises (AVX2 + FMA where the CPU has them,
//! chosen at run time; the same code runs everywhere else).
//!
//! `ln` and `exp` are evaluated by the polynomial approximations of fdlibm
//! (the classic `__ieee754_log` reduction with its `Lg1..Lg7` minimax
//! polynomial; `exp` as `2^k · e^r` with `|r| ≤ ½ ln 2` and a degree-13
//! Taylor polynomial), both within a few ulp of the correctly rounded
//! value for the arguments that occur (`r² > 0` normal, Gaussian exponents
//! in `[−708, 0]`); smaller ones give 0, as the kernels' limits do. The
//! per-pixel reference [`super::fastmap::map_error`] compares against uses
//! the standard library's `ln` / `exp`, not these.
//!
//! With AVX-512F the same loop runs eight or sixteen points per step. The
//! AVX2 and AVX-512 kernels take `ln` by a table reduction instead (the
//! exponent, a table of centres, a fit of `ln(1 + t)`: AVX-512 16 entries
//! read by a permute and seven terms, AVX2 256 entries read from memory and
//! four terms): under half of fdlibm's operations and no division, accurate
//! to about ten ulp of `max(1, |ln x|)`, far more than the kernels'
//! `r² ln r²` needs.

use crate::transform::Kernel;

/// Points per step.
pub(crate) const L: usize = 4;

/// Anchors of one radial map, structure of arrays.
#[derive(Debug, Clone, Default)]
pub(crate) struct Anchors {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub wu: Vec<f64>,
    pub wv: Vec<f64>,
    /// `1/σ²` (Gaussian), else 0.
    pub is2: Vec<f64>,
}

impl Anchors {
    pub(crate) fn len(&self) -> usize {
        self.x.len()
    }
}

/// How the kernel is evaluated in the batch loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Batch {
    /// `½ r² ln r²`, 0 at `r = 0`.
    ThinPlate,
    /// `exp(−r²/σ²)`.
    Gaussian,
    /// `½ ln(r² + c²)`, with `c²`.
    ShiftedLog(f64),
    /// `√(r² + c²)`, with `c²`: the multiquadric at its default α = ½.
    MultiquadricHalf(f64),
    /// `r^{3/2} = √r · √√r²`: the power kernel at its default α = 3/2.
    PowerThreeHalves,
    /// Any other kernel: scalar, through [`Kernel::eval_r2`].
    Scalar(Kernel),
}

impl Batch {
    pub(crate) fn of(k: Kernel) -> Batch {
        match k {
            Kernel::ThinPlate => Batch::ThinPlate,
            Kernel::Gaussian => Batch::Gaussian,
            Kernel::ShiftedLog { c } => Batch::ShiftedLog(c * c),
            // Square roots instead of `powf` (which does not vectorise and
            // costs tens of ns): within an ulp or two of it.
            Kernel::Multiquadric { alpha: 0.5, c } => Batch::MultiquadricHalf(c * c),
            Kernel::Power { alpha: 1.5 } => Batch::PowerThreeHalves,
            k => Batch::Scalar(k),
        }
    }

    /// Whether the explicit AVX2 / AVX-512 kernels serve this kernel; the
    /// others take the lane code.
    fn vectorised(self) -> bool {
        matches!(
            self,
            Batch::ThinPlate | Batch::Gaussian | Batch::ShiftedLog(_)
        )
    }
}

const LG1: f64 = 6.666_666_666_666_735e-1;
const LG2: f64 = 3.999_999_999_940_942e-1;
const LG3: f64 = 2.857_142_874_366_239e-1;
const LG4: f64 = 2.222_219_843_214_978_4e-1;
const LG5: f64 = 1.818_357_216_161_805e-1;
const LG6: f64 = 1.531_383_769_920_937_3e-1;
const LG7: f64 = 1.479_819_860_511_658_6e-1;
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// `1/c_j`, rounded, for the sixteen mantissa intervals
/// `[1 + j/16, 1 + (j + 1)/16)` with centres `c_j = 1 + (j + ½)/16`.
const RCP: [f64; 16] = [
    0.969_696_969_696_969_7,
    0.914_285_714_285_714_3,
    0.864_864_864_864_864_9,
    0.820_512_820_512_820_5,
    0.780_487_804_878_048_8,
    0.744_186_046_511_627_9,
    0.711_111_111_111_111_1,
    0.680_851_063_829_787_2,
    0.653_061_224_489_795_9,
    0.627_450_980_392_156_9,
    0.603_773_584_905_660_4,
    0.581_818_181_818_181_8,
    0.561_403_508_771_929_8,
    0.542_372_881_355_932_2,
    0.524_590_163_934_426_3,
    0.507_936_507_936_507_9,
];
/// `−ln RCP[j]` of the rounded values, correctly rounded (computed to
/// 50 digits).
const LN_C: [f64; 16] = [
    0.030_771_658_666_753_66,
    0.089_612_158_689_687_17,
    0.145_182_009_844_497_83,
    0.197_825_743_329_919_92,
    0.247_836_163_904_581_2,
    0.295_464_212_893_835_9,
    0.340_926_586_970_593_2,
    0.384_411_698_910_332_06,
    0.426_084_395_310_900_14,
    0.466_089_729_924_599_24,
    0.504_556_010_752_395_3,
    0.541_597_282_432_744_4,
    0.577_315_365_034_823_6,
    0.611_801_541_105_992_9,
    0.645_137_961_373_584_7,
    0.677_398_823_591_806_1,
];
/// `ln(1 + t)/t` on `|t| ≤ 1/32` (the AVX-512 table's range), highest
/// term first: the degree-6 Chebyshev fit (mpmath `chebyfit`, 40 digits).
/// `t·p(t)` is within 1.9·10⁻¹⁵ of `ln(1 + t)` there, against 10⁻¹⁶ for
/// the nine-term Taylor series it replaces, at two multiply-adds fewer
/// per kernel term (about a tenth of a thin-plate term's operations). The
/// maps need far less: a kernel term `r²·½ ln r²` of 10² px then errs by
/// 10⁻¹³ px.
const LN1P: [f64; 7] = [
    0.143_047_219_833_598_33,
    -0.166_880_498_516_709_75,
    0.199_999_907_161_159_04,
    -0.249_999_895_559_318_54,
    0.333_333_333_344_667_3,
    -0.500_000_000_012_750_4,
    1.0,
];
/// Mantissa intervals of the AVX2 kernels' `ln` table: 256 of them, so
/// that `|t| ≤ 1/512` and a cubic suffices (AVX-512 reads its 16-entry
/// table from registers by a permute; AVX2 reads memory, where the size
/// costs nothing but one more shift mask).
#[cfg(target_arch = "x86_64")]
const LN_BITS: u32 = 8;
/// `(r_j, −½ ln r_j)` side by side for the AVX2 kernels' loads: `r_j` is
/// `1/c_j` rounded, for the mantissa intervals `[1 + j/256, 1 + (j + 1)/256)`
/// with centres `c_j = 1 + (j + ½)/256`; the logarithm is of the rounded
/// value, so the reduction `ln x = e·ln 2 − ln r_j + ln(1 + t)`,
/// `t = m·r_j − 1`, is exact but for `ln(1 + t)`'s fit. Evaluated at
/// compile time by [`const_ln`], within 2 ulp.
#[cfg(target_arch = "x86_64")]
static HALF_LN_TABLE: [[f64; 2]; 1 << LN_BITS] = {
    let n = 1 << LN_BITS;
    let mut t = [[0.0; 2]; 1 << LN_BITS];
    let mut j = 0;
    while j < n {
        let r = 1.0 / (1.0 + (j as f64 + 0.5) / n as f64);
        t[j] = [r, -0.5 * const_ln(r)];
        j += 1;
    }
    t
};
/// `ln x` for `x` in `[½, 2]` at compile time: `2·atanh(z)`,
/// `z = (x − 1)/(x + 1)`, `|z| ≤ ⅓`, by Horner's scheme from the smallest
/// term (30 terms: `⅓^61` is far below an ulp).
#[cfg(target_arch = "x86_64")]
const fn const_ln(x: f64) -> f64 {
    let z = (x - 1.0) / (x + 1.0);
    let z2 = z * z;
    let mut k = 30;
    let mut s = 0.0;
    while k > 0 {
        k -= 1;
        s = s * z2 + 1.0 / (2 * k + 1) as f64;
    }
    2.0 * z * s
}
/// `ln(1 + t)/t` on `|t| ≤ 1/512` (the AVX2 table's range), highest term
/// first: the cubic Chebyshev fit (mpmath `chebyfit`, 40 digits). `t·p(t)`
/// is within 7.1·10⁻¹⁶ of `ln(1 + t)` there.
#[cfg(target_arch = "x86_64")]
const LN1P_CUBIC: [f64; 4] = [
    -0.250_000_635_784_469_24,
    0.333_334_096_274_605_5,
    -0.499_999_999_999_696_85,
    0.999_999_999_999_636_2,
];
/// Mantissa bits of √2: mantissas at or above it are halved (exponent + 1)
/// so that the reduced argument lies in `[√½, √2)`.
const SQRT2_MANT: u64 = 0x6_a09e_667f_3bcd;
const MANT: u64 = (1 << 52) - 1;
/// `2^52` as a float, and its bit pattern, for exact small-integer conversions.
const TWO52: f64 = 4_503_599_627_370_496.0;
const TWO52_BITS: u64 = 0x4330_0000_0000_0000;

/// `ln x` for normal positive `x` (fdlibm's reduction and polynomial);
/// 0 for `x` below the smallest normal (including 0 and NaN: callers mask).
#[inline(always)]
pub(crate) fn ln(x: [f64; L]) -> [f64; L] {
    let mut out = [0.0; L];
    for l in 0..L {
        let b = x[l].to_bits();
        let mant = b & MANT;
        let big = mant >= SQRT2_MANT;
        // Biased exponent as an exact float, via 2^52 + E (selects and bit
        // operations only, so that the lanes vectorise).
        let e = f64::from_bits(TWO52_BITS | (b >> 52)) - TWO52;
        let dk = e - if big { 1022.0 } else { 1023.0 };
        let m = f64::from_bits(mant | if big { 1022 << 52 } else { 1023 << 52 });
        let f = m - 1.0;
        let s = f / (2.0 + f);
        let z = s * s;
        let w = z * z;
        let t1 = w * (LG2 + w * (LG4 + w * LG6));
        let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
        let r = t2 + t1;
        let hfsq = 0.5 * f * f;
        let v = dk * LN2_HI - ((hfsq - (s * (hfsq + r) + dk * LN2_LO)) - f);
        out[l] = if x[l] >= f64::MIN_POSITIVE { v } else { 0.0 };
    }
    out
}

/// Taylor coefficients of `e^r`, `1/13!` down to `1/0!`, for Horner's
/// scheme in [`exp_neg`] and its vector twins.
const EXP_TAYLOR: [f64; 14] = [
    1.0 / 6_227_020_800.0,
    1.0 / 479_001_600.0,
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5_040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    0.5,
    1.0,
    1.0,
];

/// `e^x` for `x ≤ 0`; 0 below −708 (where `e^x < 3·10⁻³⁰⁸`) and for NaN.
#[inline(always)]
pub(crate) fn exp_neg(x: [f64; L]) -> [f64; L] {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    // 1.5·2^52: adding it rounds to an integer held in the low mantissa bits.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    let mut out = [0.0; L];
    for l in 0..L {
        let xl = x[l].max(-708.0);
        let t = xl * LOG2E + SHIFT;
        let kf = t - SHIFT;
        // t = 1.5·2^52 + k: the mantissa field holds 2^51 + k.
        let k = (t.to_bits() & MANT) as i64 - (1 << 51);
        let r = (xl - kf * LN2_HI) - kf * LN2_LO;
        // e^r, |r| ≤ 0.347: Taylor to r¹³ (remainder < 4·10⁻¹⁸).
        let mut p = EXP_TAYLOR[0];
        for &q in &EXP_TAYLOR[1..] {
            p = p * r + q;
        }
        let scale = f64::from_bits(((k + 1023) as u64) << 52);
        out[l] = if x[l] >= -708.0 { p * scale } else { 0.0 };
    }
    out
}

/// `g(r²)` for four squared distances, with `1/σ²` for the Gaussian.
#[inline(always)]
fn kernel4(b: Batch, r2: [f64; L], is2: f64) -> [f64; L] {
    match b {
        Batch::ThinPlate => {
            let l = ln(r2);
            let mut g = [0.0; L];
            for k in 0..L {
                g[k] = 0.5 * r2[k] * l[k];
            }
            g
        }
        Batch::Gaussian => {
            let mut a = [0.0; L];
            for k in 0..L {
                a[k] = -r2[k] * is2;
            }
            exp_neg(a)
        }
        Batch::ShiftedLog(c2) => {
            let mut a = [0.0; L];
            for k in 0..L {
                a[k] = r2[k] + c2;
            }
            let l = ln(a);
            let mut g = [0.0; L];
            for k in 0..L {
                g[k] = 0.5 * l[k];
            }
            g
        }
        Batch::MultiquadricHalf(c2) => {
            let mut g = [0.0; L];
            for k in 0..L {
                g[k] = (r2[k] + c2).sqrt();
            }
            g
        }
        Batch::PowerThreeHalves => {
            let mut g = [0.0; L];
            for k in 0..L {
                let r = r2[k].sqrt();
                g[k] = r * r.sqrt();
            }
            g
        }
        Batch::Scalar(kern) => {
            let mut g = [0.0; L];
            for k in 0..L {
                g[k] = kern.eval_r2(r2[k], 0.0);
            }
            g
        }
    }
}

/// Adds anchor `i`'s term at four points into `su`, `sv`.
#[inline(always)]
fn term(
    b: Batch,
    a: &Anchors,
    i: usize,
    x4: &[f64; L],
    y4: &[f64; L],
    su: &mut [f64; L],
    sv: &mut [f64; L],
) {
    let (ax, ay, wu, wv, is2) = (a.x[i], a.y[i], a.wu[i], a.wv[i], a.is2[i]);
    let mut r2 = [0.0; L];
    for k in 0..L {
        let (dx, dy) = (x4[k] - ax, y4[k] - ay);
        r2[k] = dx * dx + dy * dy;
    }
    let g = kernel4(b, r2, is2);
    for k in 0..L {
        su[k] += wu * g[k];
        sv[k] += wv * g[k];
    }
}

/// The loop of [`accumulate`]: for every point `(px[j], py[j])` adds the
/// radial terms of the anchors `which` (all when `None`) into `u[j], v[j]`.
#[inline(always)]
fn accumulate_body(
    b: Batch,
    a: &Anchors,
    which: Option<&[u32]>,
    px: &[f64],
    py: &[f64],
    u: &mut [f64],
    v: &mut [f64],
) {
    in_steps::<L>(px, py, u, v, |x4, y4, su, sv| match which {
        None => {
            for i in 0..a.len() {
                term(b, a, i, x4, y4, su, sv);
            }
        }
        Some(idx) => {
            for &i in idx {
                if (i as usize) < a.len() {
                    term(b, a, i as usize, x4, y4, su, sv);
                }
            }
        }
    });
}

/// Runs `sums` on the points in steps of `S` and adds each step's sums
/// into `u`, `v`: the loop all the implementations share. The last step
/// repeats its last point; the extra lanes are dropped.
#[inline(always)]
fn in_steps<const S: usize>(
    px: &[f64],
    py: &[f64],
    u: &mut [f64],
    v: &mut [f64],
    mut sums: impl FnMut(&[f64; S], &[f64; S], &mut [f64; S], &mut [f64; S]),
) {
    let n = px.len().min(py.len()).min(u.len()).min(v.len());
    let (mut su, mut sv);
    // Whole steps read the points in place: copying them lane by lane
    // into a step's array stalled its vector loads (stores that cannot
    // forward to a wider load).
    let whole = n / S * S;
    for j in (0..whole).step_by(S) {
        let (Some(xs), Some(ys)) = (px[j..].first_chunk::<S>(), py[j..].first_chunk::<S>()) else {
            break;
        };
        (su, sv) = ([0.0; S], [0.0; S]);
        sums(xs, ys, &mut su, &mut sv);
        for (o, s) in u[j..j + S].iter_mut().zip(&su) {
            *o += s;
        }
        for (o, s) in v[j..j + S].iter_mut().zip(&sv) {
            *o += s;
        }
    }
    if whole < n {
        let m = n - whole;
        let (mut xs, mut ys) = ([0.0; S], [0.0; S]);
        for k in 0..S {
            let q = whole + k.min(m - 1);
            xs[k] = px[q];
            ys[k] = py[q];
        }
        (su, sv) = ([0.0; S], [0.0; S]);
        sums(&xs, &ys, &mut su, &mut sv);
        for k in 0..m {
            u[whole + k] += su[k];
            v[whole + k] += sv[k];
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    //! The kernels with explicit AVX2 + FMA intrinsics: the table
    //! reduction of the AVX-512 kernels, four points per anchor step (eight
    //! with fewer than eight anchors), the anchors software-pipelined.
    use super::*;
    use std::arch::x86_64::*;

    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn c(v: f64) -> __m256d {
        _mm256_set1_pd(v)
    }

    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn ci(v: u64) -> __m256i {
        _mm256_set1_epi64x(v as i64)
    }

    /// `½ ln x` by the table reduction of [`super::avx512::half_ln8`], with the
    /// exponent and mantissa taken from the bits: no division. 0 below the
    /// smallest normal and for NaN. The kernels run its two halves,
    /// [`half_ln4_reduce`] and [`half_ln4_finish`], a step apart.
    #[cfg(test)]
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn half_ln4(x: __m256d) -> __m256d {
        _mm256_and_pd(
            half_ln4_finish(half_ln4_reduce(x)),
            _mm256_cmp_pd::<_CMP_GE_OQ>(x, c(f64::MIN_POSITIVE)),
        )
    }

    /// The first half of `½ ln x` for normal positive `x`, the reduction:
    /// `(t, b)` with `½ ln x = b + t·p(t)`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn half_ln4_reduce(x: __m256d) -> [__m256d; 2] {
        let b = _mm256_castpd_si256(x);
        // m ∈ [1, 2) and e (exact small integers; wrong only below the
        // smallest normal, which the mask drops).
        let m = _mm256_castsi256_pd(_mm256_or_si256(
            _mm256_and_si256(b, ci(MANT)),
            ci(1023 << 52),
        ));
        let e = _mm256_sub_pd(
            _mm256_castsi256_pd(_mm256_or_si256(_mm256_srli_epi64::<52>(b), ci(TWO52_BITS))),
            c(TWO52 + 1023.0),
        );
        // The table is read by four scalar loads of `(1/c_j, ½ ln c_j)`
        // pairs, not by gathers: those are microcoded on AMD before Zen 4
        // (on Zen 3 two gathers made the London thin-plate fields' build
        // and rows 20% slower).
        let mut js = [0u64; 4];
        // SAFETY: four u64 out.
        unsafe {
            _mm256_storeu_si256(
                js.as_mut_ptr().cast(),
                _mm256_srli_epi64::<{ 52 - LN_BITS as i32 }>(b),
            )
        };
        let pair = |k: usize| {
            let q = &HALF_LN_TABLE[(js[k] & ((1 << LN_BITS) - 1)) as usize];
            // SAFETY: two f64 in.
            unsafe { _mm_loadu_pd(q.as_ptr()) }
        };
        let (p02, p13) = (
            _mm256_set_m128d(pair(2), pair(0)),
            _mm256_set_m128d(pair(3), pair(1)),
        );
        let (r, l) = (_mm256_unpacklo_pd(p02, p13), _mm256_unpackhi_pd(p02, p13));
        let t = _mm256_fmsub_pd(m, r, c(1.0));
        // One rounding of e·ln 2 costs under 10⁻¹⁶ of the result here.
        [t, _mm256_fmadd_pd(e, c(0.5 * std::f64::consts::LN_2), l)]
    }

    /// The second half of `½ ln x`, the polynomial `b + t·p(t)`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn half_ln4_finish([t, b]: [__m256d; 2]) -> __m256d {
        // Estrin's scheme: three dependent operations. The loop is bound by
        // multiply-adds on cores that split 256-bit operations (AMD before
        // Zen 4), so the cubic of the 256-entry table, two fewer than the
        // 16-entry table's degree 6, pays there.
        let h = |k: usize| c(0.5 * LN1P_CUBIC[3 - k]);
        let t2 = _mm256_mul_pd(t, t);
        let p01 = _mm256_fmadd_pd(h(1), t, h(0));
        let p23 = _mm256_fmadd_pd(h(3), t, h(2));
        let p = _mm256_fmadd_pd(p23, t2, p01);
        _mm256_fmadd_pd(p, t, b)
    }

    /// `ln` of eight values, for the tests.
    #[cfg(test)]
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn ln_array(x: [f64; 8]) -> [f64; 8] {
        let mut out = [0.0; 8];
        for k in [0, 4] {
            // SAFETY: four f64 in and out at k ≤ 4 of eight.
            unsafe {
                _mm256_storeu_pd(out.as_mut_ptr().add(k), {
                    let v = half_ln4(_mm256_loadu_pd(x.as_ptr().add(k)));
                    _mm256_add_pd(v, v)
                })
            };
        }
        out
    }

    /// The first half of `e^x` as [`super::exp_neg`], the reduction:
    /// `(r, 2^k, mask)` with `e^x = 2^k·e^r` where `mask` is set.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn exp4_reduce(x: __m256d) -> [__m256d; 3] {
        const SHIFT: f64 = 6_755_399_441_055_744.0;
        // max_pd returns its second operand for NaN; the mask drops it.
        let xl = _mm256_max_pd(x, c(-708.0));
        let t = _mm256_fmadd_pd(xl, c(std::f64::consts::LOG2_E), c(SHIFT));
        let kf = _mm256_sub_pd(t, c(SHIFT));
        let k = _mm256_sub_epi64(
            _mm256_and_si256(_mm256_castpd_si256(t), ci(MANT)),
            ci(1 << 51),
        );
        let r = _mm256_fnmadd_pd(kf, c(LN2_LO), _mm256_fnmadd_pd(kf, c(LN2_HI), xl));
        let scale = _mm256_castsi256_pd(_mm256_slli_epi64::<52>(_mm256_add_epi64(k, ci(1023))));
        [r, scale, _mm256_cmp_pd::<_CMP_GE_OQ>(x, c(-708.0))]
    }

    /// The second half of `e^x`, the polynomial.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn exp4_finish([r, scale, mask]: [__m256d; 3]) -> __m256d {
        let mut p = c(EXP_TAYLOR[0]);
        for &q in &EXP_TAYLOR[1..] {
            p = _mm256_fmadd_pd(p, r, c(q));
        }
        _mm256_and_pd(_mm256_mul_pd(p, scale), mask)
    }

    /// The first stage of `g(r²)` for kernel `K` (0 thin-plate, 1
    /// Gaussian with `1/σ² = is2`, 2 shifted log with `c2`): its argument
    /// reduction, table reads included. [`g4_finish`] is the second.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn g4_reduce<const K: u8>(r2: __m256d, is2: f64, c2: f64) -> [__m256d; 3] {
        match K {
            // Not clamped: one constant and operation fewer in a loop that
            // its registers bound (Zen 3, one thread: London tps189 warp
            // 13.39 → 12.90 ms, tps68 6.00 → 5.87). At r² = 0 the bits
            // give a finite ½ ln (e = −1023, m = 1) and the product with
            // r² is 0; NaN and ∞ stay so. Below the smallest normal the
            // logarithm is off by a bounded amount, times r² < 10⁻³⁰⁷.
            0 => {
                let [t, b] = half_ln4_reduce(r2);
                [t, b, r2]
            }
            1 => exp4_reduce(_mm256_mul_pd(r2, c(-is2))),
            _ => {
                let x = _mm256_add_pd(r2, c(c2));
                let [t, b] = half_ln4_reduce(x);
                [t, b, _mm256_cmp_pd::<_CMP_GE_OQ>(x, c(f64::MIN_POSITIVE))]
            }
        }
    }

    /// The second stage of `g(r²)`, after [`g4_reduce`].
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn g4_finish<const K: u8>(q: [__m256d; 3]) -> __m256d {
        match K {
            0 => _mm256_mul_pd(q[2], half_ln4_finish([q[0], q[1]])),
            1 => exp4_finish(q),
            _ => _mm256_and_pd(half_ln4_finish([q[0], q[1]]), q[2]),
        }
    }

    /// `(Σ w_u·g, Σ w_v·g)` over the anchors `idx` at the `V` vectors of
    /// points `(x, y)`, for the kernel `b` resolved once, outside the
    /// anchor loop.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn terms4<const V: usize, I: Iterator<Item = usize>>(
        b: Batch,
        a: &Anchors,
        idx: I,
        x: [__m256d; V],
        y: [__m256d; V],
    ) -> ([__m256d; V], [__m256d; V]) {
        match b {
            Batch::ThinPlate => terms_k4::<0, V, I>(0.0, a, idx, x, y),
            Batch::Gaussian => terms_k4::<1, V, I>(0.0, a, idx, x, y),
            Batch::ShiftedLog(c2) => terms_k4::<2, V, I>(c2, a, idx, x, y),
            // Not reached: the caller takes the lane code for these.
            _ => ([_mm256_setzero_pd(); V], [_mm256_setzero_pd(); V]),
        }
    }

    /// [`terms4`] for kernel `K` (0 thin-plate, 1 Gaussian, 2 shifted
    /// log with `c2`). The sums are locals, not captured by a closure, so
    /// they stay in registers across the anchors.
    ///
    /// Software-pipelined in three stages: the distances of anchor
    /// `i + 2`, the argument reduction of anchor `i + 1` (table reads
    /// included) and the polynomial of anchor `i` are issued together.
    /// One anchor's chain is some 70 cycles long on cores that split
    /// 256-bit operations (AMD before Zen 4), so there the reorder window,
    /// not the execution units, bounds the loop. Measured on Zen 1, 182
    /// anchors: 10% faster with two stages than one, 5% more with three.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn terms_k4<const K: u8, const V: usize, I: Iterator<Item = usize>>(
        c2: f64,
        a: &Anchors,
        mut idx: I,
        x: [__m256d; V],
        y: [__m256d; V],
    ) -> ([__m256d; V], [__m256d; V]) {
        let mut u = [_mm256_setzero_pd(); V];
        let mut v = [_mm256_setzero_pd(); V];
        let Some(mut i) = idx.next() else {
            return (u, v);
        };
        let Some(mut j) = idx.next() else {
            let q = reduce_at::<K, V>(a, i, c2, r2_at(a, i, &x, &y));
            finish_at::<K, V>(a, i, q, &mut u, &mut v);
            return (u, v);
        };
        let mut q = reduce_at::<K, V>(a, i, c2, r2_at(a, i, &x, &y));
        let mut r2 = r2_at(a, j, &x, &y);
        for n in idx {
            let r2_next = r2_at(a, n, &x, &y);
            let q_next = reduce_at::<K, V>(a, j, c2, r2);
            finish_at::<K, V>(a, i, q, &mut u, &mut v);
            (i, j, q, r2) = (j, n, q_next, r2_next);
        }
        let q_next = reduce_at::<K, V>(a, j, c2, r2);
        finish_at::<K, V>(a, i, q, &mut u, &mut v);
        finish_at::<K, V>(a, j, q_next, &mut u, &mut v);
        (u, v)
    }

    /// Squared distances of anchor `i` to the points `(x, y)`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn r2_at<const V: usize>(
        a: &Anchors,
        i: usize,
        x: &[__m256d; V],
        y: &[__m256d; V],
    ) -> [__m256d; V] {
        let (ax, ay) = (c(a.x[i]), c(a.y[i]));
        let mut r2 = [_mm256_setzero_pd(); V];
        for k in 0..V {
            let (dx, dy) = (_mm256_sub_pd(x[k], ax), _mm256_sub_pd(y[k], ay));
            r2[k] = _mm256_fmadd_pd(dx, dx, _mm256_mul_pd(dy, dy));
        }
        r2
    }

    /// The first stage of anchor `i`'s terms at the points `(x, y)`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn reduce_at<const K: u8, const V: usize>(
        a: &Anchors,
        i: usize,
        c2: f64,
        r2: [__m256d; V],
    ) -> [[__m256d; 3]; V] {
        let mut q = [[_mm256_setzero_pd(); 3]; V];
        for k in 0..V {
            q[k] = g4_reduce::<K>(r2[k], a.is2[i], c2);
        }
        q
    }

    /// The second stage of anchor `i`'s terms, added into the sums.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn finish_at<const K: u8, const V: usize>(
        a: &Anchors,
        i: usize,
        q: [[__m256d; 3]; V],
        u: &mut [__m256d; V],
        v: &mut [__m256d; V],
    ) {
        let (wu, wv) = (c(a.wu[i]), c(a.wv[i]));
        for k in 0..V {
            let g = g4_finish::<K>(q[k]);
            u[k] = _mm256_fmadd_pd(wu, g, u[k]);
            v[k] = _mm256_fmadd_pd(wv, g, v[k]);
        }
    }

    /// `Σ w·∇g` over all anchors at four points `(x, y)`, as
    /// `[Σ w_u·∂g/∂x, Σ w_u·∂g/∂y, Σ w_v·∂g/∂x, Σ w_v·∂g/∂y]`, for kernel
    /// `K` (0 thin-plate, 1 Gaussian), with [`terms_k4`]'s stages (two
    /// here: one point vector leaves the reorder window room).
    /// `∂g/∂x = dx·h(r²)` with `h = 2·dg/dr²`: `ln r² + 1` for the
    /// thin-plate kernel, `−2·e^{−r²/σ²}/σ²` for the Gaussian.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn gradient_k4<const K: u8>(a: &Anchors, x: __m256d, y: __m256d) -> [__m256d; 4] {
        let mut j = [_mm256_setzero_pd(); 4];
        let (x, y) = ([x], [y]);
        let n = a.len();
        let finish = |j: &mut [__m256d; 4], i: usize, q: [[__m256d; 3]; 1]| {
            let h = match K {
                0 => _mm256_fmadd_pd(half_ln4_finish([q[0][0], q[0][1]]), c(2.0), c(1.0)),
                _ => _mm256_mul_pd(exp4_finish(q[0]), c(-2.0 * a.is2[i])),
            };
            let hx = _mm256_mul_pd(h, _mm256_sub_pd(x[0], c(a.x[i])));
            let hy = _mm256_mul_pd(h, _mm256_sub_pd(y[0], c(a.y[i])));
            let (wu, wv) = (c(a.wu[i]), c(a.wv[i]));
            j[0] = _mm256_fmadd_pd(wu, hx, j[0]);
            j[1] = _mm256_fmadd_pd(wu, hy, j[1]);
            j[2] = _mm256_fmadd_pd(wv, hx, j[2]);
            j[3] = _mm256_fmadd_pd(wv, hy, j[3]);
        };
        // The reduction of anchor i + 1 beside the polynomial of anchor i.
        if n == 0 {
            return j;
        }
        let mut q = reduce_at::<K, 1>(a, 0, 0.0, r2_at(a, 0, &x, &y));
        for i in 1..n {
            let q_next = reduce_at::<K, 1>(a, i, 0.0, r2_at(a, i, &x, &y));
            finish(&mut j, i - 1, q);
            q = q_next;
        }
        finish(&mut j, n - 1, q);
        j
    }

    /// [`super::accumulate_jacobian`] for the thin-plate (`K = 0`) and
    /// Gaussian (`K = 1`) kernels.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn accumulate_jacobian<const K: u8>(
        a: &Anchors,
        px: &[f64],
        py: &[f64],
        jac: &mut [[f64; 4]],
    ) {
        // The closure inherits this function's target features.
        jacobian_in_steps::<4>(px, py, jac, |x, y| {
            // SAFETY: four f64 in each.
            let (x, y) = unsafe { (_mm256_loadu_pd(x.as_ptr()), _mm256_loadu_pd(y.as_ptr())) };
            let g = gradient_k4::<K>(a, x, y);
            let mut out = [[0.0; 4]; 4];
            for (e, o) in g.iter().zip(&mut out) {
                // SAFETY: four f64 out.
                unsafe { _mm256_storeu_pd(o.as_mut_ptr(), *e) };
            }
            out
        });
    }

    /// [`super::accumulate`] with AVX2 and FMA: the explicit kernels for the
    /// vectorised batches, the lane code compiled for these features for
    /// the others.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn accumulate(
        b: Batch,
        a: &Anchors,
        which: Option<&[u32]>,
        px: &[f64],
        py: &[f64],
        u: &mut [f64],
        v: &mut [f64],
    ) {
        if !b.vectorised() {
            // The lane code, compiled here for AVX2: four-lane square
            // roots for the multiquadric and power batches.
            return accumulate_body(b, a, which, px, py, u, v);
        }
        // Measured on Zen 1 (182 anchors): one vector per step, fewer live
        // registers and no spills, is 4% faster than two; with few anchors
        // the two make no difference.
        let many = which.map_or(a.len(), <[u32]>::len) >= 8;
        // The closures inherit this function's target features.
        if many {
            in_steps::<4>(px, py, u, v, |x, y, su, sv| {
                step::<1, 4>(b, a, which, x, y, su, sv)
            })
        } else {
            in_steps::<8>(px, py, u, v, |x, y, su, sv| {
                step::<2, 8>(b, a, which, x, y, su, sv)
            })
        }
    }

    /// [`super::accumulate_row`] for the vectorised kernels, as the AVX-512
    /// one: the points' coordinates made in registers, the sums added into
    /// `u`, `v` in place, eight points per step, then four with the tail
    /// masked. The generic path's staging arrays cost more per call than a
    /// short near list's terms: this path took a London tps68 field's rows
    /// from 2.03–2.15 to 1.78 ms on Zen 3 (one thread, min of 20).
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn accumulate_row(
        b: Batch,
        a: &Anchors,
        which: &[u32],
        x0: f64,
        y: f64,
        u: &mut [f64],
        v: &mut [f64],
    ) {
        let n = u.len().min(v.len());
        let iota = _mm256_set_pd(3.0, 2.0, 1.0, 0.0);
        let lanes = _mm256_set_epi64x(3, 2, 1, 0);
        let yv = [c(y); 2];
        let idx = || which.iter().map(|&i| i as usize).filter(|&i| i < a.len());
        let (pu, pv) = (u.as_mut_ptr(), v.as_mut_ptr());
        let mut j = 0;
        while j + 8 <= n {
            let x = [
                _mm256_add_pd(c(x0 + j as f64), iota),
                _mm256_add_pd(c(x0 + (j + 4) as f64), iota),
            ];
            let (tu, tv) = terms4::<2, _>(b, a, idx(), x, yv);
            for k in 0..2 {
                // SAFETY: j + 8 ≤ n, inside both slices.
                unsafe {
                    let (qu, qv) = (pu.add(j + 4 * k), pv.add(j + 4 * k));
                    _mm256_storeu_pd(qu, _mm256_add_pd(_mm256_loadu_pd(qu), tu[k]));
                    _mm256_storeu_pd(qv, _mm256_add_pd(_mm256_loadu_pd(qv), tv[k]));
                }
            }
            j += 8;
        }
        while j < n {
            let m = _mm256_cmpgt_epi64(_mm256_set1_epi64x((n - j).min(4) as i64), lanes);
            let x = [_mm256_add_pd(c(x0 + j as f64), iota)];
            let (tu, tv) = terms4::<1, _>(b, a, idx(), x, [yv[0]]);
            // SAFETY: the mask covers only the lanes below n.
            unsafe {
                let (qu, qv) = (pu.add(j), pv.add(j));
                let su = _mm256_add_pd(_mm256_maskload_pd(qu, m), tu[0]);
                let sv = _mm256_add_pd(_mm256_maskload_pd(qv, m), tv[0]);
                _mm256_maskstore_pd(qu, m, su);
                _mm256_maskstore_pd(qv, m, sv);
            }
            j += 4;
        }
    }

    /// The sums of one step of `S = 4·V` points, `V` vectors.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn step<const V: usize, const S: usize>(
        b: Batch,
        a: &Anchors,
        which: Option<&[u32]>,
        xs: &[f64; S],
        ys: &[f64; S],
        su: &mut [f64; S],
        sv: &mut [f64; S],
    ) {
        const { assert!(S == 4 * V) };
        // SAFETY: S = 4·V, so each load reads four f64 inside the array.
        let x: [__m256d; V] =
            std::array::from_fn(|k| unsafe { _mm256_loadu_pd(xs.as_ptr().add(4 * k)) });
        let y: [__m256d; V] =
            std::array::from_fn(|k| unsafe { _mm256_loadu_pd(ys.as_ptr().add(4 * k)) });
        let (tu, tv) = match which {
            None => terms4(b, a, 0..a.len(), x, y),
            Some(idx) => terms4(
                b,
                a,
                idx.iter().map(|&i| i as usize).filter(|&i| i < a.len()),
                x,
                y,
            ),
        };
        for k in 0..V {
            // SAFETY: as for the loads.
            unsafe {
                _mm256_storeu_pd(su.as_mut_ptr().add(4 * k), tu[k]);
                _mm256_storeu_pd(sv.as_mut_ptr().add(4 * k), tv[k]);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    //! The kernels with AVX-512F: the lane code's reductions and polynomials,
    //! eight points per vector and sixteen per anchor step. `ln`'s one
    //! division, which bounds the AVX2 loop's throughput, becomes a 14-bit
    //! reciprocal estimate, a Newton step and a residual correction (within
    //! an ulp of the quotient).
    use super::*;
    use std::arch::x86_64::*;

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn c(v: f64) -> __m512d {
        _mm512_set1_pd(v)
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn ci(v: u64) -> __m512i {
        _mm512_set1_epi64(v as i64)
    }

    /// `½ ln x` (the kernels' form) by table reduction: `x = 2^e·m`,
    /// `m ∈ [1, 2)` (`getexp`,
    /// `getmant`); the top four mantissa bits pick `c_j`, and
    /// `ln x = e·ln 2 + ln c_j + ln(1 + t)` with `t = m/c_j − 1`,
    /// `|t| ≤ 1/32`, where the seven-term fit [`LN1P`] errs by under
    /// `2·10⁻¹⁵`. About half the operations of fdlibm's reduction
    /// ([`super::ln`]), and no division. The error is about ten ulp of
    /// `max(1, |ln x|)`: absolute near
    /// `x = 1`, which is what the kernels need, since their terms are
    /// `r²·ln r²` and `ln(r² + c²)`. `x` below the smallest normal, and
    /// NaN, give 0.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(super) fn half_ln8(x: __m512d) -> __m512d {
        _mm512_maskz_mov_pd(
            _mm512_cmp_pd_mask::<_CMP_GE_OQ>(x, c(f64::MIN_POSITIVE)),
            half_ln8_normal(x),
        )
    }

    /// [`half_ln8`] without its mask: only for normal positive `x` (the
    /// thin-plate kernel clamps `r²` instead, one operation fewer).
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn half_ln8_normal(x: __m512d) -> __m512d {
        // SAFETY: 16 f64 in each table, read as two vectors of eight.
        let (r_lo, r_hi, l_lo, l_hi) = unsafe {
            (
                _mm512_loadu_pd(RCP.as_ptr()),
                _mm512_loadu_pd(RCP.as_ptr().add(8)),
                _mm512_mul_pd(_mm512_loadu_pd(LN_C.as_ptr()), c(0.5)),
                _mm512_mul_pd(_mm512_loadu_pd(LN_C.as_ptr().add(8)), c(0.5)),
            )
        };
        let e = _mm512_getexp_pd(x);
        let m = _mm512_getmant_pd::<_MM_MANT_NORM_1_2, _MM_MANT_SIGN_ZERO>(x);
        // The permutes read the low four bits: mantissa bits 51..48.
        let j = _mm512_srli_epi64::<48>(_mm512_castpd_si512(x));
        let r = _mm512_permutex2var_pd(r_lo, j, r_hi);
        let l = _mm512_permutex2var_pd(l_lo, j, l_hi);
        let t = _mm512_fmsub_pd(m, r, c(1.0));
        let mut p = c(0.5 * LN1P[0]);
        for q in &LN1P[1..] {
            p = _mm512_fmadd_pd(p, t, c(0.5 * q));
        }
        // One rounding of e·ln 2 costs under 10⁻¹⁶ of the result here.
        _mm512_add_pd(
            _mm512_fmadd_pd(e, c(0.5 * std::f64::consts::LN_2), l),
            _mm512_mul_pd(p, t),
        )
    }

    /// `e^x` as [`super::exp_neg`].
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(super) fn exp8(x: __m512d) -> __m512d {
        const SHIFT: f64 = 6_755_399_441_055_744.0;
        let xl = _mm512_max_pd(x, c(-708.0));
        let t = _mm512_fmadd_pd(xl, c(std::f64::consts::LOG2_E), c(SHIFT));
        let kf = _mm512_sub_pd(t, c(SHIFT));
        let k = _mm512_sub_epi64(
            _mm512_and_si512(_mm512_castpd_si512(t), ci(MANT)),
            ci(1 << 51),
        );
        let r = _mm512_fnmadd_pd(kf, c(LN2_LO), _mm512_fnmadd_pd(kf, c(LN2_HI), xl));
        let mut p = c(EXP_TAYLOR[0]);
        for &q in &EXP_TAYLOR[1..] {
            p = _mm512_fmadd_pd(p, r, c(q));
        }
        let scale = _mm512_castsi512_pd(_mm512_slli_epi64::<52>(_mm512_add_epi64(k, ci(1023))));
        // NaN and x < −708 fail the compare and give 0.
        _mm512_maskz_mov_pd(
            _mm512_cmp_pd_mask::<_CMP_GE_OQ>(x, c(-708.0)),
            _mm512_mul_pd(p, scale),
        )
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn g8(b: Batch, r2: __m512d, is2: f64) -> __m512d {
        match b {
            // r² = 0 gives 0 · ½ ln(MIN_POSITIVE) = 0; NaN stays NaN.
            Batch::ThinPlate => {
                _mm512_mul_pd(r2, half_ln8_normal(_mm512_max_pd(r2, c(f64::MIN_POSITIVE))))
            }
            Batch::Gaussian => exp8(_mm512_mul_pd(r2, c(-is2))),
            Batch::ShiftedLog(c2) => half_ln8(_mm512_add_pd(r2, c(c2))),
            // Not reached: the caller takes the lane code for these.
            _ => _mm512_setzero_pd(),
        }
    }

    /// `(Σ w_u·g, Σ w_v·g)` over the anchors `idx` at the `V` vectors of
    /// points `(x, y)`, for the kernel `b` resolved once, outside the
    /// anchor loop.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn terms8<const V: usize, I: Iterator<Item = usize>>(
        b: Batch,
        a: &Anchors,
        idx: I,
        x: [__m512d; V],
        y: [__m512d; V],
    ) -> ([__m512d; V], [__m512d; V]) {
        match b {
            Batch::ThinPlate => terms_k8::<0, V, I>(0.0, a, idx, x, y),
            Batch::Gaussian => terms_k8::<1, V, I>(0.0, a, idx, x, y),
            Batch::ShiftedLog(c2) => terms_k8::<2, V, I>(c2, a, idx, x, y),
            // Not reached: the caller takes the lane code for these.
            _ => ([_mm512_setzero_pd(); V], [_mm512_setzero_pd(); V]),
        }
    }

    /// [`terms8`] for kernel `K` (0 thin-plate, 1 Gaussian, 2 shifted
    /// log with `c2`). The sums are locals, not captured by a closure, so
    /// they stay in registers across the anchors.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn terms_k8<const K: u8, const V: usize, I: Iterator<Item = usize>>(
        c2: f64,
        a: &Anchors,
        idx: I,
        x: [__m512d; V],
        y: [__m512d; V],
    ) -> ([__m512d; V], [__m512d; V]) {
        let b = match K {
            0 => Batch::ThinPlate,
            1 => Batch::Gaussian,
            _ => Batch::ShiftedLog(c2),
        };
        let mut u = [_mm512_setzero_pd(); V];
        let mut v = [_mm512_setzero_pd(); V];
        for i in idx {
            let (ax, ay) = (c(a.x[i]), c(a.y[i]));
            let (wu, wv) = (c(a.wu[i]), c(a.wv[i]));
            for k in 0..V {
                let (dx, dy) = (_mm512_sub_pd(x[k], ax), _mm512_sub_pd(y[k], ay));
                let r2 = _mm512_fmadd_pd(dx, dx, _mm512_mul_pd(dy, dy));
                let g = g8(b, r2, a.is2[i]);
                u[k] = _mm512_fmadd_pd(wu, g, u[k]);
                v[k] = _mm512_fmadd_pd(wv, g, v[k]);
            }
        }
        (u, v)
    }

    /// [`super::accumulate`] for the vectorised kernels.
    #[target_feature(enable = "avx512f")]
    pub(super) fn accumulate(
        b: Batch,
        a: &Anchors,
        which: Option<&[u32]>,
        px: &[f64],
        py: &[f64],
        u: &mut [f64],
        v: &mut [f64],
    ) {
        // Measured (thin-plate, 182 anchors; one Gaussian anchor per call
        // in the separable evaluator): with many anchors the steps overlap
        // in the out-of-order window and one vector per step, fewer live
        // registers and shorter tails, is 8% faster than two; with few
        // anchors each step's polynomial latency shows, and two
        // independent vectors are 7% faster than one.
        let many = which.map_or(a.len(), <[u32]>::len) >= 8;
        // The closures inherit this function's target features.
        if many {
            in_steps::<8>(px, py, u, v, |x, y, su, sv| {
                step::<1, 8>(b, a, which, x, y, su, sv)
            })
        } else {
            in_steps::<16>(px, py, u, v, |x, y, su, sv| {
                step::<2, 16>(b, a, which, x, y, su, sv)
            })
        }
    }

    /// The sums of one step of `S = 8·V` points, `V` vectors.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn step<const V: usize, const S: usize>(
        b: Batch,
        a: &Anchors,
        which: Option<&[u32]>,
        xs: &[f64; S],
        ys: &[f64; S],
        su: &mut [f64; S],
        sv: &mut [f64; S],
    ) {
        const { assert!(S == 8 * V) };
        // SAFETY: S = 8·V, so each load reads eight f64 inside the array.
        let x: [__m512d; V] =
            std::array::from_fn(|k| unsafe { _mm512_loadu_pd(xs.as_ptr().add(8 * k)) });
        let y: [__m512d; V] =
            std::array::from_fn(|k| unsafe { _mm512_loadu_pd(ys.as_ptr().add(8 * k)) });
        let (tu, tv) = match which {
            None => terms8(b, a, 0..a.len(), x, y),
            Some(idx) => terms8(
                b,
                a,
                idx.iter().map(|&i| i as usize).filter(|&i| i < a.len()),
                x,
                y,
            ),
        };
        for k in 0..V {
            // SAFETY: as for the loads.
            unsafe {
                _mm512_storeu_pd(su.as_mut_ptr().add(8 * k), tu[k]);
                _mm512_storeu_pd(sv.as_mut_ptr().add(8 * k), tv[k]);
            }
        }
    }

    /// [`super::accumulate_jacobian`] for the thin-plate (`K = 0`) and
    /// Gaussian (`K = 1`) kernels, eight points per vector: `Σ w·∇g` with
    /// `∇g = (dx, dy)·h(r²)`, `h = ln r² + 1` (thin-plate; `r² = 0` gives a
    /// finite `h` times `dx = dy = 0`) or `−2·e^{−r²/σ²}/σ²` (Gaussian), as
    /// the AVX2 kernel computes it.
    #[target_feature(enable = "avx512f")]
    pub(super) fn accumulate_jacobian<const K: u8>(
        a: &Anchors,
        px: &[f64],
        py: &[f64],
        jac: &mut [[f64; 4]],
    ) {
        // The closure inherits this function's target features.
        jacobian_in_steps::<8>(px, py, jac, |x, y| {
            // SAFETY: eight f64 in each.
            let (x, y) = unsafe { (_mm512_loadu_pd(x.as_ptr()), _mm512_loadu_pd(y.as_ptr())) };
            let mut j = [_mm512_setzero_pd(); 4];
            for i in 0..a.len() {
                let (dx, dy) = (_mm512_sub_pd(x, c(a.x[i])), _mm512_sub_pd(y, c(a.y[i])));
                let r2 = _mm512_fmadd_pd(dx, dx, _mm512_mul_pd(dy, dy));
                let h = match K {
                    0 => _mm512_fmadd_pd(
                        half_ln8_normal(_mm512_max_pd(r2, c(f64::MIN_POSITIVE))),
                        c(2.0),
                        c(1.0),
                    ),
                    _ => _mm512_mul_pd(exp8(_mm512_mul_pd(r2, c(-a.is2[i]))), c(-2.0 * a.is2[i])),
                };
                let (hx, hy) = (_mm512_mul_pd(h, dx), _mm512_mul_pd(h, dy));
                let (wu, wv) = (c(a.wu[i]), c(a.wv[i]));
                j[0] = _mm512_fmadd_pd(wu, hx, j[0]);
                j[1] = _mm512_fmadd_pd(wu, hy, j[1]);
                j[2] = _mm512_fmadd_pd(wv, hx, j[2]);
                j[3] = _mm512_fmadd_pd(wv, hy, j[3]);
            }
            let mut out = [[0.0; 8]; 4];
            for (e, o) in j.iter().zip(&mut out) {
                // SAFETY: eight f64 out.
                unsafe { _mm512_storeu_pd(o.as_mut_ptr(), *e) };
            }
            out
        });
    }

    /// [`super::accumulate_row`] for the vectorised kernels: the points'
    /// coordinates made in registers (`x0 + j`, `y`), the sums added into
    /// `u`, `v` in place, the tail masked. No staging arrays: the generic
    /// path's scalar copies in and out cost more per call than a short
    /// near list's terms (see [`super::accumulate_row`]).
    #[target_feature(enable = "avx512f")]
    pub(super) fn accumulate_row(
        b: Batch,
        a: &Anchors,
        which: &[u32],
        x0: f64,
        y: f64,
        u: &mut [f64],
        v: &mut [f64],
    ) {
        let n = u.len().min(v.len());
        let iota = _mm512_set_pd(7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0, 0.0);
        let yv = [c(y); 2];
        let idx = || which.iter().map(|&i| i as usize).filter(|&i| i < a.len());
        let (pu, pv) = (u.as_mut_ptr(), v.as_mut_ptr());
        let mut j = 0;
        // Sixteen points per step (two independent vectors: a short near
        // list's polynomial latency shows otherwise), then eight at a time.
        while j + 16 <= n {
            let x = [
                _mm512_add_pd(c(x0 + j as f64), iota),
                _mm512_add_pd(c(x0 + (j + 8) as f64), iota),
            ];
            let (tu, tv) = terms8::<2, _>(b, a, idx(), x, yv);
            for k in 0..2 {
                // SAFETY: j + 16 ≤ n, inside both slices.
                unsafe {
                    let (qu, qv) = (pu.add(j + 8 * k), pv.add(j + 8 * k));
                    _mm512_storeu_pd(qu, _mm512_add_pd(_mm512_loadu_pd(qu), tu[k]));
                    _mm512_storeu_pd(qv, _mm512_add_pd(_mm512_loadu_pd(qv), tv[k]));
                }
            }
            j += 16;
        }
        while j < n {
            let m: __mmask8 = if n - j >= 8 {
                0xff
            } else {
                (1u8 << (n - j)) - 1
            };
            let x = [_mm512_add_pd(c(x0 + j as f64), iota)];
            let (tu, tv) = terms8::<1, _>(b, a, idx(), x, [yv[0]]);
            // SAFETY: the mask covers only the lanes below n.
            unsafe {
                let (qu, qv) = (pu.add(j), pv.add(j));
                let su = _mm512_add_pd(_mm512_maskz_loadu_pd(m, qu), tu[0]);
                let sv = _mm512_add_pd(_mm512_maskz_loadu_pd(m, qv), tv[0]);
                _mm512_mask_storeu_pd(qu, m, su);
                _mm512_mask_storeu_pd(qv, m, sv);
            }
            j += 8;
        }
    }

    /// `ln` of eight values (twice `half_ln8`: exact), for the tests.
    #[cfg(test)]
    #[target_feature(enable = "avx512f")]
    pub(super) fn ln_array(x: [f64; 8]) -> [f64; 8] {
        let mut out = [0.0; 8];
        // SAFETY: eight f64 in and out.
        unsafe {
            let v = half_ln8(_mm512_loadu_pd(x.as_ptr()));
            _mm512_storeu_pd(out.as_mut_ptr(), _mm512_add_pd(v, v))
        };
        out
    }

    /// `e^x` of eight values, for the tests.
    #[cfg(test)]
    #[target_feature(enable = "avx512f")]
    pub(super) fn exp_array(x: [f64; 8]) -> [f64; 8] {
        let mut out = [0.0; 8];
        // SAFETY: eight f64 in and out.
        unsafe { _mm512_storeu_pd(out.as_mut_ptr(), exp8(_mm512_loadu_pd(x.as_ptr()))) };
        out
    }
}

/// Adds `Σ_i w_i · g(|p − c_i|²)` over the anchors `which` (all when
/// `None`) into `(u[j], v[j])` for every point `p = (px[j], py[j])`.
pub(crate) fn accumulate(
    b: Batch,
    a: &Anchors,
    which: Option<&[u32]>,
    px: &[f64],
    py: &[f64],
    u: &mut [f64],
    v: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    if b.vectorised() && crate::simd::avx512() {
        // SAFETY: the CPU has AVX-512F (checked just above).
        unsafe { avx512::accumulate(b, a, which, px, py, u, v) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        unsafe { avx2::accumulate(b, a, which, px, py, u, v) };
        return;
    }
    accumulate_body(b, a, which, px, py, u, v)
}

/// Adds the terms of the anchors `which` into `(u[j], v[j])` at the points
/// `(x0 + j, y)` of one row: [`accumulate`] for a run of pixels, as the
/// fast map's local corrections add them.
pub(crate) fn accumulate_row(
    b: Batch,
    a: &Anchors,
    which: &[u32],
    x0: f64,
    y: f64,
    u: &mut [f64],
    v: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    if b.vectorised() && crate::simd::avx512() {
        // SAFETY: the CPU has AVX-512F (checked just above).
        unsafe { avx512::accumulate_row(b, a, which, x0, y, u, v) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if b.vectorised() && crate::simd::avx2() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        unsafe { avx2::accumulate_row(b, a, which, x0, y, u, v) };
        return;
    }
    const S: usize = 64;
    let py = [y; S];
    let mut px = [0.0; S];
    for (c, (cu, cv)) in u.chunks_mut(S).zip(v.chunks_mut(S)).enumerate() {
        let n = cu.len().min(cv.len());
        for (k, p) in px[..n].iter_mut().enumerate() {
            *p = x0 + (c * S + k) as f64;
        }
        accumulate(b, a, Some(which), &px[..n], &py[..n], cu, cv);
    }
}

/// Adds the Jacobian of the radial sum `Σ_i w_i · g(|p − c_i|²)`,
/// `[∂u/∂x, ∂u/∂y, ∂v/∂x, ∂v/∂y]`, at every point `p = (px[j], py[j])`
/// into `jac[j]`, analytically: one kernel evaluation per term instead of
/// the four of central differences. Returns `false`, and leaves `jac` as
/// it was, where there is no vector derivative for this kernel or CPU (the
/// thin-plate and Gaussian kernels with AVX2 and FMA, or AVX-512, have
/// one); the caller then takes differences of [`accumulate`].
pub(crate) fn accumulate_jacobian(
    b: Batch,
    a: &Anchors,
    px: &[f64],
    py: &[f64],
    jac: &mut [[f64; 4]],
) -> bool {
    jacobian_at(crate::simd::level(), b, a, px, py, jac)
}

/// The Jacobian kernels' loop: `step` takes `L` points (the last group
/// repeats its last point; the extra lanes are dropped) and gives their
/// `[∂u/∂x, ∂u/∂y, ∂v/∂x, ∂v/∂y]` by lanes, which are added into `jac`.
#[inline(always)]
fn jacobian_in_steps<const L: usize>(
    px: &[f64],
    py: &[f64],
    jac: &mut [[f64; 4]],
    mut step: impl FnMut(&[f64; L], &[f64; L]) -> [[f64; L]; 4],
) {
    let n = px.len().min(py.len()).min(jac.len());
    let mut k = 0;
    while k < n {
        let m = (n - k).min(L);
        let lanes = |s: &[f64]| -> [f64; L] { std::array::from_fn(|l| s[k + l.min(m - 1)]) };
        let out = step(&lanes(px), &lanes(py));
        for (l, j) in jac[k..k + m].iter_mut().enumerate() {
            for (e, je) in j.iter_mut().enumerate() {
                *je += out[e][l];
            }
        }
        k += m;
    }
}

/// [`accumulate_jacobian`] with the kernels of level `level` at most (and
/// of the CPU's), so that the tests can run each.
fn jacobian_at(
    level: crate::simd::Level,
    b: Batch,
    a: &Anchors,
    px: &[f64],
    py: &[f64],
    jac: &mut [[f64; 4]],
) -> bool {
    let gaussian = match b {
        Batch::ThinPlate => false,
        Batch::Gaussian => true,
        _ => return false,
    };
    #[cfg(target_arch = "x86_64")]
    {
        use crate::simd::Level;
        let level = level.min(crate::simd::detected());
        // SAFETY (all four): the CPU has the level's features (`detected`).
        if level >= Level::Avx512 {
            match gaussian {
                false => unsafe { avx512::accumulate_jacobian::<0>(a, px, py, jac) },
                true => unsafe { avx512::accumulate_jacobian::<1>(a, px, py, jac) },
            }
            return true;
        }
        if level >= Level::Avx2 {
            match gaussian {
                false => unsafe { avx2::accumulate_jacobian::<0>(a, px, py, jac) },
                true => unsafe { avx2::accumulate_jacobian::<1>(a, px, py, jac) },
            }
            return true;
        }
    }
    let _ = (level, gaussian, a, px, py, jac);
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b.abs().max(1e-300)).abs()
    }

    #[test]
    fn ln_matches_std_to_a_few_ulp() {
        let mut worst: f64 = 0.0;
        let mut x = 1e-300;
        while x < 1e300 {
            for t in [1.0, 1.0 + 1e-9, 1.2, 1.414, 1.4143, 1.7, 1.999_999] {
                let v = x * t;
                let got = ln([v, v * 0.5, v * 3.0, 1.0])[..3].to_vec();
                for (g, w) in got.iter().zip([v.ln(), (v * 0.5).ln(), (v * 3.0).ln()]) {
                    worst = worst.max(rel(*g, w));
                }
            }
            x *= 7.3;
        }
        assert!(worst < 4.0 * f64::EPSILON, "worst relative error {worst:e}");
        assert_eq!(ln([1.0, 0.0, f64::NAN, 1e-320]), [0.0; 4]);
    }

    #[test]
    fn exp_matches_std_to_a_few_ulp() {
        let mut worst: f64 = 0.0;
        let mut x = 0.0;
        while x > -708.0 {
            let got = exp_neg([x, x - 0.1234, x * 0.5, -1e-12]);
            for (g, w) in got.iter().zip([
                x.exp(),
                (x - 0.1234).exp(),
                (x * 0.5).exp(),
                (-1e-12f64).exp(),
            ]) {
                worst = worst.max(rel(*g, w));
            }
            x -= 0.37;
        }
        assert!(worst < 4.0 * f64::EPSILON, "worst relative error {worst:e}");
        assert_eq!(exp_neg([-709.0, -1e9, f64::NAN, 0.0]), [0.0, 0.0, 0.0, 1.0]);
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_avx2_ln_table_is_within_2_ulp() {
        // const_ln (compile time) against the standard library, and every
        // r_j the rounded 1/c_j of its interval's centre.
        let n = HALF_LN_TABLE.len();
        for (j, &[r, l]) in HALF_LN_TABLE.iter().enumerate() {
            assert_eq!(r, 1.0 / (1.0 + (j as f64 + 0.5) / n as f64));
            let want = -0.5 * r.ln();
            assert!(
                (l - want).abs() <= 2.0 * f64::EPSILON * want.abs(),
                "entry {j}: {l:e} against {want:e}"
            );
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn table_ln_matches_std_to_ten_ulp_of_max_1_ln() {
        type Ln = unsafe fn([f64; 8]) -> [f64; 8];
        let mut imps: Vec<(&str, Ln)> = Vec::new();
        if crate::simd::detected() >= crate::simd::Level::Avx2 {
            imps.push(("avx2", avx2::ln_array));
        }
        if crate::simd::detected() >= crate::simd::Level::Avx512 {
            imps.push(("avx512", avx512::ln_array));
        }
        if imps.is_empty() {
            println!("skipped: this CPU has neither AVX2 + FMA nor AVX-512F");
        }
        for (name, ln) in imps {
            let mut worst: f64 = 0.0;
            let mut x = 1e-300;
            while x < 1e300 {
                let v: [f64; 8] =
                    [1.0, 1.0 + 1e-9, 1.2, 1.414, 1.4143, 1.7, 1.999_999, 3.0].map(|t| x * t);
                // SAFETY: the CPU has the features (checked above).
                let got = unsafe { ln(v) };
                for (g, w) in got.iter().zip(v.map(f64::ln)) {
                    // Absolute near x = 1, relative far from it (see `half_ln8`).
                    worst = worst.max((g - w).abs() / w.abs().max(1.0));
                }
                x *= 7.3;
            }
            // The fits' 1.9·10⁻¹⁵ (8.6 ε, AVX-512) and 7.1·10⁻¹⁶ (3.2 ε,
            // AVX2), and the last roundings.
            assert!(
                worst < 12.0 * f64::EPSILON,
                "{name} ln: worst error {worst:e} relative to max(1, |ln x|)"
            );
            // SAFETY: as above.
            let special = unsafe { ln([1.0, 0.0, f64::NAN, 1e-320, -1.0, 1.0, 1.0, 1.0]) };
            // ln 1 = −ln r_0 + ln(1 + t) at t = r_0 − 1 (−1/513 for AVX2):
            // the two cancel but for the fit's error there.
            assert!(
                special[0].abs() < 4.0 * f64::EPSILON,
                "{name}: ln 1 = {:e}",
                special[0]
            );
            assert_eq!(special[1..5], [0.0; 4], "{name}");
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn avx512_exp_matches_std_to_a_few_ulp() {
        if crate::simd::detected() < crate::simd::Level::Avx512 {
            println!("skipped: this CPU has no AVX-512F");
            return;
        }
        let mut worst: f64 = 0.0;
        let mut x = 0.0;
        while x > -708.0 {
            let v = [
                x,
                x - 0.1234,
                x * 0.5,
                -1e-12,
                x - 0.3,
                x * 0.9,
                x - 0.01,
                x * 0.1,
            ];
            // SAFETY: as above.
            let got = unsafe { avx512::exp_array(v) };
            for (g, w) in got.iter().zip(v) {
                // Below −708 the result is 0 by design (tested below).
                if w >= -708.0 {
                    worst = worst.max(rel(*g, w.exp()));
                }
            }
            x -= 0.37;
        }
        assert!(
            worst < 4.0 * f64::EPSILON,
            "exp: worst relative error {worst:e}"
        );
        // SAFETY: as above.
        let special =
            unsafe { avx512::exp_array([-709.0, -1e9, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]) };
        assert_eq!(special, [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
    }

    #[test]
    fn jacobian_matches_the_scalar_gradient() {
        let all = Anchors {
            x: (0..11).map(|i| i as f64 * 3.7 - 5.0).collect(),
            y: (0..11).map(|i| (i as f64 * 1.9).sin() * 8.0).collect(),
            wu: (0..11).map(|i| 0.3 - 0.07 * i as f64).collect(),
            wv: (0..11).map(|i| ((i * 5) % 7) as f64 * 0.2 - 0.6).collect(),
            is2: (0..11)
                .map(|i| 1.0 / (4.0 + 3.0 * i as f64).powi(2))
                .collect(),
        };
        let first = |n: usize| Anchors {
            x: all.x[..n].to_vec(),
            y: all.y[..n].to_vec(),
            wu: all.wu[..n].to_vec(),
            wv: all.wv[..n].to_vec(),
            is2: all.is2[..n].to_vec(),
        };
        // Point 0 sits on anchor 0: the thin-plate gradient there is 0.
        let px: Vec<f64> = (0..17).map(|i| -5.0 + i as f64 * 2.3).collect();
        let py: Vec<f64> = (0..17).map(|i| i as f64 * i as f64 * 0.4).collect();
        // The dispatched function and every level this CPU has.
        use crate::simd::{detected, Level};
        type Jac = Box<dyn Fn(Batch, &Anchors, &[f64], &[f64], &mut [[f64; 4]]) -> bool>;
        let mut imps: Vec<(&str, Jac)> = vec![("dispatched", Box::new(accumulate_jacobian))];
        for l in [Level::Avx2, Level::Avx512]
            .into_iter()
            .filter(|&l| l <= detected())
        {
            imps.push((
                l.name(),
                Box::new(move |b, a, px, py, j| jacobian_at(l, b, a, px, py, j)),
            ));
        }
        'imps: for (name, f) in imps {
            for kernel in [Kernel::ThinPlate, Kernel::Gaussian] {
                // 0, 1 and 2 anchors fill and drain the pipeline; 1 to 17
                // points leave every tail of the four- and eight-point steps.
                for na in [0, 1, 2, 11] {
                    let a = first(na);
                    for np in 1..=17 {
                        let mut jac = vec![[1.0, 2.0, 3.0, 4.0]; np];
                        if !f(Batch::of(kernel), &a, &px[..np], &py[..np], &mut jac) {
                            println!("{name}: no vector Jacobian at this SIMD level");
                            continue 'imps;
                        }
                        for (j, got) in jac.iter().enumerate() {
                            let mut want = [1.0, 2.0, 3.0, 4.0];
                            for i in 0..na {
                                let (dx, dy) = (px[j] - a.x[i], py[j] - a.y[i]);
                                let r2 = dx * dx + dy * dy;
                                // h = 2·dg/dr², so that ∇g = h·(dx, dy).
                                let h = match kernel {
                                    Kernel::ThinPlate if r2 == 0.0 => 0.0,
                                    Kernel::ThinPlate => r2.ln() + 1.0,
                                    _ => -2.0 * a.is2[i] * (-r2 * a.is2[i]).exp(),
                                };
                                want[0] += a.wu[i] * h * dx;
                                want[1] += a.wu[i] * h * dy;
                                want[2] += a.wv[i] * h * dx;
                                want[3] += a.wv[i] * h * dy;
                            }
                            for e in 0..4 {
                                assert!(
                                (got[e] - want[e]).abs() < 1e-13 * (1.0 + want[e].abs()),
                                "{name}, {kernel:?}, {na} anchors, point {j}: {got:?} against {want:?}"
                            );
                            }
                        }
                    }
                }
            }
        }
        // Other kernels are left to the caller's differences, untouched.
        let mut jac = [[1.0; 4]];
        assert!(!accumulate_jacobian(
            Batch::of(Kernel::Power { alpha: 1.5 }),
            &all,
            &[0.5],
            &[0.5],
            &mut jac
        ));
        assert_eq!(jac, [[1.0; 4]]);
    }

    #[test]
    fn accumulate_matches_scalar_for_every_kernel_and_subsets() {
        // Eleven anchors: all of them and a subset of two take the AVX-512
        // code's two step widths (one vector for 8 anchors or more).
        let a = Anchors {
            x: vec![0.0, 10.0, 3.5, 7.25, -4.0, 1.5, 12.0, -2.5, 6.0, 9.5, 4.25],
            y: vec![0.0, 2.0, 8.0, -1.0, 5.5, -3.0, 7.5, 1.0, 11.0, -4.5, 3.25],
            wu: vec![0.3, -0.2, 0.05, 1.5, -0.7, 0.8, -0.45, 0.1, -1.2, 0.6, 0.35],
            wv: vec![
                -0.1, 0.4, 0.9, -1.1, 0.2, -0.3, 0.7, -0.85, 0.15, 1.05, -0.5,
            ],
            is2: [
                25.0, 9.0, 100.0, 4.0, 49.0, 16.0, 36.0, 64.0, 1.0, 81.0, 12.25,
            ]
            .map(|s2: f64| 1.0 / s2)
            .to_vec(),
        };
        let kernels = [
            Kernel::ThinPlate,
            Kernel::Gaussian,
            Kernel::ShiftedLog { c: 2.0 },
            Kernel::Multiquadric { alpha: 0.5, c: 3.0 },
            Kernel::Multiquadric { alpha: 0.3, c: 3.0 },
            Kernel::Power { alpha: 1.5 },
            Kernel::Power { alpha: 1.2 },
        ];
        // The default exponents take the square-root batches.
        assert_eq!(Batch::of(kernels[3]), Batch::MultiquadricHalf(9.0));
        assert_eq!(Batch::of(kernels[5]), Batch::PowerThreeHalves);
        assert!(matches!(Batch::of(kernels[4]), Batch::Scalar(_)));
        // Every implementation this CPU can run, not only the one chosen.
        type Imp = fn(Batch, &Anchors, Option<&[u32]>, &[f64], &[f64], &mut [f64], &mut [f64]);
        let mut imps: Vec<(&str, Imp)> = vec![("dispatch", accumulate), ("lanes", accumulate_body)];
        #[cfg(target_arch = "x86_64")]
        {
            if crate::simd::detected() >= crate::simd::Level::Avx2 {
                // SAFETY: the CPU has AVX2 and FMA (checked just above).
                imps.push(("avx2", |b, a, w, px, py, u, v| unsafe {
                    avx2::accumulate(b, a, w, px, py, u, v)
                }));
            }
            if crate::simd::detected() >= crate::simd::Level::Avx512 {
                // SAFETY: the CPU has AVX-512F (checked just above).
                imps.push(("avx512", |b, a, w, px, py, u, v| unsafe {
                    avx512::accumulate(b, a, w, px, py, u, v)
                }));
            }
        }
        // 11 points: one full step of each vector width and a tail; 37
        // points: several steps.
        let px: Vec<f64> = (0..37).map(|i| i as f64 * 1.3 - 2.0).collect();
        let py: Vec<f64> = (0..37).map(|i| 3.0 - i as f64 * 0.7).collect();
        for (name, imp) in imps {
            for np in [11, 37] {
                let (px, py) = (&px[..np], &py[..np]);
                for k in kernels {
                    if !Batch::of(k).vectorised() && name == "avx512" {
                        continue; // the AVX-512 code serves only the batched kernels
                    }
                    // Subsets of 0 to 4 anchors: every fill and drain of
                    // the AVX2 code's three-stage pipeline (99 is skipped).
                    let subsets: [&[u32]; 5] = [&[], &[4], &[1, 3], &[0, 5, 9], &[2, 7, 99, 10]];
                    for which in std::iter::once(None).chain(subsets.map(Some)) {
                        let (mut u, mut v) = (vec![1.0; np], vec![2.0; np]);
                        imp(Batch::of(k), &a, which, px, py, &mut u, &mut v);
                        for j in 0..np {
                            let (mut eu, mut ev) = (1.0, 2.0);
                            for i in 0..a.len() {
                                if which.is_some_and(|w| !w.contains(&(i as u32))) {
                                    continue;
                                }
                                let (dx, dy) = (px[j] - a.x[i], py[j] - a.y[i]);
                                let s = (1.0 / a.is2[i]).sqrt();
                                let g = k.eval_r2(dx * dx + dy * dy, s);
                                eu += a.wu[i] * g;
                                ev += a.wv[i] * g;
                            }
                            // Relative to the sum's scale: the terms grow with r.
                            let tol = 1e-13 * (1.0 + eu.abs().max(ev.abs()));
                            assert!(
                                (u[j] - eu).abs() < tol && (v[j] - ev).abs() < tol,
                                "{name}: {k:?} point {j}: ({}, {}) against ({eu}, {ev})",
                                u[j],
                                v[j]
                            );
                        }
                    }
                }
            }
        }
        // The point at an anchor's centre gets g(0) = 0 from that anchor.
        let (mut u, mut v) = ([0.0], [0.0]);
        let one = Anchors {
            x: vec![1.0],
            y: vec![1.0],
            wu: vec![1.0],
            wv: vec![1.0],
            is2: vec![0.0],
        };
        accumulate(Batch::ThinPlate, &one, None, &[1.0], &[1.0], &mut u, &mut v);
        assert_eq!((u[0], v[0]), (0.0, 0.0));
        // The vector kernels take the logarithm of r² unclamped: a
        // subnormal r² still gives a term of about 0, NaN stays NaN and a
        // point at infinity gives an infinite term.
        let origin = Anchors {
            x: vec![0.0],
            y: vec![0.0],
            ..one
        };
        let px = [1e-160, f64::NAN, f64::INFINITY, 0.0, 0.0, 0.0, 0.0, 0.0];
        let (mut u, mut v) = ([0.0; 8], [0.0; 8]);
        accumulate(
            Batch::ThinPlate,
            &origin,
            None,
            &px,
            &[0.0; 8],
            &mut u,
            &mut v,
        );
        assert!(u[0].abs() < 1e-300, "subnormal r²: {}", u[0]);
        assert!(u[1].is_nan(), "NaN point: {}", u[1]);
        assert_eq!(u[2], f64::INFINITY);
        assert_eq!(u[3..], [0.0; 5]);
    }

    #[test]
    fn row_accumulation_equals_the_batched_points() {
        // The fast map's corrections add a row run's terms through
        // `accumulate_row`; it must give the same bits as `accumulate` on
        // the same points, for every run length around its step widths
        // (16 and 8 points with AVX-512, 8 and 4 with AVX2, masked tails),
        // every kernel and anchor subset.
        let a = Anchors {
            x: vec![3.0, 40.5, 17.25, -6.0, 25.0, 9.75, 31.0, 12.5, 2.25],
            y: vec![5.0, -2.0, 7.5, 3.25, 11.0, 6.0, -4.5, 8.75, 5.5],
            wu: vec![0.3, -0.2, 0.05, 1.5, -0.7, 0.8, -0.45, 0.1, -1.2],
            wv: vec![-0.1, 0.4, 0.9, -1.1, 0.2, -0.3, 0.7, -0.85, 0.15],
            is2: [25.0, 9.0, 100.0, 4.0, 49.0, 16.0, 36.0, 64.0, 1.0]
                .map(|s2: f64| 1.0 / s2)
                .to_vec(),
        };
        let kernels = [
            Kernel::ThinPlate,
            Kernel::Gaussian,
            Kernel::ShiftedLog { c: 2.0 },
            Kernel::Multiquadric { alpha: 0.5, c: 3.0 },
        ];
        let all: Vec<u32> = (0..a.len() as u32).collect();
        let subsets: [&[u32]; 4] = [&[], &[4], &[1, 3, 99], &all];
        for k in kernels {
            let b = Batch::of(k);
            for which in subsets {
                for n in 0..=41 {
                    let (x0, y) = (-3.0, 5.0);
                    let px: Vec<f64> = (0..n).map(|j| x0 + j as f64).collect();
                    let py = vec![y; n];
                    let (mut eu, mut ev) = (vec![1.5; n], vec![-2.5; n]);
                    accumulate(b, &a, Some(which), &px, &py, &mut eu, &mut ev);
                    let (mut u, mut v) = (vec![1.5; n], vec![-2.5; n]);
                    accumulate_row(b, &a, which, x0, y, &mut u, &mut v);
                    assert!(
                        u.iter().zip(&eu).all(|(p, q)| p.to_bits() == q.to_bits())
                            && v.iter().zip(&ev).all(|(p, q)| p.to_bits() == q.to_bits()),
                        "{k:?}, anchors {which:?}, {n} points: {u:?} {v:?} against {eu:?} {ev:?}"
                    );
                }
            }
        }
    }
}
