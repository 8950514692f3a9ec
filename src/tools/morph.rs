//! Morphing between two faces with their landmarks, as WebMorph users make
//! continua: at `t` both images are warped onto the shape
//! `(1 − t)·A + t·B` and their colours mixed `(1 − t) : t`.

use super::blend::blend;
use super::image_warp::{fit_warp, warp_with};
use super::Anchors;
use crate::error::{Error, Result};
use crate::landmarks::{Point, Shape};
use crate::transform::Model;
use crate::warp::{Direction, WarpOptions};
use image::DynamicImage;

/// Two faces to morph between, in the same pixel frame.
#[derive(Debug, Clone)]
pub struct MorphPair<'a> {
    /// Face A (shown at `t = 0`).
    pub a: &'a DynamicImage,
    /// A's landmarks.
    pub la: &'a Shape,
    /// Face B (shown at `t = 1`).
    pub b: &'a DynamicImage,
    /// B's landmarks, in the same scheme as A's.
    pub lb: &'a Shape,
}

/// The landmarks at `t`: `(1 − t)·la + t·lb`.
pub fn shape_at(la: &Shape, lb: &Shape, t: f64) -> Shape {
    Shape::new(
        la.points
            .iter()
            .zip(&lb.points)
            .map(|(p, q)| Point::from(p.coords * (1.0 - t) + q.coords * t))
            .collect(),
    )
}

/// The morph at `t ∈ [0, 1]` on a `w × h` canvas, by `model` (normalised
/// units resolved on the canvas). Landmarks closer than `merge_distance`
/// px at `t` are merged (the FRL scheme's closed lips coincide). The output
/// is RGBA with alpha = the blended coverage.
pub fn morph(
    pair: &MorphPair<'_>,
    t: f64,
    model: &Model,
    w: u32,
    h: u32,
    opts: &WarpOptions,
    merge_distance: f64,
) -> Result<DynamicImage> {
    if pair.la.len() != pair.lb.len() {
        return Err(Error::Invalid(format!(
            "face A has {} landmarks and face B {}: they must be the same scheme",
            pair.la.len(),
            pair.lb.len()
        )));
    }
    if !(0.0..=1.0).contains(&t) {
        return Err(Error::Invalid(format!("morph t = {t} is outside [0, 1]")));
    }
    let mid = shape_at(pair.la, pair.lb, t);
    let warp_to_mid = |img: &DynamicImage, l: &Shape| -> Result<DynamicImage> {
        let anchors = Anchors::new(l.points.clone(), mid.points.clone())?;
        let map = fit_warp(&anchors, model, Direction::Backward, w, h, merge_distance)?;
        warp_with(img, &map, Direction::Backward, w, h, opts)
    };
    let wa = warp_to_mid(pair.a, pair.la)?;
    let wb = warp_to_mid(pair.b, pair.lb)?;
    blend(&[wa, wb], Some(&[1.0 - t, t]))
}
