//! Image tools after the paper: one-image warps, λ animations, morphs,
//! superimposition, landmark overlays and warped grids, and the figures of
//! Arad, Dyn, Reisfeld & Yeshurun (1994) made with them.
//!
//! All tools share the warp semantics of [`warp_image`]: "warp IMAGE so that
//! the SRC points move to DST" — the output pixel at `DST_i` shows what was
//! at `SRC_i`. Backward mapping fits the map DST → SRC and samples the
//! source; forward mapping fits SRC → DST and splats. Normalised units
//! (λ, σ, c) are resolved against the output canvas, so the same parameters
//! give the same picture on a 300 px and a 3000 px image.

pub mod anchors;
pub mod animate;
pub mod blend;
pub mod figures;
pub mod grid;
pub mod image_warp;
pub mod morph;
pub mod overlay;

pub use anchors::Anchors;
pub use animate::{write_animation, write_frames, Sweep};
pub use blend::{blend, flatten};
pub use image_warp::{fit_warp, warp_image, WarpSpec};
