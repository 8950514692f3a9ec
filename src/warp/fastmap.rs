//! Fast evaluation of a map over every pixel centre of a canvas.
//!
//! A radial-basis map costs `N` kernel evaluations per point (68..189 for
//! faces), far too many for every pixel of a large canvas. The map is smooth
//! (DESIGN.md §2), so [`MapField`] evaluates it exactly on a coarse grid of
//! nodes and interpolates in between with separable cubic Lagrange
//! interpolation (per axis, the cubic through the four nearest nodes),
//! which reproduces cubic polynomials exactly and makes an `O(h⁴)` error on
//! smooth maps. (Catmull-Rom cubics on the same four nodes, used until the
//! eighteenth session, are `O(h³)`: the London 182-anchor map needed twice
//! the exact evaluations.)
//!
//! The error is controlled, not assumed. The canvas is cut into root tiles of
//! [`ROOT_TILE`] px, each with a grid of 4 × 4 cells. The exact map is also
//! evaluated at the midpoint of every cell edge (where the cubic's error
//! peaks, one interpolation pass at a time); a tile whose estimate there (the x pass's largest error plus the
//! y pass's) exceeds 0.3 of the bound (a safety factor for the points in
//! between), or that has an anchor within two cells of it (where a kernel
//! is singular; 2c further for a multiquadric or shifted log, which bend
//! over c px) and no local correction, is split
//! into four tiles of half the size, each with its own 4 × 4 grid, down to
//! cells of 4 px, below which
//! a tile is evaluated exactly per pixel. The test points are evaluated in
//! two halves, a checkerboard of cells each: the second only where the
//! first leaves the decision open (an estimate between half the target
//! and the target). A tile of 4 px cells that fails
//! with the local correction tries a wider one first (more anchors taken
//! out of the grid, up to half of them), which is still cheaper per pixel
//! than the exact map. A child tile with no anchor
//! within reach, where the map is smooth, is accepted without test points
//! when its parent's error at its quadrant, divided by 16 (the grid is
//! fourth order), is below a quarter of the bound. Where no anchor lies within
//! two cells (and 2c more for a kernel that bends over c px), a grid whose
//! nodes' fourth differences predict an error well
//! within the target (0.6 of it) is accepted without test points too.
//! Exact values are memoised per root tile, so a refined tile reuses its
//! parent's nodes, and its parent's test points, which are its own nodes.
//! [`map_error`] measures the true maximum error over every pixel.
//!
//! Gaussian radial maps (a single radial step) are not interpolated: their
//! kernel is separable, so `gauss_rows` evaluates the exact map at every
//! pixel from per-column and per-row factor tables with local support,
//! within a rigorous bound far below `max_map_error`.
//!
//! Affine maps (and compositions of affine maps) are evaluated exactly and
//! incrementally along each row; `max_map_error = 0` evaluates every pixel
//! with the exact map.
//!
//! Radial-basis maps are evaluated from the public fields of
//! [`crate::transform::RbfMap`]: `T(x) = Σ_i weights[i] ·
//! g(|x − centres[i]|², sigma[i]) + affine · [1, x, y]`.

#[path = "gauss_rows.rs"]
mod gauss_rows;

use super::kernels::{accumulate, accumulate_jacobian, accumulate_row, Anchors, Batch};
use super::WarpOptions;
use crate::error::{Error, Result};
use crate::transform::{Kernel, RbfMap, Transform};
use gauss_rows::GaussRows;
use rayon::prelude::*;
use std::sync::OnceLock;

/// Exact values at the points that a root tile's grids can share: the
/// lattice of [`MIN_CELL`] px over the root tile and a halo of its largest
/// cell. Cells are powers of two from multiples of [`ROOT_TILE`], so every
/// node lies on the lattice, and so does every test point that a finer
/// tile's node can meet; the other test points are never met twice and
/// are not kept. A dense table: hashing the points cost 3–4% of a
/// thin-plate warp.
#[derive(Default)]
struct Memo {
    /// The lattice point at index 0, in px.
    x0: i64,
    y0: i64,
    /// Row-major values, where `known`.
    vals: Vec<[f64; 2]>,
    known: Vec<bool>,
}

thread_local! {
    /// Each thread's [`Memo`], reused by the root tiles it builds.
    static MEMO: std::cell::Cell<Memo> = std::cell::Cell::new(Memo::default());
}

/// The largest cell, the nodes' reach beyond a root tile.
const HALO: usize = ROOT_TILE / CELLS;

/// Lattice points per side of a [`Memo`].
const MEMO_SIDE: usize = (ROOT_TILE + 2 * HALO) / MIN_CELL + 1;

impl Memo {
    /// Empties the memo for the root tile at `(x0, y0)`: only the flags are
    /// cleared, so that a reused memo costs no rewrite of its values.
    fn reset(&mut self, x0: usize, y0: usize) {
        self.x0 = x0 as i64 - HALO as i64;
        self.y0 = y0 as i64 - HALO as i64;
        self.vals.resize(MEMO_SIDE * MEMO_SIDE, [0.0; 2]);
        self.known.clear();
        self.known.resize(MEMO_SIDE * MEMO_SIDE, false);
    }

    /// The slot of `(x, y)` when it is a lattice point of this root tile.
    fn slot(&self, (x, y): (i64, i64)) -> Option<usize> {
        let (dx, dy) = (x - self.x0, y - self.y0);
        let m = MIN_CELL as i64;
        if dx < 0 || dy < 0 || dx % m != 0 || dy % m != 0 {
            return None;
        }
        let (i, j) = ((dx / m) as usize, (dy / m) as usize);
        (i < MEMO_SIDE && j < MEMO_SIDE).then_some(j * MEMO_SIDE + i)
    }
}

/// Side, in pixels, of the root tiles of the adaptive grid.
pub const ROOT_TILE: usize = 256;
/// Cells per tile side: a tile of side `s` has cells of `s / 4` px.
const CELLS: usize = 4;
/// Nodes per tile side, with one margin node on each side for the cubic.
const NODES: usize = CELLS + 3;
/// Smallest cell side (even, for the midpoint tests); a tile that would
/// need smaller cells is evaluated exactly.
const MIN_CELL: usize = 4;
/// Fraction of the bound that the test points may reach: the error between
/// test points can be larger than at them. With both quarter points of
/// every cell and 0.5, the largest true errors of `tests/fastpath.rs` were
/// 0.0085 px; with one point per cell and 0.3 they are 0.0062 px, from
/// 25% fewer exact evaluations on the 182-anchor map (seventh session,
/// Catmull-Rom grids). With the Lagrange grids and their midpoint tests,
/// 0.3 gives 0.0058 px at most (every London face on 1024², ignored sweep)
/// and 0.5 gave 0.0086 px (London, 256²) for 18% fewer evaluations.
const SAFETY: f64 = 0.3;

/// A smooth tile is accepted untested when its predicted error is below
/// this fraction of the bound (see [`Builder::build`]).
const UNTESTED_SHARE: f64 = 0.25;

/// A grid whose nodes' fourth differences predict at most this fraction of
/// the target is accepted without test points (see
/// [`fourth_difference_error`]). On the London maps the test points measured
/// 1.01–1.60 times that prediction (Lagrange grids). At 0.6 every largest
/// true error of the cluster sweeps and of `tests/fastpath.rs` (the
/// ignored 1024² sweep included) is that of 0.4, from 10% fewer exact
/// evaluations on the 182-anchor map; at 0.8 the thin-plate and power
/// sweeps' rose (0.0051 → 0.0055 and 0.0048 → 0.0056 px). (With the
/// Catmull-Rom grids, whose third-difference prediction the test points
/// measured at 0.68–1.77 times, it was 0.4: at 0.5 the multiquadric and
/// power sweeps' rose.)
const PREDICT_ACCEPT: f64 = 0.6;

/// A plain grid whose fourth-difference prediction exceeds this multiple of
/// the target fails its tests (on the London maps they measured at least
/// the prediction), so a tile that may be corrected asks the correction's
/// prediction first.
const PREDICT_REJECT: f64 = 1.5;

/// A tile whose first half of test points shows at most this fraction of
/// the target is accepted without the second half (see [`Builder::estimate`]).
/// Measured on the London maps: at 0.5 the true maximum errors stayed
/// those of the whole set (0.0033 / 0.0037 px at 1024², 68 / 182
/// anchors); at 0.7 the 68-anchor map's rose to 0.0050 px, and with the
/// first half alone (1.0) a power-kernel map on 256² broke the bound.
const EARLY_ACCEPT: f64 = 0.5;

/// A 2×3 affine matrix, `[u, v] = m · [x, y, 1]`.
type Aff = [[f64; 3]; 2];

/// One radial anchor, laid out for the evaluation loop.
#[derive(Debug, Clone, Copy)]
struct Anchor {
    x: f64,
    y: f64,
    wu: f64,
    wv: f64,
    /// `1/σ²` for the Gaussian, unused otherwise.
    inv_s2: f64,
}

/// A radial-basis map flattened for evaluation.
#[derive(Debug, Clone)]
struct RbfEval {
    kernel: Kernel,
    /// Array of structures for the scalar reference evaluation.
    anchors: Vec<Anchor>,
    affine: Aff,
    /// The same anchors as a structure of arrays, for the batched kernels.
    soa: Anchors,
    batch: Batch,
}

impl RbfEval {
    fn new(r: &RbfMap) -> Result<Self> {
        if r.weights.len() != r.centres.len() {
            return Err(Error::Invalid(format!(
                "radial-basis map has {} centres but {} weights",
                r.centres.len(),
                r.weights.len()
            )));
        }
        let gaussian = matches!(r.kernel, Kernel::Gaussian);
        if gaussian && r.sigma.len() != r.centres.len() {
            return Err(Error::Invalid(format!(
                "Gaussian radial-basis map has {} centres but {} sigmas",
                r.centres.len(),
                r.sigma.len()
            )));
        }
        if r.affine.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::Invalid(format!(
                "radial-basis map has a non-finite affine part {:?}",
                r.affine
            )));
        }
        let mut anchors = Vec::with_capacity(r.centres.len());
        for (i, (c, w)) in r.centres.iter().zip(&r.weights).enumerate() {
            let inv_s2 = if gaussian {
                let s = r.sigma[i];
                if !(s.is_finite() && s > 0.0) {
                    return Err(Error::Invalid(format!(
                        "radial-basis anchor {i} has sigma {s}; it must be > 0"
                    )));
                }
                1.0 / (s * s)
            } else {
                0.0
            };
            if !(c.x.is_finite() && c.y.is_finite() && w[0].is_finite() && w[1].is_finite()) {
                return Err(Error::Invalid(format!(
                    "radial-basis anchor {i} at ({}, {}) has a non-finite centre or weight {:?}",
                    c.x, c.y, w
                )));
            }
            anchors.push(Anchor {
                x: c.x,
                y: c.y,
                wu: w[0],
                wv: w[1],
                inv_s2,
            });
        }
        let soa = Anchors {
            x: anchors.iter().map(|a| a.x).collect(),
            y: anchors.iter().map(|a| a.y).collect(),
            wu: anchors.iter().map(|a| a.wu).collect(),
            wv: anchors.iter().map(|a| a.wv).collect(),
            is2: anchors.iter().map(|a| a.inv_s2).collect(),
        };
        Ok(RbfEval {
            kernel: r.kernel,
            anchors,
            affine: r.affine,
            soa,
            batch: Batch::of(r.kernel),
        })
    }

    /// The map at the points `(px[j], py[j])` into `(u[j], v[j])`, with the
    /// batched kernels (equal to [`RbfEval::eval`] within about ten ulp per term).
    fn eval_batch(&self, px: &[f64], py: &[f64], u: &mut [f64], v: &mut [f64]) {
        let a = &self.affine;
        for (((&x, &y), ou), ov) in px.iter().zip(py).zip(u.iter_mut()).zip(v.iter_mut()) {
            *ou = a[0][0] + a[0][1] * x + a[0][2] * y;
            *ov = a[1][0] + a[1][1] * x + a[1][2] * y;
        }
        accumulate(self.batch, &self.soa, None, px, py, u, v);
    }

    /// Adds the radial terms of the anchors `which` at `(px[j], py[j])`
    /// into `(u[j], v[j])`.
    fn add_terms(&self, which: &[u32], px: &[f64], py: &[f64], u: &mut [f64], v: &mut [f64]) {
        accumulate(self.batch, &self.soa, Some(which), px, py, u, v);
    }

    /// The exact map at `(x, y)`. The common kernels get their own loop so
    /// that the kernel is not re-dispatched per anchor.
    #[inline]
    fn eval(&self, x: f64, y: f64) -> [f64; 2] {
        let a = &self.affine;
        let mut u = a[0][0] + a[0][1] * x + a[0][2] * y;
        let mut v = a[1][0] + a[1][1] * x + a[1][2] * y;
        match self.kernel {
            Kernel::ThinPlate => {
                for an in &self.anchors {
                    let (dx, dy) = (x - an.x, y - an.y);
                    let r2 = dx * dx + dy * dy;
                    if r2 > 0.0 {
                        let g = 0.5 * r2 * r2.ln();
                        u += an.wu * g;
                        v += an.wv * g;
                    }
                }
            }
            Kernel::Gaussian => {
                for an in &self.anchors {
                    let (dx, dy) = (x - an.x, y - an.y);
                    let g = (-(dx * dx + dy * dy) * an.inv_s2).exp();
                    u += an.wu * g;
                    v += an.wv * g;
                }
            }
            k => {
                for an in &self.anchors {
                    let (dx, dy) = (x - an.x, y - an.y);
                    let g = k.eval_r2(dx * dx + dy * dy, 0.0);
                    u += an.wu * g;
                    v += an.wv * g;
                }
            }
        }
        [u, v]
    }
}

/// `b ∘ a`: first `a`, then `b`.
fn aff_then(a: &Aff, b: &Aff) -> Aff {
    let mut m = [[0.0; 3]; 2];
    for r in 0..2 {
        m[r][0] = b[r][0] * a[0][0] + b[r][1] * a[1][0];
        m[r][1] = b[r][0] * a[0][1] + b[r][1] * a[1][1];
        m[r][2] = b[r][0] * a[0][2] + b[r][1] * a[1][2] + b[r][2];
    }
    m
}

#[inline]
fn aff_apply(m: &Aff, x: f64, y: f64) -> [f64; 2] {
    [
        m[0][0] * x + m[0][1] * y + m[0][2],
        m[1][0] * x + m[1][1] * y + m[1][2],
    ]
}

/// A step of an exact evaluation chain.
#[derive(Debug, Clone)]
enum Step {
    Affine(Aff),
    Rbf(RbfEval),
    Piecewise(Box<crate::transform::PiecewiseAffine>),
}

/// The exact map: a chain of steps with consecutive affine steps folded.
#[derive(Debug, Clone)]
struct Exact {
    steps: Vec<Step>,
    /// Use the batched kernels (about ten ulp per term from the standard
    /// library's `ln`/`exp`); off for error bounds so small that this
    /// rounding could matter, and for exact mode, which is bit-exact.
    fast: bool,
}

/// Smallest error bound for which the batched kernels are used: their
/// rounding (about ten ulp of `Σ|w_i g_i|`) stays many orders below it.
const FAST_KERNEL_MIN_BOUND: f64 = 1e-6;

impl Exact {
    fn new(t: &Transform) -> Result<Self> {
        let mut steps = Vec::new();
        Self::push(t, &mut steps)?;
        Ok(Exact { steps, fast: true })
    }

    fn push(t: &Transform, steps: &mut Vec<Step>) -> Result<()> {
        match t {
            Transform::Affine(a) => {
                if a.m.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(Error::Invalid(format!(
                        "affine map has non-finite entries {:?}",
                        a.m
                    )));
                }
                if let Some(Step::Affine(prev)) = steps.last_mut() {
                    *prev = aff_then(prev, &a.m);
                } else {
                    steps.push(Step::Affine(a.m));
                }
            }
            Transform::Rbf(r) => steps.push(Step::Rbf(RbfEval::new(r)?)),
            Transform::PiecewiseAffine(m) => steps.push(Step::Piecewise(m.clone())),
            Transform::Compose(ts) => {
                for t in ts {
                    Self::push(t, steps)?;
                }
            }
        }
        Ok(())
    }

    /// The map as one affine matrix, where it is affine.
    fn as_affine(&self) -> Option<Aff> {
        match self.steps.as_slice() {
            [] => Some([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
            [Step::Affine(m)] => Some(*m),
            _ => None,
        }
    }

    #[inline]
    fn eval(&self, x: f64, y: f64) -> [f64; 2] {
        let mut p = [x, y];
        for s in &self.steps {
            p = match s {
                Step::Affine(m) => aff_apply(m, p[0], p[1]),
                Step::Rbf(r) => r.eval(p[0], p[1]),
                Step::Piecewise(m) => m.eval(p[0], p[1]),
            };
        }
        p
    }

    /// The map at `(px[j], py[j])` into `(u[j], v[j])`, with the batched
    /// kernels (at most [`BATCH`] points per call).
    fn eval_batch(&self, px: &[f64], py: &[f64], u: &mut [f64], v: &mut [f64]) {
        let n = px.len().min(py.len()).min(u.len()).min(v.len()).min(BATCH);
        let (u, v) = (&mut u[..n], &mut v[..n]);
        if !self.fast {
            for k in 0..n {
                [u[k], v[k]] = self.eval(px[k], py[k]);
            }
            return;
        }
        u.copy_from_slice(&px[..n]);
        v.copy_from_slice(&py[..n]);
        let (mut tx, mut ty) = ([0.0; BATCH], [0.0; BATCH]);
        for s in &self.steps {
            match s {
                Step::Affine(m) => {
                    for (x, y) in u.iter_mut().zip(v.iter_mut()) {
                        [*x, *y] = aff_apply(m, *x, *y);
                    }
                }
                Step::Rbf(r) => {
                    tx[..n].copy_from_slice(u);
                    ty[..n].copy_from_slice(v);
                    r.eval_batch(&tx[..n], &ty[..n], u, v);
                }
                Step::Piecewise(m) => {
                    for (x, y) in u.iter_mut().zip(v.iter_mut()) {
                        [*x, *y] = m.eval(*x, *y);
                    }
                }
            }
        }
    }

    /// The largest cell side, in px, that the error test can be trusted
    /// with: half the smallest Gaussian σ of the map's radial steps. The
    /// midpoint test assumes the error has the shape of the leading term,
    /// which holds for cells well below the kernel's length scale; with
    /// cells near σ (London, σ = 0.05 on 1024²: 64 px cells, σ = 51 px) the
    /// true maximum sat at a cell's far edge, 2.5× the estimate (measured
    /// on the Catmull-Rom grids).
    /// Unbounded for maps without Gaussian terms.
    fn max_cell(&self) -> f64 {
        self.steps
            .iter()
            .filter_map(|s| match s {
                Step::Rbf(r) if r.kernel == Kernel::Gaussian => {
                    r.anchors.iter().map(|a| a.inv_s2).reduce(f64::max)
                }
                _ => None,
            })
            .reduce(f64::max)
            .map_or(f64::INFINITY, |is2| 0.5 / is2.sqrt())
    }

    /// The map's only step when it is one radial map (the maps the pipeline
    /// fits), for local correction and the analytic Jacobian.
    fn single_rbf(&self) -> Option<&RbfEval> {
        match self.steps.as_slice() {
            [Step::Rbf(r)] => Some(r),
            _ => None,
        }
    }
}

/// Points per batched evaluation call.
const BATCH: usize = 64;

/// Lagrange weights of the four nodes at −1, 0, 1, 2 (in cells) for a point
/// at fraction `t` of the cell between nodes 0 and 1.
#[inline]
fn lagrange(t: f64) -> [f64; 4] {
    let (p, q, r) = (t + 1.0, t - 1.0, t - 2.0);
    [
        -t * q * r / 6.0,
        p * q * r / 2.0,
        -p * t * r / 2.0,
        p * t * q / 6.0,
    ]
}

/// One tile of the adaptive grid with a uniform grid of cells.
#[derive(Debug, Clone)]
struct Leaf {
    x0: usize,
    y0: usize,
    /// Cell side in px.
    h: usize,
    /// `NODES × NODES` node values, row-major; node `(i, j)` sits at
    /// `(x0 + (i − 1)·h, y0 + (j − 1)·h)`. Empty for an exact tile.
    nodes: Vec<[f64; 2]>,
    /// Local correction: the anchors near the tile, whose radial terms are
    /// left out of the nodes and added exactly at every pixel, so that the
    /// grid interpolates only the smooth remainder (empty: none).
    near: Vec<u32>,
}

/// The adaptive quadtree of one root tile while it is built; [`Root`] is
/// its flattened form for the rows.
#[derive(Debug, Clone)]
enum Tile {
    /// Lies outside the canvas.
    Outside,
    /// Interpolated from its own grid.
    Grid(Leaf),
    /// Evaluated exactly at every pixel.
    Exact,
    /// Four quadrants of half the side: top-left, top-right, bottom-left, bottom-right.
    Split(Box<[Tile; 4]>),
}

/// Rows per band of a [`Root`]: the side of the smallest tiles (exact
/// ones, quadrants of a tile of [`MIN_CELL`] px cells), so that the tiles a
/// row crosses are the same in every row of a band.
const BAND: usize = MIN_CELL * CELLS / 2;

/// One root tile's quadtree, flattened for evaluation by rows: its leaves,
/// and per band of [`BAND`] rows the tiles that cross it, left to right.
/// Walking the tree down to the leaves at every row was an eighth of a
/// thin-plate field's rows.
#[derive(Debug, Clone)]
struct Root {
    leaves: Vec<Leaf>,
    bands: Vec<Vec<Span>>,
}

/// A tile's columns `x0..x1` (clipped to the canvas) in a band: leaf
/// `leaf` of its [`Root`], or evaluated exactly where there is no such leaf.
#[derive(Debug, Clone, Copy)]
struct Span {
    x0: u32,
    x1: u32,
    leaf: u32,
}

impl Root {
    /// Flattens the tree `t` of the root tile at `(x0, y0)` on a `w × h`
    /// canvas.
    fn new(t: Tile, x0: usize, y0: usize, w: usize, h: usize) -> Root {
        let mut root = Root {
            leaves: Vec::new(),
            bands: vec![Vec::new(); ROOT_TILE / BAND],
        };
        root.add(t, x0, y0, ROOT_TILE, y0, w, h);
        root
    }

    /// Adds tile `t` at `(x, y)`, side `side`, depth first: quadrants in
    /// [`Tile::Split`]'s order, so each band's spans come left to right.
    #[allow(clippy::too_many_arguments)]
    fn add(&mut self, t: Tile, x: usize, y: usize, side: usize, y0: usize, w: usize, h: usize) {
        let leaf = match t {
            Tile::Outside => return,
            Tile::Split(q) => {
                let s = side / 2;
                for (i, t) in (*q).into_iter().enumerate() {
                    self.add(t, x + (i % 2) * s, y + (i / 2) * s, s, y0, w, h);
                }
                return;
            }
            Tile::Exact => u32::MAX,
            Tile::Grid(l) => {
                self.leaves.push(l);
                self.leaves.len() as u32 - 1
            }
        };
        let span = Span {
            x0: x as u32,
            x1: (x + side).min(w) as u32,
            leaf,
        };
        for band in (y - y0) / BAND..((y + side).min(h) - y0).div_ceil(BAND) {
            self.bands[band].push(span);
        }
    }
}

/// Counts describing how a [`MapField`] was built.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FieldStats {
    /// Exact evaluations of the map made while building (nodes and test points).
    pub exact_evaluations: usize,
    /// Interpolated tiles.
    pub grid_tiles: usize,
    /// Tiles evaluated exactly per pixel because no grid met the bound.
    pub exact_tiles: usize,
    /// Interpolated tiles with local correction (near anchors exact per pixel).
    pub corrected_tiles: usize,
    /// Exact radial terms evaluated per field pass by the corrected tiles
    /// (pixels × near anchors), a measure of their per-pixel cost.
    pub near_terms: usize,
    /// Tiles accepted without test points, because the error measured on
    /// the tile around them, scaled by the grid's order, or the error that
    /// their nodes' fourth differences predict, is well within the bound.
    pub untested_tiles: usize,
    /// Smallest cell side used, in px (0 when no grid is used).
    pub min_cell: usize,
    /// Largest error found at the test points or predicted for an
    /// accepted tile (from its parent's error or its nodes' fourth
    /// differences), in px: an estimate of the true maximum, which
    /// [`map_error`] measures.
    pub estimated_error: f64,
}

#[derive(Debug, Clone)]
enum Kind {
    Affine(Aff),
    Exact,
    /// A Gaussian map, exact per pixel through separability.
    Gauss(GaussRows),
    Grid {
        /// Root tiles, row-major, `roots_x` per row, each with the counts
        /// of its build, built on first use ([`MapField::root`]).
        roots: Vec<OnceLock<(Root, FieldStats)>>,
        roots_x: usize,
        plan: Plan,
        /// Lagrange weights per cell side: `weights[h][i]` for the pixel
        /// `i` px into a cell of side `h` (index `h` in a table up to [`ROOT_TILE`]/4).
        weights: Vec<Vec<[f64; 4]>>,
    },
}

/// What the root tiles of an interpolated field are built to.
#[derive(Debug, Clone, Copy)]
struct Plan {
    /// The error each tile's test points must meet ([`SAFETY`] of the bound).
    target: f64,
    /// [`UNTESTED_SHARE`] of the bound.
    untested: f64,
    /// Cells larger than this (px) are split untested ([`Exact::max_cell`]).
    max_cell: f64,
}

/// A map prepared for evaluation at every pixel centre `(x, y)`, `x` in
/// `0..width`, `y` in `0..height`, row by row: exact for affine maps, exact
/// per pixel when `max_map_error` is 0, otherwise interpolated from an
/// adaptive grid within (an estimate of) `max_map_error`. The grid's root
/// tiles are built when a row first crosses them (or by
/// [`MapField::build_all`]), so rows evaluated in parallel share the build.
#[derive(Debug, Clone)]
pub struct MapField {
    width: usize,
    height: usize,
    exact: Exact,
    kind: Kind,
    stats: FieldStats,
}

impl MapField {
    /// Prepares `map` on a `width × height` canvas. Fails with
    /// [`Error::Invalid`] on a negative or NaN `max_map_error`, a zero-sized
    /// canvas, or a radial map whose fields are inconsistent or not finite.
    pub fn new(map: &Transform, width: u32, height: u32, opts: &WarpOptions) -> Result<Self> {
        let bound = opts.max_map_error;
        if bound.is_nan() || bound < 0.0 {
            return Err(Error::Invalid(format!(
                "max_map_error is {bound}; it must be ≥ 0"
            )));
        }
        if width == 0 || height == 0 {
            return Err(Error::Invalid(format!(
                "canvas is {width}×{height}; both sides must be > 0"
            )));
        }
        let (w, h) = (width as usize, height as usize);
        let mut exact = Exact::new(map)?;
        exact.fast = bound >= FAST_KERNEL_MIN_BOUND;
        let mut stats = FieldStats::default();
        // A single Gaussian map (as the pipeline fits) goes to the row
        // evaluator when its bound allows.
        let single_gauss = exact
            .single_rbf()
            .filter(|r| exact.fast && bound > 0.0 && r.kernel == Kernel::Gaussian);
        let gauss = single_gauss.and_then(|r| {
            let a: Vec<_> = r
                .anchors
                .iter()
                .map(|a| (a.x, a.y, a.wu, a.wv, a.inv_s2))
                .collect();
            GaussRows::new(&a, r.affine, w, h, bound)
        });
        let kind = if let Some(m) = exact.as_affine() {
            Kind::Affine(m)
        } else if bound == 0.0
            || exact.steps.iter().any(|s| matches!(s, Step::Piecewise(_)))
            || single_gauss.is_some() && gauss.is_none()
        {
            // Piecewise-affine maps have kinks a smooth grid cannot follow.
            // A single Gaussian map that the row evaluator refuses has
            // weights so large and cancelling (σ = 0.05 on the 189 London
            // points: 10⁶ px) that the grid's error test is not to be
            // trusted either (it saw half the true error there).
            Kind::Exact
        } else if let Some(g) = gauss {
            stats.estimated_error = g.bound();
            Kind::Gauss(g)
        } else {
            let roots_x = w.div_ceil(ROOT_TILE);
            let roots_y = h.div_ceil(ROOT_TILE);
            Kind::Grid {
                roots: (0..roots_x * roots_y).map(|_| OnceLock::new()).collect(),
                roots_x,
                plan: Plan {
                    target: bound * SAFETY,
                    untested: bound * UNTESTED_SHARE,
                    max_cell: exact.max_cell(),
                },
                weights: weight_tables(),
            }
        };
        Ok(MapField {
            width: w,
            height: h,
            exact,
            kind,
            stats,
        })
    }

    /// Canvas width in px.
    pub fn width(&self) -> u32 {
        self.width as u32
    }

    /// Canvas height in px.
    pub fn height(&self) -> u32 {
        self.height as u32
    }

    /// How the field was built (building every root tile not yet built).
    pub fn stats(&self) -> FieldStats {
        let mut stats = self.stats;
        if let Kind::Grid { roots, .. } = &self.kind {
            self.build_all();
            for s in roots.iter().filter_map(|r| r.get()).map(|(_, s)| s) {
                stats.exact_evaluations += s.exact_evaluations;
                stats.grid_tiles += s.grid_tiles;
                stats.exact_tiles += s.exact_tiles;
                stats.corrected_tiles += s.corrected_tiles;
                stats.near_terms += s.near_terms;
                stats.untested_tiles += s.untested_tiles;
                if s.min_cell > 0 && (stats.min_cell == 0 || s.min_cell < stats.min_cell) {
                    stats.min_cell = s.min_cell;
                }
                stats.estimated_error = stats.estimated_error.max(s.estimated_error);
            }
        }
        stats
    }

    /// Builds every root tile of an interpolated field that is not built
    /// yet, in parallel. Rows build the tiles they cross on first use, so
    /// this is needed only to time or count the build apart from the rows.
    pub fn build_all(&self) {
        if let Kind::Grid { roots, .. } = &self.kind {
            (0..roots.len()).into_par_iter().for_each(|r| {
                self.root(r);
            });
        }
    }

    /// Root tile `r` (row-major) of an interpolated field, built on first
    /// use. Lazily, so that rows rendered in parallel start on the root
    /// tiles built first while others are still being built: building all
    /// of them before any row left a thread idle at the end of the build
    /// and put both threads on the kernel sums at once.
    fn root(&self, r: usize) -> &Root {
        let Kind::Grid {
            roots,
            roots_x,
            plan,
            ..
        } = &self.kind
        else {
            unreachable!("MapField::root on a field without root tiles")
        };
        &roots[r]
            .get_or_init(|| {
                let (x0, y0) = ((r % roots_x) * ROOT_TILE, (r / roots_x) * ROOT_TILE);
                // The thread's memo, reset per root tile and kept across
                // fields: a fresh one per tile (~160 KB) was page-faulted in
                // again at every build. Taken, not borrowed, so that a
                // nested use would only start an empty one.
                let mut memo = MEMO.take();
                memo.reset(x0, y0);
                let exact = &self.exact;
                let mut b = Builder {
                    exact,
                    rbf: exact.single_rbf().filter(|_| exact.fast),
                    w: self.width,
                    h: self.height,
                    target: plan.target,
                    untested: plan.untested,
                    max_cell: plan.max_cell,
                    memo: &mut memo,
                    stats: FieldStats::default(),
                };
                let t = b.build(x0, y0, ROOT_TILE, 0.0, None);
                let stats = b.stats;
                MEMO.set(memo);
                (Root::new(t, x0, y0, self.width, self.height), stats)
            })
            .0
    }

    /// True when every pixel is evaluated with the exact map (affine maps
    /// and `max_map_error = 0`). Gaussian maps evaluated by rows are exact
    /// only to within their bound (terms below it dropped), so not these.
    pub fn is_exact(&self) -> bool {
        matches!(self.kind, Kind::Affine(_) | Kind::Exact)
    }

    /// For an affine field, row `y` as `[u0, v0, du, dv]`: pixel `x` maps
    /// to `(u0 + x·du, v0 + x·dv)`, the same arithmetic as [`MapField::row`].
    pub(crate) fn affine_row(&self, y: usize) -> Option<[f64; 4]> {
        match &self.kind {
            Kind::Affine(m) => {
                let yf = y as f64;
                Some([
                    m[0][1] * yf + m[0][2],
                    m[1][1] * yf + m[1][2],
                    m[0][0],
                    m[1][0],
                ])
            }
            _ => None,
        }
    }

    /// The exact map at any point `(x, y)`, not only pixel centres.
    pub fn exact_point(&self, x: f64, y: f64) -> [f64; 2] {
        self.exact.eval(x, y)
    }

    /// Writes the mapped coordinates of the pixel centres `(x, y)`,
    /// `x = 0..width`, into `xs[x]` and `ys[x]`.
    ///
    /// # Panics
    /// If `y ≥ height`, or `xs` or `ys` is not `width` long (a caller bug).
    pub fn row(&self, y: u32, xs: &mut [f64], ys: &mut [f64]) {
        let y = y as usize;
        assert!(
            y < self.height && xs.len() == self.width && ys.len() == self.width,
            "MapField::row: row {y} of a {}×{} field with buffers {} and {} long",
            self.width,
            self.height,
            xs.len(),
            ys.len()
        );
        match &self.kind {
            Kind::Affine(m) => {
                // start + i·d, not a running sum, so nothing drifts along the row.
                let yf = y as f64;
                let (u0, v0) = (m[0][1] * yf + m[0][2], m[1][1] * yf + m[1][2]);
                let (du, dv) = (m[0][0], m[1][0]);
                for (i, (ox, oy)) in xs.iter_mut().zip(ys.iter_mut()).enumerate() {
                    let fi = i as f64;
                    *ox = u0 + du * fi;
                    *oy = v0 + dv * fi;
                }
            }
            Kind::Exact => self.exact_run(0, y, xs, ys),
            Kind::Gauss(g) => g.row(y, xs, ys),
            Kind::Grid {
                roots_x, weights, ..
            } => {
                let ry = y / ROOT_TILE;
                let band = (y % ROOT_TILE) / BAND;
                for r in ry * roots_x..(ry + 1) * roots_x {
                    let root = self.root(r);
                    for s in &root.bands[band] {
                        let (a, b) = (s.x0 as usize, s.x1 as usize);
                        let (xs, ys) = (&mut xs[a..b], &mut ys[a..b]);
                        match root.leaves.get(s.leaf as usize) {
                            Some(leaf) => {
                                leaf_row(leaf, y, xs, ys, &weights[leaf.h]);
                                if !leaf.near.is_empty() {
                                    self.add_near(&leaf.near, a, y, xs, ys);
                                }
                            }
                            None => self.exact_run(a, y, xs, ys),
                        }
                    }
                }
            }
        }
    }

    /// Exact values for the pixels `x0..x0 + xs.len()` of row `y`.
    fn exact_run(&self, x0: usize, y: usize, xs: &mut [f64], ys: &mut [f64]) {
        let py = [y as f64; BATCH];
        let mut px = [0.0; BATCH];
        for (c, (cx, cy)) in xs.chunks_mut(BATCH).zip(ys.chunks_mut(BATCH)).enumerate() {
            let n = cx.len();
            for (k, p) in px[..n].iter_mut().enumerate() {
                *p = (x0 + c * BATCH + k) as f64;
            }
            self.exact.eval_batch(&px[..n], &py[..n], cx, cy);
        }
    }

    /// Adds the near anchors' exact terms of a corrected leaf to the
    /// interpolated pixels `x0..x0 + xs.len()` of row `y`.
    fn add_near(&self, near: &[u32], x0: usize, y: usize, xs: &mut [f64], ys: &mut [f64]) {
        if let Some(r) = self.exact.single_rbf() {
            accumulate_row(r.batch, &r.soa, near, x0 as f64, y as f64, xs, ys);
        }
    }
}

/// Row `y` of an interpolated tile: the Lagrange cubic in y gives one value per
/// node column, then each cell's cubic in x, in power form, per pixel.
#[inline]
fn leaf_row(leaf: &Leaf, y: usize, xs: &mut [f64], ys: &mut [f64], wt: &[[f64; 4]]) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx512() {
        // SAFETY: the CPU has AVX-512F (checked just above).
        unsafe { leaf_row_avx512(leaf, y, xs, ys, wt) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        unsafe { leaf_row_avx2(leaf, y, xs, ys, wt) };
        return;
    }
    leaf_row_body::<false>(leaf, y, xs, ys, wt);
}

/// [`leaf_row_body`] in AVX-512F intrinsics, the same operations in the
/// same order (the same bits): the y pass as two vectors of node columns,
/// the four cells' power-form coefficients from lane shifts of them, and
/// the x pass eight pixels per vector, masked at a cell's or the row's
/// end; 4 px cells take two cells per vector. The compiled
/// [`leaf_row_body`] spent most of a short leaf row on loop control and on
/// moving coefficients between vectors and scalars.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn leaf_row_avx512(leaf: &Leaf, y: usize, xs: &mut [f64], ys: &mut [f64], wt: &[[f64; 4]]) {
    use std::arch::x86_64::*;
    const W: usize = 2 * NODES;
    let h = leaf.h;
    let ry = y - leaf.y0;
    let wy = wt[ry % h];
    let rows = &leaf.nodes[(ry / h) * NODES..(ry / h + 4) * NODES].as_flattened()[..4 * W];
    let p = rows.as_ptr();
    // SAFETY: `rows` holds 4·W f64; each row's first load reads its first
    // eight, the masked one the other six.
    let (lo, hi) = unsafe {
        let tail: __mmask8 = (1 << (W - 8)) - 1;
        let load = |r: usize| {
            (
                _mm512_loadu_pd(p.add(r * W)),
                _mm512_maskz_loadu_pd(tail, p.add(r * W + 8)),
            )
        };
        let w = |k: usize| _mm512_set1_pd(wy[k]);
        let (l0, h0) = load(0);
        let (mut lo, mut hi) = (_mm512_mul_pd(w(0), l0), _mm512_mul_pd(w(0), h0));
        for r in 1..4 {
            let (l, hr) = load(r);
            lo = _mm512_fmadd_pd(w(r), l, lo);
            hi = _mm512_fmadd_pd(w(r), hr, hi);
        }
        (lo, hi)
    };
    // Lane l of cell l / 2 reads node columns l, l + 2, l + 4, l + 6.
    let a = lo;
    let b = _mm512_castsi512_pd(_mm512_alignr_epi64::<2>(
        _mm512_castpd_si512(hi),
        _mm512_castpd_si512(lo),
    ));
    let c = _mm512_castsi512_pd(_mm512_alignr_epi64::<4>(
        _mm512_castpd_si512(hi),
        _mm512_castpd_si512(lo),
    ));
    let d = _mm512_castsi512_pd(_mm512_alignr_epi64::<6>(
        _mm512_castpd_si512(hi),
        _mm512_castpd_si512(lo),
    ));
    let k = |v: f64| _mm512_set1_pd(v);
    // `cubic`, operation for operation.
    let c0 = b;
    let c1 = _mm512_sub_pd(
        _mm512_sub_pd(c, _mm512_mul_pd(k(0.5), b)),
        _mm512_mul_pd(_mm512_add_pd(a, _mm512_mul_pd(k(0.5), d)), k(1.0 / 3.0)),
    );
    let c2 = _mm512_sub_pd(_mm512_mul_pd(k(0.5), _mm512_add_pd(a, c)), b);
    let c3 = _mm512_add_pd(
        _mm512_mul_pd(_mm512_sub_pd(d, a), k(1.0 / 6.0)),
        _mm512_mul_pd(k(0.5), _mm512_sub_pd(b, c)),
    );
    let inv = 1.0 / h as f64;
    let n = xs.len().min(ys.len()).min(CELLS * h);
    let iota = _mm512_set_pd(7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0, 0.0);
    let (px, py) = (xs.as_mut_ptr(), ys.as_mut_ptr());
    // Eight pixels from `x` (masked to `m`), lanes reading the coefficient
    // lanes `iu` (u) and `iu + 1` (v), at `t`.
    let put = |x: usize, m: __mmask8, iu: __m512i, t: __m512d| {
        let iv = _mm512_add_epi64(iu, _mm512_set1_epi64(1));
        let e = |idx: __m512i| {
            let q = |cj: __m512d| _mm512_permutexvar_pd(idx, cj);
            _mm512_fmadd_pd(
                t,
                _mm512_fmadd_pd(t, _mm512_fmadd_pd(t, q(c3), q(c2)), q(c1)),
                q(c0),
            )
        };
        // SAFETY: the mask keeps the lanes below n.
        unsafe {
            _mm512_mask_storeu_pd(px.add(x), m, e(iu));
            _mm512_mask_storeu_pd(py.add(x), m, e(iv));
        }
    };
    let mask = |x: usize, end: usize| -> __mmask8 {
        if end >= x + 8 {
            0xff
        } else {
            ((1u32 << (end - x)) - 1) as __mmask8
        }
    };
    if h == 4 {
        // Two cells per vector: lanes 0..4 cell 2j, lanes 4..8 cell 2j + 1.
        let t = _mm512_mul_pd(
            _mm512_set_pd(3.0, 2.0, 1.0, 0.0, 3.0, 2.0, 1.0, 0.0),
            k(inv),
        );
        for j in 0..2 {
            let x = 8 * j;
            if x >= n {
                break;
            }
            let (c0i, c1i) = (4 * j as i64, 4 * j as i64 + 2);
            let iu = _mm512_set_epi64(c1i, c1i, c1i, c1i, c0i, c0i, c0i, c0i);
            put(x, mask(x, n), iu, t);
        }
    } else {
        for cell in 0..CELLS {
            let start = cell * h;
            if start >= n {
                break;
            }
            let end = (start + h).min(n);
            let iu = _mm512_set1_epi64(2 * cell as i64);
            for i in (0..end - start).step_by(8) {
                let t = _mm512_mul_pd(_mm512_add_pd(k(i as f64), iota), k(inv));
                put(start + i, mask(start + i, end), iu, t);
            }
        }
    }
}

/// [`leaf_row_body`] in AVX2 and FMA intrinsics, the same operations in
/// the same order (the same bits), as [`leaf_row_avx512`] lays them out
/// in four lanes: the y pass as four vectors of node columns, the cells'
/// coefficients two cells per vector from 128-bit shifts of them, then
/// broadcast per cell, and the x pass four pixels per vector. With the
/// compiled [`leaf_row_body`] a London tps68 field's rows (near terms
/// included) took 2.2 ms on Zen 3, one thread, three times the AVX-512
/// paths' on Zen 5.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn leaf_row_avx2(leaf: &Leaf, y: usize, xs: &mut [f64], ys: &mut [f64], wt: &[[f64; 4]]) {
    use std::arch::x86_64::*;
    const W: usize = 2 * NODES;
    let h = leaf.h;
    let ry = y - leaf.y0;
    // Cell sides are powers of two (halved from the root tile's), so shifts
    // and masks instead of a division.
    debug_assert!(h.is_power_of_two());
    let (cy, wy) = (ry >> h.trailing_zeros(), wt[ry & (h - 1)]);
    let rows = &leaf.nodes[cy * NODES..(cy + 4) * NODES].as_flattened()[..4 * W];
    let p = rows.as_ptr();
    // Node columns 0..4, 4..8, 8..12 and 12..14 (two lanes) of the y pass.
    // SAFETY: `rows` holds 4·W = 4·14 f64: each row's loads read its
    // columns 0..14.
    let [v0, v1, v2, v3] = unsafe {
        let load = |r: usize| {
            let q = p.add(r * W);
            [
                _mm256_loadu_pd(q),
                _mm256_loadu_pd(q.add(4)),
                _mm256_loadu_pd(q.add(8)),
                _mm256_zextpd128_pd256(_mm_loadu_pd(q.add(12))),
            ]
        };
        let w = |k: usize| _mm256_set1_pd(wy[k]);
        let first = load(0);
        let mut acc = first.map(|v| _mm256_mul_pd(w(0), v));
        for r in 1..4 {
            let row = load(r);
            for (a, v) in acc.iter_mut().zip(row) {
                *a = _mm256_fmadd_pd(w(r), v, *a);
            }
        }
        acc
    };
    // Columns 2..6, 6..10 and 10..14: lane l of a pair of cells (l / 2
    // and the next) reads columns l, l + 2, l + 4, l + 6.
    let p01 = _mm256_permute2f128_pd::<0x21>(v0, v1);
    let p12 = _mm256_permute2f128_pd::<0x21>(v1, v2);
    let p23 = _mm256_permute2f128_pd::<0x21>(v2, v3);
    let k = |v: f64| _mm256_set1_pd(v);
    // `cubic`, operation for operation, for cells 0 and 1, then 2 and 3.
    let coef = |a: __m256d, b: __m256d, c: __m256d, d: __m256d| {
        let c1 = _mm256_sub_pd(
            _mm256_sub_pd(c, _mm256_mul_pd(k(0.5), b)),
            _mm256_mul_pd(_mm256_add_pd(a, _mm256_mul_pd(k(0.5), d)), k(1.0 / 3.0)),
        );
        let c2 = _mm256_sub_pd(_mm256_mul_pd(k(0.5), _mm256_add_pd(a, c)), b);
        let c3 = _mm256_add_pd(
            _mm256_mul_pd(_mm256_sub_pd(d, a), k(1.0 / 6.0)),
            _mm256_mul_pd(k(0.5), _mm256_sub_pd(b, c)),
        );
        [b, c1, c2, c3]
    };
    // cf[j][2·cell + (0 u, 1 v)]: power j's coefficient.
    let mut cf = [[0.0f64; 2 * CELLS]; 4];
    for (half, q) in [coef(v0, p01, v1, p12), coef(v1, p12, v2, p23)]
        .into_iter()
        .enumerate()
    {
        for (j, v) in q.into_iter().enumerate() {
            // SAFETY: 4 f64 at 4·half of an 8-entry row.
            unsafe { _mm256_storeu_pd(cf[j].as_mut_ptr().add(4 * half), v) };
        }
    }
    let inv = k(1.0 / h as f64);
    let n = xs.len().min(ys.len()).min(CELLS * h);
    let iota = _mm256_set_pd(3.0, 2.0, 1.0, 0.0);
    let lanes = _mm256_set_epi64x(3, 2, 1, 0);
    let (px, py) = (xs.as_mut_ptr(), ys.as_mut_ptr());
    for cell in 0..CELLS {
        let start = cell * h;
        if start >= n {
            break;
        }
        let end = (start + h).min(n);
        let b = |j: usize, l: usize| k(cf[j][2 * cell + l]);
        let (u, v) = (
            [b(0, 0), b(1, 0), b(2, 0), b(3, 0)],
            [b(0, 1), b(1, 1), b(2, 1), b(3, 1)],
        );
        let e = |c: &[__m256d; 4], t: __m256d| {
            _mm256_fmadd_pd(
                t,
                _mm256_fmadd_pd(t, _mm256_fmadd_pd(t, c[3], c[2]), c[1]),
                c[0],
            )
        };
        // `i` as a float alongside (exact), not converted each step: an
        // unsigned conversion takes five instructions without AVX-512.
        let mut fi = 0.0;
        for i in (0..end - start).step_by(4) {
            let t = _mm256_mul_pd(_mm256_add_pd(k(fi), iota), inv);
            fi += 4.0;
            let (eu, ev) = (e(&u, t), e(&v, t));
            let x = start + i;
            // SAFETY: x < end ≤ n ≤ the buffers' lengths; a partial vector
            // stores only its lanes below end.
            unsafe {
                if x + 4 <= end {
                    _mm256_storeu_pd(px.add(x), eu);
                    _mm256_storeu_pd(py.add(x), ev);
                } else {
                    let m = _mm256_cmpgt_epi64(_mm256_set1_epi64x((end - x) as i64), lanes);
                    _mm256_maskstore_pd(px.add(x), m, eu);
                    _mm256_maskstore_pd(py.add(x), m, ev);
                }
            }
        }
    }
}

/// The arithmetic of [`leaf_row`], written for the vectoriser: the x pass
/// evaluates each cell's cubic `p(t) = c0 + t·(c1 + t·(c2 + t·c3))` at
/// `t = i/h` (three multiply-adds per pixel and coordinate, no weight
/// table), the same polynomial as the Lagrange weights within rounding.
/// With `FMA` (callers compiled for it) each step is one fused
/// multiply-add: the compiler does not contract `a·b + c` by itself, and
/// separate multiplies and adds made this loop twice as long.
#[inline(always)]
fn leaf_row_body<const FMA: bool>(
    leaf: &Leaf,
    y: usize,
    xs: &mut [f64],
    ys: &mut [f64],
    wt: &[[f64; 4]],
) {
    let madd = madd::<FMA>;
    let h = leaf.h;
    let ry = y - leaf.y0;
    let wy = wt[ry % h];
    // The y pass over the node rows as flat [u, v] pairs: every node
    // column at once, which vectorises (the four cells' coefficients below
    // too; per row and leaf these were half the work of a 16 px cell).
    let rows = leaf.nodes[(ry / h) * NODES..(ry / h + 4) * NODES].as_flattened();
    const W: usize = 2 * NODES;
    let mut col = [0.0f64; W];
    for (k, c) in col.iter_mut().enumerate() {
        *c = madd(
            wy[3],
            rows[3 * W + k],
            madd(
                wy[2],
                rows[2 * W + k],
                madd(wy[1], rows[W + k], wy[0] * rows[k]),
            ),
        );
    }
    // Power-form coefficients of each cell's cubic in x, [u, v] pairs per
    // cell: lane `l` of cell `l / 2` reads columns `l`, `l + 2`, `l + 4`,
    // `l + 6` (its four nodes).
    const L: usize = 2 * CELLS;
    let (mut c0, mut c1, mut c2, mut c3) = ([0.0; L], [0.0; L], [0.0; L], [0.0; L]);
    for l in 0..L {
        [c0[l], c1[l], c2[l], c3[l]] = cubic(col[l], col[l + 2], col[l + 4], col[l + 6]);
    }
    let inv = 1.0 / h as f64;
    for (k, (cx, cy)) in xs.chunks_mut(h).zip(ys.chunks_mut(h)).enumerate() {
        let (u, v) = (2 * k, 2 * k + 1);
        for (i, (ox, oy)) in cx.iter_mut().zip(cy.iter_mut()).enumerate() {
            let t = i as f64 * inv;
            *ox = madd(t, madd(t, madd(t, c3[u], c2[u]), c1[u]), c0[u]);
            *oy = madd(t, madd(t, madd(t, c3[v], c2[v]), c1[v]), c0[v]);
        }
    }
}

/// `a·b + c`, fused where `FMA` (in code compiled for it; the compiler
/// does not contract the two operations by itself).
#[inline(always)]
fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// Power-form coefficients of the cubic through `a`, `b`, `c`, `d` at
/// t = −1, 0, 1, 2, on the cell between `b` and `c`: the weights of [`lagrange`]
/// collected by powers of `t`.
#[inline(always)]
fn cubic(a: f64, b: f64, c: f64, d: f64) -> [f64; 4] {
    [
        b,
        (c - 0.5 * b) - (a + 0.5 * d) * (1.0 / 3.0),
        0.5 * (a + c) - b,
        (d - a) * (1.0 / 6.0) + 0.5 * (b - c),
    ]
}

/// The interpolated value of a tile at one pixel (the interpolant of
/// [`leaf_row`], within rounding, for the test points).
fn leaf_point(leaf: &Leaf, x: usize, y: usize) -> [f64; 2] {
    let h = leaf.h as f64;
    let (rx, ry) = (x - leaf.x0, y - leaf.y0);
    let wx = lagrange((rx % leaf.h) as f64 / h);
    let wy = lagrange((ry % leaf.h) as f64 / h);
    let (ci, cj) = (rx / leaf.h, ry / leaf.h);
    let mut out = [0.0; 2];
    for (j, wyj) in wy.iter().enumerate() {
        let mut r = [0.0; 2];
        for (i, wxi) in wx.iter().enumerate() {
            let n = leaf.nodes[(cj + j) * NODES + ci + i];
            r[0] += wxi * n[0];
            r[1] += wxi * n[1];
        }
        out[0] += wyj * r[0];
        out[1] += wyj * r[1];
    }
    out
}

/// The error that a [`Leaf`]'s `NODES × NODES` values predict for its grid,
/// from the nodes alone: the largest `(3/128)·|Δ⁴|` over the fourth
/// differences along the node lines through the tile in x, plus the same
/// in y (the sum of the two passes, as the test points measure it). On a
/// quartic `f`, the cubic's error in a cell is
/// `f⁗h⁴·(t + 1)t(t − 1)(t − 2)/24`, whose peak (at `t = ½`) is
/// `f⁗h⁴·3/128`, and `Δ⁴ = f⁗h⁴`. Where no anchor lies
/// within the reach that makes a tile singular (two cells, see
/// [`Builder::build`]) this tracks the test points' estimate closely (see
/// [`PREDICT_ACCEPT`]).
fn fourth_difference_error(nodes: &[[f64; 2]]) -> f64 {
    const PEAK: f64 = 3.0 / 128.0;
    let d4 = |a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2], e: [f64; 2]| {
        let u = (e[0] + a[0]) - 4.0 * (d[0] + b[0]) + 6.0 * c[0];
        let v = (e[1] + a[1]) - 4.0 * (d[1] + b[1]) + 6.0 * c[1];
        u * u + v * v
    };
    let n = |i: usize, j: usize| nodes[j * NODES + i];
    let (mut ex, mut ey) = (0.0f64, 0.0f64);
    // Node lines 1..=CELLS run through the tile; every five consecutive
    // nodes of a line give one fourth difference.
    for j in 1..=CELLS {
        for i in 0..NODES - 4 {
            let (x, y) = (
                d4(n(i, j), n(i + 1, j), n(i + 2, j), n(i + 3, j), n(i + 4, j)),
                d4(n(j, i), n(j, i + 1), n(j, i + 2), n(j, i + 3), n(j, i + 4)),
            );
            // NaN (a map that overflows) predicts no bound at all.
            if x.is_nan() || y.is_nan() {
                return f64::INFINITY;
            }
            ex = ex.max(x);
            ey = ey.max(y);
        }
    }
    PEAK * (ex.sqrt() + ey.sqrt())
}

/// Lagrange weight tables for every cell side up to a root tile's cells.
fn weight_tables() -> Vec<Vec<[f64; 4]>> {
    (0..=ROOT_TILE / CELLS)
        .map(|h| (0..h).map(|i| lagrange(i as f64 / h as f64)).collect())
        .collect()
}

/// Builds the quadtree of one root tile, remembering every exact evaluation
/// so that a refined tile reuses its parent's nodes and test points.
struct Builder<'a> {
    exact: &'a Exact,
    /// The map's radial step when it is a single radial map: tiles may then
    /// be locally corrected.
    rbf: Option<&'a RbfEval>,
    w: usize,
    h: usize,
    target: f64,
    /// [`UNTESTED_SHARE`] of the bound.
    untested: f64,
    /// Cells larger than this (px) are split without testing (see [`Exact::max_cell`]).
    max_cell: f64,
    memo: &'a mut Memo,
    stats: FieldStats,
}

/// How much a grid's error shrinks when its cells are halved: cubic
/// Lagrange interpolation is fourth order (`h⁴`) where the map is smooth.
const ORDER_GAIN: f64 = 16.0;

/// Reach of the local correction, in tile sides (see [`near_anchors`]).
const NEAR_DISTANCE: f64 = 2.0;

/// Widenings of the local correction of the smallest tiles, by √2 each,
/// from [`NEAR_DISTANCE`] up to 8 tile sides.
const MAX_WIDENINGS: i32 = 4;

/// Largest cost of a corrected tile, in exact radial terms per field pass
/// per anchor of the map: about what one more level of refinement costs,
/// four tiles of [`TILE_COST`] full evaluations each.
const NEAR_BUDGET: usize = 4 * TILE_COST;

/// The exact evaluations a tile adds, measured: most of its nodes are
/// shared with its parent and neighbours through the memo, and most tiles
/// decide on the first half of their test points. On the London maps a
/// built tile added 36 (68 anchors) and 33 (182 anchors), against the
/// 113 of its nodes and test points counted whole.
const TILE_COST: usize = 36;

impl Builder<'_> {
    /// Exact values at the integer points `pts`, from the memo or evaluated
    /// in batches.
    fn eval_points(&mut self, pts: &[(i64, i64)]) -> Vec<[f64; 2]> {
        let mut out = vec![[f64::NAN; 2]; pts.len()];
        // (index in `pts`, memo slot) of the points to evaluate.
        let mut missing: Vec<(usize, Option<usize>)> = Vec::with_capacity(pts.len());
        for (k, &p) in pts.iter().enumerate() {
            match self.memo.slot(p) {
                Some(s) if self.memo.known[s] => out[k] = self.memo.vals[s],
                s => missing.push((k, s)),
            }
        }
        self.stats.exact_evaluations += missing.len();
        let (mut px, mut py) = ([0.0; BATCH], [0.0; BATCH]);
        let (mut u, mut v) = ([0.0; BATCH], [0.0; BATCH]);
        for chunk in missing.chunks(BATCH) {
            let n = chunk.len();
            for (j, &(k, _)) in chunk.iter().enumerate() {
                px[j] = pts[k].0 as f64;
                py[j] = pts[k].1 as f64;
            }
            self.exact
                .eval_batch(&px[..n], &py[..n], &mut u[..n], &mut v[..n]);
            for (j, &(k, s)) in chunk.iter().enumerate() {
                out[k] = [u[j], v[j]];
                if let Some(s) = s {
                    self.memo.vals[s] = out[k];
                    self.memo.known[s] = true;
                }
            }
        }
        out
    }

    /// The error estimate of `leaf` (side `side`) from the exact values
    /// `want` at the test points `pts`: the largest distance between them
    /// and `leaf`'s interpolation plus its near terms over `pts[..split]`
    /// (the x pass), plus the same over `pts[split..]` (the y pass); ∞ for
    /// NaN. Also the same estimate over the test points in each quadrant
    /// (the tiles a split would make, in [`Builder::split`]'s order).
    fn leaf_error(
        &self,
        leaf: &Leaf,
        side: usize,
        pts: &[(i64, i64)],
        want: &[[f64; 2]],
        split: usize,
    ) -> (f64, [f64; 4]) {
        let near = near_terms(self.rbf, &leaf.near, pts);
        let (mx, my) = ((leaf.x0 + side / 2) as i64, (leaf.y0 + side / 2) as i64);
        // Squared maxima per quadrant and pass.
        let mut err = [[0.0f64; 2]; 4];
        for (k, (&(x, y), e)) in pts.iter().zip(want).enumerate() {
            let f = leaf_point(leaf, x as usize, y as usize);
            let (du, dv) = (e[0] - f[0] - near[k][0], e[1] - f[1] - near[k][1]);
            let d2 = du * du + dv * dv;
            let q = usize::from(x >= mx) + 2 * usize::from(y >= my);
            let pass = &mut err[q][usize::from(k >= split)];
            // NaN (a map that overflows) counts as too large.
            *pass = if d2.is_nan() {
                f64::INFINITY
            } else {
                pass.max(d2)
            };
        }
        let total = (0..2)
            .map(|p| err.iter().map(|q| q[p]).fold(0.0, f64::max).sqrt())
            .sum();
        (total, err.map(|q| q[0].sqrt() + q[1].sqrt()))
    }

    /// The tile at `(x0, y0)` of side `side`. `predicted` is the error its
    /// plain grid is expected to have: the error its parent's grid had at
    /// this quadrant's test points, divided by [`ORDER_GAIN`] (0 when
    /// unknown). A tile with no anchor within reach ([`near_anchors`]),
    /// where the map is smooth and the error follows the grid's order, is
    /// accepted on that prediction, without test points, when it is below
    /// [`UNTESTED_SHARE`] of the bound. Elsewhere the order does not hold
    /// (near a thin-plate or small-`c` multiquadric anchor the error
    /// shrinks more slowly): `tests/fastpath.rs` found 0.0146 px against
    /// the 0.01 px bound on a synthetic multiquadric map when such tiles
    /// were accepted too, at the same share.
    ///
    /// `among` holds the parent's near anchors ([`NEAR_DISTANCE`] of its
    /// side), `None` for all: every anchor near a quadrant is among them,
    /// so a child scans a handful of anchors, not all of them.
    fn build(
        &mut self,
        x0: usize,
        y0: usize,
        side: usize,
        predicted: f64,
        among: Option<&[u32]>,
    ) -> Tile {
        if x0 >= self.w || y0 >= self.h {
            return Tile::Outside;
        }
        let h = side / CELLS;
        if h < MIN_CELL {
            self.stats.exact_tiles += 1;
            return Tile::Exact;
        }
        if h as f64 > self.max_cell {
            return self.split(x0, y0, side, [0.0; 4], among);
        }
        // The anchors a local correction would take out of the grid, if
        // its per-pixel cost is within budget. Two cells (half a side) lie
        // within their reach, so the singular anchors are among them.
        let near_all = self
            .rbf
            .map(|r| near_anchors(r, x0, y0, side, NEAR_DISTANCE, among));
        // An anchor within two cells of the tile puts a kernel's sharpest
        // part among the nodes of its stencil, which reaches a cell beyond
        // the tile: a singularity (thin-plate r² log r, power r^α) or a
        // bend a few px wide (multiquadric, shifted log with a small c).
        // Within a cell, the error peaks within a pixel or two of the
        // anchor, off the test points (on London maps: 2× their largest
        // error, on a node line); in the next cell, it peaks between the
        // node rows, where only the sum of the two passes is tested (a
        // synthetic cluster: 3.4× the estimate,
        // `tiles_beside_a_dense_cluster_keep_the_bound`; multiquadric and
        // shifted-log clusters with c = 1 px: 0.025 and 0.020 px against the
        // 0.01 px bound while only thin-plate and power anchors counted).
        // A kernel that bends over c px reaches c further: with c = 10 px,
        // anchors 2–3 cells of 16 px from a tile made 0.0109 px in its
        // interior, off the test points, until the reach took 2c more.
        // Such tiles are accepted only with local correction, which takes
        // the near terms out of the grid.
        let singular = self.rbf.zip(near_all.as_deref()).is_some_and(|(r, near)| {
            let reach = (2 * h) as f64 + 2.0 * bend(r.kernel);
            near.iter().any(|&i| {
                let a = &r.anchors[i as usize];
                tile_distance2(a.x, a.y, x0, y0, side) <= reach * reach
            })
        });
        // No anchor within reach: the map is smooth on the tile's scale,
        // where the grid's error follows its order (see `predicted`).
        let smooth = near_all.as_ref().is_some_and(Vec::is_empty);
        let near = self.rbf.zip(near_all.as_ref()).and_then(|(r, near)| {
            let cost = side * side * near.len();
            (!near.is_empty() && cost <= NEAR_BUDGET * r.anchors.len()).then(|| near.clone())
        });
        // A singular tile that cannot be corrected is split whatever its
        // test points say: skip evaluating them (the tree is the same).
        if singular && near.is_none() {
            return self.split(x0, y0, side, [0.0; 4], near_all.as_deref());
        }
        let ncx = (self.w - x0).min(side).div_ceil(h);
        let ncy = (self.h - y0).min(side).div_ceil(h);
        let mut node_pts = Vec::with_capacity(NODES * NODES);
        for j in 0..NODES {
            for i in 0..NODES {
                node_pts.push((
                    x0 as i64 + (i as i64 - 1) * h as i64,
                    y0 as i64 + (j as i64 - 1) * h as i64,
                ));
            }
        }
        let nodes = self.eval_points(&node_pts);
        if smooth && predicted > 0.0 && predicted <= self.untested {
            self.stats.untested_tiles += 1;
            let leaf = Leaf {
                x0,
                y0,
                h,
                nodes,
                near: Vec::new(),
            };
            return self.accept(leaf, predicted, side);
        }
        let leaf = Leaf {
            x0,
            y0,
            h,
            nodes,
            near: Vec::new(),
        };
        // The grid's error predicted from its nodes alone, where the map is
        // smooth on the cell's scale: a single radial map (whose anchors are
        // known) with none within the reach that makes a tile singular
        // (two cells, and a bending kernel's 2c more). A prediction well within the
        // target accepts the tile without test points; one far above it
        // sends a tile that may be corrected to the correction's prediction
        // first (its nodes are needed for its tests anyway).
        let plain = (self.rbf.is_some() && !singular).then(|| fourth_difference_error(&leaf.nodes));
        if let Some(e) = plain.filter(|&e| e <= PREDICT_ACCEPT * self.target) {
            self.stats.untested_tiles += 1;
            return self.accept(leaf, e, side);
        }
        let mut first = None;
        if let Some(near) = near
            .as_ref()
            .filter(|_| singular || plain.is_some_and(|e| e > PREDICT_REJECT * self.target))
        {
            let corrected = corrected_leaf(self.rbf, &leaf, near.clone(), &node_pts);
            let e = fourth_difference_error(&corrected.nodes);
            if e <= PREDICT_ACCEPT * self.target {
                self.stats.untested_tiles += 1;
                return self.accept(corrected, e, side);
            }
            first = Some(corrected);
        }
        // Test points: the midpoint of every cell on the node lines,
        // clipped to this tile's pixels inside the canvas (the only ones it
        // serves). The cubic's error on a quartic,
        // (t + 1)t(t − 1)(t − 2), vanishes at the nodes and peaks at the
        // midpoint; where higher terms move the peak, the stricter
        // [`SAFETY`] covers it. The midpoints of cells of 8 px and more are
        // nodes of the tile's quadrants, so a tile that is split has
        // already paid for most of its children's nodes. On a node row the
        // interpolation in y is exact, so the points there measure the
        // error of the x pass alone, and those on node columns the y pass
        // alone; inside a cell the two add up (or cancel). The estimate is
        // the sum of the two passes' maxima. A midpoint beyond the tile's
        // last pixel is pulled back onto it, so that a sliver of a tile at
        // the canvas edge is tested too.
        let (xend, yend) = ((x0 + side).min(self.w), (y0 + side).min(self.h));
        let qy = midpoints(y0, h, ncy, yend);
        let qx = midpoints(x0, h, ncx, xend);
        let ny: Vec<usize> = (0..ncy).map(|j| y0 + j * h).collect();
        let nx: Vec<usize> = (0..ncx).map(|i| x0 + i * h).collect();
        // The test points in two halves, a checkerboard of cells on each
        // pass, so that each half spreads over the whole tile.
        let halves = |ys: &[usize], xs: &[usize]| -> [Vec<(i64, i64)>; 2] {
            let mut h: [Vec<(i64, i64)>; 2] = Default::default();
            for (j, &y) in ys.iter().enumerate() {
                for (i, &x) in xs.iter().enumerate() {
                    h[(i + j) % 2].push((x as i64, y as i64));
                }
            }
            h
        };
        let [x1, x2] = halves(&ny, &qx);
        let [y1, y2] = halves(&qy, &nx);
        let mut tests = Tests {
            pts: x1.iter().chain(&y1).copied().collect(),
            want: Vec::new(),
            split: x1.len(),
            rest: x2.iter().chain(&y2).copied().collect(),
            rest_split: x2.len(),
        };
        tests.want = self.eval_points(&tests.pts);
        // The plain grid's error per quadrant predicts each child's plain
        // grid (none where it was not tested).
        let mut quads = [f64::INFINITY; 4];
        if !singular {
            let (err, q) = self.estimate(&mut tests, &leaf, side);
            if err <= self.target {
                return self.accept(leaf, err, side);
            }
            quads = q;
        }
        // Local correction: leave the anchors near the tile out of the grid
        // (their terms make the map rough there) and add them per pixel.
        if let Some(mut near) = near {
            let mut widenings = 0;
            loop {
                let corrected = match first.take() {
                    Some(c) => c,
                    None => corrected_leaf(self.rbf, &leaf, near, &node_pts),
                };
                let (err, _) = self.estimate(&mut tests, &corrected, side);
                if err <= self.target {
                    return self.accept(corrected, err, side);
                }
                // The smallest tiles would be evaluated exactly when split.
                // A wider correction costs less per pixel while it takes at
                // most half the anchors. Its error need not fall as the
                // reach grows (the anchors left in the grid no longer
                // cancel as the whole set does), so the reach grows by √2
                // at a time, not 2: the first that passes is often the
                // smaller one (London 182-anchor map: 28 → 4 exact tiles,
                // near terms per pass 2.03 → 1.71 M, field rows −6%).
                widenings += 1;
                let Some(r) = self
                    .rbf
                    .filter(|_| h == MIN_CELL && widenings <= MAX_WIDENINGS)
                else {
                    break;
                };
                let reach = NEAR_DISTANCE * std::f64::consts::SQRT_2.powi(widenings);
                let wider = near_anchors(r, x0, y0, side, reach, None);
                if 2 * wider.len() > r.anchors.len() {
                    break;
                }
                near = wider;
            }
        }
        let predicted = quads.map(|e| if e.is_finite() { e / ORDER_GAIN } else { 0.0 });
        self.split(x0, y0, side, predicted, near_all.as_deref())
    }

    /// The error estimate of `leaf` (and per quadrant, as
    /// [`Builder::leaf_error`]) from the test points `t`. The first half
    /// decides where its estimate is above the target (the whole set's
    /// could only be larger) or below [`EARLY_ACCEPT`] of it; otherwise the
    /// second half is evaluated, once per tile, and the whole set decides.
    /// A tile that fails on the first half predicts its children's errors
    /// from that half.
    fn estimate(&mut self, t: &mut Tests, leaf: &Leaf, side: usize) -> (f64, [f64; 4]) {
        let e = self.leaf_error(leaf, side, &t.pts, &t.want, t.split);
        if t.rest.is_empty() || e.0 > self.target || e.0 <= EARLY_ACCEPT * self.target {
            return e;
        }
        let rest = std::mem::take(&mut t.rest);
        let want = self.eval_points(&rest);
        let (x1, y1) = t.pts.split_at(t.split);
        let (w1, v1) = t.want.split_at(t.split);
        let (x2, y2) = rest.split_at(t.rest_split);
        let (w2, v2) = want.split_at(t.rest_split);
        let split = x1.len() + x2.len();
        t.pts = [x1, x2, y1, y2].concat();
        t.want = [w1, w2, v1, v2].concat();
        t.split = split;
        self.leaf_error(leaf, side, &t.pts, &t.want, t.split)
    }

    /// The tile as four quadrants of half the side, with their predicted
    /// errors (see [`Builder::build`]).
    fn split(
        &mut self,
        x0: usize,
        y0: usize,
        side: usize,
        predicted: [f64; 4],
        among: Option<&[u32]>,
    ) -> Tile {
        let s = side / 2;
        Tile::Split(Box::new([
            self.build(x0, y0, s, predicted[0], among),
            self.build(x0 + s, y0, s, predicted[1], among),
            self.build(x0, y0 + s, s, predicted[2], among),
            self.build(x0 + s, y0 + s, s, predicted[3], among),
        ]))
    }

    fn accept(&mut self, leaf: Leaf, err: f64, side: usize) -> Tile {
        self.stats.grid_tiles += 1;
        if !leaf.near.is_empty() {
            self.stats.corrected_tiles += 1;
            let (cw, ch) = ((self.w - leaf.x0).min(side), (self.h - leaf.y0).min(side));
            self.stats.near_terms += cw * ch * leaf.near.len();
        }
        self.stats.estimated_error = self.stats.estimated_error.max(err);
        if self.stats.min_cell == 0 || leaf.h < self.stats.min_cell {
            self.stats.min_cell = leaf.h;
        }
        Tile::Grid(leaf)
    }
}

/// A tile's test points: the first half (`pts`, `want`, x pass before
/// `split`) until [`Builder::estimate`] moves the `rest` (x pass before
/// `rest_split`) in; an empty `rest` means the whole set is there.
struct Tests {
    pts: Vec<(i64, i64)>,
    want: Vec<[f64; 2]>,
    split: usize,
    rest: Vec<(i64, i64)>,
    rest_split: usize,
}

/// The anchors of `r` within `reach` tile sides of the tile at `(x0, y0)`
/// (side `side`). At [`NEAR_DISTANCE`], the first reach tried, an anchor
/// beyond it is at least eight cells from every pixel of the tile, where
/// its term is smooth on the grid's scale. (Measured on the London maps:
/// 0.5 and 1 side left more tiles exact, 2 sides gave the fastest
/// thin-plate fields.) Only the anchors `among` are looked at (all for
/// `None`); the result keeps their order.
fn near_anchors(
    r: &RbfEval,
    x0: usize,
    y0: usize,
    side: usize,
    reach: f64,
    among: Option<&[u32]>,
) -> Vec<u32> {
    let d = reach * side as f64;
    let d2 = d * d;
    let (ax, ay) = (&r.soa.x, &r.soa.y);
    // Each candidate written and kept by the test's outcome, from the
    // structure of arrays: no branch per anchor (a filtered collect here
    // was a tenth of a thin-plate field's build).
    let mut out = vec![0u32; among.map_or(ax.len(), <[u32]>::len)];
    let mut n = 0;
    let mut keep = |i: u32| {
        let k = i as usize;
        out[n] = i;
        n += usize::from(tile_distance2(ax[k], ay[k], x0, y0, side) <= d2);
    };
    match among {
        Some(c) => c.iter().for_each(|&i| keep(i)),
        None => (0..ax.len() as u32).for_each(keep),
    }
    out.truncate(n);
    out
}

/// The distance over which `k` bends from its behaviour near the anchor to
/// its behaviour far from it: `c` for the multiquadric and the shifted
/// log, 0 for the kernels singular at the anchor.
fn bend(k: Kernel) -> f64 {
    match k {
        Kernel::Multiquadric { c, .. } | Kernel::ShiftedLog { c } => c.abs(),
        _ => 0.0,
    }
}

/// Squared distance from the point `(ax, ay)` (an anchor) to the nearest
/// pixel centre of the tile at `(x0, y0)` (side `side`).
fn tile_distance2(ax: f64, ay: f64, x0: usize, y0: usize, side: usize) -> f64 {
    let (lx, ly) = (x0 as f64, y0 as f64);
    let (hx, hy) = (lx + side as f64 - 1.0, ly + side as f64 - 1.0);
    let dx = (lx - ax).max(ax - hx).max(0.0);
    let dy = (ly - ay).max(ay - hy).max(0.0);
    dx * dx + dy * dy
}

/// `leaf` locally corrected: the radial terms of the anchors `near` taken
/// out of its nodes `node_pts`, to be added back exactly at every pixel.
fn corrected_leaf(
    rbf: Option<&RbfEval>,
    leaf: &Leaf,
    near: Vec<u32>,
    node_pts: &[(i64, i64)],
) -> Leaf {
    let at_nodes = near_terms(rbf, &near, node_pts);
    let nodes = leaf
        .nodes
        .iter()
        .zip(&at_nodes)
        .map(|(n, t)| [n[0] - t[0], n[1] - t[1]])
        .collect();
    Leaf {
        nodes,
        near,
        ..*leaf
    }
}

/// The radial terms of the anchors `near` at the points `pts` (zeros when
/// there are none).
fn near_terms(rbf: Option<&RbfEval>, near: &[u32], pts: &[(i64, i64)]) -> Vec<[f64; 2]> {
    let mut out = vec![[0.0; 2]; pts.len()];
    let Some(r) = rbf.filter(|_| !near.is_empty()) else {
        return out;
    };
    let (mut px, mut py) = ([0.0; BATCH], [0.0; BATCH]);
    let (mut u, mut v) = ([0.0; BATCH], [0.0; BATCH]);
    for (c, chunk) in pts.chunks(BATCH).enumerate() {
        let n = chunk.len();
        for (k, &(x, y)) in chunk.iter().enumerate() {
            px[k] = x as f64;
            py[k] = y as f64;
        }
        u[..n].fill(0.0);
        v[..n].fill(0.0);
        r.add_terms(near, &px[..n], &py[..n], &mut u[..n], &mut v[..n]);
        for k in 0..n {
            out[c * BATCH + k] = [u[k], v[k]];
        }
    }
    out
}

/// The midpoints `start + k·h + h/2` of `n` cells; one at or past `end`
/// is replaced by a point at `end − 1`, the last.
fn midpoints(start: usize, h: usize, n: usize, end: usize) -> Vec<usize> {
    let mut v = Vec::with_capacity(n);
    for k in 0..n {
        let p = start + k * h + h / 2;
        if p >= end {
            v.push(end - 1);
            break;
        }
        v.push(p);
    }
    v
}

/// Step of the central differences in [`jacobian_determinants`], in px: a
/// power of two, small against every length scale of a face map (the
/// truncation error is `e²/6 · |T'''|`), large enough that rounding
/// (~10⁻¹³ px on maps of canvas size, divided by `2e`) stays far below it.
const JACOBIAN_STEP: f64 = 1.0 / 64.0;

/// The Jacobian determinant of `map` at each point `(px[j], py[j])`, for
/// the pipeline's fold check. A single thin-plate or Gaussian map (what the
/// pipeline fits) gets its analytic Jacobian from the vector kernels: one
/// kernel value per anchor and point. Any other map gets central
/// differences of the batched evaluation, four map values per point, within
/// ~10⁻⁸ of the analytic determinant on face maps, which is all a sign test
/// (does the map fold here?) needs. Either is many times faster than
/// [`Transform::jacobian`] per point, whose scalar `ln` per anchor once
/// dominated the fold check on thin-plate maps.
pub fn jacobian_determinants(map: &Transform, px: &[f64], py: &[f64]) -> Result<Vec<f64>> {
    let exact = Exact::new(map)?;
    let n = px.len().min(py.len());
    if let Some(r) = exact.single_rbf() {
        let a = &r.affine;
        let mut jac = vec![[a[0][1], a[0][2], a[1][1], a[1][2]]; n];
        if accumulate_jacobian(r.batch, &r.soa, &px[..n], &py[..n], &mut jac) {
            return Ok(jac.iter().map(|j| j[0] * j[3] - j[1] * j[2]).collect());
        }
    }
    let e = JACOBIAN_STEP;
    let mut out = Vec::with_capacity(n);
    // Per chunk of points: the four displaced copies side by side.
    const Q: usize = BATCH / 4;
    let (mut qx, mut qy) = ([0.0; BATCH], [0.0; BATCH]);
    let (mut u, mut v) = ([0.0; BATCH], [0.0; BATCH]);
    for (cx, cy) in px[..n].chunks(Q).zip(py[..n].chunks(Q)) {
        let m = cx.len();
        for (k, (&x, &y)) in cx.iter().zip(cy).enumerate() {
            for (d, (dx, dy)) in [(e, 0.0), (-e, 0.0), (0.0, e), (0.0, -e)]
                .into_iter()
                .enumerate()
            {
                qx[d * Q + k] = x + dx;
                qy[d * Q + k] = y + dy;
            }
        }
        exact.eval_batch(&qx, &qy, &mut u, &mut v);
        for k in 0..m {
            let (ux, vx) = (u[k] - u[Q + k], v[k] - v[Q + k]);
            let (uy, vy) = (u[2 * Q + k] - u[3 * Q + k], v[2 * Q + k] - v[3 * Q + k]);
            out.push((ux * vy - uy * vx) / (4.0 * e * e));
        }
    }
    Ok(out)
}

/// The true largest distance, in source pixels, between the fast
/// evaluation of `map` by [`MapField`] with `opts` and the exact map, over
/// every pixel centre of a `width × height` canvas. Slow (the exact map at
/// every pixel): for tests and benchmarks. Returns `f64::INFINITY` when the
/// field cannot be built (invalid options or map), and NaN never.
pub fn map_error(map: &Transform, width: u32, height: u32, opts: &WarpOptions) -> f64 {
    let Ok(field) = MapField::new(map, width, height, opts) else {
        return f64::INFINITY;
    };
    let w = field.width;
    (0..field.height)
        .into_par_iter()
        .map_init(
            || (vec![0.0; w], vec![0.0; w]),
            |(xs, ys), y| {
                field.row(y as u32, xs, ys);
                let mut m: f64 = 0.0;
                for (x, (u, v)) in xs.iter().zip(ys.iter()).enumerate() {
                    let e = field.exact.eval(x as f64, y as f64);
                    let d = (e[0] - u).hypot(e[1] - v);
                    m = if d.is_nan() { f64::INFINITY } else { m.max(d) };
                }
                m
            },
        )
        .reduce(|| 0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::landmarks::Point;
    use crate::transform::Affine2;

    fn tps(centres: &[(f64, f64)], weights: &[[f64; 2]]) -> RbfMap {
        RbfMap {
            kernel: Kernel::ThinPlate,
            centres: centres.iter().map(|&(x, y)| Point::new(x, y)).collect(),
            sigma: vec![],
            weights: weights.to_vec(),
            affine: [[1.0, 1.0, 0.0], [-2.0, 0.0, 1.0]],
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn vector_leaf_rows_equal_the_compiled_ones_bit_for_bit() {
        type Row = unsafe fn(&Leaf, usize, &mut [f64], &mut [f64], &[[f64; 4]]);
        let mut paths: Vec<(&str, Row)> = Vec::new();
        if crate::simd::avx2() {
            paths.push(("avx2", leaf_row_avx2));
        }
        if crate::simd::avx512() {
            paths.push(("avx512", leaf_row_avx512));
        }
        if paths.is_empty() {
            eprintln!("skipped: no AVX2 on this CPU");
            return;
        }
        let mut rng = crate::synth::SplitMix(99);
        let wt = weight_tables();
        for h in [4, 8, 16, 32, 64] {
            let leaf = Leaf {
                x0: 3 * h,
                y0: 5 * h,
                h,
                nodes: (0..NODES * NODES)
                    .map(|_| [rng.range(-300.0, 700.0), rng.range(50.0, 850.0)])
                    .collect(),
                near: Vec::new(),
            };
            // Every row of the tile, the row whole and clipped at every
            // length (a tile at the canvas's right edge).
            for ry in 0..CELLS * h {
                let y = leaf.y0 + ry;
                for n in 1..=CELLS * h {
                    let (mut ex, mut ey) = (vec![0.0; n], vec![0.0; n]);
                    leaf_row_body::<true>(&leaf, y, &mut ex, &mut ey, &wt[h]);
                    let same = |a: &[f64], b: &[f64]| {
                        a.iter().zip(b).all(|(p, q)| p.to_bits() == q.to_bits())
                    };
                    for &(name, path) in &paths {
                        let (mut gx, mut gy) = (vec![0.0; n], vec![0.0; n]);
                        // SAFETY: the CPU has the path's features (checked above).
                        unsafe { path(&leaf, y, &mut gx, &mut gy, &wt[h]) };
                        assert!(
                            same(&gx, &ex) && same(&gy, &ey),
                            "{name}: h {h}, row {ry}, {n} px"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn lagrange_weights_reproduce_cubics() {
        assert_eq!(lagrange(0.0), [0.0, 1.0, 0.0, 0.0]);
        assert_eq!(lagrange(1.0), [0.0, 0.0, 1.0, 0.0]);
        for i in 0..=10 {
            let t = i as f64 / 10.0;
            let w = lagrange(t);
            // Σ w_k (k − 1)^p = t^p for p = 0..=3: exact on cubics.
            for p in 0..4 {
                let m: f64 = w
                    .iter()
                    .enumerate()
                    .map(|(k, wk)| wk * (k as f64 - 1.0).powi(p))
                    .sum();
                assert!((m - t.powi(p)).abs() < 1e-13, "t = {t}, power {p}: {m}");
            }
            // The power form of leaf_row is the same cubic.
            let n = [3.0, -1.5, 7.25, 2.0];
            let p = cubic(n[0], n[1], n[2], n[3]);
            let want: f64 = w.iter().zip(n).map(|(wk, nk)| wk * nk).sum();
            let got = p[0] + t * (p[1] + t * (p[2] + t * p[3]));
            assert!((got - want).abs() < 1e-13, "t = {t}: {got} vs {want}");
        }
    }

    #[test]
    fn affine_rows_are_exact() {
        let a = Affine2 {
            m: [[0.9, -0.2, 5.5], [0.3, 1.1, -7.0]],
        };
        let f = MapField::new(&Transform::Affine(a), 37, 11, &WarpOptions::default()).unwrap();
        assert!(f.is_exact());
        let (mut xs, mut ys) = (vec![0.0; 37], vec![0.0; 37]);
        f.row(9, &mut xs, &mut ys);
        for x in 0..37 {
            let p = a.apply(Point::new(x as f64, 9.0));
            assert!((xs[x] - p.x).abs() < 1e-12 && (ys[x] - p.y).abs() < 1e-12);
        }
    }

    #[test]
    fn composition_of_affine_maps_folds_to_one() {
        let a = Transform::Affine(Affine2 {
            m: [[2.0, 0.0, 1.0], [0.0, 3.0, 0.0]],
        });
        let b = Transform::Affine(Affine2 {
            m: [[0.0, -1.0, 0.0], [1.0, 0.0, 4.0]],
        });
        let e = Exact::new(&a.then(b)).unwrap();
        let m = e.as_affine().unwrap();
        // (x, y) → (2x + 1, 3y) → (−3y, 2x + 5)
        assert_eq!(aff_apply(&m, 1.0, 2.0), [-6.0, 7.0]);
    }

    #[test]
    fn jacobian_determinants_match_the_analytic_jacobian() {
        let centres: Vec<(f64, f64)> = (0..12)
            .map(|i| {
                (
                    80.0 * i as f64 + 37.5,
                    500.0 + 300.0 * (i as f64 * 1.7).sin(),
                )
            })
            .collect();
        let weights: Vec<[f64; 2]> = (0..12)
            .map(|i| [6e-6 * (i as f64 - 5.5), -4.5e-6 * ((i % 3) as f64 - 1.0)])
            .collect();
        let mut gauss = tps(&centres, &weights);
        gauss.kernel = Kernel::Gaussian;
        gauss.sigma = vec![60.0; 12];
        gauss.weights = weights.iter().map(|w| [w[0] * 1e6, w[1] * 1e6]).collect();
        let maps = [
            Transform::Rbf(tps(&centres, &weights)),
            Transform::Rbf(gauss.clone()),
            Transform::Compose(vec![
                Transform::Rbf(gauss),
                Transform::Affine(crate::transform::Affine2 {
                    m: [[0.5, -0.2, 3.0], [0.1, 0.7, -4.0]],
                }),
            ]),
        ];
        let mut px = Vec::new();
        let mut py = Vec::new();
        for j in 0..40 {
            for i in 0..40 {
                px.push(-50.0 + 27.5 * i as f64);
                py.push(-50.0 + 27.5 * j as f64);
            }
        }
        // On an anchor too (the thin-plate kernel's singular point).
        px.push(centres[3].0);
        py.push(centres[3].1);
        // Does this CPU take the analytic path for single radial maps?
        let analytic = accumulate_jacobian(
            Batch::ThinPlate,
            &RbfEval::new(&tps(&[], &[])).unwrap().soa,
            &[0.0],
            &[0.0],
            &mut [[0.0; 4]],
        );
        for map in &maps {
            let d = jacobian_determinants(map, &px, &py).unwrap();
            assert_eq!(d.len(), px.len());
            // Differences are good to ~10⁻⁸; the analytic path to rounding.
            let tol = if analytic && matches!(map, Transform::Rbf(_)) {
                1e-12
            } else {
                1e-7
            };
            let mut folded = 0;
            for ((&x, &y), &got) in px.iter().zip(&py).zip(&d) {
                let want = map.jacobian(Point::new(x, y)).determinant();
                assert!(
                    (got - want).abs() <= tol * want.abs().max(1.0),
                    "at ({x}, {y}): {got} vs {want}"
                );
                folded += usize::from(want <= 0.0);
            }
            // The test must see both signs to mean anything for a fold check.
            if matches!(map, Transform::Rbf(r) if r.kernel == Kernel::ThinPlate) {
                assert!(folded > 0 && folded < d.len(), "{folded} of {}", d.len());
            }
        }
    }

    #[test]
    fn thin_plate_evaluator_matches_formula() {
        let r = tps(&[(0.0, 0.0), (10.0, 0.0)], &[[1.0, 0.5], [-1.0, 0.25]]);
        let e = RbfEval::new(&r).unwrap();
        let [u, v] = e.eval(3.0, 4.0);
        // r² = 25 and 65; g = ½ r² ln r².
        let g1 = 0.5 * 25.0 * 25f64.ln();
        let g2 = 0.5 * 65.0 * 65f64.ln();
        assert!((u - (1.0 + 3.0 + g1 - g2)).abs() < 1e-9);
        assert!((v - (-2.0 + 4.0 + 0.5 * g1 + 0.25 * g2)).abs() < 1e-9);
        // At a centre the kernel is 0, not NaN.
        assert!(e.eval(0.0, 0.0)[0].is_finite());
    }

    #[test]
    fn inconsistent_maps_are_errors() {
        let mut r = tps(&[(0.0, 0.0), (10.0, 0.0)], &[[1.0, 0.5]]);
        let t = Transform::Rbf(r.clone());
        assert!(matches!(
            MapField::new(&t, 10, 10, &WarpOptions::default()),
            Err(Error::Invalid(_))
        ));
        r.weights.push([f64::NAN, 0.0]);
        assert!(matches!(
            MapField::new(&Transform::Rbf(r.clone()), 10, 10, &WarpOptions::default()),
            Err(Error::Invalid(_))
        ));
        r.weights[1] = [0.0, 0.0];
        r.kernel = Kernel::Gaussian;
        assert!(MapField::new(&Transform::Rbf(r), 10, 10, &WarpOptions::default()).is_err());
        let id = Transform::Affine(Affine2::identity());
        let bad = WarpOptions {
            max_map_error: -1.0,
            ..Default::default()
        };
        assert!(MapField::new(&id, 10, 10, &bad).is_err());
        assert!(MapField::new(&id, 0, 10, &WarpOptions::default()).is_err());
        assert_eq!(map_error(&id, 10, 10, &bad), f64::INFINITY);
    }

    #[test]
    fn grid_meets_bound_on_odd_canvas_under_strong_distortion() {
        // Canvas sides that are not multiples of the tiles or cells.
        let r = tps(
            &[(5.0, 5.0), (60.0, 20.0), (30.0, 70.0), (90.0, 90.0)],
            &[[0.01, -0.02], [-0.03, 0.01], [0.015, 0.02], [0.005, -0.01]],
        );
        let t = Transform::Rbf(r);
        let opts = WarpOptions {
            max_map_error: 0.01,
            ..Default::default()
        };
        let f = MapField::new(&t, 301, 97, &opts).unwrap();
        assert!(!f.is_exact());
        assert!(f.stats().grid_tiles > 0);
        let e = map_error(&t, 301, 97, &opts);
        assert!(e <= 0.01, "max error {e}");
        // Exact mode is exact.
        let ex = WarpOptions {
            max_map_error: 0.0,
            ..Default::default()
        };
        assert_eq!(map_error(&t, 301, 97, &ex), 0.0);
    }

    #[test]
    fn smooth_tiles_accepted_from_their_parents_error_keep_the_bound() {
        // Anchors in one corner: far from them the map is smooth, so the
        // children of a tile that failed its test there can be accepted
        // from its error per quadrant, untested.
        let r = tps(
            &[
                (10.0, 12.0),
                (70.0, 25.0),
                (30.0, 80.0),
                (85.0, 90.0),
                (50.0, 50.0),
            ],
            &[
                [0.6, -0.4],
                [-0.5, 0.3],
                [0.2, 0.5],
                [0.1, -0.6],
                [-0.4, 0.2],
            ],
        );
        let t = Transform::Rbf(r);
        let opts = WarpOptions {
            max_map_error: 0.01,
            ..Default::default()
        };
        let f = MapField::new(&t, 700, 600, &opts).unwrap();
        let st = f.stats();
        assert!(st.untested_tiles > 0, "{st:?}");
        let e = map_error(&t, 700, 600, &opts);
        assert!(e <= 0.01, "max error {e}, {st:?}");
    }

    #[test]
    fn gaussian_maps_are_evaluated_exactly_by_rows() {
        // Large cancelling weights, as the Gaussian face maps have.
        let centres: Vec<(f64, f64)> = (0..12)
            .map(|i| (20.0 + 23.0 * i as f64, 30.0 + 11.0 * ((i * 7) % 12) as f64))
            .collect();
        let weights: Vec<[f64; 2]> = (0..12)
            .map(|i| {
                let s = if i % 2 == 0 { 1.0 } else { -1.0 };
                [s * 3e5 * (1.0 + i as f64 / 7.0), -s * 2e5]
            })
            .collect();
        let r = RbfMap {
            kernel: Kernel::Gaussian,
            sigma: vec![25.0; 12],
            ..tps(&centres, &weights)
        };
        let t = Transform::Rbf(r);
        let opts = WarpOptions::default();
        let f = MapField::new(&t, 311, 190, &opts).unwrap();
        assert!(matches!(f.kind, Kind::Gauss(_)) && !f.is_exact());
        assert_eq!(f.stats().exact_evaluations, 0);
        let e = map_error(&t, 311, 190, &opts);
        // Within the rows' bound, which takes a tenth of the target.
        assert!(
            e <= f.stats().estimated_error
                && f.stats().estimated_error <= 0.11 * opts.max_map_error,
            "max error {e}, bound {}",
            f.stats().estimated_error
        );
        // A composition goes through the grid, still within the bound.
        let c = Transform::Affine(Affine2 {
            m: [[1.0, 0.0, 3.0], [0.0, 1.0, -2.0]],
        })
        .then(t);
        let g = MapField::new(&c, 311, 190, &opts).unwrap();
        assert!(matches!(g.kind, Kind::Grid { .. }));
        assert!(map_error(&c, 311, 190, &opts) <= 0.01);
    }

    /// A thin-plate fit through square clusters of anchors (`(n, offset)`:
    /// `n × n` anchors 10 px apart from `offset`, jittered by ±2 px), each
    /// moved by up to ±`shift`/2 px at random. Close anchors pulled apart
    /// give large, alternating weights, as the close contour points of the
    /// 189-point template do.
    fn clustered_tps(clusters: &[(usize, f64)], shift: f64) -> Transform {
        clustered(Kernel::ThinPlate, clusters, shift)
    }

    /// A map of `kernel` through jittered square clusters of `n × n`
    /// anchors 10 px apart at `(o, o)`, each moved by up to `shift` px.
    fn clustered(kernel: Kernel, clusters: &[(usize, f64)], shift: f64) -> Transform {
        use crate::transform::{PerAnchor, RbfParams, Units};
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let (mut src, mut dst) = (Vec::new(), Vec::new());
        for &(n, o) in clusters {
            for j in 0..n {
                for i in 0..n {
                    let p = Point::new(
                        o + 10.0 * i as f64 + 4.0 * rnd(),
                        o + 10.0 * j as f64 + 4.0 * rnd(),
                    );
                    src.push(p);
                    dst.push(Point::new(p.x + shift * rnd(), p.y + shift * rnd()));
                }
            }
        }
        let params = RbfParams {
            kernel,
            sigma: PerAnchor::Global(1.0),
            lambda: PerAnchor::Global(0.0),
            units: Units::Raw,
        };
        Transform::Rbf(RbfMap::fit(&src, &dst, &params).unwrap())
    }

    #[test]
    fn fourth_differences_predict_the_error_on_a_quartic() {
        // u = x⁴/10⁷ + y³/50 (the y part is cubic: the Lagrange cubic is
        // exact on it), v = y⁴/10⁷: the prediction is the largest x-pass
        // error plus the largest y-pass error, which the midpoints of a
        // 64 px cell's pixels reach.
        let f = |x: f64, y: f64| {
            let (x2, y2) = (x * x, y * y);
            [x2 * x2 / 1e7 + y2 * y / 50.0, y2 * y2 / 1e7]
        };
        let (x0, y0, h) = (256usize, 512usize, 64usize);
        let mut nodes = Vec::new();
        for j in 0..NODES {
            for i in 0..NODES {
                let (x, y) = (
                    (x0 + i * h) as f64 - h as f64,
                    (y0 + j * h) as f64 - h as f64,
                );
                nodes.push(f(x, y));
            }
        }
        let leaf = Leaf {
            x0,
            y0,
            h,
            nodes,
            near: Vec::new(),
        };
        let (mut ex, mut ey) = (0.0f64, 0.0f64);
        for k in 0..CELLS * h {
            // Along a node column the x pass is exact, along a node row the
            // y pass.
            let p = leaf_point(&leaf, x0 + k, y0);
            let q = f((x0 + k) as f64, y0 as f64);
            ex = ex.max(((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt());
            let p = leaf_point(&leaf, x0, y0 + k);
            let q = f(x0 as f64, (y0 + k) as f64);
            ey = ey.max(((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt());
        }
        let predicted = fourth_difference_error(&leaf.nodes);
        let measured = ex + ey;
        assert!(measured > 1.0, "measured {measured}");
        assert!(
            (predicted - measured).abs() <= 1e-3 * measured,
            "predicted {predicted}, measured {measured}"
        );
        // A node that overflowed predicts no bound.
        let mut bad = leaf.nodes.clone();
        bad[3 * NODES + 3] = [f64::NAN, 0.0];
        assert_eq!(fourth_difference_error(&bad), f64::INFINITY);
    }

    #[test]
    fn tiles_beside_a_dense_cluster_keep_the_bound() {
        // A tile whose stencil's margin nodes reach within a few px of the
        // cluster passed its test points at 0.0043 px but erred 0.0145 px
        // between node rows, when only anchors within one cell of the tile
        // itself counted as singular.
        let t = clustered_tps(&[(8, 90.0)], 1.0);
        let opts = WarpOptions::default();
        let e = map_error(&t, 256, 256, &opts);
        assert!(e <= opts.max_map_error, "max error {e}");
    }

    #[test]
    fn small_tiles_take_a_wider_correction_before_going_exact() {
        // Two clusters: a smallest tile in one fails with the first reach
        // of the correction, and the wider reach takes fewer than half of
        // the anchors, so it is corrected instead of evaluated exactly.
        let t = clustered_tps(&[(8, 40.0), (9, 150.0)], 6.0);
        let Transform::Rbf(map) = &t else {
            unreachable!()
        };
        let r = RbfEval::new(map).unwrap();
        let opts = WarpOptions::default();
        let f = MapField::new(&t, 256, 256, &opts).unwrap();
        assert!(matches!(f.kind, Kind::Grid { .. }), "not a grid");
        // Corrected leaves whose near anchors go beyond the first reach.
        let n = f
            .root(0)
            .leaves
            .iter()
            .filter(|l| {
                let first = near_anchors(&r, l.x0, l.y0, CELLS * l.h, NEAR_DISTANCE, None).len();
                l.near.len() > first
            })
            .count();
        assert!(n > 0, "no tile took a wider correction");
        let e = map_error(&t, 256, 256, &opts);
        assert!(e <= opts.max_map_error, "max error {e}");
    }

    #[test]
    fn clusters_of_every_size_and_spread_keep_the_bound() {
        // Single and paired clusters of 16 to 100 anchors across the canvas,
        // from nearly rigid to strongly bent, for every kernel the grid
        // takes: the test points' estimate and the nodes' prediction are
        // trusted only because maps like these keep them honest.
        let opts = WarpOptions::default();
        for kernel in [
            Kernel::ThinPlate,
            Kernel::Multiquadric { alpha: 0.5, c: 1.0 },
            Kernel::Multiquadric {
                alpha: 0.5,
                c: 10.0,
            },
            Kernel::ShiftedLog { c: 1.0 },
            Kernel::ShiftedLog { c: 10.0 },
            Kernel::Power { alpha: 1.5 },
        ] {
            let worst = worst_cluster_error(kernel, &opts);
            assert!(
                worst.0 <= opts.max_map_error,
                "{kernel:?}: max error {worst:?}"
            );
        }
    }

    /// The largest map error over the cluster sweep of
    /// [`clusters_of_every_size_and_spread_keep_the_bound`], and its case.
    fn worst_cluster_error(kernel: Kernel, opts: &WarpOptions) -> (f64, String) {
        let mut worst = (0.0f64, String::new());
        for n in [4usize, 6, 8, 10] {
            let mut cases: Vec<(Vec<(usize, f64)>, f64)> = Vec::new();
            for o in [20.0, 63.0, 90.0, 128.0, 170.0] {
                for shift in [1.0, 3.0, 6.0, 12.0] {
                    cases.push((vec![(n, o)], shift));
                }
            }
            for shift in [2.0, 6.0] {
                cases.push((vec![(n, 40.0), (n, 150.0)], shift));
            }
            for (clusters, shift) in cases {
                let e = map_error(&clustered(kernel, &clusters, shift), 256, 256, opts);
                if e > worst.0 {
                    worst = (e, format!("{clusters:?}, shift {shift}"));
                }
            }
        }
        worst
    }

    #[test]
    fn tight_bound_falls_back_to_exact_tiles() {
        let r = tps(
            &[(5.0, 5.0), (60.0, 20.0), (30.0, 70.0)],
            &[[5.0, -2.0], [-3.0, 1.0], [1.5, 2.0]],
        );
        let t = Transform::Rbf(r);
        let opts = WarpOptions {
            max_map_error: 1e-12,
            ..Default::default()
        };
        let f = MapField::new(&t, 64, 64, &opts).unwrap();
        assert!(f.stats().exact_tiles > 0);
        assert!(map_error(&t, 64, 64, &opts) <= 1e-12);
    }
}
