//! Radial kernels `g(r)` of DESIGN.md §1.

/// A radial kernel. Lengths (σ, c) are stored in raw pixels once a map is fitted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kernel {
    /// `r² log r`, `g(0) = 0`.
    ThinPlate,
    /// `exp(−r²/σ²)`; σ comes from [`super::RbfParams::sigma`] (global or per anchor).
    Gaussian,
    /// `(r² + c²)^α`, `0 < α < 1`, `c > 0`.
    Multiquadric {
        /// Exponent α.
        alpha: f64,
        /// Shift c.
        c: f64,
    },
    /// `½ log(r² + c²)`, `c² ≥ 1`.
    ShiftedLog {
        /// Shift c.
        c: f64,
    },
    /// `r^α`, `1 < α < 2`.
    Power {
        /// Exponent α.
        alpha: f64,
    },
}

impl Kernel {
    /// `g` as a function of the squared distance `r2`, with the anchor's
    /// σ (raw pixels; used by the Gaussian only). Written on r² so that
    /// no square root is taken in the per-pixel loop.
    #[inline]
    pub fn eval_r2(&self, r2: f64, sigma: f64) -> f64 {
        match *self {
            Kernel::ThinPlate => {
                if r2 > 0.0 {
                    0.5 * r2 * r2.ln()
                } else {
                    0.0
                }
            }
            Kernel::Gaussian => (-r2 / (sigma * sigma)).exp(),
            Kernel::Multiquadric { alpha, c } => (r2 + c * c).powf(alpha),
            Kernel::ShiftedLog { c } => 0.5 * (r2 + c * c).ln(),
            Kernel::Power { alpha } => r2.powf(0.5 * alpha),
        }
    }
}
