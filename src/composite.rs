//! Composites: the coverage-weighted mean of aligned images,
//! `Σ coverage·value / Σ coverage`, streamed one image at a time.
//!
//! Sums are exact integers: every value and coverage (alpha) is first put
//! on the 16-bit scale (8-bit values × 257, so that 8- and 16-bit inputs mix),
//! and [`Accumulator`] adds the products `alpha · value` into `u64` per pixel
//! and channel, and `alpha` into a `u64` per pixel. Integer addition is
//! associative, so the composite is bit-identical whatever the order of the
//! images, the way they are split over [`Accumulator::merge`]d workers, and
//! the number of threads. A `u64` holds the sums of more than 4·10⁹ images.
//!
//! 8-bit images (what the warp writes) are first summed on the 8-bit scale
//! in `u32`, four lanes per pixel (`Σ a·r, Σ a·g, Σ a·b, Σ a`), which halves
//! the memory traffic of each addition and vectorises. Each lane times
//! 257² (or 257 for coverage) is the 16-bit-scale sum exactly, so these
//! narrow sums are folded into the `u64` ones, with no rounding, before
//! 65 536 images could overflow them and whenever the sums are read.
//!
//! [`Accumulator::finish`] gives a 16-bit image (RGB or grey); to save 8 bits
//! use [`Accumulator::finish_8bit`] (rounded, `v8 = round(v16 / 257)`). The
//! `image` crate's `save` writes either as PNG; JPEG needs the 8-bit one.

use crate::error::{Error, Result};
use image::{DynamicImage, ImageBuffer, Luma, Rgb};
use rayon::prelude::*;
use std::borrow::Cow;
use std::sync::Mutex;

/// What uncovered pixels (coverage sum 0) of a composite become.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Background {
    /// A fixed colour on the 16-bit scale (`[r, g, b]`; a grey composite
    /// uses its Rec. 709 luma, `0.2126 r + 0.7152 g + 0.0722 b`, rounded).
    Color([u16; 3]),
    /// The mean of the composite's values over the covered pixels that
    /// have an uncovered 4-neighbour inside the canvas (the rim of the
    /// covered area), so the background continues the face's border colour.
    /// Black where nothing is covered.
    MeanBorder,
}

/// A running coverage-weighted sum of aligned images on one canvas.
#[derive(Debug, Clone)]
pub struct Accumulator {
    width: u32,
    height: u32,
    channels: usize,
    /// `Σ alpha·value` per pixel and channel, both on the 16-bit scale.
    sums: Vec<u64>,
    /// `Σ alpha` per pixel, 65535 per fully covering image.
    cov: Vec<u64>,
    /// 8-bit images not yet folded into `sums` and `cov`: per pixel
    /// `channels + 1` lanes, `Σ a·v` per channel then `Σ a`, on the 8-bit
    /// scale. Empty until the first 8-bit image.
    narrow: Vec<u32>,
    /// Images summed in `narrow`.
    narrow_count: u32,
    /// Whether `sums` and `cov` may hold anything: until then their pages
    /// are never touched (a zeroed allocation costs no memory), which keeps
    /// an accumulator of 8-bit images at one narrow canvas of sums.
    wide_used: bool,
    /// An RGBA8 image held back from the narrow sums (canvas size; empty
    /// until an image is held), so that it and the next one go in with
    /// one pass over the sums (see [`ImageBands`]).
    held: Vec<u8>,
    /// Whether `held` is a complete image: counted, not yet summed.
    held_full: bool,
    count: usize,
}

/// Equal when the folded sums are: where an image was summed (narrow or
/// wide) does not matter.
impl PartialEq for Accumulator {
    fn eq(&self, other: &Self) -> bool {
        let (a, b) = (self.folded(), other.folded());
        (a.width, a.height, a.channels, a.count) == (b.width, b.height, b.channels, b.count)
            && a.sums == b.sums
            && a.cov == b.cov
    }
}

impl Eq for Accumulator {}

/// Accumulators shared by parallel workers. Each [`add`](Pool::add) takes
/// one out (or makes one), adds with no lock held (the add runs in
/// parallel itself and may steal work that needs this pool), and puts it
/// back; [`drain_into`](Pool::drain_into) merges them into one total.
/// Integer sums make the total independent of which worker added what.
#[derive(Debug)]
pub struct Pool {
    width: u32,
    height: u32,
    channels: usize,
    accs: Mutex<Vec<Accumulator>>,
}

impl Pool {
    /// An empty pool of `width × height` accumulators with `channels`
    /// channels (see [`Accumulator::new`]). Fails as that does, and when
    /// one accumulator per worker thread (the most a pool makes) would not
    /// fit in the memory available ([`crate::mem::check_fits`]): once, up
    /// front, not at every face.
    pub fn new(width: u32, height: u32, channels: usize) -> Result<Self> {
        Accumulator::check(width, height, channels)?;
        // What an accumulator of 8-bit images touches: narrow sums and a
        // held image.
        let touched = (width as u64 * height as u64) * (4 * (channels as u64 + 1) + 4);
        let workers = rayon::current_num_threads() as u64;
        crate::mem::check_fits(
            touched * workers,
            &format!("a {width}×{height} composite on {workers} worker threads"),
        )?;
        Ok(Pool {
            width,
            height,
            channels,
            accs: Mutex::new(Vec::new()),
        })
    }

    fn poisoned() -> Error {
        Error::Invalid("a worker panicked".into())
    }

    /// Adds one image (see [`Accumulator::add`]) into one of the pool's
    /// accumulators.
    pub fn add(&self, img: &DynamicImage) -> Result<()> {
        self.with(|acc| acc.add(img))
    }

    /// Runs `f` on one of the pool's accumulators, taken out for the time
    /// (made when none is free). `f` should not wait on parallel work that
    /// may run another `with` of this pool: while it holds one accumulator,
    /// that would make another.
    pub fn with<R>(&self, f: impl FnOnce(&mut Accumulator) -> Result<R>) -> Result<R> {
        let taken = self.accs.lock().map_err(|_| Self::poisoned())?.pop();
        let mut acc = match taken {
            Some(a) => a,
            None => Accumulator::new(self.width, self.height, self.channels)?,
        };
        let r = f(&mut acc);
        self.accs.lock().map_err(|_| Self::poisoned())?.push(acc);
        r
    }

    /// Merges every accumulator of the pool into `total` (which becomes the
    /// first one when it is `None`), leaving the pool empty.
    pub fn drain_into(&self, total: &mut Option<Accumulator>) -> Result<()> {
        let drained: Vec<Accumulator> = self
            .accs
            .lock()
            .map_err(|_| Self::poisoned())?
            .drain(..)
            .collect();
        for mut a in drained {
            // A total holds no image back: it is what checkpoints write.
            a.flush_held();
            match total {
                None => *total = Some(a),
                Some(t) => t.merge(a)?,
            }
        }
        Ok(())
    }

    /// The merged total of everything added, [settled](Accumulator::settle);
    /// `None` when nothing was.
    pub fn total(&self) -> Result<Option<Accumulator>> {
        let mut t = None;
        self.drain_into(&mut t)?;
        if let Some(a) = &mut t {
            a.settle();
        }
        Ok(t)
    }
}

/// One image being added to an [`Accumulator`] band by band (from
/// [`Accumulator::start_image`]): [`push`](Self::push) its bands of rows
/// top to bottom, then [`finish`](Self::finish) counts it. Push only
/// bands that are ready: an image left unfinished is partly in the sums.
///
/// RGBA8 images (what the warp writes) added to a colour composite go in
/// pairs: the first is held back whole, and the second's bands are added
/// together with the held rows, so that each pass over the narrow sums (16
/// bytes per pixel, read and written) serves two images; the held copy
/// costs 4 bytes per pixel written and read once. Readers of the sums add
/// a held image first, so the sums are the same either way.
#[derive(Debug)]
pub struct ImageBands<'a> {
    acc: &'a mut Accumulator,
    next_row: u32,
    narrow: bool,
    mode: BandMode,
}

/// How the bands of an image are added (decided by its first band).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum BandMode {
    /// No band yet.
    Unknown,
    /// Added alone (not RGBA8, or not a colour composite).
    Alone,
    /// Copied into the accumulator's held image.
    Hold,
    /// Added together with the held image's same rows.
    Pair,
    /// Finished or dropped: nothing more to do.
    Settled,
}

impl ImageBands<'_> {
    /// Adds the next rows of the image: `band` has the canvas width and
    /// at most the rows left, and the pixel type of the image's first
    /// band. Fails with [`Error::Invalid`] otherwise, adding nothing.
    pub fn push(&mut self, band: &DynamicImage) -> Result<()> {
        let (w, h) = (self.acc.width, self.acc.height);
        if band.width() != w || band.height() > h - self.next_row {
            return Err(Error::Invalid(format!(
                "a band of {}×{} rows from row {} does not fit the {w}×{h} composite canvas",
                band.width(),
                band.height(),
                self.next_row
            )));
        }
        let rgba = match band {
            DynamicImage::ImageRgba8(b) if self.acc.channels == 3 => Some(b.as_raw()),
            _ => None,
        };
        let mode = match (self.mode, rgba.is_some()) {
            (BandMode::Unknown, true) if self.acc.held_full => BandMode::Pair,
            (BandMode::Unknown, true) => BandMode::Hold,
            (BandMode::Unknown, false) => {
                self.acc.flush_held();
                BandMode::Alone
            }
            (BandMode::Alone, false) => BandMode::Alone,
            (m, true) if m != BandMode::Alone => m,
            _ => {
                return Err(Error::Invalid(format!(
                    "the band from row {} is not of the pixel type of the image's first band",
                    self.next_row
                )))
            }
        };
        self.mode = mode;
        let (y0, rows) = (self.next_row as usize, band.height() as usize);
        match (mode, rgba) {
            (BandMode::Hold, Some(px)) => {
                let held = self.acc.held_rows(y0, rows);
                held.copy_from_slice(&px[..held.len()]);
            }
            (BandMode::Pair, Some(px)) => self.acc.add_pair(y0, rows, px),
            _ => self.narrow |= self.acc.add_band(self.next_row, band),
        }
        self.next_row += band.height();
        Ok(())
    }

    /// Counts the image. Fails with [`Error::Invalid`] when its bands did
    /// not reach the canvas's last row (the rows pushed stay in the sums).
    pub fn finish(mut self) -> Result<()> {
        let (rows, h) = (self.next_row, self.acc.height);
        self.settle();
        self.acc.count += 1;
        if rows != h {
            return Err(Error::Invalid(format!(
                "an image added in bands stopped at row {rows} of {h}"
            )));
        }
        Ok(())
    }

    /// Puts what was pushed where it belongs, once: a complete image to be
    /// paired stays held; anything else is in the narrow sums, counted
    /// there (against their overflow), with a held image this one was
    /// paired with complete.
    fn settle(&mut self) {
        let (rows, h) = (self.next_row as usize, self.acc.height as usize);
        let acc = &mut *self.acc;
        match self.mode {
            BandMode::Hold if rows == h => acc.held_full = true,
            BandMode::Hold => {
                acc.add_held(0..rows);
                acc.narrow_count += 1;
            }
            BandMode::Pair => {
                // The held image's rows this one did not reach, alone.
                acc.add_held(rows..h);
                acc.held_full = false;
                acc.narrow_count += 2;
            }
            BandMode::Alone if self.narrow => acc.narrow_count += 1,
            BandMode::Alone | BandMode::Unknown | BandMode::Settled => {}
        }
        self.mode = BandMode::Settled;
    }
}

/// An image dropped unfinished (its producer failed) stays partly in the
/// sums, uncounted, and never leaves a held image half paired.
impl Drop for ImageBands<'_> {
    fn drop(&mut self) {
        self.settle();
    }
}

/// Tag at the start of a checkpointed accumulator.
const ACC_MAGIC: &[u8; 8] = b"FNACC001";

/// Full scale of the 16-bit values and coverage.
const FULL: u64 = 65535;

/// 8-bit images summed in `u32` before they are folded: 65 536 · 255² < 2³².
const NARROW_MAX: u32 = 65536;

impl Accumulator {
    /// An empty accumulator for `width × height` images with 1 (grey) or
    /// 3 (RGB) channels. Fails with [`Error::Invalid`] for another channel
    /// count, an empty canvas, or one too large for the memory available
    /// ([`crate::mem::check_fits`]).
    pub fn new(width: u32, height: u32, channels: usize) -> Result<Self> {
        Self::check(width, height, channels)?;
        let n = width as usize * height as usize;
        Ok(Accumulator {
            width,
            height,
            channels,
            sums: vec![0; n * channels],
            cov: vec![0; n],
            narrow: Vec::new(),
            narrow_count: 0,
            held: Vec::new(),
            held_full: false,
            wide_used: false,
            count: 0,
        })
    }

    /// The errors of [`Accumulator::new`], without allocating.
    fn check(width: u32, height: u32, channels: usize) -> Result<()> {
        if channels != 1 && channels != 3 {
            return Err(Error::Invalid(format!(
                "a composite has 1 or 3 channels, not {channels}"
            )));
        }
        if width == 0 || height == 0 {
            return Err(Error::Invalid(format!(
                "composite canvas is {width}×{height}; both sides must be > 0"
            )));
        }
        let n = width as usize * height as usize;
        // The wide sums, the narrow ones and a held image: the wide ones
        // stay untouched for 8-bit images, but an allocation that large
        // would abort, not fail.
        let per_px = 8 * (channels + 1) + 4 * (channels + 1) + 4;
        crate::mem::check_fits(
            n as u64 * per_px as u64,
            &format!("a {width}×{height} composite"),
        )
    }

    /// Canvas width in px.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Canvas height in px.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Channels of the composite (1 or 3).
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Number of images added (including those of merged accumulators).
    pub fn count(&self) -> usize {
        self.count
    }

    /// `Σ coverage` per pixel, row-major, with 65535 for one image that
    /// covers the pixel fully.
    pub fn coverage_sum(&self) -> Vec<u64> {
        if self.held_full {
            return self.folded().coverage_sum();
        }
        (0..self.cov.len()).map(|p| self.cov_at(p)).collect()
    }

    /// The folded sum of channel `c` at pixel `p`: its wide sum plus its
    /// narrow one times 257², what folding would store. Wide sums never
    /// used are not read (their pages stay untouched). Excludes a held
    /// image: callers fold first when `held_full`.
    #[inline]
    fn sum_at(&self, p: usize, c: usize) -> u64 {
        let nc = self.channels;
        (if self.wide_used {
            self.sums[p * nc + c]
        } else {
            0
        }) + if self.narrow_count > 0 {
            257 * 257 * self.narrow[p * (nc + 1) + c] as u64
        } else {
            0
        }
    }

    /// The folded coverage of pixel `p`, as [`sum_at`](Self::sum_at) (the
    /// narrow coverage counts 257 times).
    #[inline]
    fn cov_at(&self, p: usize) -> u64 {
        let nc = self.channels;
        (if self.wide_used { self.cov[p] } else { 0 })
            + if self.narrow_count > 0 {
                257 * self.narrow[p * (nc + 1) + nc] as u64
            } else {
                0
            }
    }

    /// Adds one aligned image whose alpha channel is its coverage (as the
    /// warp writes it); an image without alpha covers every pixel. 8- and
    /// 16-bit images of any channel layout are accepted: grey goes into
    /// every channel of an RGB composite, colour into a grey composite
    /// through the `image` crate's luma conversion, and floating-point
    /// images through 16 bits. Fails with [`Error::Invalid`] when the image
    /// is not the canvas size.
    pub fn add(&mut self, img: &DynamicImage) -> Result<()> {
        if img.width() != self.width || img.height() != self.height {
            return Err(Error::Invalid(format!(
                "image is {}×{} but the composite canvas is {}×{}",
                img.width(),
                img.height(),
                self.width,
                self.height
            )));
        }
        let mut adding = self.start_image();
        adding.push(img)?;
        adding.finish()
    }

    /// Starts adding one image band by band, top to bottom, so that no
    /// whole canvas of it need exist (the pipeline adds each band of rows
    /// as the warp renders it). The sums are those of [`add`](Self::add)
    /// with the whole image.
    pub fn start_image(&mut self) -> ImageBands<'_> {
        // Room for a pair (the held image and this one).
        if self.narrow_count + 2 > NARROW_MAX {
            self.fold();
        }
        ImageBands {
            acc: self,
            next_row: 0,
            narrow: false,
            mode: BandMode::Unknown,
        }
    }

    /// Makes the narrow sums on first use.
    fn ensure_narrow(&mut self) {
        if self.narrow.is_empty() {
            let lanes = self.channels + 1;
            self.narrow = crate::mem::zeroed(self.width as usize * self.height as usize * lanes);
        }
    }

    /// Rows `y0..y0 + rows` of the held image (made on first use).
    fn held_rows(&mut self, y0: usize, rows: usize) -> &mut [u8] {
        let w = self.width as usize;
        if self.held.is_empty() {
            self.held = crate::mem::zeroed(w * self.height as usize * 4);
        }
        &mut self.held[y0 * w * 4..(y0 + rows) * w * 4]
    }

    /// Adds the RGBA8 rows `px` (from row `y0`, `rows` of them) and the held
    /// image's same rows into the narrow sums, in one pass.
    fn add_pair(&mut self, y0: usize, rows: usize, px: &[u8]) {
        let w = self.width as usize;
        self.ensure_narrow();
        let span = y0 * w * 4..(y0 + rows) * w * 4;
        add_rows_pair(&mut self.narrow[span.clone()], &self.held[span], px, w);
    }

    /// Adds the held image's rows `rows` alone into the narrow sums.
    fn add_held(&mut self, rows: std::ops::Range<usize>) {
        if rows.is_empty() {
            return;
        }
        let w = self.width as usize;
        self.ensure_narrow();
        let span = rows.start * w * 4..rows.end * w * 4;
        add_rows_narrow::<4, 3, 4>(&mut self.narrow[span.clone()], &self.held[span], w);
    }

    /// Adds a complete held image, if any, into the narrow sums (folding
    /// them first when they are full).
    fn flush_held(&mut self) {
        if !self.held_full {
            return;
        }
        if self.narrow_count == NARROW_MAX {
            self.fold_narrow();
        }
        self.add_held(0..self.height as usize);
        self.narrow_count += 1;
        self.held_full = false;
    }

    /// Adds the rows of `band` from canvas row `y0`; returns whether they
    /// went into the narrow sums.
    fn add_band(&mut self, y0: u32, band: &DynamicImage) -> bool {
        use DynamicImage as D;
        match (self.channels, band) {
            (_, D::ImageLuma8(b)) => self.add_narrow::<1>(y0, b.as_raw()),
            (_, D::ImageLumaA8(b)) => self.add_narrow::<2>(y0, b.as_raw()),
            (_, D::ImageLuma16(b)) => self.add_raw::<u16, 1>(y0, b.as_raw(), 1),
            (_, D::ImageLumaA16(b)) => self.add_raw::<u16, 2>(y0, b.as_raw(), 1),
            (3, D::ImageRgb8(b)) => self.add_narrow::<3>(y0, b.as_raw()),
            (3, D::ImageRgba8(b)) => self.add_narrow::<4>(y0, b.as_raw()),
            (3, D::ImageRgb16(b)) => self.add_raw::<u16, 3>(y0, b.as_raw(), 1),
            (3, D::ImageRgba16(b)) => self.add_raw::<u16, 4>(y0, b.as_raw(), 1),
            (3, other) => self.add_raw::<u16, 4>(y0, other.to_rgba16().as_raw(), 1),
            (_, other) => self.add_raw::<u16, 2>(y0, other.to_luma_alpha16().as_raw(), 1),
        }
    }

    /// Adds rows of a raw image of `C` channels (alpha last when `C` is 2
    /// or 4) from canvas row `y0`; `scale` puts values on the 16-bit scale.
    fn add_raw<T: Copy + Into<u64> + Sync, const C: usize>(
        &mut self,
        y0: u32,
        data: &[T],
        scale: u64,
    ) -> bool {
        let w = self.width as usize;
        let (nc, p0) = (self.channels, y0 as usize * w);
        self.wide_used = true;
        let (sums, cov) = (&mut self.sums[p0 * nc..], &mut self.cov[p0..]);
        match nc {
            1 => add_rows::<T, C, 1>(sums, cov, data, w, scale),
            _ => add_rows::<T, C, 3>(sums, cov, data, w, scale),
        }
        false
    }

    /// Adds rows of an 8-bit image of `C` channels (alpha last when `C` is
    /// 2 or 4) from canvas row `y0` into the narrow sums.
    fn add_narrow<const C: usize>(&mut self, y0: u32, data: &[u8]) -> bool {
        let w = self.width as usize;
        let lanes = self.channels + 1;
        self.ensure_narrow();
        let narrow = &mut self.narrow[y0 as usize * w * lanes..];
        match self.channels {
            1 => add_rows_narrow::<C, 1, 2>(narrow, data, w),
            _ => add_rows_narrow::<C, 3, 4>(narrow, data, w),
        }
        true
    }

    /// Adds a held image, then moves the narrow sums into the wide ones.
    fn fold(&mut self) {
        self.flush_held();
        self.fold_narrow();
    }

    /// Moves the narrow sums into the wide ones (exactly: each narrow lane
    /// times 257², or 257 for coverage, is its 16-bit-scale sum).
    fn fold_narrow(&mut self) {
        if self.narrow_count == 0 {
            return;
        }
        let (nc, w) = (self.channels, self.width as usize);
        let fresh = !self.wide_used;
        fold_narrow(&self.narrow, nc, w, &mut self.sums, &mut self.cov, fresh);
        self.wide_used = true;
        self.narrow.fill(0);
        self.narrow_count = 0;
    }

    /// Adds a held image into the sums and frees its buffer. Call it once
    /// no more images will be added. The narrow sums stay as they are:
    /// [`finish`](Self::finish) reads them together with the wide ones, so
    /// folding them into a fresh wide canvas first (32 MB of new pages for
    /// 1024² RGB, then read back) would only cost time.
    pub fn settle(&mut self) {
        self.flush_held();
        self.held = Vec::new();
    }

    /// `self` with every narrow sum folded in (a copy only when some are
    /// pending).
    fn folded(&self) -> Cow<'_, Accumulator> {
        if self.narrow_count == 0 && !self.held_full {
            Cow::Borrowed(self)
        } else {
            let mut a = self.clone();
            a.fold();
            Cow::Owned(a)
        }
    }

    /// Adds the sums of `other` (same canvas and channels) into `self`, so
    /// that workers can each fill one accumulator. Fails with
    /// [`Error::Invalid`] when the canvases or channels differ.
    pub fn merge(&mut self, mut other: Accumulator) -> Result<()> {
        if (other.width, other.height, other.channels) != (self.width, self.height, self.channels) {
            return Err(Error::Invalid(format!(
                "cannot merge a {}×{}×{} composite into a {}×{}×{} one",
                other.width, other.height, other.channels, self.width, self.height, self.channels
            )));
        }
        other.flush_held();
        if other.wide_used {
            self.wide_used = true;
            self.sums
                .par_iter_mut()
                .zip(other.sums.par_iter())
                .for_each(|(a, b)| *a += b);
            self.cov
                .par_iter_mut()
                .zip(other.cov.par_iter())
                .for_each(|(a, b)| *a += b);
        }
        // Narrow sums stay narrow while they fit, so that a total of 8-bit
        // images holds one narrow canvas, not a wide one.
        if other.narrow_count > 0 {
            if self.narrow_count + other.narrow_count <= NARROW_MAX {
                if self.narrow.is_empty() {
                    self.narrow = other.narrow;
                } else {
                    self.narrow
                        .par_iter_mut()
                        .zip(other.narrow.par_iter())
                        .for_each(|(a, b)| *a += b);
                }
                self.narrow_count += other.narrow_count;
            } else {
                let (nc, w) = (self.channels, self.width as usize);
                let fresh = !self.wide_used;
                fold_narrow(&other.narrow, nc, w, &mut self.sums, &mut self.cov, fresh);
                self.wide_used = true;
            }
        }
        self.count += other.count;
        Ok(())
    }

    /// Writes the exact sums (for checkpoints that `--resume` reads back):
    /// a magic tag, the canvas, the count, then every sum as little-endian u64.
    pub fn write_to(&self, w: &mut impl std::io::Write) -> std::io::Result<()> {
        if self.held_full {
            // Rare (a checkpoint between the two images of a pair): a copy.
            return self.folded().write_to(w);
        }
        w.write_all(ACC_MAGIC)?;
        for v in [
            self.width as u64,
            self.height as u64,
            self.channels as u64,
            self.count as u64,
        ] {
            w.write_all(&v.to_le_bytes())?;
        }
        // The folded sums, computed as they are written (no copy).
        let mut buf = Vec::with_capacity(8 * 4096);
        let mut put = |v: u64, buf: &mut Vec<u8>| -> std::io::Result<()> {
            buf.extend_from_slice(&v.to_le_bytes());
            if buf.len() >= 8 * 4096 {
                w.write_all(buf)?;
                buf.clear();
            }
            Ok(())
        };
        for p in 0..self.cov.len() {
            for c in 0..self.channels {
                put(self.sum_at(p, c), &mut buf)?;
            }
        }
        for p in 0..self.cov.len() {
            put(self.cov_at(p), &mut buf)?;
        }
        w.write_all(&buf)
    }

    /// Reads sums written by [`Accumulator::write_to`].
    pub fn read_from(r: &mut impl std::io::Read) -> Result<Self> {
        let bad = |m: &str| Error::Invalid(format!("composite checkpoint: {m}"));
        let mut tag = [0u8; 8];
        r.read_exact(&mut tag).map_err(|_| bad("truncated"))?;
        if &tag != ACC_MAGIC {
            return Err(bad("not a facenorm checkpoint"));
        }
        let mut word = || -> Result<u64> {
            let mut b = [0u8; 8];
            r.read_exact(&mut b).map_err(|_| bad("truncated"))?;
            Ok(u64::from_le_bytes(b))
        };
        let (w, h, c, count) = (word()?, word()?, word()?, word()?);
        if w > 65_536 || h > 65_536 {
            return Err(bad("canvas out of range"));
        }
        let mut acc = Accumulator::new(w as u32, h as u32, c as usize)?;
        acc.count = count as usize;
        acc.wide_used = true;
        let mut buf = vec![0u8; 8 * 4096];
        for dst in [&mut acc.sums, &mut acc.cov] {
            for chunk in dst.chunks_mut(4096) {
                let bytes = &mut buf[..8 * chunk.len()];
                r.read_exact(bytes).map_err(|_| bad("truncated"))?;
                for (v, b) in chunk.iter_mut().zip(bytes.chunks_exact(8)) {
                    let mut a = [0u8; 8];
                    a.copy_from_slice(b);
                    *v = u64::from_le_bytes(a);
                }
            }
        }
        Ok(acc)
    }

    /// The composite on the 16-bit scale: each covered pixel is
    /// `round(Σ alpha·value / Σ alpha)`, each uncovered one the background.
    /// RGB16 for a 3-channel accumulator, L16 for a grey one.
    pub fn finish(&self, background: Background) -> DynamicImage {
        if self.held_full {
            // An image still held back (read between the two of a pair):
            // a folded copy, which holds none.
            return self.folded().finish(background);
        }
        let nc = self.channels;
        let w = self.width as usize;
        let n = w * self.height as usize;
        let mut out = crate::mem::zeroed::<u16>(n * nc);
        // 1 where a pixel is covered: the background's rim and fill read
        // it, not the sums again.
        let mut mask = vec![0u8; n];
        if !self.wide_used && self.narrow_count > 0 {
            // The usual case (at most 65 536 images, none resumed from
            // wide sums): the narrow sums alone, read in order, row by row.
            out.par_chunks_mut(w * nc)
                .zip(mask.par_chunks_mut(w))
                .zip(self.narrow.par_chunks(w * (nc + 1)))
                .for_each(|((o, m), s)| {
                    for ((op, mp), sp) in o.chunks_exact_mut(nc).zip(m).zip(s.chunks_exact(nc + 1))
                    {
                        let cp = 257 * u64::from(sp[nc]);
                        if mean_into(op, cp, |c| 257 * 257 * u64::from(sp[c])) {
                            *mp = 1;
                        }
                    }
                });
        } else {
            out.par_chunks_mut(w * nc)
                .zip(mask.par_chunks_mut(w))
                .enumerate()
                .for_each(|(y, (o, m))| {
                    for (x, (op, mp)) in o.chunks_exact_mut(nc).zip(m).enumerate() {
                        let p = y * w + x;
                        if mean_into(op, self.cov_at(p), |c| self.sum_at(p, c)) {
                            *mp = 1;
                        }
                    }
                });
        }
        if mask.contains(&0) {
            let bg = self.background_value(background, &out, &mask);
            out.par_chunks_mut(w * nc)
                .zip(mask.par_chunks(w))
                .for_each(|(o, m)| {
                    for (op, _) in o.chunks_exact_mut(nc).zip(m).filter(|(_, &c)| c == 0) {
                        op.copy_from_slice(&bg[..nc]);
                    }
                });
        }
        let (wu, hu) = (self.width, self.height);
        let img = if nc == 3 {
            ImageBuffer::<Rgb<u16>, _>::from_raw(wu, hu, out).map(DynamicImage::ImageRgb16)
        } else {
            ImageBuffer::<Luma<u16>, _>::from_raw(wu, hu, out).map(DynamicImage::ImageLuma16)
        };
        // The buffer has exactly width × height × channels values by construction.
        img.unwrap_or_else(|| DynamicImage::new_rgb16(wu, hu))
    }

    /// [`finish`](Self::finish) rounded to 8 bits: RGB8 or L8.
    pub fn finish_8bit(&self, background: Background) -> DynamicImage {
        let img = match self.finish(background) {
            DynamicImage::ImageRgb16(b) => {
                let v = b.as_raw().iter().map(|&x| to_8bit(x)).collect();
                ImageBuffer::<Rgb<u8>, _>::from_raw(self.width, self.height, v)
                    .map(DynamicImage::ImageRgb8)
            }
            DynamicImage::ImageLuma16(b) => {
                let v = b.as_raw().iter().map(|&x| to_8bit(x)).collect();
                ImageBuffer::<Luma<u8>, _>::from_raw(self.width, self.height, v)
                    .map(DynamicImage::ImageLuma8)
            }
            _ => None,
        };
        img.unwrap_or_else(|| DynamicImage::new_rgb8(self.width, self.height))
    }

    /// The mean coverage per pixel, `Σ coverage / count`, as a 16-bit grey
    /// image (65535 = covered by every image); black before any image.
    pub fn coverage_image(&self) -> DynamicImage {
        let n = self.count.max(1) as u64;
        let v = self
            .coverage_sum()
            .into_iter()
            .map(|c| ((c + n / 2) / n).min(FULL) as u16)
            .collect();
        ImageBuffer::<Luma<u16>, _>::from_raw(self.width, self.height, v)
            .map(DynamicImage::ImageLuma16)
            .unwrap_or_else(|| DynamicImage::new_luma16(self.width, self.height))
    }

    /// The background colour (channels of the composite) for `background`,
    /// given the finished covered values `out` and the coverage `mask`
    /// (non-zero: covered).
    fn background_value(&self, background: Background, out: &[u16], mask: &[u8]) -> [u16; 3] {
        let nc = self.channels;
        match background {
            Background::Color(c) => {
                if nc == 3 {
                    c
                } else {
                    let l = (2126 * c[0] as u64 + 7152 * c[1] as u64 + 722 * c[2] as u64 + 5000)
                        / 10000;
                    [l as u16; 3]
                }
            }
            Background::MeanBorder => {
                let (w, h) = (self.width as usize, self.height as usize);
                let covered = |x: usize, y: usize| mask[y * w + x] != 0;
                // Row by row in parallel; integer sums, so the order of
                // the reduction does not matter.
                let (sum, n) = (0..h)
                    .into_par_iter()
                    .map(|y| {
                        let mut sum = [0u64; 3];
                        let mut n = 0u64;
                        for x in 0..w {
                            if !covered(x, y) {
                                continue;
                            }
                            let rim = (x > 0 && !covered(x - 1, y))
                                || (x + 1 < w && !covered(x + 1, y))
                                || (y > 0 && !covered(x, y - 1))
                                || (y + 1 < h && !covered(x, y + 1));
                            if rim {
                                let p = &out[(y * w + x) * nc..(y * w + x + 1) * nc];
                                for (s, &v) in sum.iter_mut().zip(p) {
                                    *s += v as u64;
                                }
                                n += 1;
                            }
                        }
                        (sum, n)
                    })
                    .reduce(
                        || ([0u64; 3], 0u64),
                        |(a, m), (b, k)| ([a[0] + b[0], a[1] + b[1], a[2] + b[2]], m + k),
                    );
                if n == 0 {
                    return [0; 3];
                }
                let m = sum.map(|s| ((s + n / 2) / n) as u16);
                if nc == 3 {
                    m
                } else {
                    [m[0]; 3]
                }
            }
        }
    }
}

/// Writes into `out` the rounded means `round(sum(c) / cov)` of a pixel
/// with coverage `cov` (folded scale) and channel sums `sum`; `false`, and
/// nothing written, for an uncovered pixel.
///
/// One float division per channel: a 64-bit `div` takes ~40 cycles on the
/// cores measured, a float one ~5 in a pipeline, and a composite needs one
/// per pixel and channel. Exact while `n + d < 2⁵³` for `⌊n / d⌋`: then
/// `n / d` lies at least `1/d` below the next integer, more than half an
/// ulp, so it cannot round up to it. Means are at most 65535, so `n` stays
/// below `2¹⁶ · cov`, and `cov < 2³⁶` (below a million images) suffices.
#[inline(always)]
fn mean_into(out: &mut [u16], cov: u64, sum: impl Fn(usize) -> u64) -> bool {
    if cov == 0 {
        return false;
    }
    let half = cov / 2;
    // Sums above the full scale (only a damaged checkpoint holds them)
    // give 65535 on both paths rather than wrapping.
    let cap = 65535u64.saturating_mul(cov).saturating_add(half);
    if cov < 1 << 36 {
        // Through i64: x86 converts signed integers in one instruction,
        // unsigned ones (before AVX-512) in several.
        let d = (cov as i64) as f64;
        for (c, o) in out.iter_mut().enumerate() {
            let n = sum(c).saturating_add(half).min(cap);
            *o = ((n as i64) as f64 / d) as u16;
        }
    } else {
        for (c, o) in out.iter_mut().enumerate() {
            *o = (sum(c).saturating_add(half).min(cap) / cov) as u16;
        }
    }
    true
}

/// `round(v / 257)`: the 8-bit value nearest a 16-bit one.
#[inline]
fn to_8bit(v: u16) -> u8 {
    ((v as u32 + 128) / 257) as u8
}

/// Adds narrow sums (`nc + 1` lanes per pixel, 8-bit scale) into wide
/// ones exactly: each value lane times 257², the coverage lane times 257.
/// `fresh` wide sums (all zero, never touched) are written, not added to,
/// so that their pages are never read first (see [`crate::mem::zeroed`]).
fn fold_narrow(
    narrow: &[u32],
    nc: usize,
    w: usize,
    sums: &mut [u64],
    cov: &mut [u64],
    fresh: bool,
) {
    sums.par_chunks_mut(w * nc)
        .zip(cov.par_chunks_mut(w))
        .zip(narrow.par_chunks(w * (nc + 1)))
        .for_each(|((s, c), n)| {
            for ((sp, cp), np) in s.chunks_exact_mut(nc).zip(c).zip(n.chunks_exact(nc + 1)) {
                for (sv, nv) in sp.iter_mut().zip(np) {
                    let v = 257 * 257 * *nv as u64;
                    *sv = if fresh { v } else { *sv + v };
                }
                let v = 257 * np[nc] as u64;
                *cp = if fresh { v } else { *cp + v };
            }
        });
}

/// Adds rows of an 8-bit `C`-channel image into narrow sums of `L = NC + 1`
/// lanes per pixel. No branch on alpha: adding a zero product is cheaper
/// than testing for it, and the fixed lane count lets the loop vectorise.
///
/// Sequential on purpose: workers add while holding an accumulator taken
/// from a [`Pool`], and a parallel loop here would let a worker steal
/// another image's task, find the pool empty and make one more accumulator
/// (measured: +20% peak memory over 408 faces). Images run in parallel
/// across workers instead.
fn add_rows_narrow<const C: usize, const NC: usize, const L: usize>(
    narrow: &mut [u32],
    data: &[u8],
    w: usize,
) {
    let has_alpha = C == 2 || C == 4;
    let colour = C >= 3;
    narrow
        .chunks_mut(w * L)
        .zip(data.chunks(w * C))
        .for_each(|(s, d)| {
            #[cfg(target_arch = "x86_64")]
            if C == 4 && L == 4 && crate::simd::avx2() {
                // SAFETY: the CPU has AVX2 (checked just above).
                unsafe { avx2::add_rgba_rows(s, [d]) };
                return;
            }
            for (sp, px) in s.chunks_exact_mut(L).zip(d.chunks_exact(C)) {
                let a = if has_alpha { px[C - 1] as u32 } else { 255 };
                for k in 0..NC {
                    sp[k] += px[if colour { k } else { 0 }] as u32 * a;
                }
                sp[NC] += a;
            }
        });
}

/// [`add_rows_narrow`] of two RGBA8 images `a` and `b` at once (rows of
/// `w` pixels into four-lane sums): one pass over the sums for both.
fn add_rows_pair(narrow: &mut [u32], a: &[u8], b: &[u8], w: usize) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        for ((s, ra), rb) in narrow
            .chunks_mut(w * 4)
            .zip(a.chunks(w * 4))
            .zip(b.chunks(w * 4))
        {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { avx2::add_rgba_rows(s, [ra, rb]) };
        }
        return;
    }
    add_rows_narrow::<4, 3, 4>(narrow, a, w);
    add_rows_narrow::<4, 3, 4>(narrow, b, w);
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    //! The narrow addition of RGBA8 rows with AVX2, four pixels per step.
    use std::arch::x86_64::*;

    /// `sums[4p..4p + 4] += [r·a, g·a, b·a, a]` for every pixel `p` of
    /// each RGBA8 row of `rows` (the products fit 16 bits: 255² < 2¹⁶):
    /// each sum lane is loaded and stored once for all `N` rows.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn add_rgba_rows<const N: usize>(sums: &mut [u32], rows: [&[u8]; N]) {
        let n = rows.iter().fold(sums.len() / 4, |n, r| n.min(r.len() / 4));
        // Per pixel of 16-bit lanes [r g b a]: the multiplier [a a a 1].
        let spread = _mm256_setr_epi8(
            6, 7, 6, 7, 6, 7, -128, -128, 14, 15, 14, 15, 14, 15, -128, -128, 6, 7, 6, 7, 6, 7,
            -128, -128, 14, 15, 14, 15, 14, 15, -128, -128,
        );
        let one = _mm256_setr_epi16(0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1);
        let sp = sums.as_mut_ptr();
        let mut i = 0;
        while i + 4 <= n {
            // SAFETY: i + 4 ≤ n, so 16 bytes of each row at 4i and 16 lanes
            // of `sums` at 4i are in bounds.
            unsafe {
                let (mut lo, mut hi) = (_mm256_setzero_si256(), _mm256_setzero_si256());
                for r in &rows {
                    let v = _mm256_cvtepu8_epi16(_mm_loadu_si128(r.as_ptr().add(4 * i).cast()));
                    let m = _mm256_or_si256(_mm256_shuffle_epi8(v, spread), one);
                    let prod = _mm256_mullo_epi16(v, m);
                    lo = _mm256_add_epi32(lo, _mm256_cvtepu16_epi32(_mm256_castsi256_si128(prod)));
                    hi = _mm256_add_epi32(
                        hi,
                        _mm256_cvtepu16_epi32(_mm256_extracti128_si256::<1>(prod)),
                    );
                }
                let s0 = sp.add(4 * i).cast::<__m256i>();
                let s1 = sp.add(4 * i + 8).cast::<__m256i>();
                _mm256_storeu_si256(s0, _mm256_add_epi32(_mm256_loadu_si256(s0), lo));
                _mm256_storeu_si256(s1, _mm256_add_epi32(_mm256_loadu_si256(s1), hi));
            }
            i += 4;
        }
        for px in rows {
            for p in i..n {
                let a = px[4 * p + 3] as u32;
                for k in 0..3 {
                    sums[4 * p + k] += px[4 * p + k] as u32 * a;
                }
                sums[4 * p + 3] += a;
            }
        }
    }
}

/// Adds rows of a `C`-channel image into `NC`-channel sums (sequential, as
/// [`add_rows_narrow`] is).
fn add_rows<T: Copy + Into<u64> + Sync, const C: usize, const NC: usize>(
    sums: &mut [u64],
    cov: &mut [u64],
    data: &[T],
    w: usize,
    scale: u64,
) {
    let has_alpha = C == 2 || C == 4;
    let colour = C >= 3;
    sums.chunks_mut(w * NC)
        .zip(cov.chunks_mut(w))
        .zip(data.chunks(w * C))
        .for_each(|((s, c), d)| {
            for ((sp, cp), px) in s
                .chunks_exact_mut(NC)
                .zip(c.iter_mut())
                .zip(d.chunks_exact(C))
            {
                let a = if has_alpha {
                    px[C - 1].into() * scale
                } else {
                    FULL
                };
                if a == 0 {
                    continue;
                }
                *cp += a;
                for (k, sv) in sp.iter_mut().enumerate() {
                    let v: u64 = px[if colour { k } else { 0 }].into() * scale;
                    *sv += v * a;
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{LumaA, Rgba};

    fn rgba8(w: u32, h: u32, f: impl Fn(u32, u32) -> [u8; 4]) -> DynamicImage {
        DynamicImage::ImageRgba8(ImageBuffer::from_fn(w, h, |x, y| Rgba(f(x, y))))
    }

    #[test]
    fn rejects_bad_channels_and_sizes() {
        assert!(matches!(Accumulator::new(4, 4, 2), Err(Error::Invalid(_))));
        assert!(Accumulator::new(0, 4, 3).is_err());
        let mut a = Accumulator::new(4, 4, 3).unwrap();
        let e = a.add(&rgba8(5, 4, |_, _| [0; 4])).unwrap_err();
        assert!(e.to_string().contains("5×4"), "{e}");
        assert_eq!(a.count(), 0);
        assert!(a.merge(Accumulator::new(4, 4, 1).unwrap()).is_err());
    }

    #[test]
    fn weighted_mean_of_two_half_covered_images() {
        let mut a = Accumulator::new(3, 2, 3).unwrap();
        // Alpha 128 and 64 (8-bit): weights 2:1.
        a.add(&rgba8(3, 2, |_, _| [200, 0, 30, 128])).unwrap();
        a.add(&rgba8(3, 2, |_, _| [50, 255, 30, 64])).unwrap();
        let out = a.finish(Background::Color([0; 3])).into_rgb16();
        let want = |v1: f64, v2: f64| ((2.0 * v1 + v2) / 3.0 * 257.0).round() as u16;
        assert_eq!(
            out.get_pixel(1, 1).0,
            [want(200.0, 50.0), want(0.0, 255.0), 30 * 257]
        );
        assert_eq!(a.coverage_sum()[0], 192 * 257);
        assert_eq!(a.count(), 2);
        assert_eq!(
            a.finish_8bit(Background::Color([0; 3]))
                .into_rgb8()
                .get_pixel(0, 0)
                .0,
            [150, 85, 30]
        );
    }

    #[test]
    fn background_colour_and_mean_border() {
        let mut a = Accumulator::new(4, 3, 3).unwrap();
        // Columns 1 and 2 covered, with values 10 and 20 (× 257), rows alike.
        a.add(&rgba8(4, 3, |x, _| {
            if x == 1 || x == 2 {
                [10 * x as u8, 0, 0, 255]
            } else {
                [99, 99, 99, 0]
            }
        }))
        .unwrap();
        let out = a.finish(Background::Color([1, 2, 3])).into_rgb16();
        assert_eq!(out.get_pixel(0, 0).0, [1, 2, 3]);
        assert_eq!(out.get_pixel(3, 2).0, [1, 2, 3]);
        assert_eq!(out.get_pixel(2, 1).0, [20 * 257, 0, 0]);
        let out = a.finish(Background::MeanBorder).into_rgb16();
        // Every covered pixel borders an uncovered one: mean of 10 and 20.
        assert_eq!(out.get_pixel(0, 1).0, [15 * 257, 0, 0]);
        // Nothing covered: black.
        let empty = Accumulator::new(2, 2, 1).unwrap();
        assert_eq!(
            empty
                .finish(Background::MeanBorder)
                .into_luma16()
                .get_pixel(1, 1)
                .0,
            [0]
        );
        assert_eq!(
            empty
                .finish(Background::Color([65535, 0, 0]))
                .into_luma16()
                .get_pixel(0, 0)
                .0,
            [13933]
        );
    }

    #[test]
    fn mixed_depths_and_layouts() {
        let mut a = Accumulator::new(2, 1, 3).unwrap();
        a.add(&DynamicImage::ImageLumaA8(ImageBuffer::from_fn(
            2,
            1,
            |_, _| LumaA([100, 255]),
        )))
        .unwrap();
        a.add(&DynamicImage::ImageRgb16(ImageBuffer::from_fn(
            2,
            1,
            |_, _| Rgb([100 * 257, 0, 65535]),
        )))
        .unwrap();
        let out = a.finish(Background::MeanBorder).into_rgb16();
        assert_eq!(out.get_pixel(0, 0).0, [100 * 257, 50 * 257, 45618]);
        let mut g = Accumulator::new(2, 1, 1).unwrap();
        g.add(&rgba8(2, 1, |_, _| [255, 255, 255, 255])).unwrap();
        assert_eq!(
            g.finish(Background::MeanBorder)
                .into_luma16()
                .get_pixel(1, 0)
                .0,
            [65535]
        );
        assert_eq!(g.coverage_image().into_luma16().get_pixel(0, 0).0, [65535]);
    }

    #[test]
    fn order_and_merge_do_not_change_the_result() {
        let imgs: Vec<DynamicImage> = (0..7u32)
            .map(|k| {
                rgba8(5, 4, move |x, y| {
                    [
                        (x * 37 + k * 11) as u8,
                        (y * 53 + k) as u8,
                        (k * 29) as u8,
                        ((x + y + k) * 31 % 256) as u8,
                    ]
                })
            })
            .collect();
        let mut fwd = Accumulator::new(5, 4, 3).unwrap();
        for i in &imgs {
            fwd.add(i).unwrap();
        }
        let mut rev = Accumulator::new(5, 4, 3).unwrap();
        for i in imgs.iter().rev() {
            rev.add(i).unwrap();
        }
        let mut a = Accumulator::new(5, 4, 3).unwrap();
        let mut b = Accumulator::new(5, 4, 3).unwrap();
        for (k, i) in [3usize, 0, 6, 1, 5, 2, 4].iter().enumerate() {
            (if k % 2 == 0 { &mut a } else { &mut b })
                .add(&imgs[*i])
                .unwrap();
        }
        b.merge(a).unwrap();
        assert_eq!(fwd, rev);
        assert_eq!(fwd, b);
        assert_eq!(b.count(), 7);
        assert_eq!(
            fwd.finish(Background::MeanBorder),
            b.finish(Background::MeanBorder)
        );
    }

    #[test]
    fn bands_add_what_the_whole_image_adds() {
        let (w, h) = (13u32, 11u32);
        let imgs = [
            rgba8(w, h, |x, y| {
                [(x * 19) as u8, (y * 23) as u8, 7, ((x + y) * 12) as u8]
            }),
            DynamicImage::ImageRgb16(ImageBuffer::from_fn(w, h, |x, y| {
                Rgb([x as u16 * 4000, y as u16 * 5000, 300])
            })),
        ];
        let (mut whole, mut banded) = (
            Accumulator::new(w, h, 3).unwrap(),
            Accumulator::new(w, h, 3).unwrap(),
        );
        for img in &imgs {
            whole.add(img).unwrap();
            let mut adding = banded.start_image();
            for (y0, n) in [(0, 4), (4, 1), (5, 6)] {
                adding.push(&img.crop_imm(0, y0, w, n)).unwrap();
            }
            adding.finish().unwrap();
        }
        assert_eq!(whole, banded);
        assert_eq!(banded.count(), 2);

        // A band that does not fit adds nothing; an unfinished image says so.
        let mut adding = banded.start_image();
        let e = adding.push(&rgba8(w + 1, 2, |_, _| [1; 4])).unwrap_err();
        assert!(e.to_string().contains("does not fit"), "{e}");
        adding.push(&rgba8(w, 10, |_, _| [1; 4])).unwrap();
        let e = adding.push(&rgba8(w, 2, |_, _| [1; 4])).unwrap_err();
        assert!(e.to_string().contains("from row 10"), "{e}");
        let e = adding.finish().unwrap_err();
        assert!(e.to_string().contains("stopped at row 10 of 11"), "{e}");
    }

    #[test]
    fn paired_rgba8_images_sum_as_if_added_alone() {
        let (w, h) = (9u32, 5u32);
        let to16 = |i: &DynamicImage| DynamicImage::ImageRgba16(i.to_rgba16());
        let imgs: Vec<DynamicImage> = (0..7u32)
            .map(|k| {
                rgba8(w, h, move |x, y| {
                    [
                        (x * 31 + k * 17) as u8,
                        (y * 47 + k) as u8,
                        (k * 29) as u8,
                        ((x + 2 * y) * 13 + k * 7) as u8,
                    ]
                })
            })
            .collect();
        // The reference: the same images at 16 bits, never held or narrow.
        let mut want = Accumulator::new(w, h, 3).unwrap();
        for img in &imgs {
            want.add(&to16(img)).unwrap();
        }
        // Whole and banded, an odd count (the last one stays held).
        let mut got = Accumulator::new(w, h, 3).unwrap();
        for (k, img) in imgs.iter().enumerate() {
            if k % 3 == 0 {
                got.add(img).unwrap();
            } else {
                let mut adding = got.start_image();
                adding.push(&img.crop_imm(0, 0, w, 2)).unwrap();
                adding.push(&img.crop_imm(0, 2, w, 3)).unwrap();
                adding.finish().unwrap();
            }
        }
        assert!(got.held_full);
        assert_eq!((got.count(), &got), (7, &want));
        assert_eq!(got.coverage_sum(), want.coverage_sum());
        // A checkpoint taken while an image is held reads back equal.
        let mut bytes = Vec::new();
        got.write_to(&mut bytes).unwrap();
        assert_eq!(Accumulator::read_from(&mut bytes.as_slice()).unwrap(), want);
        // A pool's drained total holds nothing back (checkpoints write it).
        let pool = Pool::new(w, h, 3).unwrap();
        for img in &imgs {
            pool.add(img).unwrap();
        }
        let mut total = None;
        pool.drain_into(&mut total).unwrap();
        let total = total.unwrap();
        assert!(!total.held_full);
        assert_eq!(total, want);
        // A 16-bit image between adds the held one first.
        let mut mixed = Accumulator::new(w, h, 3).unwrap();
        mixed.add(&imgs[0]).unwrap();
        mixed.add(&to16(&imgs[1])).unwrap();
        for img in &imgs[2..] {
            mixed.add(img).unwrap();
        }
        assert_eq!(mixed, want);
        // Two workers that each hold an image merge exactly.
        let (mut a, mut b) = (
            Accumulator::new(w, h, 3).unwrap(),
            Accumulator::new(w, h, 3).unwrap(),
        );
        for (k, img) in imgs[..6].iter().enumerate() {
            if k < 3 { &mut a } else { &mut b }.add(img).unwrap();
        }
        assert!(a.held_full && b.held_full);
        a.merge(b).unwrap();
        a.add(&imgs[6]).unwrap();
        assert_eq!(a, want);
        assert_eq!(
            a.finish(Background::MeanBorder),
            want.finish(Background::MeanBorder)
        );
        // Images dropped unfinished, as the first or the second of a
        // pair, leave their pushed rows in and the held image whole, as
        // unfinished 16-bit images (added alone) do.
        let (mut p, mut q) = (
            Accumulator::new(w, h, 3).unwrap(),
            Accumulator::new(w, h, 3).unwrap(),
        );
        for (k, img) in imgs[..4].iter().enumerate() {
            if k % 2 == 0 {
                p.add(img).unwrap();
                q.add(&to16(img)).unwrap();
            } else {
                p.start_image().push(&img.crop_imm(0, 0, w, 2)).unwrap();
                q.start_image()
                    .push(&to16(img).crop_imm(0, 0, w, 2))
                    .unwrap();
            }
        }
        p.start_image().push(&imgs[4].crop_imm(0, 0, w, 3)).unwrap();
        q.start_image()
            .push(&to16(&imgs[4]).crop_imm(0, 0, w, 3))
            .unwrap();
        assert_eq!((p.count(), &p), (2, &q));
        // One pixel type per image.
        let mut adding = p.start_image();
        adding.push(&imgs[5].crop_imm(0, 0, w, 2)).unwrap();
        let e = adding
            .push(&to16(&imgs[5]).crop_imm(0, 2, w, 3))
            .unwrap_err();
        assert!(e.to_string().contains("pixel type"), "{e}");
    }

    #[test]
    fn checkpoint_round_trip_is_exact() {
        let mut a = Accumulator::new(5, 3, 3).unwrap();
        let img = DynamicImage::ImageRgba8(image::RgbaImage::from_fn(5, 3, |x, y| {
            image::Rgba([x as u8 * 40, y as u8 * 70, 9, 128 + x as u8])
        }));
        a.add(&img).unwrap();
        let mut bytes = Vec::new();
        a.write_to(&mut bytes).unwrap();
        let b = Accumulator::read_from(&mut bytes.as_slice()).unwrap();
        assert_eq!(b.count(), 1);
        assert_eq!(b.coverage_sum(), a.coverage_sum());
        assert_eq!(
            b.finish(Background::MeanBorder),
            a.finish(Background::MeanBorder)
        );
        assert!(Accumulator::read_from(&mut &bytes[..bytes.len() - 1]).is_err());
        assert!(Accumulator::read_from(&mut &b"garbage!"[..]).is_err());
    }

    #[test]
    fn narrow_sums_equal_the_16_bit_path_and_survive_overflow() {
        // The same image as 8-bit (narrow sums) and as 16-bit (× 257, wide
        // sums) gives identical accumulators.
        // 11 px wide: the vector loop (4 px a step) and its tail.
        let img8 = rgba8(11, 3, |x, y| {
            [(x * 23) as u8, (y * 120) as u8, 255, (x * 37 + y * 5) as u8]
        });
        let img16 = DynamicImage::ImageRgba16(img8.to_rgba16());
        let (mut a, mut b) = (
            Accumulator::new(11, 3, 3).unwrap(),
            Accumulator::new(11, 3, 3).unwrap(),
        );
        for _ in 0..2 {
            a.add(&img8).unwrap();
            b.add(&img16).unwrap();
        }
        assert_eq!(a, b);
        assert_ne!(a.folded().sums, vec![0; 11 * 3 * 3]);
        // Past NARROW_MAX images the narrow sums are folded, not wrapped.
        let white = rgba8(1, 1, |_, _| [255; 4]);
        let mut c = Accumulator::new(1, 1, 3).unwrap();
        let n = NARROW_MAX as u64 + 3;
        for _ in 0..n {
            c.add(&white).unwrap();
        }
        assert_eq!(c.coverage_sum(), vec![n * FULL]);
        assert_eq!(c.folded().sums, vec![n * FULL * FULL; 3]);
        assert_eq!(
            c.finish(Background::MeanBorder)
                .into_rgb16()
                .get_pixel(0, 0)
                .0,
            [65535; 3]
        );
        // Two totals whose narrow sums together would overflow are merged
        // through the wide sums, exactly; a checkpoint of pending narrow
        // sums reads back equal.
        let grey = rgba8(1, 1, |_, _| [100, 150, 200, 128]);
        let (mut d, mut e) = (
            Accumulator::new(1, 1, 3).unwrap(),
            Accumulator::new(1, 1, 3).unwrap(),
        );
        for _ in 0..40_000 {
            d.add(&grey).unwrap();
            e.add(&grey).unwrap();
        }
        let mut bytes = Vec::new();
        e.write_to(&mut bytes).unwrap();
        assert_eq!(Accumulator::read_from(&mut bytes.as_slice()).unwrap(), e);
        d.merge(e).unwrap();
        assert_eq!(d.count(), 80_000);
        assert_eq!(d.coverage_sum(), vec![80_000 * 128 * 257]);
        assert_eq!(
            d.folded().sums,
            [100u64, 150, 200]
                .map(|v| 80_000 * v * 257 * 128 * 257)
                .to_vec()
        );
    }

    #[test]
    fn means_are_exact_rounded_quotients() {
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            seed
        };
        let check = |cov: u64, sums: [u64; 3]| {
            let mut out = [0u16; 3];
            assert!(mean_into(&mut out, cov, |c| sums[c]));
            for c in 0..3 {
                let want = (sums[c] + cov / 2) / cov;
                assert_eq!(u64::from(out[c]), want, "{} / {cov}", sums[c]);
            }
        };
        for _ in 0..200_000 {
            // Coverage on both sides of the float path's end, means
            // anywhere in 0..=65535, sums at, below and above multiples.
            let cov = 1 + next() % (1 << (1 + next() % 40));
            let m = next() % 65536;
            let sums = [
                m * cov,
                (m * cov).saturating_sub(cov / 2 + 1),
                m * cov + next() % cov,
            ];
            check(cov, sums.map(|s| s.min(65535 * cov + (cov - 1) / 2)));
        }
        // Quotients a hair below a half, where rounding turns.
        for cov in [3u64, 255 * 257, (1 << 31) - 1, (1 << 36) - 1, (1 << 36) + 7] {
            for m in [0u64, 1, 32767, 65534] {
                let s = m * cov + (cov - 1) / 2;
                check(cov, [s, s + 1, s.saturating_sub(1)]);
            }
        }
        let mut out = [7u16; 3];
        assert!(!mean_into(&mut out, 0, |_| 0));
        assert_eq!(out, [7; 3], "an uncovered pixel is left alone");
        // Sums beyond the full scale (a damaged checkpoint) saturate.
        for cov in [5u64, (1 << 36) + 1] {
            assert!(mean_into(&mut out, cov, |c| [
                u64::MAX,
                65536 * cov,
                65535 * cov
            ][c]));
            assert_eq!(out, [65535; 3], "{cov}");
        }
    }

    #[test]
    fn finish_reads_wide_and_narrow_sums_as_folding_would() {
        // 8-bit images (narrow sums), 16-bit ones (wide sums) and both, with
        // uncovered pixels for the background: `finish` combines the sums
        // as it reads them; the folded copy holds only wide ones.
        let img8 = rgba8(9, 4, |x, y| {
            let a = if x == 0 && y < 2 {
                0
            } else {
                (x * 29 + y * 7) as u8
            };
            [(x * 23) as u8, (y * 60) as u8, 200, a]
        });
        let img16 = DynamicImage::ImageRgba16(
            rgba8(9, 4, |x, y| {
                [(y * 50) as u8, 7, (x * 28) as u8, (x * 9 + 40) as u8]
            })
            .to_rgba16(),
        );
        for (eights, sixteens) in [(3, 0), (0, 2), (3, 2), (1, 1)] {
            let mut a = Accumulator::new(9, 4, 3).unwrap();
            for _ in 0..eights {
                a.add(&img8).unwrap();
            }
            for _ in 0..sixteens {
                a.add(&img16).unwrap();
            }
            a.settle();
            let folded = a.folded().into_owned();
            assert_eq!(folded.narrow_count, 0);
            for bg in [Background::MeanBorder, Background::Color([1, 2, 3])] {
                assert_eq!(a.finish(bg), folded.finish(bg), "{eights} + {sixteens}");
            }
        }
    }
}
