//! Which vector instructions the hot loops use.
//!
//! Every kernel with a vector path asks here rather than testing CPU
//! features itself, so that one setting chooses for all of them. The level is
//! what the CPU supports, capped by the environment variable
//! `FACENORM_SIMD` (`scalar`, `avx2` or `avx512`). The cap can only lower the
//! level, never enable an instruction set the CPU lacks; it exists to measure
//! one path against another on the same machine (on AMD Zen 5 it showed the
//! first AVX-512 bilinear kernel, with gathers, 1.7× slower than the AVX2
//! one) and to test the lower paths. The paths
//! compute the same arithmetic: the 8-bit bilinear sampler's bytes are
//! identical on all of them, and the radial kernels' sums agree within a
//! few ulp per term (their `ln` and `exp` differ in the last bits).

use std::sync::OnceLock;

/// A level of vector instructions, in increasing order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// Plain code (what the compiler makes of it for the baseline target).
    Scalar,
    /// AVX2 with FMA (x86-64, Haswell / Zen 1 and later).
    Avx2,
    /// AVX-512 F and BW as well (Skylake-X, Zen 4 and later).
    Avx512,
}

impl Level {
    /// The name `FACENORM_SIMD` takes for this level.
    pub fn name(self) -> &'static str {
        match self {
            Level::Scalar => "scalar",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }

    fn parse(s: &str) -> Option<Level> {
        [Level::Scalar, Level::Avx2, Level::Avx512]
            .into_iter()
            .find(|l| s.eq_ignore_ascii_case(l.name()))
    }
}

/// The highest level this CPU supports.
pub fn detected() -> Level {
    #[cfg(target_arch = "x86_64")]
    {
        let avx2 = std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma");
        let avx512 = std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512bw");
        if avx2 && avx512 {
            return Level::Avx512;
        }
        if avx2 {
            return Level::Avx2;
        }
    }
    Level::Scalar
}

/// The level the kernels use: [`detected`], capped by `FACENORM_SIMD` (an
/// unknown value leaves it uncapped; see [`requested`]). Read once per
/// process.
pub fn level() -> Level {
    static LEVEL: OnceLock<Level> = OnceLock::new();
    *LEVEL.get_or_init(|| detected().min(requested().ok().flatten().unwrap_or(Level::Avx512)))
}

/// The cap `FACENORM_SIMD` asks for: `Ok(None)` when it is unset or empty,
/// `Err` with a message naming the accepted values when it is not one of
/// them (for the command line to warn about; [`level`] then ignores it).
pub fn requested() -> Result<Option<Level>, String> {
    let Some(v) = std::env::var_os("FACENORM_SIMD") else {
        return Ok(None);
    };
    let v = v.to_string_lossy();
    let v = v.trim();
    if v.is_empty() {
        return Ok(None);
    }
    Level::parse(v).map(Some).ok_or_else(|| {
        format!("FACENORM_SIMD={v:?} is not one of scalar, avx2, avx512; it is ignored")
    })
}

/// Whether the AVX2 + FMA paths may run: the CPU has both and the level
/// allows them.
#[inline]
pub(crate) fn avx2() -> bool {
    level() >= Level::Avx2
}

/// Whether the AVX-512 (F + BW) paths may run.
#[inline]
pub(crate) fn avx512() -> bool {
    level() >= Level::Avx512
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_level_never_exceeds_what_the_cpu_has() {
        assert!(level() <= detected());
        assert_eq!(avx512(), level() == Level::Avx512);
        assert_eq!(avx2(), level() >= Level::Avx2);
    }

    #[test]
    fn names_parse_back_to_their_levels() {
        for l in [Level::Scalar, Level::Avx2, Level::Avx512] {
            assert_eq!(Level::parse(l.name()), Some(l));
            assert_eq!(Level::parse(&l.name().to_uppercase()), Some(l));
        }
        assert_eq!(Level::parse("sse9"), None);
    }
}
