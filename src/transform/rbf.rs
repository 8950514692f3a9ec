//! Radial-basis maps: an affine part plus radial terms, exact or regularised.
//!
//! The fit solves the (N+3) system of DESIGN.md §1 once for both output
//! coordinates by full-pivot LU, with an exact condition number and a
//! residual check; see [`RbfMap::fit_report`].

use super::affine::{check_finite, spread, Spread};
use super::{Affine2, Kernel};
use crate::error::{Error, Result};
use crate::landmarks::Point;
use nalgebra::{DMatrix, Dyn, FullPivLU, Matrix2};

/// A parameter given once for all anchors or once per anchor.
#[derive(Debug, Clone, PartialEq)]
pub enum PerAnchor {
    /// One value for every anchor.
    Global(f64),
    /// One value per anchor, in anchor order.
    Each(Vec<f64>),
}

impl PerAnchor {
    /// The value for each of `n` anchors; fails when a per-anchor list has
    /// the wrong length.
    fn resolve(&self, n: usize, what: &str) -> Result<Vec<f64>> {
        match self {
            PerAnchor::Global(v) => Ok(vec![*v; n]),
            PerAnchor::Each(v) if v.len() == n => Ok(v.clone()),
            PerAnchor::Each(v) => Err(Error::Invalid(format!(
                "{what} is given per anchor with {} values, but there are {n} anchors",
                v.len()
            ))),
        }
    }
}

/// Units of λ, σ and c.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Units {
    /// Pixels: λ, σ and c go into the system as given.
    Raw,
    /// Independent of the image size, on a `w × h` canvas:
    /// `λ_raw = λ · N · 10⁻⁴ · w · h`, and σ, c scale with `√(w·h)`:
    /// `σ_raw = σ · √(w·h)`, `c_raw = c · √(w·h)` (N: number of anchors).
    Normalized {
        /// Canvas width in pixels.
        w: f64,
        /// Canvas height in pixels.
        h: f64,
    },
}

/// How to fit a radial-basis map.
#[derive(Debug, Clone, PartialEq)]
pub struct RbfParams {
    /// The kernel.
    pub kernel: Kernel,
    /// Gaussian σ (ignored by other kernels).
    pub sigma: PerAnchor,
    /// Regularisation λ added to the diagonal of G (0 = exact interpolation).
    pub lambda: PerAnchor,
    /// Units of λ, σ and c.
    pub units: Units,
}

/// A fitted radial-basis map `T(x) = Σ a_i g_i(|x − x_i|) + A·[x, y, 1]`.
/// All lengths are raw pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct RbfMap {
    /// The kernel, with c in raw pixels.
    pub kernel: Kernel,
    /// The anchors `x_i` (the map's domain points).
    pub centres: Vec<Point>,
    /// Per-anchor σ in raw pixels (Gaussian), empty for other kernels.
    pub sigma: Vec<f64>,
    /// Radial weights `a_i`, one `[a_u, a_v]` per anchor.
    pub weights: Vec<[f64; 2]>,
    /// The affine part, `[[c0, c1, c2] for u, [c0, c1, c2] for v]`: `u = c0 + c1·x + c2·y`.
    pub affine: [[f64; 3]; 2],
}

/// What a fit found out besides the map.
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    /// Reciprocal 1-norm condition number `1 / (‖A‖₁ ‖A⁻¹‖₁)` of the
    /// (equilibrated) system matrix A. Fits below [`RCOND_MIN`] are refused.
    pub rcond: f64,
    /// The λ of each anchor in raw units, as it went into the system.
    pub lambda_raw: Vec<f64>,
}

/// Smallest reciprocal condition number [`RbfMap::fit`] accepts. Below it the
/// solution would keep fewer than about 3 significant digits (f64 has 16).
pub const RCOND_MIN: f64 = 1e-13;

/// Anchors closer than this fraction of the anchors' bounding-box diagonal
/// count as coincident.
const COINCIDE_RTOL: f64 = 1e-9;

impl RbfMap {
    /// Fits the map sending `src[i]` to `dst[i]` (see [`RbfMap::fit_report`]).
    pub fn fit(src: &[Point], dst: &[Point], params: &RbfParams) -> Result<Self> {
        Self::fit_report(src, dst, params).map(|(m, _)| m)
    }

    /// Fits the map sending `src[i]` to `dst[i]` and reports its condition.
    ///
    /// Solves `[[G + Λ, P], [Pᵀ, 0]] [a; c] = [u; 0]` with
    /// `G_ij = g_j(|x_i − x_j|)` (column j uses anchor j's σ), `P` rows
    /// `(1, x_i, y_i)`, both output coordinates at once. For a well-scaled
    /// system the polynomial columns are centred and scaled and the G block
    /// is divided by its largest entry (an exact change of variables, undone
    /// afterwards). That matrix is factorised once by full-pivot LU, which
    /// gives the solution (with one step of iterative refinement and a
    /// residual check) and, through the explicit inverse, the exact 1-norm
    /// reciprocal condition number.
    ///
    /// Units: with [`Units::Normalized`] `{w, h}`, `λ_raw = λ · N · 10⁻⁴ · w · h`,
    /// `σ_raw = σ · √(w·h)` and `c_raw = c · √(w·h)`; [`Units::Raw`] takes them as given.
    ///
    /// Errors:
    /// - [`Error::Degenerate`]: mismatched lengths, fewer than 3 anchors,
    ///   non-finite coordinates, two coincident anchors (closer than 1e-9
    ///   of the anchors' extent; merge them first with [`merge_coincident`]),
    ///   all anchors collinear, a fitted map that overflows (is not finite,
    ///   or has a non-finite Jacobian) at an anchor;
    /// - [`Error::Invalid`]: σ ≤ 0 (Gaussian), λ < 0, per-anchor lists of the
    ///   wrong length, kernel parameters out of range ([`Kernel::validate`],
    ///   in raw units), a non-positive canvas, anything non-finite;
    /// - [`Error::Singular`]: reciprocal condition number below [`RCOND_MIN`],
    ///   or a solution that fails the residual check (relative residual
    ///   above 1e-10) or is not finite.
    pub fn fit_report(
        src: &[Point],
        dst: &[Point],
        params: &RbfParams,
    ) -> Result<(Self, FitReport)> {
        check_points(src, dst)?;
        RbfSystem::new(src, params)?.solve(dst)
    }

    /// Number of anchors.
    pub fn len(&self) -> usize {
        self.centres.len()
    }

    /// Whether the map has no anchors (never true for a fitted map).
    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// The affine part as an [`Affine2`].
    pub fn affine_part(&self) -> Affine2 {
        let [u, v] = self.affine;
        Affine2 {
            m: [[u[1], u[2], u[0]], [v[1], v[2], v[0]]],
        }
    }

    /// Maps one point. Allocation-free; one kernel evaluation per anchor.
    #[inline]
    pub fn apply(&self, p: Point) -> Point {
        let [au, av] = self.affine;
        let mut u = au[0] + au[1] * p.x + au[2] * p.y;
        let mut v = av[0] + av[1] * p.x + av[2] * p.y;
        // The kernel match sits outside the loop so each loop body is a
        // straight line for the optimiser.
        macro_rules! accumulate {
            ($r2:ident => $g:expr) => {
                for (c, w) in self.centres.iter().zip(&self.weights) {
                    let (dx, dy) = (p.x - c.x, p.y - c.y);
                    let $r2 = dx * dx + dy * dy;
                    let g = $g;
                    u += w[0] * g;
                    v += w[1] * g;
                }
            };
        }
        match self.kernel {
            Kernel::Gaussian => {
                for ((c, w), s) in self.centres.iter().zip(&self.weights).zip(&self.sigma) {
                    let (dx, dy) = (p.x - c.x, p.y - c.y);
                    let g = (-(dx * dx + dy * dy) / (s * s)).exp();
                    u += w[0] * g;
                    v += w[1] * g;
                }
            }
            Kernel::ThinPlate => accumulate!(r2 => if r2 > 0.0 { 0.5 * r2 * r2.ln() } else { 0.0 }),
            Kernel::Multiquadric { alpha, c } => {
                let c2 = c * c;
                accumulate!(r2 => (r2 + c2).powf(alpha))
            }
            Kernel::ShiftedLog { c } => {
                let c2 = c * c;
                accumulate!(r2 => 0.5 * (r2 + c2).ln())
            }
            Kernel::Power { alpha } => {
                let e = 0.5 * alpha;
                accumulate!(r2 => r2.powf(e))
            }
        }
        Point::new(u, v)
    }

    /// The Jacobian at `p`, rows `(∂u/∂x, ∂u/∂y)` and `(∂v/∂x, ∂v/∂y)`, from
    /// the analytic kernel derivatives ([`Kernel::grad_factor_r2`]; finite at
    /// the anchors themselves).
    pub fn jacobian(&self, p: Point) -> Matrix2<f64> {
        self.apply_with_jacobian(p).1
    }

    /// `T(p)` and its Jacobian in one pass over the anchors (for Newton).
    pub fn apply_with_jacobian(&self, p: Point) -> (Point, Matrix2<f64>) {
        let [au, av] = self.affine;
        let (mut u, mut v) = (
            au[0] + au[1] * p.x + au[2] * p.y,
            av[0] + av[1] * p.x + av[2] * p.y,
        );
        let (mut ux, mut uy, mut vx, mut vy) = (au[1], au[2], av[1], av[2]);
        let gaussian = matches!(self.kernel, Kernel::Gaussian);
        for (i, (c, w)) in self.centres.iter().zip(&self.weights).enumerate() {
            let s = if gaussian {
                self.sigma.get(i).copied().unwrap_or(f64::NAN)
            } else {
                0.0
            };
            let (dx, dy) = (p.x - c.x, p.y - c.y);
            let r2 = dx * dx + dy * dy;
            let (g, h) = self.kernel.eval_and_grad_factor_r2(r2, s);
            u += w[0] * g;
            v += w[1] * g;
            ux += w[0] * h * dx;
            uy += w[0] * h * dy;
            vx += w[1] * h * dx;
            vy += w[1] * h * dy;
        }
        (Point::new(u, v), Matrix2::new(ux, uy, vx, vy))
    }

    /// Thin-plate bending energy `J = ∬_R² f_xx² + 2 f_xy² + f_yy²` of the
    /// map, summed over both coordinates; `None` for other kernels.
    ///
    /// With `f = Σ a_i φ(|x − x_i|) + affine`, `φ = r² log r` and the side
    /// conditions, `J(f) = 8π · aᵀ K a` with `K_ij = φ(|x_i − x_j|)` (φ/8π is
    /// the fundamental solution of Δ²). The affine part costs nothing.
    pub fn bending_energy(&self) -> Option<f64> {
        if self.kernel != Kernel::ThinPlate {
            return None;
        }
        let mut e = 0.0;
        for (ci, wi) in self.centres.iter().zip(&self.weights) {
            for (cj, wj) in self.centres.iter().zip(&self.weights) {
                let k = Kernel::ThinPlate.eval_r2((ci - cj).norm_squared(), 0.0);
                e += k * (wi[0] * wj[0] + wi[1] * wj[1]);
            }
        }
        Some(8.0 * std::f64::consts::PI * e)
    }
}

/// Fails unless there is one finite target per finite anchor and at least
/// three of them (the checks of [`RbfMap::fit_report`] that come first).
fn check_points(src: &[Point], dst: &[Point]) -> Result<()> {
    check_count(src.len(), dst)?;
    check_anchors(src)?;
    check_finite(dst, "target")
}

/// Fails unless there are `n` targets.
fn check_count(n: usize, dst: &[Point]) -> Result<()> {
    if dst.len() != n {
        return Err(Error::Degenerate(format!(
            "radial-basis map needs one target per anchor: got {n} anchors and {} targets",
            dst.len()
        )));
    }
    Ok(())
}

/// Fails unless there are at least three anchors, all finite.
fn check_anchors(src: &[Point]) -> Result<()> {
    let n = src.len();
    if n < 3 {
        return Err(Error::Degenerate(format!(
            "radial-basis map needs at least 3 anchors, got {n}"
        )));
    }
    check_finite(src, "anchor")
}

/// The factorised system of a radial-basis fit: everything that depends on
/// the anchors and parameters, none of it on the targets. Faces aligned
/// backward to one template share their anchors, so [`SystemCache`]
/// factorises once per template and every face only solves (the
/// factorisation and explicit inverse were 10% of a 189-point pipeline's
/// CPU time). Solving gives exactly [`RbfMap::fit_report`]'s result.
#[derive(Debug)]
pub struct RbfSystem {
    params: RbfParams,
    kernel: Kernel,
    centres: Vec<Point>,
    sigma: Vec<f64>,
    lambda: Vec<f64>,
    /// The equilibrated system matrix and its factorisation.
    a: DMatrix<f64>,
    lu: FullPivLU<f64, Dyn, Dyn>,
    rcond: f64,
    /// The G block's divisor and the polynomial columns' centre and scale.
    gscale: f64,
    centre: Point,
    pscale: f64,
}

impl RbfSystem {
    /// Checks the anchors `src` and `params`, builds the system matrix
    /// and factorises it, with the errors of [`RbfMap::fit_report`] that
    /// do not concern the targets.
    pub fn new(src: &[Point], params: &RbfParams) -> Result<Self> {
        check_anchors(src)?;
        let n = src.len();
        let (kernel, sigma, lambda) = resolve_params(params, n)?;
        check_coincident(src)?;
        match spread(src) {
            Spread::General => {}
            Spread::Coincident(m) => {
                // Unreachable after check_coincident, kept for a clear message.
                return Err(Error::Degenerate(format!(
                    "all {n} anchors coincide at {}",
                    crate::error::At(m.x, m.y, 2)
                )));
            }
            Spread::Collinear((i, j)) => {
                return Err(Error::Degenerate(format!(
                    "all {n} anchors are collinear (on the line through anchors {i} ({:.2}, {:.2}) and {j} ({:.2}, {:.2})); a radial-basis map needs anchors spanning the plane",
                    src[i].x, src[i].y, src[j].x, src[j].y
                )));
            }
        }

        let sig = |j: usize| if sigma.is_empty() { 0.0 } else { sigma[j] };
        let m = n + 3;
        let mut a = DMatrix::<f64>::zeros(m, m);
        let mut gmax = 0.0_f64;
        for i in 0..n {
            for j in 0..n {
                let r2 = (src[i] - src[j]).norm_squared();
                let mut g = kernel.eval_r2(r2, sig(j));
                if i == j {
                    g += lambda[i];
                }
                a[(i, j)] = g;
                gmax = gmax.max(g.abs());
            }
        }
        if !gmax.is_finite() {
            return Err(Error::Singular(format!(
                "the {} kernel overflows on these anchors (largest entry {gmax:e})",
                kernel.name()
            )));
        }
        let gscale = if gmax > 0.0 { gmax } else { 1.0 };
        let centre = super::affine::mean(src);
        let pscale =
            (src.iter().map(|p| (p - centre).norm_squared()).sum::<f64>() / n as f64).sqrt();
        for i in 0..n {
            for j in 0..n {
                a[(i, j)] /= gscale;
            }
            let row = [
                1.0,
                (src[i].x - centre.x) / pscale,
                (src[i].y - centre.y) / pscale,
            ];
            for (k, v) in row.into_iter().enumerate() {
                a[(i, n + k)] = v;
                a[(n + k, i)] = v;
            }
        }

        // Full-pivot LU: both coordinates share the factorisation. (Not
        // nalgebra's SVD: with eps = f64::EPSILON its 0.35 implementation
        // returned a wrong decomposition of a harmless 12×12 system here.)
        let lu = a.clone().full_piv_lu();
        let inv = lu
            .try_inverse()
            .ok_or_else(|| singular_msg(kernel, src, 0.0))?;
        // Exact 1-norm reciprocal condition number: the system is small
        // (N+3 ≤ a few hundred), so the explicit inverse is cheap.
        let rcond = 1.0 / (norm1(&a) * norm1(&inv));
        if rcond.is_nan() || rcond < RCOND_MIN {
            return Err(singular_msg(kernel, src, rcond));
        }
        Ok(RbfSystem {
            params: params.clone(),
            kernel,
            centres: src.to_vec(),
            sigma,
            lambda,
            a,
            lu,
            rcond,
            gscale,
            centre,
            pscale,
        })
    }

    /// Whether this is the system of anchors `src` under `params` (exactly:
    /// the same coordinates, bit for bit, and the same parameters).
    pub fn is_for(&self, src: &[Point], params: &RbfParams) -> bool {
        self.centres == src && self.params == *params
    }

    /// The map sending the anchors to `dst` (one target per anchor), with
    /// its report: one solve, one step of iterative refinement and the
    /// residual and overflow checks of [`RbfMap::fit_report`].
    pub fn solve(&self, dst: &[Point]) -> Result<(RbfMap, FitReport)> {
        // The anchors were checked when the system was made.
        check_count(self.centres.len(), dst)?;
        check_finite(dst, "target")?;
        let (n, kernel, src, rcond) = (
            self.centres.len(),
            self.kernel,
            &self.centres[..],
            self.rcond,
        );
        let (a, lu, gscale, centre, pscale) =
            (&self.a, &self.lu, self.gscale, self.centre, self.pscale);
        let mut b = DMatrix::<f64>::zeros(n + 3, 2);
        for (i, d) in dst.iter().enumerate() {
            b[(i, 0)] = d.x;
            b[(i, 1)] = d.y;
        }
        let mut x = lu
            .solve(&b)
            .ok_or_else(|| singular_msg(kernel, src, rcond))?;
        // One step of iterative refinement, then an a-posteriori residual check
        // so that a factorisation gone wrong can never pass silently.
        let r = &b - a * &x;
        if let Some(dx) = lu.solve(&r) {
            x += dx;
        }
        let r = &b - a * &x;
        let rel = r.amax() / (a.amax() * x.amax() + b.amax()).max(f64::MIN_POSITIVE);
        if rel.is_nan() || rel > 1e-10 || x.iter().any(|v| !v.is_finite()) {
            return Err(Error::Singular(format!(
                "radial-basis solve is inaccurate: relative residual {rel:.3e} (reciprocal condition number {rcond:.3e})"
            )));
        }
        let weights: Vec<[f64; 2]> = (0..n)
            .map(|i| [x[(i, 0)] / gscale, x[(i, 1)] / gscale])
            .collect();
        let mut affine = [[0.0; 3]; 2];
        for (k, row) in affine.iter_mut().enumerate() {
            // Undo the centring and scaling of the polynomial columns.
            let (c0, c1, c2) = (x[(n, k)], x[(n + 1, k)] / pscale, x[(n + 2, k)] / pscale);
            *row = [c0 - c1 * centre.x - c2 * centre.y, c1, c2];
        }
        if weights
            .iter()
            .flatten()
            .chain(affine.iter().flatten())
            .any(|v| !v.is_finite())
        {
            return Err(Error::Singular(format!(
                "radial-basis solve gave a non-finite solution (reciprocal condition number {rcond:.3e})"
            )));
        }
        let map = RbfMap {
            kernel,
            centres: src.to_vec(),
            sigma: self.sigma.clone(),
            weights,
            affine,
        };
        // Finite coefficients can still overflow when summed: targets near
        // f64::MAX (found by fuzzing) gave T(anchor) = -inf. O(N²), the
        // same as building the system.
        // (apply_with_jacobian's value is apply's, bit for bit: tested.)
        for (i, p) in src.iter().enumerate() {
            let (q, j) = map.apply_with_jacobian(*p);
            let finite = [q.x, q.y].iter().chain(j.iter()).all(|v| v.is_finite());
            if !finite {
                let big = dst
                    .iter()
                    .map(|d| d.x.abs().max(d.y.abs()))
                    .fold(0.0, f64::max);
                let at = crate::error::At(p.x, p.y, 2);
                // Moderate coordinates: the kernel's own parameters (a
                // multiquadric c of 1e-300, whose c² underflows) are to blame.
                let why = if big < 1e100 {
                    format!("the kernel's parameters ({kernel:?}) are too extreme for double precision, not the coordinates (largest target coordinate {big:e})")
                } else {
                    format!("coordinates too large (largest target coordinate {big:e})")
                };
                return Err(Error::Degenerate(format!(
                    "the radial-basis map is not finite at anchor {i} {at}: {why}"
                )));
            }
        }
        Ok((
            map,
            FitReport {
                rcond,
                lambda_raw: self.lambda.clone(),
            },
        ))
    }
}

/// The factorised systems of recent fits, for reuse by fits with the same
/// anchors and parameters (a batch aligned backward to one template). It
/// holds at most [`SystemCache::CAPACITY`] systems, dropping the oldest, so
/// that fits whose anchors change every time (forward mapping) do not pile
/// up matrices. Shared between threads; a system is factorised outside the
/// lock, so two threads may both factorise the first one.
#[derive(Debug, Default)]
pub struct SystemCache {
    systems: std::sync::Mutex<std::collections::VecDeque<std::sync::Arc<RbfSystem>>>,
}

impl SystemCache {
    /// Systems kept at most.
    pub const CAPACITY: usize = 4;

    /// [`RbfMap::fit_report`], with the factorisation taken from the cache
    /// when one for `src` and `params` is there. Same result, same errors.
    pub fn fit_report(
        &self,
        src: &[Point],
        dst: &[Point],
        params: &RbfParams,
    ) -> Result<(RbfMap, FitReport)> {
        check_points(src, dst)?;
        self.system(src, params)?.solve(dst)
    }

    /// The system of `src` under `params`, factorised now unless cached.
    /// Failures are not cached.
    pub fn system(&self, src: &[Point], params: &RbfParams) -> Result<std::sync::Arc<RbfSystem>> {
        // A thread that panicked while holding the lock left the list whole
        // (pushes and pops only): keep using it.
        let lock = || self.systems.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(s) = lock().iter().find(|s| s.is_for(src, params)) {
            return Ok(s.clone());
        }
        let s = std::sync::Arc::new(RbfSystem::new(src, params)?);
        let mut list = lock();
        if !list.iter().any(|t| t.is_for(src, params)) {
            if list.len() == Self::CAPACITY {
                list.pop_front();
            }
            list.push_back(s.clone());
        }
        Ok(s)
    }

    /// Number of systems held.
    pub fn len(&self) -> usize {
        self.systems.lock().map_or(0, |l| l.len())
    }

    /// Whether no system is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Raw-unit kernel, per-anchor σ (empty unless Gaussian) and per-anchor λ.
fn resolve_params(params: &RbfParams, n: usize) -> Result<(Kernel, Vec<f64>, Vec<f64>)> {
    let (lscale, len) = match params.units {
        Units::Raw => (1.0, 1.0),
        Units::Normalized { w, h } => {
            if !(w > 0.0 && h > 0.0 && w.is_finite() && h.is_finite()) {
                return Err(Error::Invalid(format!(
                    "normalised units need a positive canvas, got {w} × {h}"
                )));
            }
            (n as f64 * 1e-4 * w * h, (w * h).sqrt())
        }
    };
    let kernel = match params.kernel {
        Kernel::Multiquadric { alpha, c } => Kernel::Multiquadric { alpha, c: c * len },
        Kernel::ShiftedLog { c } => Kernel::ShiftedLog { c: c * len },
        k => k,
    };
    kernel.validate()?;
    let mut lambda = params.lambda.resolve(n, "lambda")?;
    for (i, l) in lambda.iter_mut().enumerate() {
        if !(l.is_finite() && *l >= 0.0) {
            return Err(Error::Invalid(format!(
                "lambda of anchor {i} is {l}: it must be finite and ≥ 0"
            )));
        }
        *l *= lscale;
    }
    let sigma = if kernel == Kernel::Gaussian {
        let mut s = params.sigma.resolve(n, "sigma")?;
        for (i, v) in s.iter_mut().enumerate() {
            if !(v.is_finite() && *v > 0.0) {
                return Err(Error::Invalid(format!(
                    "gaussian sigma of anchor {i} is {v}: it must be finite and > 0"
                )));
            }
            *v *= len;
        }
        s
    } else {
        Vec::new()
    };
    Ok((kernel, sigma, lambda))
}

/// Fails on the first pair of anchors (lowest indices) closer than
/// [`COINCIDE_RTOL`] of the anchors' extent.
fn check_coincident(src: &[Point]) -> Result<()> {
    let (mut lo, mut hi) = (src[0], src[0]);
    for p in src {
        lo = Point::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Point::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    let tol = COINCIDE_RTOL * (hi - lo).norm();
    let tol2 = tol * tol;
    for i in 0..src.len() {
        for j in i + 1..src.len() {
            if (src[i] - src[j]).norm_squared() <= tol2 {
                return Err(Error::Degenerate(format!(
                    "anchors {i} and {j} coincide at {}; merge them (`--merge-distance` on the command line, `merge_coincident` in the library)",
                    crate::error::At(src[i].x, src[i].y, 2)
                )));
            }
        }
    }
    Ok(())
}

/// The `Singular` error for a badly conditioned system, naming the closest anchors.
fn singular_msg(kernel: Kernel, src: &[Point], rcond: f64) -> Error {
    let (i, j, d) = closest_pair(src);
    Error::Singular(format!(
        "the {} system for {} anchors is too badly conditioned: reciprocal condition number {rcond:.3e} < {RCOND_MIN:e} (closest anchors {i} and {j} are {d:.3} px apart; increase lambda, change sigma/c, or drop near-duplicate anchors)",
        kernel.name(),
        src.len()
    ))
}

/// The matrix 1-norm (largest column sum of absolute values).
fn norm1(a: &DMatrix<f64>) -> f64 {
    a.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// The closest pair of points and their distance (for messages).
fn closest_pair(src: &[Point]) -> (usize, usize, f64) {
    let mut best = (0, 0, f64::INFINITY);
    for i in 0..src.len() {
        for j in i + 1..src.len() {
            let d = (src[i] - src[j]).norm();
            if d < best.2 {
                best = (i, j, d);
            }
        }
    }
    best
}

/// Anchors merged because they coincide in the map's domain.
#[derive(Debug, Clone, PartialEq)]
pub struct Merged {
    /// The surviving anchors.
    pub src: Vec<Point>,
    /// Their targets (the mean of the merged targets).
    pub dst: Vec<Point>,
    /// Groups of original indices that were merged (only groups of 2 or more).
    pub groups: Vec<Vec<usize>>,
    /// For each original index, the index of the surviving anchor it went into.
    pub index_of: Vec<usize>,
}

impl Merged {
    /// The merged groups as a message lists them: `2+20, 6+29`.
    pub fn groups_text(&self) -> String {
        let group = |g: &Vec<usize>| {
            g.iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join("+")
        };
        self.groups.iter().map(group).collect::<Vec<_>>().join(", ")
    }

    /// `p` for the surviving anchors (a merged anchor's λ combined as
    /// `1 / Σ 1/λᵢ`, its σ its first member's), refusing a per-anchor λ or σ list that has
    /// neither one value per original point (the primary form, which does
    /// not change with the merge distance or the canvas) nor one per
    /// surviving anchor (also accepted, as before): the error gives both
    /// counts, so that a list for the wrong `--points` can be told from
    /// one that a merge made too long.
    pub fn checked_params(&self, p: &RbfParams) -> Result<RbfParams> {
        let (points, anchors) = (self.index_of.len(), self.src.len());
        // σ only counts for the kernel that uses it, as in the fit.
        let sigma = (p.kernel == Kernel::Gaussian).then_some(("sigma", &p.sigma));
        for (what, v) in std::iter::once(("lambda", &p.lambda)).chain(sigma) {
            let PerAnchor::Each(v) = v else { continue };
            if v.len() == points || v.len() == anchors {
                continue;
            }
            let merged = if anchors == points {
                String::new()
            } else {
                format!(
                    " ({anchors} anchors once the coincident points {} are merged)",
                    self.groups_text()
                )
            };
            return Err(Error::Invalid(format!(
                "{what} is given per anchor with {} values, but there are {points} points{merged}: give one value per point, in point order",
                v.len()
            )));
        }
        Ok(self.params(p))
    }

    /// `p` for the surviving anchors. A merged anchor of `k` members
    /// takes their λ combined as `1 / Σ 1/λᵢ` (`λ/k` for a λ given once;
    /// 0 if any member's is 0): the regularised fit weighs each anchor's
    /// misfit by `1/λᵢ`, so `k` anchors at one point are one anchor at
    /// their mean target with that λ (exactly so when their λ and σ agree), and
    /// merging exact duplicates leaves a regularised map as it was. A
    /// per-anchor σ keeps the value of each survivor's first member.
    /// Values per anchor for another number of anchors (which the fit
    /// then reports) are left as they are.
    fn params(&self, p: &RbfParams) -> RbfParams {
        if self.groups.is_empty() {
            return p.clone();
        }
        let n = self.index_of.len();
        let lambda_of = |i: usize| match &p.lambda {
            PerAnchor::Global(l) => Some(*l),
            PerAnchor::Each(v) if v.len() == n => Some(v[i]),
            PerAnchor::Each(_) => None,
        };
        let lambda = match (0..n).map(lambda_of).collect::<Option<Vec<f64>>>() {
            Some(each) => {
                // Σ 1/λᵢ per survivor; a member with λ = 0 makes it ∞ (λ 0).
                let mut conductance = vec![0.0; self.src.len()];
                for (i, &k) in self.index_of.iter().enumerate() {
                    conductance[k] += 1.0 / each[i];
                }
                let merged: Vec<f64> = conductance.iter().map(|c| 1.0 / c).collect();
                match &p.lambda {
                    PerAnchor::Global(l) if merged.iter().all(|m| m == l) => p.lambda.clone(),
                    _ => PerAnchor::Each(merged),
                }
            }
            None => p.lambda.clone(),
        };
        // Survivors are numbered in the order of their first members.
        let mut seen = vec![false; self.src.len()];
        let firsts: Vec<usize> = self
            .index_of
            .iter()
            .enumerate()
            .filter_map(|(i, &k)| (!std::mem::replace(&mut seen[k], true)).then_some(i))
            .collect();
        let sigma = match &p.sigma {
            PerAnchor::Each(v) if v.len() == n => {
                PerAnchor::Each(firsts.iter().map(|&i| v[i]).collect())
            }
            other => other.clone(),
        };
        RbfParams {
            lambda,
            sigma,
            ..p.clone()
        }
    }
}

/// Merges anchors of `src` within `tol` px of each other (distance ≤ `tol`,
/// transitively: a chain of close anchors becomes one group) into one anchor
/// at the mean of their positions, whose target is the mean of their targets.
///
/// Surviving anchors keep the order of their first member; `groups` lists the
/// merged groups (2 or more members) in the same order. `tol = 0` merges exact
/// duplicates only. If `src` and `dst` differ in length, only the first
/// `min(len)` pairs are used (the fit itself reports mismatched lengths).
pub fn merge_coincident(src: &[Point], dst: &[Point], tol: f64) -> Merged {
    let n = src.len().min(dst.len());
    // Union-find with path halving; N is small, so the O(N²) pair scan is fine.
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    let tol2 = tol * tol;
    if tol >= 0.0 {
        for i in 0..n {
            for j in i + 1..n {
                if (src[i] - src[j]).norm_squared() <= tol2 {
                    let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
                    // The smaller index is the root, so a group's root is its first member.
                    if ri != rj {
                        parent[ri.max(rj)] = ri.min(rj);
                    }
                }
            }
        }
    }
    let mut index_of = vec![usize::MAX; n];
    let mut members: Vec<Vec<usize>> = Vec::new();
    for i in 0..n {
        let r = find(&mut parent, i);
        if r == i {
            index_of[i] = members.len();
            members.push(vec![i]);
        } else {
            // Roots precede their members, so the root already has its slot.
            index_of[i] = index_of[r];
            members[index_of[r]].push(i);
        }
    }
    let avg = |pts: &[Point], g: &[usize]| {
        let (sx, sy) = g
            .iter()
            .fold((0.0, 0.0), |(sx, sy), &i| (sx + pts[i].x, sy + pts[i].y));
        Point::new(sx / g.len() as f64, sy / g.len() as f64)
    };
    Merged {
        src: members.iter().map(|g| avg(src, g)).collect(),
        dst: members.iter().map(|g| avg(dst, g)).collect(),
        groups: members.iter().filter(|g| g.len() > 1).cloned().collect(),
        index_of,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(v: &[(f64, f64)]) -> Vec<Point> {
        v.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    fn tps(lambda: f64) -> RbfParams {
        RbfParams {
            kernel: Kernel::ThinPlate,
            sigma: PerAnchor::Global(1.0),
            lambda: PerAnchor::Global(lambda),
            units: Units::Raw,
        }
    }

    fn grid() -> (Vec<Point>, Vec<Point>) {
        let mut s = Vec::new();
        let mut d = Vec::new();
        for j in 0..4 {
            for i in 0..4 {
                let (x, y) = (i as f64 * 100.0 + 10.0, j as f64 * 90.0 + 20.0);
                s.push(Point::new(x, y));
                d.push(Point::new(
                    x + 8.0 * (0.01 * y).sin(),
                    y + 5.0 * (0.013 * x).cos() + 0.1 * x,
                ));
            }
        }
        (s, d)
    }

    fn err_of(r: Result<RbfMap>) -> Error {
        match r {
            Err(e) => e,
            Ok(m) => panic!("expected an error, got {m:?}"),
        }
    }

    #[test]
    fn interpolates_and_reports_condition() {
        let (s, d) = grid();
        let (m, rep) = RbfMap::fit_report(&s, &d, &tps(0.0)).unwrap();
        for (p, q) in s.iter().zip(&d) {
            assert!(
                (m.apply(*p) - q).norm() < 1e-9,
                "{p} -> {} not {q}",
                m.apply(*p)
            );
        }
        assert!(rep.rcond > RCOND_MIN && rep.rcond <= 1.0, "{}", rep.rcond);
        assert_eq!(m.len(), 16);
    }

    #[test]
    fn cached_systems_give_the_fit_and_are_shared_by_anchors_and_params() {
        let (s, d) = grid();
        let cache = SystemCache::default();
        // Several target sets on the same anchors: one factorisation, and
        // exactly the result of a fresh fit for each.
        for k in 0..3 {
            let dk: Vec<Point> = d
                .iter()
                .map(|p| Point::new(p.x + k as f64 * 1.5, p.y - 0.3 * k as f64 * p.x / 100.0))
                .collect();
            let fresh = RbfMap::fit_report(&s, &dk, &tps(0.0)).unwrap();
            assert_eq!(cache.fit_report(&s, &dk, &tps(0.0)).unwrap(), fresh);
        }
        assert_eq!(cache.len(), 1);
        // Other parameters or moved anchors are other systems.
        let reg = cache.fit_report(&s, &d, &tps(0.5)).unwrap();
        assert_eq!(reg, RbfMap::fit_report(&s, &d, &tps(0.5)).unwrap());
        let mut moved = s.clone();
        moved[3].x += 1e-9;
        cache.fit_report(&moved, &d, &tps(0.0)).unwrap();
        assert_eq!(cache.len(), 3);
        // The cache is bounded, and failures are not kept.
        for i in 0..SystemCache::CAPACITY {
            let mut t = s.clone();
            t[0].y += i as f64 + 1.0;
            cache.fit_report(&t, &d, &tps(0.0)).unwrap();
        }
        assert_eq!(cache.len(), SystemCache::CAPACITY);
        let mut dup = s.clone();
        dup[1] = dup[0];
        assert!(cache.fit_report(&dup, &d, &tps(0.0)).is_err());
        // The target checks come first, as in a fresh fit.
        let e = cache.fit_report(&s, &d[..5], &tps(0.0)).unwrap_err();
        assert!(e.to_string().contains("one target per anchor"), "{e}");
        let mut bad = d.clone();
        bad[2].x = f64::NAN;
        let e = cache.fit_report(&s, &bad, &tps(0.0)).unwrap_err();
        assert!(e.to_string().contains("target 2 is not finite"), "{e}");
        assert_eq!(cache.len(), SystemCache::CAPACITY);
    }

    #[test]
    fn side_conditions_hold() {
        let (s, d) = grid();
        let m = RbfMap::fit(&s, &d, &tps(3.0)).unwrap();
        for k in 0..2 {
            let sum: f64 = m.weights.iter().map(|w| w[k]).sum();
            let sx: f64 = m.weights.iter().zip(&s).map(|(w, p)| w[k] * p.x).sum();
            let sy: f64 = m.weights.iter().zip(&s).map(|(w, p)| w[k] * p.y).sum();
            let scale: f64 = m.weights.iter().map(|w| w[k].abs()).sum();
            assert!(scale > 0.0);
            assert!(sum.abs() < 1e-9 * scale, "Σa = {sum}");
            assert!(
                sx.abs() < 1e-9 * scale * 400.0 && sy.abs() < 1e-9 * scale * 400.0,
                "Σax = {sx}, Σay = {sy}"
            );
        }
    }

    #[test]
    fn jacobian_matches_finite_differences_for_every_kernel() {
        let (s, d) = grid();
        let kernels = [
            Kernel::ThinPlate,
            Kernel::Gaussian,
            Kernel::Multiquadric {
                alpha: 0.5,
                c: 50.0,
            },
            Kernel::ShiftedLog { c: 20.0 },
            Kernel::Power { alpha: 1.5 },
        ];
        for k in kernels {
            let params = RbfParams {
                kernel: k,
                sigma: PerAnchor::Global(120.0),
                ..tps(0.0)
            };
            let m = RbfMap::fit(&s, &d, &params).unwrap();
            for p in [Point::new(57.3, 81.9), Point::new(210.0, 200.0), s[5]] {
                let j = m.jacobian(p);
                let e = 1e-4;
                let fx = (m.apply(p + nalgebra::Vector2::new(e, 0.0))
                    - m.apply(p - nalgebra::Vector2::new(e, 0.0)))
                    / (2.0 * e);
                let fy = (m.apply(p + nalgebra::Vector2::new(0.0, e))
                    - m.apply(p - nalgebra::Vector2::new(0.0, e)))
                    / (2.0 * e);
                let fd = Matrix2::new(fx.x, fy.x, fx.y, fy.y);
                assert!(
                    (j - fd).abs().max() < 1e-5,
                    "{}: at {p}: {j} vs {fd}",
                    k.name()
                );
                assert_eq!(m.apply_with_jacobian(p).0, m.apply(p));
            }
        }
    }

    #[test]
    fn regression_nalgebra_svd_gave_a_wrong_solution() {
        // Affine data must be reproduced exactly (a = 0) for any λ. With
        // nalgebra's SVD (eps = f64::EPSILON) this case came out 12 px wrong.
        let s = pts(&[
            (247.50733551540728, 26.40360910058251),
            (467.9971034214338, 57.237281215785565),
            (69.10647672806024, 250.64344278519926),
            (447.18258974097074, 238.00777874034083),
            (127.27374548279622, 336.83015783588326),
            (369.87475548827285, 368.04695657552793),
            (463.2324772647424, 366.17533156699295),
            (146.6406309600438, 441.63751183712634),
            (452.7960027032577, 474.6748937196922),
        ]);
        let d: Vec<Point> = s.iter().map(|p| Point::new(0.5 * p.x, 0.5 * p.y)).collect();
        let params = RbfParams {
            kernel: Kernel::Power {
                alpha: 1.1398757160509216,
            },
            ..tps(896.3369501045056)
        };
        let m = RbfMap::fit(&s, &d, &params).unwrap();
        let q = Point::new(0.0, 0.0);
        assert!(m.apply(q).coords.norm() < 1e-9, "{}", m.apply(q));
        assert!(
            m.weights.iter().flatten().all(|w| w.abs() < 1e-12),
            "{:?}",
            m.weights
        );
    }

    #[test]
    fn fewer_than_three_anchors() {
        let s = pts(&[(174.76, 459.78), (349.0, 421.7)]);
        match err_of(RbfMap::fit(&s, &s, &tps(0.0))) {
            Error::Degenerate(m) => {
                assert_eq!(m, "radial-basis map needs at least 3 anchors, got 2")
            }
            e => panic!("{e:?}"),
        }
    }

    #[test]
    fn mismatched_lengths() {
        let (s, d) = grid();
        match err_of(RbfMap::fit(&s, &d[..15], &tps(0.0))) {
            Error::Degenerate(m) => assert!(m.contains("16 anchors and 15 targets"), "{m}"),
            e => panic!("{e:?}"),
        }
    }

    #[test]
    fn coincident_anchors_are_named() {
        let (mut s, d) = grid();
        s[5] = s[0];
        match err_of(RbfMap::fit(&s, &d, &tps(0.0))) {
            Error::Degenerate(m) => assert!(
                m.contains("anchors 0 and 5 coincide at (10.00, 20.00)"),
                "{m}"
            ),
            e => panic!("{e:?}"),
        }
        // Also with smoothing: the system would be solvable, but the anchors
        // are still reported (the caller should merge them).
        assert!(matches!(
            RbfMap::fit(&s, &d, &tps(5.0)),
            Err(Error::Degenerate(_))
        ));
    }

    #[test]
    fn collinear_anchors() {
        let s = pts(&[(0.0, 100.0), (40.0, 125.0), (80.0, 150.0), (120.0, 175.0)]);
        match err_of(RbfMap::fit(&s, &s, &tps(0.0))) {
            Error::Degenerate(m) => assert!(
                m.contains("collinear") && m.contains("anchors 0 (0.00, 100.00) and 3"),
                "{m}"
            ),
            e => panic!("{e:?}"),
        }
    }

    #[test]
    fn non_finite_input() {
        let (mut s, d) = grid();
        s[3].y = f64::NAN;
        match err_of(RbfMap::fit(&s, &d, &tps(0.0))) {
            Error::Degenerate(m) => assert!(m.contains("anchor 3 is not finite"), "{m}"),
            e => panic!("{e:?}"),
        }
    }

    #[test]
    fn badly_conditioned_is_singular_not_nan() {
        // Two anchors 1e-6 px apart with different targets: above the
        // coincidence tolerance, but far too close for a thin-plate system.
        let (mut s, mut d) = grid();
        s[5] = s[0] + nalgebra::Vector2::new(1e-6, 0.0);
        d[5] = d[0] + nalgebra::Vector2::new(3.0, 0.0);
        match err_of(RbfMap::fit(&s, &d, &tps(0.0))) {
            Error::Singular(m) => {
                assert!(
                    m.contains("reciprocal condition number") && m.contains("anchors 0 and 5"),
                    "{m}"
                )
            }
            e => panic!("{e:?}"),
        }
        // A very wide Gaussian makes G numerically rank-deficient.
        let (s, d) = grid();
        let wide = RbfParams {
            kernel: Kernel::Gaussian,
            sigma: PerAnchor::Global(1e5),
            ..tps(0.0)
        };
        assert!(matches!(
            RbfMap::fit(&s, &d, &wide),
            Err(Error::Singular(_))
        ));
    }

    #[test]
    fn invalid_parameters() {
        let (s, d) = grid();
        let cases: Vec<(RbfParams, &str)> = vec![
            (tps(-1.0), "lambda of anchor 0 is -1"),
            (tps(f64::NAN), "lambda of anchor 0 is NaN"),
            (
                RbfParams {
                    lambda: PerAnchor::Each(vec![0.0; 3]),
                    ..tps(0.0)
                },
                "lambda is given per anchor with 3 values, but there are 16",
            ),
            (
                RbfParams {
                    kernel: Kernel::Gaussian,
                    sigma: PerAnchor::Global(0.0),
                    ..tps(0.0)
                },
                "sigma of anchor 0 is 0",
            ),
            (
                RbfParams {
                    kernel: Kernel::Gaussian,
                    sigma: PerAnchor::Each(vec![1.0; 2]),
                    ..tps(0.0)
                },
                "sigma is given per anchor with 2 values",
            ),
            (
                RbfParams {
                    kernel: Kernel::Multiquadric { alpha: 1.5, c: 1.0 },
                    ..tps(0.0)
                },
                "multiquadric exponent",
            ),
            (
                RbfParams {
                    kernel: Kernel::Multiquadric {
                        alpha: 0.5,
                        c: -1.0,
                    },
                    ..tps(0.0)
                },
                "multiquadric shift",
            ),
            (
                RbfParams {
                    kernel: Kernel::ShiftedLog { c: 0.9 },
                    ..tps(0.0)
                },
                "c² ≥ 1",
            ),
            (
                RbfParams {
                    kernel: Kernel::Power { alpha: 2.5 },
                    ..tps(0.0)
                },
                "power exponent",
            ),
            (
                RbfParams {
                    units: Units::Normalized { w: 0.0, h: 10.0 },
                    ..tps(0.0)
                },
                "positive canvas",
            ),
            // c² ≥ 1 holds in normalised units only after scaling: 0.01 · 1000 = 10.
            (
                RbfParams {
                    kernel: Kernel::ShiftedLog { c: 0.0005 },
                    units: Units::Normalized {
                        w: 1000.0,
                        h: 1000.0,
                    },
                    ..tps(0.0)
                },
                "c² ≥ 1",
            ),
        ];
        for (p, want) in cases {
            match err_of(RbfMap::fit(&s, &d, &p)) {
                Error::Invalid(m) => assert!(m.contains(want), "{m} lacks {want}"),
                e => panic!("{p:?}: {e:?}"),
            }
        }
        // Sigma is ignored by kernels other than the Gaussian.
        assert!(RbfMap::fit(
            &s,
            &d,
            &RbfParams {
                sigma: PerAnchor::Global(-1.0),
                ..tps(0.0)
            }
        )
        .is_ok());
    }

    #[test]
    fn normalised_units_scale_lambda_sigma_and_c() {
        let (s, d) = grid();
        let (w, h) = (400.0_f64, 900.0_f64);
        let len = (w * h).sqrt();
        let n = s.len() as f64;
        let pairs = [
            (Kernel::ThinPlate, Kernel::ThinPlate),
            (
                Kernel::Multiquadric { alpha: 0.5, c: 0.1 },
                Kernel::Multiquadric {
                    alpha: 0.5,
                    c: 0.1 * len,
                },
            ),
            (
                Kernel::ShiftedLog { c: 0.05 },
                Kernel::ShiftedLog { c: 0.05 * len },
            ),
        ];
        for (kn, kr) in pairs {
            let norm = RbfParams {
                kernel: kn,
                sigma: PerAnchor::Global(0.2),
                lambda: PerAnchor::Global(0.3),
                units: Units::Normalized { w, h },
            };
            let raw = RbfParams {
                kernel: kr,
                sigma: PerAnchor::Global(0.2 * len),
                lambda: PerAnchor::Global(0.3 * n * 1e-4 * w * h),
                units: Units::Raw,
            };
            let (a, ra) = RbfMap::fit_report(&s, &d, &norm).unwrap();
            let b = RbfMap::fit(&s, &d, &raw).unwrap();
            assert_eq!(a.kernel, b.kernel);
            assert!((ra.lambda_raw[0] - 0.3 * n * 1e-4 * w * h).abs() < 1e-9);
            let q = Point::new(123.0, 77.0);
            assert!((a.apply(q) - b.apply(q)).norm() < 1e-9);
        }
        let g = RbfParams {
            kernel: Kernel::Gaussian,
            sigma: PerAnchor::Global(0.2),
            lambda: PerAnchor::Global(0.0),
            units: Units::Normalized { w, h },
        };
        let m = RbfMap::fit(&s, &d, &g).unwrap();
        assert!(m.sigma.iter().all(|&v| (v - 0.2 * len).abs() < 1e-9));
    }

    #[test]
    fn bending_energy_matches_quadrature() {
        // Midpoint rule on the analytic second derivatives of r² log r over a
        // large square; the integrand decays like r⁻⁴ far from the anchors.
        let s = pts(&[
            (0.0, 0.0),
            (10.0, 0.0),
            (0.0, 10.0),
            (10.0, 10.0),
            (4.0, 6.0),
        ]);
        let d = pts(&[
            (0.0, 0.0),
            (10.0, 0.0),
            (0.0, 10.0),
            (10.0, 10.0),
            (5.0, 5.0),
        ]);
        let m = RbfMap::fit(&s, &d, &tps(0.0)).unwrap();
        let e = m.bending_energy().unwrap();
        let (half, step) = (300.0, 0.2);
        let k = (2.0 * half / step) as usize;
        let mut sum = 0.0;
        for iy in 0..k {
            let y = -half + 5.0 + (iy as f64 + 0.5) * step;
            for ix in 0..k {
                let x = -half + 5.0 + (ix as f64 + 0.5) * step;
                let (mut fxx, mut fxy, mut fyy) = ([0.0; 2], [0.0; 2], [0.0; 2]);
                for (c, w) in m.centres.iter().zip(&m.weights) {
                    let (dx, dy) = (x - c.x, y - c.y);
                    let r2 = dx * dx + dy * dy;
                    let l = r2.ln() + 1.0;
                    for q in 0..2 {
                        fxx[q] += w[q] * (l + 2.0 * dx * dx / r2);
                        fyy[q] += w[q] * (l + 2.0 * dy * dy / r2);
                        fxy[q] += w[q] * (2.0 * dx * dy / r2);
                    }
                }
                for q in 0..2 {
                    sum += fxx[q] * fxx[q] + 2.0 * fxy[q] * fxy[q] + fyy[q] * fyy[q];
                }
            }
        }
        let quad = sum * step * step;
        assert!(e > 0.0);
        assert!(
            (quad - e).abs() < 0.005 * e,
            "formula {e} vs quadrature {quad}"
        );
        // Smoothing lowers the bending energy; affine data has none.
        let e_smooth = RbfMap::fit(&s, &d, &tps(10.0))
            .unwrap()
            .bending_energy()
            .unwrap();
        assert!(e_smooth < e, "{e_smooth} !< {e}");
        let flat = RbfMap::fit(&s, &s, &tps(0.0))
            .unwrap()
            .bending_energy()
            .unwrap();
        assert!(flat.abs() < 1e-12, "{flat}");
        let params = RbfParams {
            kernel: Kernel::Gaussian,
            sigma: PerAnchor::Global(5.0),
            ..tps(0.0)
        };
        assert_eq!(RbfMap::fit(&s, &d, &params).unwrap().bending_energy(), None);
    }

    #[test]
    fn merge_groups_transitively_in_first_member_order() {
        let s = pts(&[
            (0.0, 0.0),
            (50.0, 50.0),
            (0.4, 0.0),
            (50.0, 50.0),
            (0.8, 0.0),
            (9.0, 9.0),
        ]);
        let d = pts(&[
            (1.0, 1.0),
            (2.0, 2.0),
            (4.0, 1.0),
            (4.0, 4.0),
            (7.0, 1.0),
            (9.0, 9.0),
        ]);
        let m = merge_coincident(&s, &d, 0.5);
        assert_eq!(m.groups, vec![vec![0, 2, 4], vec![1, 3]]);
        assert_eq!(m.index_of, vec![0, 1, 0, 1, 0, 2]);
        assert_eq!(m.src.len(), 3);
        assert!((m.src[0] - Point::new(0.4, 0.0)).norm() < 1e-12);
        assert_eq!(m.dst[0], Point::new(4.0, 1.0));
        assert_eq!(m.dst[1], Point::new(3.0, 3.0));
        assert_eq!(m.src[2], s[5]);
        // Per-anchor values follow each survivor's first member (0, 1, 5);
        // a list for another anchor count is left for the fit to report.
        let each = |v: &[f64]| super::PerAnchor::Each(v.to_vec());
        let p = RbfParams {
            lambda: each(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]),
            sigma: each(&[9.0, 8.0]),
            ..tps(0.0)
        };
        // λ combine as 1/Σ(1/λᵢ): {0, 2, 4} holds a 0, {1, 3} gives 0.75.
        let q = m.params(&p);
        let PerAnchor::Each(l) = &q.lambda else {
            panic!("{:?}", q.lambda)
        };
        assert_eq!((l.len(), l[0], l[2]), (3, 0.0, 5.0));
        assert!((l[1] - 0.75).abs() < 1e-15, "{l:?}");
        assert_eq!(q.sigma, p.sigma);
        let q = m.params(&tps(0.6));
        assert_eq!(q.lambda, each(&[0.2, 0.3, 0.6]));
        assert_eq!(m.params(&tps(0.0)).lambda, PerAnchor::Global(0.0));
        // tol = 0 merges exact duplicates only; a negative tol merges nothing.
        assert_eq!(merge_coincident(&s, &d, 0.0).groups, vec![vec![1, 3]]);
        let none = merge_coincident(&s, &d, -1.0);
        assert!(
            none.groups.is_empty() && none.src == s && none.index_of == (0..6).collect::<Vec<_>>()
        );
        // Merged anchors make a fit possible again.
        let (mut gs, gd) = grid();
        gs[7] = gs[2];
        assert!(RbfMap::fit(&gs, &gd, &tps(0.0)).is_err());
        let mg = merge_coincident(&gs, &gd, 1e-6);
        assert_eq!(mg.groups, vec![vec![2, 7]]);
        assert!(RbfMap::fit(&mg.src, &mg.dst, &tps(0.0)).is_ok());
    }

    #[test]
    fn per_anchor_lists_count_points_or_merged_anchors() {
        // Six points, merged into three anchors.
        let s = pts(&[
            (0.0, 0.0),
            (5.0, 5.0),
            (0.2, 0.0),
            (5.0, 5.0),
            (0.4, 0.0),
            (9.0, 9.0),
        ]);
        let m = merge_coincident(&s, &s, 0.5);
        assert_eq!(m.src.len(), 3);
        let with = |lambda: Vec<f64>, sigma: Vec<f64>| RbfParams {
            kernel: Kernel::Gaussian,
            sigma: PerAnchor::Each(sigma),
            lambda: PerAnchor::Each(lambda),
            units: Units::Raw,
        };
        // One per point (the primary form) and one per merged anchor.
        let q = m.checked_params(&with(vec![1.0; 6], vec![2.0; 6])).unwrap();
        assert_eq!(q.sigma, PerAnchor::Each(vec![2.0; 3]));
        assert!(m.checked_params(&with(vec![1.0; 3], vec![2.0; 3])).is_ok());
        // Anything else names both counts.
        let e = m
            .checked_params(&with(vec![1.0; 5], vec![2.0; 6]))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("lambda is given per anchor with 5 values")
                && e.contains("6 points")
                && e.contains("3 anchors once the coincident points 0+2+4, 1+3 are merged"),
            "{e}"
        );
        let e = m
            .checked_params(&with(vec![1.0; 6], vec![2.0; 4]))
            .unwrap_err();
        assert!(
            e.to_string().contains("sigma is given per anchor with 4"),
            "{e}"
        );
        // σ counts only for the Gaussian kernel, which uses it.
        let tps_sigma = RbfParams {
            kernel: Kernel::ThinPlate,
            ..with(vec![1.0; 6], vec![2.0; 4])
        };
        assert!(m.checked_params(&tps_sigma).is_ok());
    }

    #[test]
    fn merging_near_duplicates_keeps_a_regularised_map() {
        // Two anchors 1e-5 px apart with other targets: the regularised fit
        // of all 17 is (to O(1e-5)) the fit of 16 with the pair merged at
        // half the λ, which `Merged::params` gives it; with the pair's λ
        // left as it was the maps differ by far more.
        let (mut s, mut d) = grid();
        s.push(Point::new(s[5].x + 1e-5, s[5].y));
        d.push(Point::new(d[5].x + 3.0, d[5].y - 2.0));
        let p = tps(50.0);
        let all = RbfMap::fit(&s, &d, &p).unwrap();
        let m = merge_coincident(&s, &d, 1e-3);
        assert_eq!(m.groups, vec![vec![5, 16]]);
        let merged = RbfMap::fit(&m.src, &m.dst, &m.params(&p)).unwrap();
        let kept = RbfMap::fit(&m.src, &m.dst, &p).unwrap();
        let gap = |a: &RbfMap, b: &RbfMap| {
            (0..40)
                .map(|k| {
                    let q = Point::new(10.0 + 7.7 * k as f64, 20.0 + 6.6 * k as f64);
                    (a.apply(q) - b.apply(q)).norm()
                })
                .fold(0.0, f64::max)
        };
        let (ok, off) = (gap(&all, &merged), gap(&all, &kept));
        assert!(ok < 1e-4 && off > 50.0 * ok, "merged {ok}, λ kept {off}");
    }
}
