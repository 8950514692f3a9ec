//! Warping one image by anchor points: "warp IMAGE so that SRC moves to DST".

use super::Anchors;
use crate::error::{Error, Result};
use crate::pipeline::on_canvas;
use crate::transform::{fit_merging, Model, Transform};
use crate::warp::{warp_backward, warp_forward, Direction, WarpOptions};
use image::DynamicImage;

/// How one image is warped by its anchors.
#[derive(Debug, Clone, PartialEq)]
pub struct WarpSpec {
    /// The map family and its parameters. Normalised units are resolved
    /// against the output canvas, whatever canvas they name.
    pub model: Model,
    /// Backward (sample the source) or forward (splat the source).
    pub direction: Direction,
    /// Sampling and map-evaluation accuracy.
    pub opts: WarpOptions,
    /// Output canvas; `None` keeps the input's size.
    pub size: Option<(u32, u32)>,
    /// Radial-basis anchors closer than this (px, in the map's domain) are
    /// merged into one at their mean, their targets averaged and their
    /// λ and σ as [`crate::transform::Merged::checked_params`] gives them; 0 merges
    /// exact duplicates only, a negative distance nothing (coincident
    /// anchors are then an error).
    pub merge_distance: f64,
}

impl WarpSpec {
    /// Backward bilinear warp with `model` on the input's canvas.
    pub fn new(model: Model) -> Self {
        WarpSpec {
            model,
            direction: Direction::Backward,
            opts: WarpOptions::default(),
            size: None,
            merge_distance: 0.0,
        }
    }
}

/// Fits the map that warps an image so that `anchors.src` moves to
/// `anchors.dst` on a `w × h` output canvas: DST → SRC for backward
/// mapping, SRC → DST for forward mapping, with normalised units resolved
/// against `w × h`. `merge_distance` as in [`WarpSpec`].
pub fn fit_warp(
    anchors: &Anchors,
    model: &Model,
    direction: Direction,
    w: u32,
    h: u32,
    merge_distance: f64,
) -> Result<Transform> {
    let model = on_canvas(model, w as f64, h as f64);
    let (domain, target) = match direction {
        Direction::Backward => (&anchors.dst, &anchors.src),
        Direction::Forward => (&anchors.src, &anchors.dst),
    };
    Ok(fit_merging(&model, domain, target, Some(merge_distance))?.0)
}

/// Warps `img` so that `anchors.src` moves to `anchors.dst`: the output
/// pixel at `DST_i` shows what was at `SRC_i`. The output carries coverage
/// in alpha (see [`crate::warp`]); it is the input's size unless
/// `spec.size` says otherwise.
pub fn warp_image(img: &DynamicImage, anchors: &Anchors, spec: &WarpSpec) -> Result<DynamicImage> {
    let (w, h) = spec.size.unwrap_or((img.width(), img.height()));
    if w == 0 || h == 0 {
        return Err(Error::Invalid(format!("output canvas {w}×{h} is empty")));
    }
    let map = fit_warp(
        anchors,
        &spec.model,
        spec.direction,
        w,
        h,
        spec.merge_distance,
    )?;
    warp_with(img, &map, spec.direction, w, h, &spec.opts)
}

/// Warps `img` through an already fitted `map` (output → source for
/// backward, source → output for forward) onto `w × h`.
pub fn warp_with(
    img: &DynamicImage,
    map: &Transform,
    direction: Direction,
    w: u32,
    h: u32,
    opts: &WarpOptions,
) -> Result<DynamicImage> {
    match direction {
        Direction::Backward => warp_backward(img, map, w, h, opts),
        Direction::Forward => warp_forward(img, map, w, h, opts),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::landmarks::Point;
    use crate::transform::{Kernel, PerAnchor, RbfParams, Units};

    fn tps() -> Model {
        Model::Rbf(RbfParams {
            kernel: Kernel::ThinPlate,
            sigma: PerAnchor::Global(0.1),
            lambda: PerAnchor::Global(0.0),
            units: Units::Normalized { w: 1.0, h: 1.0 },
        })
    }

    fn square() -> Anchors {
        let src = vec![
            Point::new(10.0, 10.0),
            Point::new(50.0, 10.0),
            Point::new(10.0, 50.0),
            Point::new(50.0, 50.0),
            Point::new(30.0, 30.0),
        ];
        let mut dst = src.clone();
        dst[4] = Point::new(34.0, 27.0);
        Anchors::new(src, dst).unwrap()
    }

    #[test]
    fn backward_map_goes_from_dst_to_src_and_forward_the_other_way() {
        let a = square();
        let b = fit_warp(&a, &tps(), Direction::Backward, 64, 64, 0.0).unwrap();
        let f = fit_warp(&a, &tps(), Direction::Forward, 64, 64, 0.0).unwrap();
        for (s, d) in a.src.iter().zip(&a.dst) {
            assert!((b.apply(*d) - s).norm() < 1e-8);
            assert!((f.apply(*s) - d).norm() < 1e-8);
        }
    }

    #[test]
    fn merging_makes_coincident_anchors_fittable() {
        let mut a = square();
        a.dst.push(Point::new(34.0, 27.0));
        a.src.push(Point::new(30.0, 31.0));
        // Not merged (a negative distance), the pair is refused; 0 merges
        // exact duplicates, and the merged anchor goes to the mean of its
        // two targets.
        assert!(fit_warp(&a, &tps(), Direction::Backward, 64, 64, -1.0).is_err());
        for tol in [0.0, 0.5] {
            let m = fit_warp(&a, &tps(), Direction::Backward, 64, 64, tol).unwrap();
            assert!((m.apply(Point::new(34.0, 27.0)) - Point::new(30.0, 30.5)).norm() < 1e-8);
        }
    }

    #[test]
    fn empty_canvas_is_an_error() {
        let img = DynamicImage::new_rgb8(8, 8);
        let mut spec = WarpSpec::new(Model::Affine);
        spec.size = Some((0, 8));
        assert!(warp_image(&img, &square(), &spec).is_err());
    }
}
