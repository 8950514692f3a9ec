//! Reading and writing images: decoding limits, EXIF orientation, and
//! atomic saves by extension.

use crate::error::{Error, Result};
use crate::fsutil::write_atomic_with;
use image::{DynamicImage, ImageBuffer, ImageDecoder, ImageFormat, ImageReader, ImageResult};
use std::borrow::Cow;
use std::cell::RefCell;
use std::path::Path;

/// How EXIF orientation tags are treated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Exif {
    /// Rotate/flip the image as its tag says (the default: what a viewer shows).
    #[default]
    Apply,
    /// Use the stored pixels as they are.
    Ignore,
}

/// Options for decoding.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadOptions {
    /// Refuse images with more pixels than this (decoding-bomb guard).
    pub max_pixels: u64,
    /// EXIF orientation handling.
    pub exif: Exif,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            max_pixels: 100_000_000,
            exif: Exif::Apply,
        }
    }
}

/// Reads an image file whole (decoders read it whole anyway), so that it
/// can be checked and decoded from one copy in memory.
pub fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::image(path, format!("cannot open image: {e}")))
}

/// Reads and decodes an image with size limits, applying its EXIF
/// orientation unless told not to. Returns the image and whether an
/// orientation was applied. A JPEG whose data stops before its
/// end-of-image marker is refused (see [`decode`]).
pub fn load(path: &Path, opts: &LoadOptions) -> Result<(DynamicImage, bool)> {
    decode(path, &read(path)?, opts)
}

/// Decodes the image file `path` whose contents are `bytes`, as [`load`]
/// does. The format is guessed from the contents, else taken from the
/// extension. A truncated JPEG is an error
/// ([`checks::jpeg_incomplete`](super::checks::jpeg_incomplete)): the
/// decoder would fill the missing part with grey and report nothing.
pub fn decode(path: &Path, bytes: &[u8], opts: &LoadOptions) -> Result<(DynamicImage, bool)> {
    if let Some(m) = super::checks::jpeg_incomplete(bytes) {
        return Err(Error::image(path, m));
    }
    let mut reader = with_format(ImageReader::new(std::io::Cursor::new(bytes)), path)?;
    let mut limits = image::Limits::default();
    // Room for a 16-bit RGBA decode of the allowed size, plus slack.
    limits.max_alloc = Some(opts.max_pixels.saturating_mul(8).saturating_add(1 << 26));
    reader.limits(limits);
    let mut decoder = reader
        .into_decoder()
        .map_err(|e| decoder_error(path, "cannot read image header", &e))?;
    let (w, h) = decoder.dimensions();
    if (w as u64) * (h as u64) > opts.max_pixels {
        return Err(Error::image(
            path,
            format!(
                "image is {w}x{h} = {} pixels, over the limit of {} (raise it with --max-pixels)",
                w as u64 * h as u64,
                opts.max_pixels
            ),
        ));
    }
    let orientation = match opts.exif {
        Exif::Apply => decoder.orientation().ok(),
        Exif::Ignore => None,
    };
    let spare = SPARE.with(|s| s.borrow_mut().take());
    let mut img =
        read_into(decoder, spare).map_err(|e| decoder_error(path, "cannot decode image", &e))?;
    let mut applied = false;
    if let Some(o) = orientation {
        if o != image::metadata::Orientation::NoTransforms {
            img.apply_orientation(o);
            applied = true;
        }
    }
    Ok((img, applied))
}

/// The error for `e`, met reading `path` while doing `what`.
fn decoder_error(path: &Path, what: &str, e: &image::ImageError) -> Error {
    Error::image(path, format!("{what}: {}", decoder_message(e)))
}

/// A decoder's error in words a user can act on: its own, except for a
/// pixel layout it does not read, which it names only by a bit count
/// (the TIFF decoder's "color type `Unknown(16)`" for grey with alpha).
fn decoder_message(e: &image::ImageError) -> String {
    use image::error::{ImageError, UnsupportedErrorKind};
    if let ImageError::Unsupported(u) = e {
        if let UnsupportedErrorKind::Color(image::ExtendedColorType::Unknown(bits)) = u.kind() {
            return format!(
                "unsupported pixel layout: {bits} bits per pixel in a form the {} decoder does not read (for instance grey with alpha, or floating-point samples); save the image as 8- or 16-bit grey, RGB or RGBA",
                u.format_hint()
            );
        }
    }
    e.to_string()
}

/// `reader` with its format known: guessed from the contents, else taken
/// from `path`'s extension; an error naming `path` when neither tells.
fn with_format<R: std::io::BufRead + std::io::Seek>(
    mut reader: ImageReader<R>,
    path: &Path,
) -> Result<ImageReader<R>> {
    if let Ok(f) = ImageFormat::from_path(path) {
        reader.set_format(f);
    }
    let reader = reader
        .with_guessed_format()
        .map_err(|e| Error::image(path, format!("cannot read image: {e}")))?;
    if reader.format().is_none() {
        return Err(Error::image(
            path,
            "not an image (unrecognised file format)",
        ));
    }
    Ok(reader)
}

/// The size `path` decodes to with [`load`] under `exif` (applied, an EXIF
/// quarter turn swaps width and height), read from the header alone. A
/// header that cannot be read fails with the message `load` would give.
pub fn dimensions(path: &Path, exif: Exif) -> Result<(u32, u32)> {
    use image::metadata::Orientation as O;
    let file = std::fs::File::open(path)
        .map_err(|e| Error::image(path, format!("cannot open image: {e}")))?;
    let reader = with_format(ImageReader::new(std::io::BufReader::new(file)), path)?;
    let mut decoder = reader
        .into_decoder()
        .map_err(|e| decoder_error(path, "cannot read image header", &e))?;
    let (w, h) = decoder.dimensions();
    let turned = exif == Exif::Apply
        && matches!(
            decoder.orientation(),
            Ok(O::Rotate90 | O::Rotate270 | O::Rotate90FlipH | O::Rotate270FlipH)
        );
    Ok(if turned { (h, w) } else { (w, h) })
}

thread_local! {
    /// An image handed back by [`recycle`], whose buffer the next decode on
    /// this thread overwrites.
    static SPARE: RefCell<Option<DynamicImage>> = const { RefCell::new(None) };
}

/// Hands back a decoded image that is no longer needed: the next [`decode`]
/// on this thread decodes into its buffer instead of allocating and zeroing
/// a new one (5.5 MB for a 1350² RGB photograph; the zeroing was about 1%
/// of a similarity run's profile).
pub fn recycle(img: DynamicImage) {
    SPARE.with(|s| *s.borrow_mut() = Some(img));
}

/// Decodes 8-bit images into the buffer of `spare` when there is one
/// (the decoder overwrites every byte); other types as the `image` crate
/// does.
fn read_into(decoder: impl ImageDecoder, spare: Option<DynamicImage>) -> ImageResult<DynamicImage> {
    use image::ColorType as C;
    use DynamicImage as D;
    let (w, h) = decoder.dimensions();
    let color = decoder.color_type();
    if !matches!(color, C::L8 | C::La8 | C::Rgb8 | C::Rgba8) {
        return D::from_decoder(decoder);
    }
    let mut buf = match spare {
        Some(D::ImageLuma8(b)) => b.into_raw(),
        Some(D::ImageLumaA8(b)) => b.into_raw(),
        Some(D::ImageRgb8(b)) => b.into_raw(),
        Some(D::ImageRgba8(b)) => b.into_raw(),
        _ => Vec::new(),
    };
    let n = usize::try_from(decoder.total_bytes()).map_err(|_| {
        image::ImageError::Limits(image::error::LimitError::from_kind(
            image::error::LimitErrorKind::InsufficientMemory,
        ))
    })?;
    // Only a growing buffer is written (zeroed) here, in fresh memory on
    // huge pages: the sampler's reads across it then miss the TLB less.
    crate::mem::resize_for_overwrite(&mut buf, n);
    decoder.read_image(&mut buf)?;
    let img = match color {
        C::L8 => ImageBuffer::from_raw(w, h, buf).map(D::ImageLuma8),
        C::La8 => ImageBuffer::from_raw(w, h, buf).map(D::ImageLumaA8),
        C::Rgb8 => ImageBuffer::from_raw(w, h, buf).map(D::ImageRgb8),
        _ => ImageBuffer::from_raw(w, h, buf).map(D::ImageRgba8),
    };
    img.ok_or_else(|| {
        image::ImageError::Parameter(image::error::ParameterError::from_kind(
            image::error::ParameterErrorKind::DimensionMismatch,
        ))
    })
}

/// `img` in a colour type the encoder of `format` takes (`ext`: the
/// output's extension, lower case): the `image` crate's TIFF encoder has no
/// grey + alpha, BMP and WebP hold 8 bits and no grey + alpha, WebP no grey,
/// GIF only RGBA, its PNM encoders 8 bits, and `.ppm` and `.pgm` RGB and
/// grey (see [`save`] for their subtypes). Alpha and 16 bits are kept
/// wherever the format holds them.
fn storable<'a>(img: &'a DynamicImage, format: ImageFormat, ext: &str) -> Cow<'a, DynamicImage> {
    use DynamicImage as D;
    let c = img.color();
    let (wide, alpha, grey) = (
        c.bytes_per_pixel() > c.channel_count(),
        c.has_alpha(),
        !c.has_color(),
    );
    let to = |f: fn(&DynamicImage) -> DynamicImage| Cow::Owned(f(img));
    // The same channels in 8 bits.
    let narrow = || match (grey, alpha) {
        (true, false) => to(|i| D::ImageLuma8(i.to_luma8())),
        (true, true) => to(|i| D::ImageLumaA8(i.to_luma_alpha8())),
        (false, false) => to(|i| D::ImageRgb8(i.to_rgb8())),
        (false, true) => to(|i| D::ImageRgba8(i.to_rgba8())),
    };
    match format {
        ImageFormat::Tiff if grey && alpha && !wide => to(|i| D::ImageRgba8(i.to_rgba8())),
        ImageFormat::Tiff if grey && alpha => to(|i| D::ImageRgba16(i.to_rgba16())),
        ImageFormat::Bmp | ImageFormat::WebP if grey && alpha => {
            to(|i| D::ImageRgba8(i.to_rgba8()))
        }
        ImageFormat::WebP if grey => to(|i| D::ImageRgb8(i.to_rgb8())),
        ImageFormat::Gif if !matches!(img, D::ImageRgba8(_)) => to(|i| D::ImageRgba8(i.to_rgba8())),
        ImageFormat::Pnm if ext == "ppm" && !matches!(img, D::ImageRgb8(_)) => {
            to(|i| D::ImageRgb8(i.to_rgb8()))
        }
        ImageFormat::Pnm if ext == "pgm" && !matches!(img, D::ImageLuma8(_)) => {
            to(|i| D::ImageLuma8(i.to_luma8()))
        }
        ImageFormat::Bmp | ImageFormat::WebP | ImageFormat::Pnm if wide => narrow(),
        _ => Cow::Borrowed(img),
    }
}

/// Saves an image atomically, in the format its extension names (PNG
/// keeps 16 bits and alpha; JPEG drops alpha and is written at `quality`;
/// other formats as `storable` converts for them).
pub fn save(path: &Path, img: &DynamicImage, jpeg_quality: u8) -> Result<()> {
    let format = ImageFormat::from_path(path).map_err(|_| {
        Error::Invalid(format!(
            "{}: unknown image extension (use .png or .jpg)",
            path.display()
        ))
    })?;
    let ext = path
        .extension()
        .map_or(String::new(), |e| e.to_string_lossy().to_ascii_lowercase());
    let img = &*storable(img, format, &ext);
    write_atomic_with(path, |w| {
        let r = match format {
            ImageFormat::Jpeg => {
                let rgb = img.to_rgb8();
                let enc = image::codecs::jpeg::JpegEncoder::new_with_quality(
                    w,
                    jpeg_quality.clamp(1, 100),
                );
                rgb.write_with_encoder(enc)
            }
            ImageFormat::Png => super::png_encode::encode(w, img)
                .map_err(|e| image::ImageError::IoError(std::io::Error::other(e))),
            ImageFormat::Pnm => {
                // By the extension: the encoder's default is a PAM.
                use image::codecs::pnm::{PnmEncoder, PnmSubtype, SampleEncoding};
                let enc = PnmEncoder::new(&mut *w);
                let enc = match &ext[..] {
                    "ppm" => enc.with_subtype(PnmSubtype::Pixmap(SampleEncoding::Binary)),
                    "pgm" => enc.with_subtype(PnmSubtype::Graymap(SampleEncoding::Binary)),
                    _ => enc,
                };
                img.write_with_encoder(enc)
            }
            other => {
                let mut buf = std::io::Cursor::new(Vec::new());
                img.write_to(&mut buf, other).and_then(|_| {
                    std::io::Write::write_all(w, buf.get_ref()).map_err(image::ImageError::IoError)
                })
            }
        };
        r.map_err(std::io::Error::other)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{Rgb, RgbImage};

    #[test]
    fn unreadable_pixel_layouts_are_named_in_words() {
        // What the TIFF decoder returns for 8-bit grey with alpha.
        use image::error::{ImageFormatHint, UnsupportedError, UnsupportedErrorKind};
        let e = image::ImageError::Unsupported(UnsupportedError::from_format_and_kind(
            ImageFormatHint::Exact(ImageFormat::Tiff),
            UnsupportedErrorKind::Color(image::ExtendedColorType::Unknown(16)),
        ));
        let m = decoder_message(&e);
        assert!(!m.contains("Unknown(16)"), "{m}");
        assert!(m.contains("16 bits per pixel") && m.contains("Tiff"), "{m}");
        assert!(m.contains("grey with alpha") && m.contains("RGBA"), "{m}");
        // Other errors keep the decoder's words.
        let other = image::ImageError::IoError(std::io::Error::other("cut short"));
        assert_eq!(decoder_message(&other), other.to_string());
    }

    #[test]
    fn every_colour_type_saves_in_every_output_format() {
        // What warp and the other commands may hand to `save`: each type
        // in each format must write a file that reads back at its size,
        // keeping alpha where the format holds it (TIFF refused grey +
        // alpha, GIF anything but RGBA, and .ppm became a PAM).
        let rgba = image::RgbaImage::from_fn(5, 3, |x, y| {
            image::Rgba([
                (x * 40) as u8,
                (y * 60) as u8,
                7,
                if x == 0 { 0 } else { 200 },
            ])
        });
        let base = DynamicImage::ImageRgba8(rgba);
        let types = [
            DynamicImage::ImageLuma8(base.to_luma8()),
            DynamicImage::ImageLumaA8(base.to_luma_alpha8()),
            DynamicImage::ImageRgb8(base.to_rgb8()),
            base.clone(),
            DynamicImage::ImageLuma16(base.to_luma16()),
            DynamicImage::ImageLumaA16(base.to_luma_alpha16()),
            DynamicImage::ImageRgb16(base.to_rgb16()),
            DynamicImage::ImageRgba16(base.to_rgba16()),
        ];
        let dir = tempfile::tempdir().unwrap();
        for (k, img) in types.iter().enumerate() {
            for ext in [
                "png", "tif", "jpg", "webp", "bmp", "gif", "ppm", "pgm", "pam",
            ] {
                let p = dir.path().join(format!("t{k}.{ext}"));
                save(&p, img, 90).unwrap_or_else(|e| panic!("{:?} as .{ext}: {e}", img.color()));
                let back =
                    image::open(&p).unwrap_or_else(|e| panic!("{:?} as .{ext}: {e}", img.color()));
                assert_eq!((back.width(), back.height()), (5, 3), ".{ext}");
                let keeps_alpha = matches!(ext, "png" | "tif" | "webp" | "bmp" | "gif" | "pam");
                if img.color().has_alpha() && keeps_alpha {
                    assert_eq!(
                        back.to_rgba8().get_pixel(0, 0)[3],
                        0,
                        "{:?} as .{ext}",
                        img.color()
                    );
                }
                let head = std::fs::read(&p).unwrap();
                match ext {
                    "ppm" => assert!(head.starts_with(b"P6"), "{:?}", img.color()),
                    "pgm" => assert!(head.starts_with(b"P5"), "{:?}", img.color()),
                    _ => {}
                }
            }
        }
    }

    /// A JPEG of `w × h` with a gradient in blue `b`, encoded in memory.
    fn jpeg(w: u32, h: u32, b: u8) -> Vec<u8> {
        let img = RgbImage::from_fn(w, h, |x, y| Rgb([(x * 7) as u8, (y * 5) as u8, b]));
        let mut bytes = Vec::new();
        DynamicImage::ImageRgb8(img)
            .write_to(&mut std::io::Cursor::new(&mut bytes), ImageFormat::Jpeg)
            .unwrap();
        bytes
    }

    #[test]
    fn decoding_into_a_recycled_image_equals_a_fresh_decode() {
        let path = Path::new("face.jpg");
        let opts = LoadOptions::default();
        let bytes = jpeg(37, 29, 90);
        let (fresh, _) = decode(path, &bytes, &opts).unwrap();
        // Spares of the same size with other pixels, larger, smaller, and
        // of other types: each is overwritten or replaced.
        let spare = |w, h| decode(path, &jpeg(w, h, 200), &opts).unwrap().0;
        let spares = [
            spare(37, 29),
            spare(80, 60),
            spare(5, 4),
            DynamicImage::new_rgba16(37, 29),
            DynamicImage::new_luma8(37, 29),
        ];
        for spare in spares {
            let what = format!("{:?} {}x{}", spare.color(), spare.width(), spare.height());
            recycle(spare);
            let (img, _) = decode(path, &bytes, &opts).unwrap();
            assert!(img == fresh, "after a spare {what}");
        }
    }
}
