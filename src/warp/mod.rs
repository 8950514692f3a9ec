//! The warp engine: backward mapping (each output pixel samples the source at
//! `T(p)`) and forward mapping (each source pixel is splatted into the
//! output), with a coverage value per output pixel (DESIGN.md §2).
//!
//! Output images carry coverage in their alpha channel: grey input gives
//! grey+alpha, colour gives RGBA, at the input's bit depth (8 or 16):
//! L8, La8 → La8; Rgb8, Rgba8 → Rgba8; L16, La16 → La16; Rgb16, Rgba16 →
//! Rgba16. Floating-point images (and any other colour type) are converted
//! to Rgba16 first (values clamped to `[0, 1]`) and give Rgba16. A source
//! alpha channel multiplies into coverage: output alpha = coverage × source
//! alpha, rounded, and pixels whose output alpha is 0 are all zero.
//!
//! Sources with alpha are resampled premultiplied (the `premul` module): α·colour
//! and α are interpolated and the colour is divided by the result, so that
//! the colour stored under transparent pixels (invisible there, often green,
//! black or white) does not fringe the partially transparent pixels along a
//! transparency edge, nor a composite weighted by alpha. Fully opaque
//! sources, sources without alpha and nearest sampling (which blends no
//! pixels) sample the source as it is. An 8-bit colour premultiplied at
//! alpha `a` is exact to about `127.5 / a` levels.
//!
//! Coverage of an output pixel whose source position is `(sx, sy)` on a
//! `w × h` source is `c(sx, w) · c(sy, h)`, with
//! `c(s, n) = clamp(2 · min(s + ½, n − ½ − s), 0, 1)`: 1 between the
//! outermost pixel centres (`0 ≤ s ≤ n − 1`), a linear ramp to 0 across the
//! outer half pixel (an antialiased border), and 0 outside the pixel area
//! `[−½, n − ½]`. Samples near the border clamp their taps to the edge.
//!
//! Maps are evaluated by [`fastmap::MapField`]: exactly for affine maps,
//! and from an adaptive interpolation grid within
//! [`WarpOptions::max_map_error`] for radial-basis maps and compositions.
//! Rows (backward) or bands of rows (forward) are processed in parallel with
//! rayon; results do not depend on the number of threads. A prepared
//! [`Backward`] warp also renders any band of rows on the calling thread,
//! for callers that consume the output as it comes (the pipeline adds each
//! band into the composite, and never holds a whole canvas of a face).

mod backward;
pub mod fastmap;
mod forward;
mod kernels;
mod premul;
mod sample;

pub use fastmap::{jacobian_determinants, map_error, FieldStats, MapField};

use crate::error::{Error, Result};
use crate::transform::Transform;
use image::{DynamicImage, ImageBuffer, Pixel};
use sample::{Px, Src};
use std::borrow::Cow;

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
/// the source value at `map(p)`. `map` goes from output to source. The
/// output is `width × height` with coverage in alpha (see the module
/// documentation). Fails with [`Error::Invalid`] on an empty source or
/// canvas, invalid options, or an inconsistent map.
pub fn warp_backward(
    src: &DynamicImage,
    map: &Transform,
    width: u32,
    height: u32,
    opts: &WarpOptions,
) -> Result<DynamicImage> {
    Backward::new(src, map, width, height, opts)?.render()
}

/// A backward warp with its map prepared, which renders the whole canvas
/// or any band of its rows: a caller that consumes the output band by band
/// (the pipeline adding into a composite) never holds, writes or zeroes a
/// whole canvas. Every band equals the same rows of [`render`](Self::render).
pub struct Backward<'a> {
    /// The source as sampled: premultiplied where `premultiplied`.
    src: Cow<'a, DynamicImage>,
    premultiplied: bool,
    field: MapField,
    sampling: Sampling,
    height: u32,
}

impl<'a> Backward<'a> {
    /// Prepares the warp of `src` by `map` (output → source) onto a
    /// `width × height` canvas, as [`warp_backward`] does, with the same
    /// errors.
    pub fn new(
        src: &'a DynamicImage,
        map: &Transform,
        width: u32,
        height: u32,
        opts: &WarpOptions,
    ) -> Result<Self> {
        check_sizes(src, width, height)?;
        let field = MapField::new(map, width, height, opts)?;
        // Once per warp, not per band.
        let (src, premultiplied) = premul::prepare(src, opts.sampling)?;
        Ok(Backward {
            src,
            premultiplied,
            field,
            sampling: opts.sampling,
            height,
        })
    }

    /// The whole canvas, its rows rendered in parallel.
    pub fn render(&self) -> Result<DynamicImage> {
        self.render_reusing(None)
    }

    /// [`render`](Self::render) into the buffer of `previous` (typically
    /// the last canvas a warp of the same size rendered), which is
    /// overwritten: a backward warp writes every pixel, so a recycled
    /// buffer is neither freed, zeroed nor faulted in again. An image of
    /// another subpixel type than the output's is dropped. Same result as
    /// `render`.
    pub fn render_reusing(&self, previous: Option<DynamicImage>) -> Result<DynamicImage> {
        render(
            &self.src,
            self.premultiplied,
            Job::Backward(&self.field),
            self.sampling,
            0..self.height,
            true,
            previous,
        )
    }

    /// Output rows `rows` (clipped to the canvas) as an image of the
    /// canvas width, rendered on the calling thread: bands are meant to be
    /// consumed as they come, by a caller that runs images in parallel.
    pub fn render_rows(&self, rows: std::ops::Range<u32>) -> Result<DynamicImage> {
        self.render_rows_reusing(rows, None)
    }

    /// [`render_rows`](Self::render_rows) into the buffer of `previous`
    /// (typically the band rendered before), which is overwritten: a
    /// backward warp writes every pixel, so a recycled buffer is neither
    /// freed nor zeroed again. An image of another subpixel type than the
    /// output's is dropped. Same result as `render_rows`.
    pub fn render_rows_reusing(
        &self,
        rows: std::ops::Range<u32>,
        previous: Option<DynamicImage>,
    ) -> Result<DynamicImage> {
        let rows = rows.start.min(self.height)..rows.end.min(self.height);
        render(
            &self.src,
            self.premultiplied,
            Job::Backward(&self.field),
            self.sampling,
            rows,
            false,
            previous,
        )
    }
}

/// Forward warp: `map` goes from source to output; every source pixel is
/// splatted so the covered area has no holes. The source pixel area is cut
/// into triangles between pixel centres (and a ring half a pixel outside
/// them); each mapped triangle is rasterised, sampling the source at the
/// exact inverse of the triangle's affine map with `opts.sampling`. Where
/// the map folds, the triangle last in source row order wins. Coverage is as
/// for [`warp_backward`]. `opts.max_map_error` bounds the error of the
/// mapped vertices, evaluated on the source canvas.
pub fn warp_forward(
    src: &DynamicImage,
    map: &Transform,
    width: u32,
    height: u32,
    opts: &WarpOptions,
) -> Result<DynamicImage> {
    check_sizes(src, width, height)?;
    let field = MapField::new(map, src.width(), src.height(), opts)?;
    let (src, premultiplied) = premul::prepare(src, opts.sampling)?;
    render(
        &src,
        premultiplied,
        Job::Forward(&field, width),
        opts.sampling,
        0..height,
        true,
        None,
    )
}

fn check_sizes(src: &DynamicImage, width: u32, height: u32) -> Result<()> {
    if src.width() == 0 || src.height() == 0 {
        return Err(Error::Invalid(format!(
            "source image is {}×{}; it has no pixels",
            src.width(),
            src.height()
        )));
    }
    if width == 0 || height == 0 {
        return Err(Error::Invalid(format!(
            "output canvas is {width}×{height}; both sides must be > 0"
        )));
    }
    Ok(())
}

/// Which warp to run, with its map prepared.
#[derive(Clone, Copy)]
enum Job<'a> {
    Backward(&'a MapField),
    /// The field and the output width (splatting needs the whole canvas).
    Forward(&'a MapField, u32),
}

impl Job<'_> {
    fn width(&self) -> u32 {
        match self {
            Job::Backward(f) => f.width(),
            Job::Forward(_, w) => *w,
        }
    }
}

/// Renders output rows `rows` of `job` on `src` (all rows in parallel when
/// `parallel`), monomorphised on the source's channel type and count, into
/// the buffer of `previous` when it has the output's subpixel type (only
/// for backward jobs, which write every pixel). `premultiplied`: `src` is
/// [`premul::premultiplied`]'s copy, and the output is divided back.
fn render(
    src: &DynamicImage,
    premultiplied: bool,
    job: Job<'_>,
    sampling: Sampling,
    rows: std::ops::Range<u32>,
    parallel: bool,
    previous: Option<DynamicImage>,
) -> Result<DynamicImage> {
    use DynamicImage as D;
    let (w, h) = (job.width(), rows.end.saturating_sub(rows.start));
    let previous = previous.filter(|_| matches!(job, Job::Backward(_)));
    let (mut u8s, mut u16s) = (Vec::new(), Vec::new());
    match previous {
        Some(D::ImageLumaA8(b)) => u8s = b.into_raw(),
        Some(D::ImageRgba8(b)) => u8s = b.into_raw(),
        Some(D::ImageLumaA16(b)) => u16s = b.into_raw(),
        Some(D::ImageRgba16(b)) => u16s = b.into_raw(),
        _ => {}
    }
    let r = Rows {
        y0: rows.start,
        h,
        parallel,
        job,
        sampling,
        premultiplied,
    };
    // One arm per source type: (output variant, subpixel, C, CO, buffer).
    macro_rules! warp_into {
        ($out:ident, $t:ty, $c:literal, $co:literal, $img:expr, $buf:ident) => {{
            let img = $img;
            let v =
                r.run::<$t, $c, $co>(img.as_raw(), img.dimensions(), std::mem::take(&mut $buf))?;
            D::$out(buffer(w, h, v)?)
        }};
    }
    Ok(match src {
        D::ImageLuma8(b) => warp_into!(ImageLumaA8, u8, 1, 2, b, u8s),
        D::ImageLumaA8(b) => warp_into!(ImageLumaA8, u8, 2, 2, b, u8s),
        D::ImageRgb8(b) => warp_into!(ImageRgba8, u8, 3, 4, b, u8s),
        D::ImageRgba8(b) => warp_into!(ImageRgba8, u8, 4, 4, b, u8s),
        D::ImageLuma16(b) => warp_into!(ImageLumaA16, u16, 1, 2, b, u16s),
        D::ImageLumaA16(b) => warp_into!(ImageLumaA16, u16, 2, 2, b, u16s),
        D::ImageRgb16(b) => warp_into!(ImageRgba16, u16, 3, 4, b, u16s),
        D::ImageRgba16(b) => warp_into!(ImageRgba16, u16, 4, 4, b, u16s),
        // Float (and future) colour types: through 16-bit RGBA.
        other => warp_into!(ImageRgba16, u16, 4, 4, &other.to_rgba16(), u16s),
    })
}

/// One render request: `h` output rows from `y0`.
struct Rows<'a> {
    y0: u32,
    h: u32,
    parallel: bool,
    job: Job<'a>,
    sampling: Sampling,
    /// The source is premultiplied (it has alpha): divide the output back.
    premultiplied: bool,
}

impl Rows<'_> {
    /// Runs the warp into `out`, resized to the rows (reused as it is when
    /// it has their size: a backward warp overwrites every value).
    fn run<T: Px, const C: usize, const CO: usize>(
        &self,
        data: &[T],
        (sw, sh): (u32, u32),
        mut out: Vec<T>,
    ) -> Result<Vec<T>> {
        let (sw, sh) = (sw as usize, sh as usize);
        let data = data
            .get(..sw * sh * C)
            .ok_or_else(|| Error::Invalid(format!("source buffer too short for {sw}×{sh}×{C}")))?;
        let w = self.job.width();
        let len = (w as usize)
            .checked_mul(self.h as usize)
            .and_then(|n| n.checked_mul(CO))
            .ok_or_else(|| Error::Invalid(format!("output canvas {w}×{} is too large", self.h)))?;
        let premultiplied = self.premultiplied && C == CO;
        let src = Src::<T, C>::new(data, sw, sh).premultiplied(premultiplied);
        if out.len() != len || matches!(self.job, Job::Forward(..)) {
            if out.capacity() < len {
                crate::mem::check_fits(
                    (len * std::mem::size_of::<T>()) as u64,
                    &format!("a {w}×{} warped image", self.h),
                )?;
            }
            out.clear(); // then all zeros, which forward splatting needs
            crate::mem::resize_for_overwrite(&mut out, len);
        }
        match self.job {
            Job::Backward(field) => backward::warp::<T, C, CO>(
                &src,
                field,
                self.sampling,
                self.y0 as usize,
                &mut out,
                self.parallel,
            ),
            Job::Forward(field, _) => {
                forward::warp::<T, C, CO>(&src, field, self.sampling, w as usize, &mut out)
            }
        }
        if premultiplied {
            premul::unpremultiply::<T, CO>(&mut out, self.parallel);
        }
        Ok(out)
    }
}

fn buffer<P: Pixel>(
    w: u32,
    h: u32,
    v: Vec<P::Subpixel>,
) -> Result<ImageBuffer<P, Vec<P::Subpixel>>> {
    ImageBuffer::from_raw(w, h, v)
        .ok_or_else(|| Error::Invalid(format!("output buffer does not fit {w}×{h}")))
}
