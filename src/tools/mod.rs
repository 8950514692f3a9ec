//! Image tools after the paper: one-image warps, λ animations, morphs, superimposition, landmark overlays and warped grids.
