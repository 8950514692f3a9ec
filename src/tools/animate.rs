//! Animations from one snapshot (paper §3.3, Figure 6): sweep λ from
//! large (≈ the least-squares affine map) to 0 (exact), or move the
//! anchors step by step; write the frames as PNGs and as an animated GIF
//! or APNG.

use super::image_warp::{fit_warp, warp_with, WarpSpec};
use super::Anchors;
use crate::error::{Error, Result};
use crate::fsutil::write_atomic_with;
use crate::pipeline::image_io::save;
use crate::transform::{Model, PerAnchor};
use image::{DynamicImage, RgbaImage};
use std::path::{Path, PathBuf};

/// What changes from frame to frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Sweep {
    /// One frame per λ, in the given order (the model's λ is replaced).
    Lambdas(Vec<f64>),
    /// `n` frames moving the anchors from where they are (`t = 0`, the
    /// input itself) to their destinations (`t = 1`), `t_k = k/(n−1)`.
    Frames(usize),
}

/// `model` with its λ replaced by `lambda` for every anchor. Fails for
/// linear models, which have no λ.
pub fn with_lambda(model: &Model, lambda: f64) -> Result<Model> {
    match model {
        Model::Rbf(p) => {
            if !(lambda.is_finite() && lambda >= 0.0) {
                return Err(Error::Invalid(format!(
                    "λ = {lambda}: it must be finite and ≥ 0"
                )));
            }
            let mut p = p.clone();
            p.lambda = PerAnchor::Global(lambda);
            Ok(Model::Rbf(p))
        }
        _ => Err(Error::Invalid(
            "a λ sweep needs a radial kernel (similarity and affine maps have no λ)".into(),
        )),
    }
}

/// The frames of an animation of `img` warped by `anchors` (see [`Sweep`]).
pub fn frames(
    img: &DynamicImage,
    anchors: &Anchors,
    spec: &WarpSpec,
    sweep: &Sweep,
) -> Result<Vec<DynamicImage>> {
    let (w, h) = spec.size.unwrap_or((img.width(), img.height()));
    let steps: Vec<(Model, Anchors)> = match sweep {
        Sweep::Lambdas(ls) => {
            if ls.is_empty() {
                return Err(Error::Invalid("no λ values to animate".into()));
            }
            ls.iter()
                .map(|&l| Ok((with_lambda(&spec.model, l)?, anchors.clone())))
                .collect::<Result<_>>()?
        }
        Sweep::Frames(n) => {
            if *n < 2 {
                return Err(Error::Invalid(format!(
                    "an animation needs at least 2 frames, not {n}"
                )));
            }
            (0..*n)
                .map(|k| {
                    let t = k as f64 / (*n - 1) as f64;
                    (spec.model.clone(), anchors.partway(t))
                })
                .collect()
        }
    };
    steps
        .iter()
        .enumerate()
        .map(|(k, (model, a))| {
            // At t = 0 every anchor stays put, which a radial fit handles
            // (it is the identity), but say which frame failed if not.
            let map = fit_warp(a, model, spec.direction, w, h, spec.merge_distance)
                .map_err(|e| Error::Invalid(format!("frame {k}: {e}")))?;
            warp_with(img, &map, spec.direction, w, h, &spec.opts)
        })
        .collect()
}

/// Writes `frames` as `dir/frame_000.png`, `frame_001.png`, ... (creating
/// `dir`) and returns their paths. Frames left in `dir` by a longer
/// animation written there before (`frame_NNN.png` from the count on) are
/// removed, so the folder holds this animation's frames only.
pub fn write_frames(dir: &Path, frames: &[DynamicImage]) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let paths = frames
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let p = dir.join(frame_name(k));
            save(&p, f, 92)?;
            Ok(p)
        })
        .collect::<Result<Vec<_>>>()?;
    for k in frames.len().. {
        let p = dir.join(frame_name(k));
        if !p.is_file() {
            break;
        }
        std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
    }
    Ok(paths)
}

/// The file name of frame `k`.
fn frame_name(k: usize) -> String {
    format!("frame_{k:03}.png")
}

/// The frame number `k` when `name` is the file name [`write_frames`]
/// gives frame `k` (`frame_007.png` → 7), else `None`. Any such file in a
/// frames folder may be overwritten, or removed as a stale frame.
pub fn frame_index(name: &str) -> Option<usize> {
    let k: usize = name
        .strip_prefix("frame_")?
        .strip_suffix(".png")?
        .parse()
        .ok()?;
    (frame_name(k) == name).then_some(k)
}

/// The default frames folder for an animation written to `out`:
/// `STEM_EXT_frames` beside it (`anim.gif` → `anim_gif_frames/`,
/// `anim.apng` → `anim_apng_frames/`). The extension is part of the name
/// so that two animations of one stem keep their frames apart.
pub fn frames_dir_for(out: &Path) -> PathBuf {
    let part = |s: Option<&std::ffi::OsStr>| s.map(|s| s.to_string_lossy().into_owned());
    let stem = part(out.file_stem()).unwrap_or_else(|| "animation".into());
    let name = match part(out.extension()) {
        Some(ext) => format!("{stem}_{ext}_frames"),
        None => format!("{stem}_frames"),
    };
    out.with_file_name(name)
}

/// Writes `frames` (all the same size) as an animation playing them in
/// order, `delay_ms` each, looping forever: a GIF for `.gif`, an APNG for
/// `.png` / `.apng`. Alpha (coverage) is kept; GIF makes it on/off.
pub fn write_animation(path: &Path, frames: &[DynamicImage], delay_ms: u32) -> Result<()> {
    let first = frames
        .first()
        .ok_or_else(|| Error::Invalid("an animation needs at least one frame".into()))?;
    let (w, h) = (first.width(), first.height());
    if let Some((k, f)) = frames
        .iter()
        .enumerate()
        .find(|(_, f)| (f.width(), f.height()) != (w, h))
    {
        return Err(Error::Invalid(format!(
            "frame {k} is {}×{}, frame 0 is {w}×{h}",
            f.width(),
            f.height()
        )));
    }
    let rgba: Vec<RgbaImage> = frames.iter().map(|f| f.to_rgba8()).collect();
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "gif" => write_gif(path, rgba, delay_ms),
        "png" | "apng" => write_apng(path, &rgba, delay_ms),
        _ => Err(Error::Invalid(format!(
            "{}: animations are written as .gif, .png or .apng",
            path.display()
        ))),
    }
}

fn write_gif(path: &Path, frames: Vec<RgbaImage>, delay_ms: u32) -> Result<()> {
    use image::codecs::gif::{GifEncoder, Repeat};
    use image::{Delay, Frame};
    write_atomic_with(path, |w| {
        // Speed 10: the quantiser's good-enough setting; 1 is minutes per frame.
        let mut enc = GifEncoder::new_with_speed(w, 10);
        enc.set_repeat(Repeat::Infinite)
            .map_err(std::io::Error::other)?;
        let delay = Delay::from_numer_denom_ms(delay_ms, 1);
        enc.encode_frames(
            frames
                .into_iter()
                .map(|f| Frame::from_parts(f, 0, 0, delay)),
        )
        .map_err(std::io::Error::other)
    })
}

fn write_apng(path: &Path, frames: &[RgbaImage], delay_ms: u32) -> Result<()> {
    let (w, h) = frames[0].dimensions();
    let n = frames.len() as u32;
    let delay = delay_ms.min(u16::MAX as u32) as u16;
    write_atomic_with(path, |out| {
        let err = std::io::Error::other;
        let mut enc = png::Encoder::new(out, w, h);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_animated(n, 0).map_err(err)?;
        enc.set_frame_delay(delay, 1000).map_err(err)?;
        let mut writer = enc.write_header().map_err(err)?;
        for f in frames {
            writer.write_image_data(f.as_raw()).map_err(err)?;
        }
        writer.finish().map_err(err)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_frames() -> Vec<DynamicImage> {
        let a = RgbaImage::from_pixel(6, 4, image::Rgba([255, 0, 0, 255]));
        let b = RgbaImage::from_pixel(6, 4, image::Rgba([0, 0, 255, 255]));
        vec![DynamicImage::ImageRgba8(a), DynamicImage::ImageRgba8(b)]
    }

    #[test]
    fn gif_and_apng_hold_every_frame() {
        use image::AnimationDecoder;
        let dir = tempfile::tempdir().unwrap();
        let g = dir.path().join("a.gif");
        write_animation(&g, &two_frames(), 100).unwrap();
        let dec = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
            std::fs::File::open(&g).unwrap(),
        ))
        .unwrap();
        let fr: Vec<_> = dec
            .into_frames()
            .collect::<std::result::Result<_, _>>()
            .unwrap();
        assert_eq!(fr.len(), 2);
        assert!(fr[1].buffer().get_pixel(0, 0)[2] > 200);

        let p = dir.path().join("a.png");
        write_animation(&p, &two_frames(), 100).unwrap();
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&p).unwrap()));
        let reader = dec.read_info().unwrap();
        let actl = reader.info().animation_control().unwrap();
        assert_eq!(actl.num_frames, 2);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        assert!(write_animation(&dir.path().join("a.bmp"), &two_frames(), 50).is_err());
        assert!(write_animation(&dir.path().join("a.gif"), &[], 50).is_err());
        let mut f = two_frames();
        f.push(DynamicImage::new_rgba8(3, 3));
        assert!(write_animation(&dir.path().join("a.gif"), &f, 50).is_err());
        assert!(with_lambda(&Model::Affine, 1.0).is_err());
        assert_eq!(
            frames_dir_for(Path::new("x/anim.gif")),
            PathBuf::from("x/anim_gif_frames")
        );
        assert_eq!(
            frames_dir_for(Path::new("anim.apng")),
            PathBuf::from("anim_apng_frames")
        );
        assert_eq!(
            frames_dir_for(Path::new("x/anim")),
            PathBuf::from("x/anim_frames")
        );
        assert_eq!(frame_index("frame_007.png"), Some(7));
        assert_eq!(frame_index("frame_1234.png"), Some(1234));
        for other in [
            "frame_7.png",
            "frame_0007.png",
            "frame_+07.png",
            "frame_007.jpg",
        ] {
            assert_eq!(frame_index(other), None, "{other}");
        }
    }
}
