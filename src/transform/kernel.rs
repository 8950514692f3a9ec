//! Radial kernels `g(r)` of DESIGN.md §1.

use crate::error::{Error, Result};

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

    /// [`Kernel::eval_r2`] and [`Kernel::grad_factor_r2`] at once, the same
    /// values, sharing the logarithm (thin-plate) or the exponential
    /// (Gaussian): half the transcendental calls of the two apart, in the
    /// Newton steps and the fit's checks that need both.
    #[inline]
    pub fn eval_and_grad_factor_r2(&self, r2: f64, sigma: f64) -> (f64, f64) {
        match *self {
            Kernel::ThinPlate if r2 > 0.0 => {
                let l = r2.ln();
                (0.5 * r2 * l, l + 1.0)
            }
            Kernel::ThinPlate => (0.0, 0.0),
            Kernel::Gaussian => {
                let s2 = sigma * sigma;
                let e = (-r2 / s2).exp();
                (e, -2.0 / s2 * e)
            }
            _ => (self.eval_r2(r2, sigma), self.grad_factor_r2(r2, sigma)),
        }
    }

    /// The gradient factor `h(r²) = 2 · dg/d(r²)`, so that the gradient of
    /// `x ↦ g(|x − x_i|)` is `h(|x − x_i|²) · (x − x_i)`.
    ///
    /// Thin-plate: `d/dr (r² log r) = r (2 log r + 1)`, i.e. `h = log r² + 1`;
    /// power: `h = α r^(α−2)`. Both blow up at `r = 0` but the gradient
    /// itself tends to 0 there (`r log r → 0`, `r^(α−1) → 0` for `α > 1`), so
    /// `h(0)` is defined as 0, which gives the correct (zero) gradient.
    #[inline]
    pub fn grad_factor_r2(&self, r2: f64, sigma: f64) -> f64 {
        match *self {
            Kernel::ThinPlate => {
                if r2 > 0.0 {
                    r2.ln() + 1.0
                } else {
                    0.0
                }
            }
            Kernel::Gaussian => {
                let s2 = sigma * sigma;
                -2.0 / s2 * (-r2 / s2).exp()
            }
            Kernel::Multiquadric { alpha, c } => 2.0 * alpha * (r2 + c * c).powf(alpha - 1.0),
            Kernel::ShiftedLog { c } => 1.0 / (r2 + c * c),
            Kernel::Power { alpha } => {
                if r2 > 0.0 {
                    alpha * r2.powf(0.5 * alpha - 1.0)
                } else {
                    0.0
                }
            }
        }
    }

    /// A short name for messages: `thin-plate`, `gaussian`, `multiquadric`,
    /// `shifted-log`, `power`.
    pub fn name(&self) -> &'static str {
        match self {
            Kernel::ThinPlate => "thin-plate",
            Kernel::Gaussian => "gaussian",
            Kernel::Multiquadric { .. } => "multiquadric",
            Kernel::ShiftedLog { .. } => "shifted-log",
            Kernel::Power { .. } => "power",
        }
    }

    /// The parameters the kernel reads besides λ, as options and mode
    /// texts name them: `sigma` (Gaussian), `alpha` and `c`.
    pub fn parameters(&self) -> &'static [&'static str] {
        match self {
            Kernel::ThinPlate => &[],
            Kernel::Gaussian => &["sigma"],
            Kernel::Multiquadric { .. } => &["alpha", "c"],
            Kernel::ShiftedLog { .. } => &["c"],
            Kernel::Power { .. } => &["alpha"],
        }
    }

    /// Checks the kernel's own parameters, with lengths in raw pixels:
    /// multiquadric `0 < α < 1`, `c > 0`; shifted log `c² ≥ 1` (so that
    /// `g ≥ 0`, as the paper requires); power `1 < α < 2`; all finite.
    /// Gaussian σ lives outside the kernel and is checked by the fit.
    pub fn validate(&self) -> Result<()> {
        match *self {
            Kernel::ThinPlate | Kernel::Gaussian => Ok(()),
            Kernel::Multiquadric { alpha, c } => {
                if !(alpha > 0.0 && alpha < 1.0) {
                    return Err(Error::Invalid(format!(
                        "multiquadric exponent must satisfy 0 < alpha < 1, got {alpha}"
                    )));
                }
                if !(c > 0.0 && c.is_finite()) {
                    return Err(Error::Invalid(format!(
                        "multiquadric shift must be finite and > 0, got c = {c}"
                    )));
                }
                Ok(())
            }
            Kernel::ShiftedLog { c } => {
                if !(c.is_finite() && c * c >= 1.0) {
                    return Err(Error::Invalid(format!(
                        "shifted-log shift must satisfy c² ≥ 1 in raw pixels, got c = {c}"
                    )));
                }
                Ok(())
            }
            Kernel::Power { alpha } => {
                if !(alpha > 1.0 && alpha < 2.0) {
                    return Err(Error::Invalid(format!(
                        "power exponent must satisfy 1 < alpha < 2, got {alpha}"
                    )));
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const KERNELS: [Kernel; 5] = [
        Kernel::ThinPlate,
        Kernel::Gaussian,
        Kernel::Multiquadric {
            alpha: 0.5,
            c: 30.0,
        },
        Kernel::ShiftedLog { c: 5.0 },
        Kernel::Power { alpha: 1.5 },
    ];

    #[test]
    fn value_and_gradient_together_are_the_two_apart() {
        for k in KERNELS {
            for r2 in [0.0, 1e-12, 0.25, 1.0, 7.5, 1e4, 3e6] {
                let (g, h) = k.eval_and_grad_factor_r2(r2, 40.0);
                assert_eq!(g.to_bits(), k.eval_r2(r2, 40.0).to_bits(), "{k:?} {r2}");
                assert_eq!(
                    h.to_bits(),
                    k.grad_factor_r2(r2, 40.0).to_bits(),
                    "{k:?} {r2}"
                );
            }
        }
    }

    #[test]
    fn values_match_the_design_table() {
        let r: f64 = 7.0;
        let r2 = r * r;
        assert!((Kernel::ThinPlate.eval_r2(r2, 0.0) - r2 * r.ln()).abs() < 1e-12);
        assert_eq!(Kernel::ThinPlate.eval_r2(0.0, 0.0), 0.0);
        assert!((Kernel::Gaussian.eval_r2(r2, 3.0) - (-r2 / 9.0).exp()).abs() < 1e-15);
        let mq = Kernel::Multiquadric {
            alpha: 0.5,
            c: 30.0,
        };
        assert!((mq.eval_r2(r2, 0.0) - (r2 + 900.0).sqrt()).abs() < 1e-12);
        let sl = Kernel::ShiftedLog { c: 5.0 };
        assert!((sl.eval_r2(r2, 0.0) - (r2 + 25.0).sqrt().ln()).abs() < 1e-12);
        let pw = Kernel::Power { alpha: 1.5 };
        assert!((pw.eval_r2(r2, 0.0) - r.powf(1.5)).abs() < 1e-12);
    }

    #[test]
    fn gradient_factor_matches_finite_differences() {
        // d/dx g(|x|) at x = (r, 0) is h(r²)·r; compare with a central difference.
        for k in KERNELS {
            for &r in &[0.5_f64, 3.0, 40.0] {
                let sigma = 20.0;
                let e = 1e-5 * r;
                let fd = (k.eval_r2((r + e) * (r + e), sigma)
                    - k.eval_r2((r - e) * (r - e), sigma))
                    / (2.0 * e);
                let an = k.grad_factor_r2(r * r, sigma) * r;
                assert!(
                    (fd - an).abs() <= 1e-6 * (1.0 + an.abs()),
                    "{}: r = {r}: finite difference {fd} vs analytic {an}",
                    k.name()
                );
            }
        }
    }

    #[test]
    fn gradient_is_zero_and_finite_at_the_centre() {
        for k in KERNELS {
            let h = k.grad_factor_r2(0.0, 10.0);
            assert!(h.is_finite(), "{}: h(0) = {h}", k.name());
        }
        assert_eq!(Kernel::ThinPlate.grad_factor_r2(0.0, 0.0), 0.0);
        assert_eq!(Kernel::Power { alpha: 1.5 }.grad_factor_r2(0.0, 0.0), 0.0);
    }

    #[test]
    fn validate_rejects_out_of_range_parameters() {
        let bad = [
            Kernel::Multiquadric { alpha: 1.0, c: 1.0 },
            Kernel::Multiquadric { alpha: 0.0, c: 1.0 },
            Kernel::Multiquadric { alpha: 0.5, c: 0.0 },
            Kernel::Multiquadric {
                alpha: f64::NAN,
                c: 1.0,
            },
            Kernel::ShiftedLog { c: 0.5 },
            Kernel::ShiftedLog { c: f64::INFINITY },
            Kernel::Power { alpha: 2.0 },
            Kernel::Power { alpha: 1.0 },
        ];
        for k in bad {
            match k.validate() {
                Err(Error::Invalid(msg)) => assert!(msg.contains(k.name()), "{msg}"),
                other => panic!("{k:?}: expected Invalid, got {other:?}"),
            }
        }
        for k in KERNELS {
            assert!(k.validate().is_ok(), "{k:?}");
        }
        assert!(
            Kernel::ShiftedLog { c: -1.0 }.validate().is_ok(),
            "c² = 1 is allowed"
        );
    }
}
