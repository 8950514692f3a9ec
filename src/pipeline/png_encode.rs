//! PNG encoding on all workers.
//!
//! A run ends by encoding its composite, alone on one thread: through the
//! `image` crate, a 16-bit 1024² composite took 30–40 ms (four filters
//! tried on every row, then compressed by fdeflate), about 5% of a 102-face
//! similarity run. Here bands of rows are filtered and compressed in
//! parallel, with the png crate's adaptive filter choice reproduced exactly
//! and fdeflate, its compressor at `Compression::Fast`, fed the same rows;
//! the bands' deflate blocks are joined by sync flushes into one zlib
//! stream. The file inflates to the png crate's filtered rows byte for
//! byte (tested below), about 60 bytes larger per band. Images saved by
//! the pool's workers (aligned faces) take the same bands in turn.

use image::DynamicImage;
use png::{BitDepth, ColorType};
use rayon::prelude::*;
use std::io::Write;

/// Rows per band, each filtered and compressed on its own: a band costs a
/// deflate block header, its end and a sync flush (about 60 bytes) and
/// swaps one row twice; at 1024 rows, 16 bands keep 2–8 workers busy.
const BAND_ROWS: usize = 64;

/// Encodes `img` as a PNG into `w`: 8 or 16 bits, grey, grey + alpha, RGB
/// or RGBA as the image is; other pixel types are widened to 16-bit RGBA
/// (or RGB without alpha).
pub fn encode(w: impl Write, img: &DynamicImage) -> Result<(), png::EncodingError> {
    use DynamicImage as D;
    let (color, sixteen) = match img {
        D::ImageLuma8(_) => (ColorType::Grayscale, false),
        D::ImageLumaA8(_) => (ColorType::GrayscaleAlpha, false),
        D::ImageRgb8(_) => (ColorType::Rgb, false),
        D::ImageRgba8(_) => (ColorType::Rgba, false),
        D::ImageLuma16(_) => (ColorType::Grayscale, true),
        D::ImageLumaA16(_) => (ColorType::GrayscaleAlpha, true),
        D::ImageRgb16(_) => (ColorType::Rgb, true),
        D::ImageRgba16(_) => (ColorType::Rgba, true),
        other if other.color().has_alpha() => {
            return encode(w, &D::ImageRgba16(other.to_rgba16()));
        }
        other => return encode(w, &D::ImageRgb16(other.to_rgb16())),
    };
    let (width, height) = (img.width(), img.height());
    let bpp = color.samples() * if sixteen { 2 } else { 1 };
    // The rows are read from the pixels' bytes: a buffer longer than the
    // image (which `ImageBuffer` accepts) has its rows at the start.
    let stride = width as usize * bpp;
    let raw = img
        .as_bytes()
        .get(..stride * height as usize)
        .ok_or_else(|| std::io::Error::other("image buffer shorter than its size"))?;
    let idat = compress(raw, stride, bpp, sixteen)?;
    let mut enc = png::Encoder::new(w, width, height);
    enc.set_color(color);
    enc.set_depth(if sixteen {
        BitDepth::Sixteen
    } else {
        BitDepth::Eight
    });
    let mut writer = enc.write_header()?;
    // The png crate's own chunk limit, so that the chunks are its chunks.
    for chunk in idat.chunks((u32::MAX >> 1) as usize) {
        writer.write_chunk(png::chunk::IDAT, chunk)?;
    }
    writer.finish()
}

/// The zlib stream of the IDAT chunks for the rows of `raw`, `stride`
/// bytes each (native byte order, 16-bit samples when `sixteen`), with
/// `bpp` bytes per pixel, the distance the filters look left.
///
/// Bands of [`BAND_ROWS`] rows are filtered and compressed on all workers,
/// each into a deflate block of its own, and joined ([`Joined`]); the band
/// size is fixed, so the bytes do not depend on the thread count.
fn compress(raw: &[u8], stride: usize, bpp: usize, sixteen: bool) -> std::io::Result<Vec<u8>> {
    if stride == 0 {
        return fdeflate::Compressor::new(Vec::new())?.finish();
    }
    let height = raw.len() / stride;
    let rows = Rows {
        raw,
        stride,
        bpp,
        sixteen,
    };
    let line = stride + 1;
    let z = if height > BAND_ROWS && joining_works() {
        let n = height.div_ceil(BAND_ROWS);
        let band = |b: usize| b * BAND_ROWS..((b + 1) * BAND_ROWS).min(height);
        let mut joined = Joined::new(raw.len() * 3 / 4);
        if rayon::current_thread_index().is_some() {
            // On a worker of the pool (aligned images, saved by the
            // workers that warp them) the bands run in turn, through one
            // buffer: the other workers are busy with faces of their own,
            // and nested tasks would let this one start another face.
            let mut z = Vec::new();
            for b in 0..n {
                z = rows.deflate(band(b), z)?;
                joined.push(&z, band(b).len() * line, b + 1 == n);
            }
        } else {
            let bands = (0..n)
                .into_par_iter()
                .map(|b| rows.deflate(band(b), Vec::with_capacity(band(b).len() * line)))
                .collect::<std::io::Result<Vec<_>>>()?;
            for (b, z) in bands.iter().enumerate() {
                joined.push(z, band(b).len() * line, b + 1 == n);
            }
        }
        match joined.finish() {
            Some(z) => z,
            None => rows.deflate(0..height, Vec::new())?,
        }
    } else {
        rows.deflate(0..height, Vec::new())?
    };
    if z.len() <= fdeflate::StoredOnlyCompressor::<()>::compressed_size(line * height) {
        return Ok(z);
    }
    // Noise: stored, unfiltered rows are smaller (as the png crate does).
    let mut s = fdeflate::StoredOnlyCompressor::new(std::io::Cursor::new(Vec::new()))?;
    let mut cur = vec![0u8; stride];
    for row in raw.chunks_exact(stride) {
        big_endian(row, sixteen, &mut cur);
        s.write_data(&[0])?;
        s.write_data(&cur)?;
    }
    Ok(s.finish()?.into_inner())
}

/// The rows of an image as the encoder reads them.
struct Rows<'a> {
    /// Native byte order, `stride` bytes per row.
    raw: &'a [u8],
    stride: usize,
    /// Bytes per pixel.
    bpp: usize,
    /// 16-bit samples (swapped to big-endian).
    sixteen: bool,
}

impl Rows<'_> {
    /// Rows `ys` filtered (adaptively, as the png crate does) and compressed
    /// by fdeflate, one `write_data` per row as the png crate calls it: the
    /// zlib stream, written over `into` (a buffer to reuse).
    fn deflate(&self, ys: std::ops::Range<usize>, mut into: Vec<u8>) -> std::io::Result<Vec<u8>> {
        let n = self.stride;
        // The band's rows and the one above, in PNG byte order: 8-bit rows
        // as they are, 16-bit ones swapped once into a buffer of the band.
        let top = ys.start.saturating_sub(1);
        let src = &self.raw[top * n..ys.end * n];
        let swapped;
        let rows = if self.sixteen {
            let mut b = vec![0u8; src.len()];
            big_endian(src, true, &mut b);
            swapped = b;
            &swapped[..]
        } else {
            src
        };
        let zeros = vec![0u8; if ys.start == 0 { n } else { 0 }];
        let mut line = vec![0u8; n + 1];
        into.clear();
        let mut c = fdeflate::Compressor::new(into)?;
        for y in ys {
            let at = (y - top) * n;
            let prev = if y == 0 {
                &zeros[..]
            } else {
                &rows[at - n..at]
            };
            let (kind, row) = line.split_at_mut(1);
            kind[0] = adaptive(self.bpp, prev, &rows[at..at + n], row);
            c.write_data(&line)?;
        }
        c.finish()
    }
}

/// The zlib header fdeflate writes: deflate, 32 KiB window, fastest.
const ZLIB_HEADER: [u8; 2] = [0x78, 0x01];

/// One zlib stream joined from fdeflate's streams of consecutive bands.
///
/// fdeflate writes one final dynamic block after the zlib header, ends it
/// with its end-of-block code, pads with zero bits and appends the Adler-32
/// of its input. The blocks are kept whole: every one but the last loses
/// its final flag and is followed by an empty stored block (the zlib sync
/// flush), which brings the next block to a byte boundary, where it starts
/// in its own stream; the checksums are combined. The stored block's three
/// header bits go into the padding if it has room: fdeflate's end-of-block
/// code ends in a 1 bit, so the padding is the last byte's leading zeros.
struct Joined {
    out: Vec<u8>,
    adler: u32,
    /// A band was not laid out as above (a changed fdeflate).
    broken: bool,
}

impl Joined {
    fn new(capacity: usize) -> Self {
        let mut out = crate::mem::with_capacity(capacity);
        out.extend_from_slice(&ZLIB_HEADER);
        Joined {
            out,
            adler: 1,
            broken: false,
        }
    }

    /// Appends the stream `z` of the next band (`len` bytes), the `last`
    /// keeping its final flag.
    fn push(&mut self, z: &[u8], len: usize, last: bool) {
        if self.broken || self.try_push(z, len, last).is_none() {
            self.broken = true;
        }
    }

    fn try_push(&mut self, z: &[u8], len: usize, last: bool) -> Option<()> {
        let body = z.get(2..z.len().checked_sub(4)?)?;
        let end = *body.last()?;
        if z[..2] != ZLIB_HEADER || body.len() < 2 || body[0] & 1 != 1 || end == 0 {
            return None;
        }
        let sum = u32::from_be_bytes(z[z.len() - 4..].try_into().ok()?);
        self.adler = adler32_combine(self.adler, sum, len as u64);
        let at = self.out.len();
        self.out.extend_from_slice(body);
        if !last {
            // Not the final block; then three header bits (not final,
            // stored) and on to the byte.
            self.out[at] &= !1;
            if end.leading_zeros() < 3 {
                self.out.push(0);
            }
            self.out.extend_from_slice(&[0, 0, 0xFF, 0xFF]); // LEN 0, NLEN
        }
        Some(())
    }

    /// The joined stream; `None` when a band was not laid out as above.
    fn finish(mut self) -> Option<Vec<u8>> {
        self.out.extend_from_slice(&self.adler.to_be_bytes());
        (!self.broken).then_some(self.out)
    }
}

/// [`Joined`] over whole bands (each with the number of bytes it holds).
#[cfg(test)]
fn join(bands: &[(Vec<u8>, usize)]) -> Option<Vec<u8>> {
    let mut j = Joined::new(0);
    for (i, (z, len)) in bands.iter().enumerate() {
        j.push(z, *len, i + 1 == bands.len());
    }
    j.finish()
}

/// The Adler-32 of `a ‖ b` from those of `a` and of `b` (`len_b` bytes),
/// as zlib's `adler32_combine`.
fn adler32_combine(a: u32, b: u32, len_b: u64) -> u32 {
    const BASE: u64 = 65521;
    let rem = len_b % BASE;
    let (a1, a2) = (u64::from(a & 0xFFFF), u64::from(a >> 16));
    let (b1, b2) = (u64::from(b & 0xFFFF), u64::from(b >> 16));
    let s1 = (a1 + b1 + BASE - 1) % BASE;
    let s2 = (rem * a1 % BASE + a2 + b2 + BASE - rem) % BASE;
    ((s2 << 16) | s1) as u32
}

/// Whether [`Joined`] gives a stream that inflates to what went in, checked
/// once on bands of every padding length: the layout it relies on is
/// fdeflate's, not a promise of its API. Where it fails, images are
/// compressed in one piece.
fn joining_works() -> bool {
    static WORKS: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *WORKS.get_or_init(|| {
        let data: Vec<u8> = (0..4096u32)
            .map(|i| (i * i / 7 % 253) as u8 & 0xF3)
            .collect();
        let lens: Vec<usize> = (1..24).chain([0, 300, 5]).collect();
        let mut j = Joined::new(0);
        let mut at = 0;
        for (i, &len) in lens.iter().enumerate() {
            let part = &data[at..at + len];
            at += len;
            let z = fdeflate::Compressor::new(Vec::new()).and_then(|mut c| {
                c.write_data(part)?;
                c.finish()
            });
            match z {
                Ok(z) => j.push(&z, len, i + 1 == lens.len()),
                Err(_) => return false,
            }
        }
        j.finish()
            .and_then(|z| fdeflate::decompress_to_vec(&z).ok())
            .is_some_and(|d| d == data[..at])
    })
}

/// `src` in PNG byte order: 16-bit samples big-endian.
fn big_endian(src: &[u8], sixteen: bool, dst: &mut [u8]) {
    if !sixteen {
        dst.copy_from_slice(src);
        return;
    }
    for (d, s) in dst.chunks_exact_mut(2).zip(src.chunks_exact(2)) {
        let v = u16::from_ne_bytes([s[0], s[1]]).to_be_bytes();
        d.copy_from_slice(&v);
    }
}

/// PNG row filter types.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Filter {
    Sub = 1,
    Up = 2,
    Avg = 3,
    Paeth = 4,
}

/// Filters `cur` (row above: `prev`) into `out` with the filter whose
/// output has the smallest sum of absolute signed bytes, the png crate's
/// `Filter::Adaptive` to the tie: tried in the order Up, Sub, Avg, Paeth,
/// a later filter winning ties, a zero cost ending the search.
fn adaptive(bpp: usize, prev: &[u8], cur: &[u8], out: &mut [u8]) -> u8 {
    let mut best = (u64::MAX, Filter::Up);
    let mut last = Filter::Up;
    for f in [Filter::Up, Filter::Sub, Filter::Avg, Filter::Paeth] {
        apply(f, bpp, prev, cur, out);
        last = f;
        let cost = cost(out);
        if cost <= best.0 {
            best = (cost, f);
            if cost == 0 {
                break;
            }
        }
    }
    if best.1 != last {
        apply(best.1, bpp, prev, cur, out);
    }
    best.1 as u8
}

/// Σ |byte as i8|: the adaptive heuristic's cost, four times per row.
fn cost(row: &[u8]) -> u64 {
    // |b as i8| = min(b, −b) as unsigned bytes (128 included).
    let abs = |b: u8| u64::from(b.min(b.wrapping_neg()));
    #[cfg(target_arch = "x86_64")]
    {
        // SSE2, part of x86-64: 16 bytes at a time, summed by `psadbw`.
        // The compiler's own loop widened to 32 bits, 8 bytes a step.
        use std::arch::x86_64::*;
        let blocks = row.chunks_exact(16);
        let tail: u64 = blocks.remainder().iter().map(|&b| abs(b)).sum();
        // SAFETY: SSE2 is always present on x86-64; the loads are
        // unaligned loads of 16-byte blocks inside `row`.
        let sum = unsafe {
            let zero = _mm_setzero_si128();
            let mut acc = zero;
            for b in blocks {
                let x = _mm_loadu_si128(b.as_ptr().cast());
                let a = _mm_min_epu8(x, _mm_sub_epi8(zero, x));
                acc = _mm_add_epi64(acc, _mm_sad_epu8(a, zero));
            }
            let hi = _mm_unpackhi_epi64(acc, acc);
            _mm_cvtsi128_si64(_mm_add_epi64(acc, hi)) as u64
        };
        sum + tail
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        row.iter().map(|&b| abs(b)).sum()
    }
}

/// One filter over a row: `out[i] = cur[i] − predict(a, b, c)` with `a`
/// the byte `bpp` to the left, `b` the one above, `c` above-left (0 left
/// of the row).
fn apply(f: Filter, bpp: usize, prev: &[u8], cur: &[u8], out: &mut [u8]) {
    match f {
        Filter::Sub => each(bpp, prev, cur, out, |a, _, _| a),
        Filter::Up => each(bpp, prev, cur, out, |_, b, _| b),
        // ⌊(a + b) / 2⌋ without widening.
        Filter::Avg => each(bpp, prev, cur, out, |a, b, _| (a & b) + ((a ^ b) >> 1)),
        Filter::Paeth => each(bpp, prev, cur, out, paeth),
    }
}

/// `out[i] = cur[i] − predict(a, b, c)` over a row. The bulk runs in
/// blocks of 32 bytes over slices of equal length, which the compiler
/// turns into vector code without bounds checks (as the png crate's
/// filters are written); the first `bpp` bytes see `a = c = 0`.
#[inline(always)]
fn each(bpp: usize, prev: &[u8], cur: &[u8], out: &mut [u8], predict: impl Fn(u8, u8, u8) -> u8) {
    const BLOCK: usize = 32;
    let n = cur.len();
    let bpp = bpp.min(n);
    for i in 0..bpp {
        out[i] = cur[i].wrapping_sub(predict(0, prev[i], 0));
    }
    let (x, b) = (&cur[bpp..], &prev[bpp..n]);
    let (a, c) = (&cur[..n - bpp], &prev[..n - bpp]);
    let o = &mut out[bpp..n];
    let mut oc = o.chunks_exact_mut(BLOCK);
    let mut xc = x.chunks_exact(BLOCK);
    let mut ac = a.chunks_exact(BLOCK);
    let mut bc = b.chunks_exact(BLOCK);
    let mut cc = c.chunks_exact(BLOCK);
    for ((((o, x), a), b), c) in (&mut oc)
        .zip(&mut xc)
        .zip(&mut ac)
        .zip(&mut bc)
        .zip(&mut cc)
    {
        for i in 0..BLOCK {
            o[i] = x[i].wrapping_sub(predict(a[i], b[i], c[i]));
        }
    }
    let rest = oc.into_remainder().iter_mut().zip(xc.remainder());
    for (((o, x), a), (b, c)) in rest
        .zip(ac.remainder())
        .zip(bc.remainder().iter().zip(cc.remainder()))
    {
        *o = x.wrapping_sub(predict(*a, *b, *c));
    }
}

/// The Paeth predictor in 8-bit arithmetic (the form of Versari's fpnge,
/// the png crate's): the neighbour nearest `a + b − c`, ties to `a`, then `b`.
#[inline(always)]
fn paeth(a: u8, b: u8, c: u8) -> u8 {
    let pa = b.max(c) - b.min(c);
    let pb = a.max(c) - a.min(c);
    // When c lies outside [min(a, b), max(a, b)], pc exceeds pa and pb.
    let pc = if (a < c) == (c < b) {
        pa.max(pb) - pa.min(pb)
    } else {
        255
    };
    if pa <= pb && pa <= pc {
        a
    } else if pb <= pc {
        b
    } else {
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageBuffer, Luma, LumaA, Rgb, Rgba};

    /// The png crate's own encoding at the settings `image` uses for
    /// `CompressionType::Fast` + `FilterType::Adaptive`.
    fn reference(img: &DynamicImage) -> Vec<u8> {
        let mut v = Vec::new();
        let enc = image::codecs::png::PngEncoder::new_with_quality(
            &mut v,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Adaptive,
        );
        img.write_with_encoder(enc).unwrap();
        v
    }

    fn ours(img: &DynamicImage) -> Vec<u8> {
        let mut v = Vec::new();
        encode(&mut v, img).unwrap();
        v
    }

    /// A pseudo-random generator (xorshift), so that test images are
    /// reproducible without a dependency.
    fn noise(seed: u64) -> impl FnMut() -> u64 {
        let mut s = seed.max(1);
        move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        }
    }

    /// Smooth gradients with a little noise, flat runs and a hard edge:
    /// every filter wins somewhere.
    fn value(x: u32, y: u32, c: u32, r: &mut impl FnMut() -> u64) -> u32 {
        match (y / 7) % 4 {
            0 => 0,
            1 => x * 3 + c * 40,
            2 => (x * x + y * 5 + c * 17) % 251,
            _ => ((x + y) * 2 + (r() % 5) as u32) * (1 + c) + if x > 20 { 90 } else { 0 },
        }
    }

    fn images(w: u32, h: u32) -> Vec<DynamicImage> {
        let mut r = noise(u64::from(w * 977 + h));
        let mut p8 = |x, y, c| (value(x, y, c, &mut r) % 256) as u8;
        let l8 = ImageBuffer::from_fn(w, h, |x, y| Luma([p8(x, y, 0)]));
        let la8 = ImageBuffer::from_fn(w, h, |x, y| LumaA([p8(x, y, 0), p8(x, y, 3)]));
        let rgb8 = ImageBuffer::from_fn(w, h, |x, y| Rgb([p8(x, y, 0), p8(x, y, 1), p8(x, y, 2)]));
        let rgba8 = ImageBuffer::from_fn(w, h, |x, y| {
            Rgba([p8(x, y, 0), p8(x, y, 1), p8(x, y, 2), p8(x, y, 3)])
        });
        let mut r = noise(u64::from(w + 31 * h));
        let mut p16 = |x, y, c| (value(x, y, c, &mut r) * 257 % 65536) as u16;
        let l16 = ImageBuffer::from_fn(w, h, |x, y| Luma([p16(x, y, 0)]));
        let la16 = ImageBuffer::from_fn(w, h, |x, y| LumaA([p16(x, y, 0), p16(x, y, 1)]));
        let rgb16 =
            ImageBuffer::from_fn(w, h, |x, y| Rgb([p16(x, y, 0), p16(x, y, 1), p16(x, y, 2)]));
        let rgba16 = ImageBuffer::from_fn(w, h, |x, y| {
            Rgba([p16(x, y, 0), p16(x, y, 1), p16(x, y, 2), p16(x, y, 3)])
        });
        vec![
            DynamicImage::ImageLuma8(l8),
            DynamicImage::ImageLumaA8(la8),
            DynamicImage::ImageRgb8(rgb8),
            DynamicImage::ImageRgba8(rgba8),
            DynamicImage::ImageLuma16(l16),
            DynamicImage::ImageLumaA16(la16),
            DynamicImage::ImageRgb16(rgb16),
            DynamicImage::ImageRgba16(rgba16),
        ]
    }

    /// The inflated IDAT stream of a PNG file, its filtered rows, by
    /// flate2, an inflater other than fdeflate's.
    fn filtered_rows(png: &[u8]) -> Vec<u8> {
        let mut z = Vec::new();
        let mut at = 8;
        while at + 8 <= png.len() {
            let len = u32::from_be_bytes(png[at..at + 4].try_into().unwrap()) as usize;
            if &png[at + 4..at + 8] == b"IDAT" {
                z.extend_from_slice(&png[at + 8..at + 8 + len]);
            }
            at += 12 + len;
        }
        let mut rows = Vec::new();
        std::io::Read::read_to_end(&mut flate2::read::ZlibDecoder::new(&z[..]), &mut rows).unwrap();
        rows
    }

    #[test]
    fn the_rows_are_the_png_crates_byte_for_byte() {
        assert!(joining_works());
        // Sizes below and above a band, one pixel wide and tall, rows
        // shorter than a filter's vector width, a last band of one row.
        let sizes = [
            (1, 1),
            (1, 150),
            (40, 1),
            (5, 3),
            (37, 29),
            (64, 17),
            (257, 35),
            (33, 129),
        ];
        for (w, h) in sizes {
            for img in images(w, h) {
                let what = format!("{:?} {w}×{h}", img.color());
                let (a, b) = (ours(&img), reference(&img));
                let bands = (h as usize).div_ceil(BAND_ROWS);
                if bands == 1 {
                    assert!(a == b, "{what}: one band is the png crate's file");
                }
                // Unless one of them fell back to stored rows (filter type
                // 0 on every row, which the adaptive choice never makes):
                // the bands' overhead can tip the balance.
                let (ra, rb) = (filtered_rows(&a), filtered_rows(&b));
                let line = ra.len() / h as usize;
                let stored = |r: &[u8]| r.chunks(line).all(|l| l[0] == 0);
                assert!(ra == rb || stored(&ra) || stored(&rb), "{what}");
                assert!(
                    a.len() <= b.len() + 60 * (bands - 1),
                    "{what}: {} vs {}",
                    a.len(),
                    b.len()
                );
                let back = image::load_from_memory(&a).unwrap();
                assert!(back == img, "{what}: decoded");
            }
        }
    }

    #[test]
    fn a_worker_of_the_pool_writes_the_same_bytes() {
        // On a worker the bands run in turn through one buffer; the file
        // must not depend on where it was encoded.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        for img in images(57, 300) {
            let here = ours(&img);
            let there = pool.install(|| {
                assert!(rayon::current_thread_index().is_some());
                ours(&img)
            });
            assert!(here == there, "{:?}", img.color());
        }
    }

    #[test]
    fn a_buffer_longer_than_the_image_is_read_from_its_start() {
        let img = images(37, 90).swap_remove(2); // RGB8
        let mut raw = img.as_bytes().to_vec();
        raw.extend_from_slice(&[7; 1000]);
        let long = image::RgbImage::from_raw(37, 90, raw).unwrap();
        assert!(ours(&DynamicImage::ImageRgb8(long)) == ours(&img));
    }

    #[test]
    fn joined_checksums_are_those_of_the_whole() {
        let adler = |d: &[u8]| {
            let (mut a, mut b) = (1u32, 0u32);
            for &x in d {
                a = (a + u32::from(x)) % 65521;
                b = (b + a) % 65521;
            }
            (b << 16) | a
        };
        let data: Vec<u8> = (0..200_000u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
            .collect();
        for cut in [0, 1, 5551, 65520, 65521, 65522, 131_042, 199_999, 200_000] {
            let (x, y) = data.split_at(cut);
            let joined = adler32_combine(adler(x), adler(y), y.len() as u64);
            assert_eq!(joined, adler(&data), "cut at {cut}");
        }
    }

    #[test]
    fn a_stream_not_laid_out_as_fdeflates_is_not_joined() {
        let z = |d: &[u8]| fdeflate::compress_to_vec(d);
        let good = (z(b"abc"), 3);
        assert!(join(&[good.clone(), good.clone()]).is_some());
        // Another zlib header; a block not final; too short.
        let mut other = good.0.clone();
        other[1] = 0x9C;
        assert!(join(&[(other, 3), good.clone()]).is_none());
        let mut open = good.0.clone();
        open[2] &= !1;
        assert!(join(&[(open, 3), good.clone()]).is_none());
        assert!(join(&[(vec![0x78, 0x01, 0], 0), good]).is_none());
    }

    #[test]
    fn noise_falls_back_to_stored_rows_as_the_png_crate_does() {
        let mut r = noise(7);
        let img = DynamicImage::ImageRgba16(ImageBuffer::from_fn(61, 23, |_, _| {
            let v = r();
            Rgba([
                v as u16,
                (v >> 16) as u16,
                (v >> 32) as u16,
                (v >> 48) as u16,
            ])
        }));
        let a = ours(&img);
        assert!(a == reference(&img), "one band");
        // Stored: at least the raw size of the rows.
        assert!(a.len() > 61 * 23 * 8);
        let back = image::load_from_memory(&a).unwrap();
        assert!(back == img);
    }

    #[test]
    fn decodes_to_the_same_pixels() {
        for img in images(37, 29) {
            let back = image::load_from_memory(&ours(&img)).unwrap();
            assert!(back == img, "{:?}", img.color());
        }
    }

    #[test]
    fn other_pixel_types_are_widened_to_16_bits() {
        let f = ImageBuffer::from_fn(9, 4, |x, y| Rgb([x as f32 / 8.0, y as f32 / 3.0, 0.5]));
        let back = image::load_from_memory(&ours(&DynamicImage::ImageRgb32F(f.clone()))).unwrap();
        assert!(back == DynamicImage::ImageRgb16(DynamicImage::ImageRgb32F(f).to_rgb16()));
    }

    #[test]
    fn the_cost_is_the_sum_of_absolute_signed_bytes() {
        let mut r = noise(3);
        let row: Vec<u8> = (0..1000)
            .map(|_| r() as u8)
            .chain([0, 127, 128, 129, 255])
            .collect();
        for len in [0, 1, 15, 16, 17, 100, row.len()] {
            let want: u64 = row[..len]
                .iter()
                .map(|&b| u64::from((b as i8).unsigned_abs()))
                .sum();
            assert_eq!(cost(&row[..len]), want, "{len} bytes");
        }
    }

    #[test]
    fn paeth_matches_the_specification() {
        for a in 0..=255u8 {
            for b in (0..=255u8).step_by(3) {
                for c in (0..=255u8).step_by(5) {
                    let p = a as i32 + b as i32 - c as i32;
                    let (pa, pb, pc) = (
                        (p - a as i32).abs(),
                        (p - b as i32).abs(),
                        (p - c as i32).abs(),
                    );
                    let want = if pa <= pb && pa <= pc {
                        a
                    } else if pb <= pc {
                        b
                    } else {
                        c
                    };
                    assert_eq!(paeth(a, b, c), want, "{a} {b} {c}");
                }
            }
        }
    }
}
