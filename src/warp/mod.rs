//! The warp engine: backward mapping (each output pixel samples the source at
//! `T(p)`) and forward mapping (each source pixel is splatted into the
//! output), with a coverage value per output pixel (DESIGN.md §2).
//!
//! Output images carry coverage in their alpha channel: grey input gives
//! grey+alpha, colour gives RGBA, at the input's bit depth (8 or 16). A source
//! alpha channel multiplies into coverage.

use crate::error::Result;
use crate::transform::Transform;
use image::DynamicImage;

/// How the source is sampled between pixel centres.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Sampling {
    /// Nearest pixel.
    Nearest,
    /// Bilinear interpolation (the default).
    #[default]
    Bilinear,
    /// Bicubic (Catmull-Rom) interpolation.
    Bicubic,
}

/// Which way the map is fitted and applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Direction {
    /// The map goes from output to source; each output pixel samples the source.
    #[default]
    Backward,
    /// The map goes from source to output; source pixels are splatted.
    Forward,
}

/// Options of a warp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WarpOptions {
    /// Sampling of the source.
    pub sampling: Sampling,
    /// Largest error, in source pixels, that the fast evaluation of a
    /// non-affine map may make against the exact per-pixel map.
    pub max_map_error: f64,
}

impl Default for WarpOptions {
    fn default() -> Self {
        WarpOptions {
            sampling: Sampling::Bilinear,
            max_map_error: 0.01,
        }
    }
}

/// Backward warp: output pixel `p` (centre at integer coordinates) takes
/// the source value at `map(p)`. `map` goes from output to source.
pub fn warp_backward(
    _src: &DynamicImage,
    _map: &Transform,
    _width: u32,
    _height: u32,
    _opts: &WarpOptions,
) -> Result<DynamicImage> {
    todo!()
}

/// Forward warp: `map` goes from source to output; every source pixel is
/// splatted so the covered area has no holes.
pub fn warp_forward(
    _src: &DynamicImage,
    _map: &Transform,
    _width: u32,
    _height: u32,
    _opts: &WarpOptions,
) -> Result<DynamicImage> {
    todo!()
}
