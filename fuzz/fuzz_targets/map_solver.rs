//! Fuzzes the map solver with arbitrary points and parameters: fitting must
//! return a map or an error, never panic, and a fitted map must give finite
//! values and Jacobians at its anchors.
#![no_main]

use facenorm::transform::{self, Kernel, Model, PerAnchor, RbfParams, Units};
use facenorm::Point;

/// Reads f64s from the input: mostly small pixel-like coordinates (so that
/// near-coincident and collinear anchors are common), sometimes raw bit
/// patterns (NaN, infinities, huge values).
struct Input<'a>(&'a [u8]);

impl Input<'_> {
    fn byte(&mut self) -> u8 {
        let (b, rest) = self.0.split_first().map_or((0, &[][..]), |(b, r)| (*b, r));
        self.0 = rest;
        b
    }
    fn num(&mut self) -> f64 {
        match self.byte() % 8 {
            0 => {
                let mut b = [0u8; 8];
                for v in &mut b {
                    *v = self.byte();
                }
                f64::from_le_bytes(b)
            }
            _ => {
                let hi = self.byte() as f64;
                let lo = self.byte() as f64;
                (hi * 256.0 + lo) / 64.0
            }
        }
    }
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let mut inp = Input(data);
    let n = (inp.byte() % 24) as usize;
    let model = match inp.byte() % 8 {
        0 => Model::Similarity,
        1 => Model::Affine,
        7 => Model::PiecewiseAffine,
        k => {
            let kernel = match k {
                2 => Kernel::ThinPlate,
                3 => Kernel::Gaussian,
                4 => Kernel::Multiquadric {
                    alpha: inp.num(),
                    c: inp.num(),
                },
                5 => Kernel::ShiftedLog { c: inp.num() },
                _ => Kernel::Power { alpha: inp.num() },
            };
            let per = |inp: &mut Input, n: usize| {
                if inp.byte() % 4 == 0 {
                    PerAnchor::Each((0..n).map(|_| inp.num()).collect())
                } else {
                    PerAnchor::Global(inp.num())
                }
            };
            let sigma = per(&mut inp, n);
            let lambda = per(&mut inp, n);
            let units = if inp.byte() % 2 == 0 {
                Units::Raw
            } else {
                Units::Normalized {
                    w: inp.num(),
                    h: inp.num(),
                }
            };
            Model::Rbf(RbfParams {
                kernel,
                sigma,
                lambda,
                units,
            })
        }
    };
    let src: Vec<Point> = (0..n).map(|_| Point::new(inp.num(), inp.num())).collect();
    let dst: Vec<Point> = (0..n).map(|_| Point::new(inp.num(), inp.num())).collect();
    let Ok(map) = transform::fit(&model, &src, &dst) else {
        return;
    };
    for p in &src {
        let q = map.apply(*p);
        let j = map.jacobian(*p);
        assert!(
            q.x.is_finite() && q.y.is_finite(),
            "{model:?}: T({p}) = {q}"
        );
        assert!(j.iter().all(|v| v.is_finite()), "{model:?}: J({p}) = {j}");
        // Inversion may fail (folds), but must not panic.
        let _ = map.invert_point(q);
    }
    let _ = map.inverse();
});
