//! Backward warp: every output pixel samples the source at `map(p)`.

use super::fastmap::MapField;
use super::sample::{sample_affine_run, sample_run, Px, Src};
use super::Sampling;
use rayon::prelude::*;

/// Fills `out` (`field.width() × field.height()` pixels of `CO` channels)
/// row by row in parallel: the field gives the row's source coordinates,
/// then one monomorphised sampling loop writes the row.
pub(crate) fn warp<T: Px, const C: usize, const CO: usize>(
    src: &Src<'_, T, C>,
    field: &MapField,
    sampling: Sampling,
    out: &mut [T],
) {
    let w = field.width() as usize;
    out.par_chunks_mut(w * CO).enumerate().for_each_init(
        || (vec![0.0; w], vec![0.0; w]),
        |(xs, ys), (y, row)| {
            if let Some(line) = field.affine_row(y) {
                // Affine rows: coordinates computed inside the sampling loop.
                sample_affine_run::<T, C, CO>(src, sampling, line, xs, ys, row);
            } else {
                field.row(y as u32, xs, ys);
                sample_run::<T, C, CO>(src, sampling, xs, ys, row);
            }
        },
    );
}
