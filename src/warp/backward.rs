//! Backward warp: every output pixel samples the source at `map(p)`.

use super::fastmap::MapField;
use super::sample::{sample_affine_run, sample_run, Px, Src};
use super::Sampling;
use rayon::prelude::*;

/// Fills `out` (whole rows of `field.width()` pixels of `CO` channels,
/// the first being output row `y0`) row by row, in parallel when
/// `parallel`: the field gives the row's source coordinates, then one
/// monomorphised sampling loop writes the row.
pub(crate) fn warp<T: Px, const C: usize, const CO: usize>(
    src: &Src<'_, T, C>,
    field: &MapField,
    sampling: Sampling,
    y0: usize,
    out: &mut [T],
    parallel: bool,
) {
    let w = field.width() as usize;
    let scratch = || (vec![0.0; w], vec![0.0; w]);
    let row = |(xs, ys): &mut (Vec<f64>, Vec<f64>), (i, row): (usize, &mut [T])| {
        let y = y0 + i;
        if let Some(line) = field.affine_row(y) {
            // Affine rows: coordinates computed inside the sampling loop.
            sample_affine_run::<T, C, CO>(src, sampling, line, xs, ys, row);
        } else {
            field.row(y as u32, xs, ys);
            sample_run::<T, C, CO>(src, sampling, xs, ys, row);
        }
    };
    if parallel {
        out.par_chunks_mut(w * CO)
            .enumerate()
            .for_each_init(scratch, row);
    } else {
        let mut s = scratch();
        out.chunks_mut(w * CO)
            .enumerate()
            .for_each(|r| row(&mut s, r));
    }
}
