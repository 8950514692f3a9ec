//! Composites: the coverage-weighted mean of aligned images,
//! `Σ coverage·value / Σ coverage`, streamed one image at a time.
