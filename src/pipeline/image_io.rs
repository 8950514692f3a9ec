//! Reading and writing images: decoding limits, EXIF orientation, and
//! atomic saves by extension.

use crate::error::{Error, Result};
use crate::fsutil::write_atomic_with;
use image::{DynamicImage, ImageDecoder, ImageFormat, ImageReader};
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
/// orientation was applied.
pub fn load(path: &Path, opts: &LoadOptions) -> Result<(DynamicImage, bool)> {
    decode(path, &read(path)?, opts)
}

/// Decodes the image file `path` whose contents are `bytes`, as [`load`]
/// does. The format is guessed from the contents, else taken from the
/// extension.
pub fn decode(path: &Path, bytes: &[u8], opts: &LoadOptions) -> Result<(DynamicImage, bool)> {
    let mut reader = ImageReader::new(std::io::Cursor::new(bytes));
    if let Ok(f) = ImageFormat::from_path(path) {
        reader.set_format(f);
    }
    let mut reader = reader
        .with_guessed_format()
        .map_err(|e| Error::image(path, format!("cannot read image: {e}")))?;
    if reader.format().is_none() {
        return Err(Error::image(
            path,
            "not an image (unrecognised file format)",
        ));
    }
    let mut limits = image::Limits::default();
    // Room for a 16-bit RGBA decode of the allowed size, plus slack.
    limits.max_alloc = Some(opts.max_pixels.saturating_mul(8).saturating_add(1 << 26));
    reader.limits(limits);
    let mut decoder = reader
        .into_decoder()
        .map_err(|e| Error::image(path, format!("cannot read image header: {e}")))?;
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
    let mut img = DynamicImage::from_decoder(decoder)
        .map_err(|e| Error::image(path, format!("cannot decode image: {e}")))?;
    let mut applied = false;
    if let Some(o) = orientation {
        if o != image::metadata::Orientation::NoTransforms {
            img.apply_orientation(o);
            applied = true;
        }
    }
    Ok((img, applied))
}

/// Saves an image atomically, in the format its extension names (PNG
/// keeps 16 bits and alpha; JPEG drops alpha and is written at `quality`).
pub fn save(path: &Path, img: &DynamicImage, jpeg_quality: u8) -> Result<()> {
    let format = ImageFormat::from_path(path).map_err(|_| {
        Error::Invalid(format!(
            "{}: unknown image extension (use .png or .jpg)",
            path.display()
        ))
    })?;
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
            ImageFormat::Png => {
                let enc = image::codecs::png::PngEncoder::new_with_quality(
                    w,
                    image::codecs::png::CompressionType::Fast,
                    image::codecs::png::FilterType::Adaptive,
                );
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
