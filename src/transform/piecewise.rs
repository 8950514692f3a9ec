//! Piecewise-affine maps: a Delaunay triangulation of the domain points
//! (spade), one affine map per triangle, as in face_morpher, learnopencv's
//! FaceAverage and WebMorph's "linear" warp.
//!
//! Outside the convex hull of the domain points the map continues from the
//! nearest hull point `q` with the linear part `L` of the least-squares
//! affine fit of all anchors: `T(p) = T(q) + L·(p − q)`. Projection onto a
//! convex set is continuous, so `T` is continuous everywhere, and it is
//! affine on each strip beside a hull edge and each wedge at a hull vertex:
//! the whole plane is cut into pieces, each with its own affine map. With
//! three anchors the result is exactly the affine map through them.
//!
//! Domain points closer than [`MERGE_PX`] are merged into one vertex at
//! their mean, with the mean of their targets (a Delaunay triangulation has
//! no coincident vertices, and near-coincident ones would give slivers).

use super::{merge_coincident, Affine2};
use crate::error::{Error, Result};
use crate::landmarks::Point;
use nalgebra::Matrix2;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

/// Domain points closer than this (px) are merged before triangulating.
pub const MERGE_PX: f64 = 0.5;

/// Barycentric tolerance of the point-in-triangle test: points this far
/// outside (in barycentric units) still count as inside, so that pixels on a
/// shared edge never fall between two triangles through rounding.
const BARY_EPS: f64 = 1e-9;

/// Cells per side of the point-location grid.
const GRID: usize = 48;

/// A piecewise-affine map (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct PiecewiseAffine {
    /// Domain vertices after merging.
    pub vertices: Vec<Point>,
    /// Their targets.
    pub targets: Vec<Point>,
    /// Triangles as vertex indices, counter-clockwise in the domain
    /// (y down, so clockwise on screen).
    pub triangles: Vec<[usize; 3]>,
    /// Hull vertices in the triangulation's order.
    pub hull: Vec<usize>,
    /// Linear part used outside the hull (least-squares affine fit).
    pub outside: Matrix2<f64>,
    /// Groups of original anchor indices merged into one vertex.
    pub merged: Vec<Vec<usize>>,
    /// Per triangle: `(l1, l2) = bary · (x, y, 1)`, `l0 = 1 − l1 − l2`.
    bary: Vec<[[f64; 3]; 2]>,
    /// Per triangle: its affine map.
    maps: Vec<[[f64; 3]; 2]>,
    /// Per hull edge `hull[k] → hull[k+1]`: the triangle that owns it.
    edge_tri: Vec<usize>,
    /// Per hull edge: the affine map of its outside strip.
    strip_maps: Vec<Affine2>,
    /// Per hull vertex: the affine map of its outside wedge.
    wedge_maps: Vec<Affine2>,
    grid: Grid,
}

/// A uniform grid over (an enlargement of) the domain's bounding box, each
/// cell listing the triangles that may contain its points and the hull
/// edges that may be nearest to them, in flat (CSR) arrays.
#[derive(Debug, Clone, PartialEq)]
struct Grid {
    x0: f64,
    y0: f64,
    inv_cell: f64,
    cell: f64,
    tri_start: Vec<u32>,
    tri_list: Vec<u32>,
    edge_start: Vec<u32>,
    edge_list: Vec<u32>,
}

struct V {
    p: Point2<f64>,
}

impl HasPosition for V {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.p
    }
}

fn aff_apply(m: &[[f64; 3]; 2], x: f64, y: f64) -> [f64; 2] {
    [
        m[0][0] * x + m[0][1] * y + m[0][2],
        m[1][0] * x + m[1][1] * y + m[1][2],
    ]
}

/// Distance from `p` to the segment `a b`, and the clamped parameter.
fn seg_dist(p: Point, a: Point, b: Point) -> (f64, f64) {
    let d = b - a;
    let l2 = d.norm_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(&d) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p - (a + d * t)).norm(), t)
}

impl PiecewiseAffine {
    /// Fits the map sending `src[i]` to `dst[i]`, merging domain points
    /// closer than [`MERGE_PX`]. Fails with [`Error::Invalid`] on mismatched
    /// lengths or non-finite points and [`Error::Degenerate`] with fewer
    /// than 3 distinct points, all of them on one line, or coordinates so
    /// large that the map overflows at one of them.
    pub fn fit(src: &[Point], dst: &[Point]) -> Result<Self> {
        Self::fit_with(src, dst, MERGE_PX)
    }

    /// As [`fit`](Self::fit) with a merge distance `merge` (px, ≥ 0).
    pub fn fit_with(src: &[Point], dst: &[Point], merge: f64) -> Result<Self> {
        if src.len() != dst.len() {
            return Err(Error::Invalid(format!(
                "piecewise-affine fit: {} domain points but {} targets",
                src.len(),
                dst.len()
            )));
        }
        if let Some(i) = (0..src.len()).find(|&i| {
            !(src[i].x.is_finite()
                && src[i].y.is_finite()
                && dst[i].x.is_finite()
                && dst[i].y.is_finite())
        }) {
            return Err(Error::Invalid(format!(
                "piecewise-affine fit: point {i} is not finite"
            )));
        }
        let m = merge_coincident(src, dst, merge.max(0.0));
        let (vertices, targets) = (m.src, m.dst);
        if vertices.len() < 3 {
            return Err(Error::Degenerate(format!(
                "a piecewise-affine map needs 3 distinct points, got {} (after merging points closer than {merge} px)",
                vertices.len()
            )));
        }
        let mut tri: DelaunayTriangulation<V> = DelaunayTriangulation::new();
        let mut handle_to_vertex = vec![usize::MAX; vertices.len()];
        for (i, p) in vertices.iter().enumerate() {
            let h = tri.insert(V {
                p: Point2::new(p.x, p.y),
            });
            let h =
                h.map_err(|e| Error::Degenerate(format!("triangulating point {i} ({p}): {e:?}")))?;
            let hi = h.index();
            if hi >= handle_to_vertex.len() {
                handle_to_vertex.resize(hi + 1, usize::MAX);
            }
            handle_to_vertex[hi] = i;
        }
        let vid = |h: spade::handles::FixedVertexHandle| handle_to_vertex[h.index()];
        let mut triangles = Vec::new();
        for f in tri.inner_faces() {
            let [a, b, c] = f.vertices();
            let mut t = [vid(a.fix()), vid(b.fix()), vid(c.fix())];
            if cross(vertices[t[0]], vertices[t[1]], vertices[t[2]]) < 0.0 {
                t.swap(1, 2);
            }
            triangles.push(t);
        }
        if triangles.is_empty() {
            return Err(Error::Degenerate(format!(
                "the {} domain points of the piecewise-affine map lie on one line",
                vertices.len()
            )));
        }
        let mut bary = Vec::with_capacity(triangles.len());
        let mut maps = Vec::with_capacity(triangles.len());
        for (k, t) in triangles.iter().enumerate() {
            let (p0, p1, p2) = (vertices[t[0]], vertices[t[1]], vertices[t[2]]);
            // Affine map of the triangle: the solve of the 3-point system,
            // via the barycentric matrix (inverse of [p1−p0, p2−p0]).
            let e1 = p1 - p0;
            let e2 = p2 - p0;
            let det = e1.x * e2.y - e1.y * e2.x;
            if det.is_nan() || det.abs() <= 1e-12 * (e1.norm_squared() + e2.norm_squared()) {
                return Err(Error::Degenerate(format!(
                    "triangle {k} of the piecewise-affine map ({}, {}, {}) has no area",
                    t[0], t[1], t[2]
                )));
            }
            let inv = [[e2.y / det, -e2.x / det], [-e1.y / det, e1.x / det]];
            let b = [
                [inv[0][0], inv[0][1], -(inv[0][0] * p0.x + inv[0][1] * p0.y)],
                [inv[1][0], inv[1][1], -(inv[1][0] * p0.x + inv[1][1] * p0.y)],
            ];
            let (q0, q1, q2) = (targets[t[0]], targets[t[1]], targets[t[2]]);
            let f1 = q1 - q0;
            let f2 = q2 - q0;
            // T(p) = q0 + l1·f1 + l2·f2 with (l1, l2) = b·(p, 1).
            let row = |a1: f64, a2: f64, a0: f64| {
                [
                    a1 * b[0][0] + a2 * b[1][0],
                    a1 * b[0][1] + a2 * b[1][1],
                    a1 * b[0][2] + a2 * b[1][2] + a0,
                ]
            };
            let mm = [row(f1.x, f2.x, q0.x), row(f1.y, f2.y, q0.y)];
            bary.push(b);
            maps.push(mm);
        }
        // The hull, walked counter-clockwise in the domain (positive
        // area), and the triangle that owns each of its edges.
        let mut hull: Vec<usize> = tri
            .convex_hull()
            .map(|e| vid(e.vertices()[0].fix()))
            .collect();
        if polygon_area(&vertices, &hull) < 0.0 {
            hull.reverse();
        }
        let nh = hull.len();
        let mut edge_tri = Vec::with_capacity(nh);
        for k in 0..nh {
            let (ia, ib) = (hull[k], hull[(k + 1) % nh]);
            let owner = triangles
                .iter()
                .position(|t| t.contains(&ia) && t.contains(&ib))
                .ok_or_else(|| Error::Degenerate(format!("hull edge {ia}–{ib} has no triangle")))?;
            edge_tri.push(owner);
        }
        let outside = Affine2::fit_affine(src, dst)?.linear();
        let mut pw = PiecewiseAffine {
            vertices,
            targets,
            triangles,
            hull,
            outside,
            merged: m.groups,
            bary,
            maps,
            edge_tri,
            strip_maps: Vec::new(),
            wedge_maps: Vec::new(),
            grid: Grid {
                x0: 0.0,
                y0: 0.0,
                inv_cell: 1.0,
                cell: 1.0,
                tri_start: Vec::new(),
                tri_list: Vec::new(),
                edge_start: Vec::new(),
                edge_list: Vec::new(),
            },
        };
        pw.build_outside();
        pw.build_grid();
        // Finite points can still overflow in the triangle maps: targets
        // near f64::MAX (found by fuzzing) gave T(point) = NaN.
        for (i, p) in src.iter().enumerate() {
            let (q, j) = (pw.apply(*p), pw.jacobian(*p));
            if !(q.x.is_finite() && q.y.is_finite() && j.iter().all(|v| v.is_finite())) {
                let big = dst
                    .iter()
                    .map(|d| d.x.abs().max(d.y.abs()))
                    .fold(0.0, f64::max);
                return Err(Error::Degenerate(format!(
                    "the piecewise-affine map overflows at point {i} ({:.2}, {:.2}): coordinates too large (largest target coordinate {big:e})",
                    p.x, p.y
                )));
            }
        }
        Ok(pw)
    }

    /// The affine maps of the outside pieces: for the strip of edge `a → b`
    /// with owner map `A`, `T(p) = A(q) + L(p − q)` with `q` the projection
    /// onto the edge's line (affine in `p`); for the wedge at `v`,
    /// `T(p) = T(v) + L(p − v)`.
    fn build_outside(&mut self) {
        let n = self.hull.len();
        let l = self.outside;
        let lin = |m: Matrix2<f64>, t: Point, at: Point| -> Affine2 {
            // p ↦ t + m (p − at)
            let c = t.coords - m * at.coords;
            Affine2 {
                m: [[m[(0, 0)], m[(0, 1)], c.x], [m[(1, 0)], m[(1, 1)], c.y]],
            }
        };
        self.strip_maps.clear();
        self.wedge_maps.clear();
        for k in 0..n {
            let a = self.vertices[self.hull[k]];
            let b = self.vertices[self.hull[(k + 1) % n]];
            let m = &self.maps[self.edge_tri[k]];
            let am = Matrix2::new(m[0][0], m[0][1], m[1][0], m[1][1]);
            let d = (b - a).normalize();
            let ttt = d * d.transpose();
            let j = am * ttt + l * (Matrix2::identity() - ttt);
            let ta = aff_apply(m, a.x, a.y);
            self.strip_maps.push(lin(j, Point::new(ta[0], ta[1]), a));
            self.wedge_maps.push(lin(l, self.targets[self.hull[k]], a));
        }
    }

    fn build_grid(&mut self) {
        let (mut lo, mut hi) = (self.vertices[0], self.vertices[0]);
        for p in &self.vertices {
            lo = Point::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        // Cover the bounding box enlarged by its size on every side: the
        // canvas around a face's landmarks; farther points scan the hull.
        let ext = (hi.x - lo.x).max(hi.y - lo.y).max(1.0);
        let cell = 3.0 * ext / GRID as f64;
        let (x0, y0) = (lo.x - ext, lo.y - ext);
        let mut tri_cells: Vec<Vec<u32>> = vec![Vec::new(); GRID * GRID];
        let clampi = |v: f64| (v.floor().max(0.0) as usize).min(GRID - 1);
        for (k, t) in self.triangles.iter().enumerate() {
            let ps = t.map(|i| self.vertices[i]);
            let (mnx, mxx) = (
                ps[0].x.min(ps[1].x).min(ps[2].x),
                ps[0].x.max(ps[1].x).max(ps[2].x),
            );
            let (mny, mxy) = (
                ps[0].y.min(ps[1].y).min(ps[2].y),
                ps[0].y.max(ps[1].y).max(ps[2].y),
            );
            for cy in clampi((mny - y0) / cell)..=clampi((mxy - y0) / cell) {
                for cx in clampi((mnx - x0) / cell)..=clampi((mxx - x0) / cell) {
                    tri_cells[cy * GRID + cx].push(k as u32);
                }
            }
        }
        let n = self.hull.len();
        let mut edge_cells: Vec<Vec<u32>> = vec![Vec::new(); GRID * GRID];
        for cy in 0..GRID {
            for cx in 0..GRID {
                let c0 = Point::new(x0 + cx as f64 * cell, y0 + cy as f64 * cell);
                let corners = [
                    c0,
                    c0 + nalgebra::Vector2::new(cell, 0.0),
                    c0 + nalgebra::Vector2::new(0.0, cell),
                    c0 + nalgebra::Vector2::new(cell, cell),
                ];
                let centre = c0 + nalgebra::Vector2::new(cell / 2.0, cell / 2.0);
                let half_diag = cell * std::f64::consts::FRAC_1_SQRT_2;
                // dmax: distance to a segment is convex, so its maximum over
                // the cell is at a corner; dmin ≥ centre distance − half diagonal.
                let mut best_max = f64::INFINITY;
                let mut dmins = Vec::with_capacity(n);
                for k in 0..n {
                    let a = self.vertices[self.hull[k]];
                    let b = self.vertices[self.hull[(k + 1) % n]];
                    let dmax = corners
                        .iter()
                        .map(|&c| seg_dist(c, a, b).0)
                        .fold(0.0, f64::max);
                    best_max = best_max.min(dmax);
                    dmins.push(seg_dist(centre, a, b).0 - half_diag);
                }
                let list = &mut edge_cells[cy * GRID + cx];
                for (k, &d) in dmins.iter().enumerate() {
                    if d <= best_max + 1e-9 {
                        list.push(k as u32);
                    }
                }
            }
        }
        let csr = |cells: Vec<Vec<u32>>| {
            let mut start = Vec::with_capacity(cells.len() + 1);
            let mut list = Vec::new();
            start.push(0u32);
            for c in cells {
                list.extend(c);
                start.push(list.len() as u32);
            }
            (start, list)
        };
        let (tri_start, tri_list) = csr(tri_cells);
        let (edge_start, edge_list) = csr(edge_cells);
        self.grid = Grid {
            x0,
            y0,
            inv_cell: 1.0 / cell,
            cell,
            tri_start,
            tri_list,
            edge_start,
            edge_list,
        };
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.triangles.len()
    }

    /// Never true: a fitted map has at least one triangle.
    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }

    /// The grid cell of `(x, y)`, if inside the grid.
    #[inline]
    fn cell_of(&self, x: f64, y: f64) -> Option<usize> {
        let g = &self.grid;
        let cx = (x - g.x0) * g.inv_cell;
        let cy = (y - g.y0) * g.inv_cell;
        if cx >= 0.0 && cy >= 0.0 && cx < GRID as f64 && cy < GRID as f64 {
            Some(cy as usize * GRID + cx as usize)
        } else {
            None
        }
    }

    #[inline]
    fn inside(&self, k: usize, x: f64, y: f64) -> bool {
        let b = &self.bary[k];
        let l1 = b[0][0] * x + b[0][1] * y + b[0][2];
        let l2 = b[1][0] * x + b[1][1] * y + b[1][2];
        l1 >= -BARY_EPS && l2 >= -BARY_EPS && l1 + l2 <= 1.0 + BARY_EPS
    }

    /// Where `(x, y)` lies: `Ok(triangle)` inside the hull, else
    /// `Err((hull edge, clamped parameter along it))` of the nearest hull point.
    #[inline]
    fn locate(&self, x: f64, y: f64) -> std::result::Result<usize, (usize, f64)> {
        let p = Point::new(x, y);
        let cell = self.cell_of(x, y);
        if let Some(c) = cell {
            let g = &self.grid;
            let (s, e) = (g.tri_start[c] as usize, g.tri_start[c + 1] as usize);
            for &k in &g.tri_list[s..e] {
                if self.inside(k as usize, x, y) {
                    return Ok(k as usize);
                }
            }
        }
        let n = self.hull.len();
        let nearest = |ks: &mut dyn Iterator<Item = usize>| {
            let mut best = (f64::INFINITY, 0usize, 0.0);
            for k in ks {
                let a = self.vertices[self.hull[k]];
                let b = self.vertices[self.hull[(k + 1) % n]];
                let (d, t) = seg_dist(p, a, b);
                if d < best.0 {
                    best = (d, k, t);
                }
            }
            (best.1, best.2)
        };
        match cell {
            Some(c) if self.grid.edge_start[c] < self.grid.edge_start[c + 1] => {
                let g = &self.grid;
                let (s, e) = (g.edge_start[c] as usize, g.edge_start[c + 1] as usize);
                Err(nearest(&mut g.edge_list[s..e].iter().map(|&k| k as usize)))
            }
            _ => Err(nearest(&mut (0..n))),
        }
    }

    /// The affine map of the piece containing `(x, y)`.
    #[inline]
    fn piece(&self, x: f64, y: f64) -> [[f64; 3]; 2] {
        match self.locate(x, y) {
            Ok(k) => self.maps[k],
            Err((e, t)) => {
                let n = self.hull.len();
                if t <= 0.0 {
                    self.wedge_maps[e].m
                } else if t >= 1.0 {
                    self.wedge_maps[(e + 1) % n].m
                } else {
                    self.strip_maps[e].m
                }
            }
        }
    }

    /// Maps one point.
    #[inline]
    pub fn eval(&self, x: f64, y: f64) -> [f64; 2] {
        aff_apply(&self.piece(x, y), x, y)
    }

    /// Maps one point.
    pub fn apply(&self, p: Point) -> Point {
        let [u, v] = self.eval(p.x, p.y);
        Point::new(u, v)
    }

    /// The Jacobian at `p`: the linear part of its piece (one-sided on
    /// piece boundaries, where the map has a kink).
    pub fn jacobian(&self, p: Point) -> Matrix2<f64> {
        let m = self.piece(p.x, p.y);
        Matrix2::new(m[0][0], m[0][1], m[1][0], m[1][1])
    }

    /// Exact inversion: finds `p` with `T(p) = q` by inverting each piece's
    /// affine map and keeping the first preimage that lies in its own piece
    /// (triangles first, then outside strips, then wedges). Where the map
    /// folds, that is one of several preimages. Fails with
    /// [`Error::NotConverged`] where no piece contains a preimage.
    pub fn invert_point(&self, q: Point) -> Result<Point> {
        let tol = 1e-9;
        for (k, m) in self.maps.iter().enumerate() {
            if let Ok(inv) = (Affine2 { m: *m }).inverse() {
                let p = inv.apply(q);
                if self.inside(k, p.x, p.y) {
                    return Ok(p);
                }
            }
        }
        let n = self.hull.len();
        let scale = self
            .vertices
            .iter()
            .map(|p| p.coords.norm())
            .fold(1.0, f64::max);
        for k in 0..n {
            let a = self.vertices[self.hull[k]];
            let b = self.vertices[self.hull[(k + 1) % n]];
            if let Ok(inv) = self.strip_maps[k].inverse() {
                let p = inv.apply(q);
                let d = b - a;
                let t = (p - a).dot(&d) / d.norm_squared();
                // Outside: to the right of a → b when the hull is counter-clockwise.
                let side = d.x * (p.y - a.y) - d.y * (p.x - a.x);
                if (-tol..=1.0 + tol).contains(&t) && side <= tol * scale * d.norm() {
                    return Ok(p);
                }
            }
        }
        for k in 0..n {
            let v = self.vertices[self.hull[k]];
            let prev = v - self.vertices[self.hull[(k + n - 1) % n]];
            let next = self.vertices[self.hull[(k + 1) % n]] - v;
            if let Ok(inv) = self.wedge_maps[k].inverse() {
                let p = inv.apply(q);
                let r = p - v;
                if r.dot(&prev) >= -tol * scale * prev.norm()
                    && r.dot(&next) <= tol * scale * next.norm()
                {
                    return Ok(p);
                }
            }
        }
        Err(Error::NotConverged(format!(
            "inverting the piecewise-affine map at {}: no piece has a preimage there",
            crate::error::At(q.x, q.y, 4)
        )))
    }

    /// The fraction of the area of the hull whose triangles are flipped
    /// (negative Jacobian determinant) by the map.
    pub fn folded_hull_fraction(&self) -> f64 {
        let (mut all, mut folded) = (0.0, 0.0);
        for (t, m) in self.triangles.iter().zip(&self.maps) {
            let a = cross(
                self.vertices[t[0]],
                self.vertices[t[1]],
                self.vertices[t[2]],
            )
            .abs();
            all += a;
            if m[0][0] * m[1][1] - m[0][1] * m[1][0] <= 0.0 {
                folded += a;
            }
        }
        if all > 0.0 {
            folded / all
        } else {
            0.0
        }
    }

    /// The grid cell side, px (for tests).
    #[cfg(test)]
    fn cell(&self) -> f64 {
        self.grid.cell
    }
}

/// Twice the signed area of `a b c` (positive: counter-clockwise with y up).
fn cross(a: Point, b: Point, c: Point) -> f64 {
    (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x)
}

fn polygon_area(v: &[Point], idx: &[usize]) -> f64 {
    let n = idx.len();
    (0..n)
        .map(|k| {
            let (a, b) = (v[idx[k]], v[idx[(k + 1) % n]]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn face_like() -> (Vec<Point>, Vec<Point>) {
        let mut s = Vec::new();
        let mut d = Vec::new();
        for j in 0..5 {
            for i in 0..6 {
                let p = Point::new(
                    40.0 + i as f64 * 37.0 + (j % 2) as f64 * 9.0,
                    30.0 + j as f64 * 41.0,
                );
                s.push(p);
                d.push(Point::new(
                    1.2 * p.x + 0.1 * p.y + 8.0 * (p.y * 0.03).sin() + 3.0,
                    -0.05 * p.x + 0.95 * p.y + 6.0 * (p.x * 0.02).cos(),
                ));
            }
        }
        (s, d)
    }

    #[test]
    fn reproduces_every_anchor() {
        let (s, d) = face_like();
        let m = PiecewiseAffine::fit(&s, &d).unwrap();
        assert_eq!(m.vertices.len(), s.len());
        for (p, q) in s.iter().zip(&d) {
            assert!(
                (m.apply(*p) - q).norm() < 1e-9,
                "{p} -> {} not {q}",
                m.apply(*p)
            );
        }
    }

    #[test]
    fn continuous_across_edges_and_hull() {
        let (s, d) = face_like();
        let m = PiecewiseAffine::fit(&s, &d).unwrap();
        // Every triangle's map agrees with its neighbour's at each edge midpoint.
        for t in &m.triangles {
            for e in 0..3 {
                let (a, b) = (m.vertices[t[e]], m.vertices[t[(e + 1) % 3]]);
                let mid = Point::new((a.x + b.x) / 2.0, (a.y + b.y) / 2.0);
                let ours = m.triangles.iter().position(|x| x == t).unwrap();
                let mine = aff_apply(&m.maps[ours], mid.x, mid.y);
                // Evaluate just off the midpoint on both sides.
                let n = Point::new(-(b.y - a.y), b.x - a.x);
                let off = (n - Point::origin()) * (1e-7 / (b - a).norm());
                for q in [mid + off, mid - off] {
                    let v = m.eval(q.x, q.y);
                    assert!(
                        (v[0] - mine[0]).hypot(v[1] - mine[1]) < 1e-5,
                        "{q}: {v:?} vs {mine:?}"
                    );
                }
            }
        }
        // Continuity across strip/wedge boundaries far outside the hull:
        // a fine walk around a big circle has no jumps.
        let c = Point::new(150.0, 110.0);
        let mut prev = m.apply(c + nalgebra::Vector2::new(400.0, 0.0));
        for k in 1..=20000 {
            let a = k as f64 * std::f64::consts::TAU / 20000.0;
            let p = c + nalgebra::Vector2::new(400.0 * a.cos(), 400.0 * a.sin());
            let q = m.apply(p);
            // Step length 0.126 px, the map's Lipschitz constant is below 3.
            assert!((q - prev).norm() < 0.5, "jump at {p}: {prev} -> {q}");
            prev = q;
        }
    }

    #[test]
    fn three_points_give_the_affine_map_everywhere() {
        let s = [
            Point::new(0.0, 0.0),
            Point::new(10.0, 0.0),
            Point::new(0.0, 10.0),
        ];
        let a = Affine2 {
            m: [[1.5, 0.2, 3.0], [-0.3, 0.8, -2.0]],
        };
        let d: Vec<Point> = s.iter().map(|p| a.apply(*p)).collect();
        let m = PiecewiseAffine::fit(&s, &d).unwrap();
        for p in [
            Point::new(3.0, 3.0),
            Point::new(-50.0, 7.0),
            Point::new(80.0, 90.0),
            Point::new(5.0, -30.0),
        ] {
            assert!((m.apply(p) - a.apply(p)).norm() < 1e-9, "{p}");
            assert!((m.jacobian(p) - a.linear()).norm() < 1e-12);
        }
    }

    #[test]
    fn inverts_exactly_inside_and_outside() {
        let (s, d) = face_like();
        let m = PiecewiseAffine::fit(&s, &d).unwrap();
        for p in [
            Point::new(100.0, 100.0),
            Point::new(41.0, 31.0),
            Point::new(-100.0, 50.0),
            Point::new(500.0, -200.0),
            Point::new(150.0, 400.0),
        ] {
            let q = m.apply(p);
            let back = m.invert_point(q).unwrap();
            assert!((m.apply(back) - q).norm() < 1e-8, "{p}");
            assert!((back - p).norm() < 1e-6, "{p} -> {back}");
        }
        assert_eq!(m.folded_hull_fraction(), 0.0);
        assert!(m.cell() > 0.0);
    }

    #[test]
    fn merges_coincident_points_and_rejects_degenerate_sets() {
        let mut s = vec![
            Point::new(0.0, 0.0),
            Point::new(10.0, 0.0),
            Point::new(0.0, 10.0),
        ];
        let mut d = s.clone();
        s.push(Point::new(0.1, 0.0));
        d.push(Point::new(1.0, 0.0));
        let m = PiecewiseAffine::fit(&s, &d).unwrap();
        assert_eq!(m.merged, vec![vec![0, 3]]);
        assert_eq!(m.vertices.len(), 3);
        let line: Vec<Point> = (0..5)
            .map(|i| Point::new(i as f64, 2.0 * i as f64))
            .collect();
        assert!(matches!(
            PiecewiseAffine::fit(&line, &line),
            Err(Error::Degenerate(_))
        ));
        assert!(matches!(
            PiecewiseAffine::fit(&line[..2], &line[..2]),
            Err(Error::Degenerate(_))
        ));
        assert!(matches!(
            PiecewiseAffine::fit(&line, &line[..3]),
            Err(Error::Invalid(_))
        ));
        let nan = vec![Point::new(f64::NAN, 0.0); 3];
        assert!(matches!(
            PiecewiseAffine::fit(&nan, &nan),
            Err(Error::Invalid(_))
        ));
    }
}
