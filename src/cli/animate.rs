//! `facenorm animate`: animate a warp by λ or by the anchor positions, or
//! morph between two faces.

use super::args::{background, size};
use super::warp::{load_image, not_an_input, AnchorArgs, MapOptions};
use super::{usage, Outcome};
use anyhow::{Context, Result};
use clap::Args;
use facenorm::composite::Background;
use facenorm::landmarks::read_shape;
use facenorm::pipeline::checks::far_outside_message;
use facenorm::tools::animate::{frame_index, frames, frames_dir_for};
use facenorm::tools::morph::{morph, MorphPair};
use facenorm::tools::{flatten, write_animation, write_frames, Sweep};
use image::DynamicImage;
use std::path::{Path, PathBuf};

/// Animate a warp of one image, or morph two faces.
///
/// First form: `animate IMAGE --from SRC --to DST --lambdas 1,0.1,0.01,0`
/// warps IMAGE once per λ (in the order given: from large, near the
/// least-squares affine map, to 0, the exact warp), or with `--frames N`
/// moves the anchors from where they are to DST in N steps. Second form:
/// `animate A --landmarks LA --morph B --morph-landmarks LB --frames N`
/// morphs A into B (shapes and colours blended by t = 0 … 1; the faces
/// should be in one frame, e.g. aligned by `facenorm align`).
///
/// Writes the frames as PNGs (frame_000.png, ... in --frames-dir, by
/// default STEM_EXT_frames/ beside OUT: anim.gif → anim_gif_frames/, so
/// anim.gif and anim.apng keep their frames apart) and OUT, an animated GIF
/// (.gif) or APNG (.png, .apng). Frames a longer earlier animation left in
/// that folder are removed.
#[derive(Args, Debug)]
pub struct AnimateArgs {
    /// The image to animate (face A of a morph).
    image: PathBuf,
    #[command(flatten)]
    anchors: AnchorArgs,
    /// λ values, one frame each, in order (normalised unless --units raw).
    #[arg(
        long,
        value_name = "L,L,...",
        value_delimiter = ',',
        conflicts_with = "frames",
        allow_hyphen_values = true
    )]
    lambdas: Option<Vec<f64>>,
    /// Number of frames moving the anchors (or morphing) from t = 0 to 1.
    #[arg(long, value_name = "N")]
    frames: Option<usize>,
    /// Morph: face B.
    #[arg(
        long,
        value_name = "B",
        requires = "landmarks",
        requires = "morph_landmarks"
    )]
    morph: Option<PathBuf>,
    /// Morph: landmarks of IMAGE (face A).
    #[arg(long, value_name = "LA")]
    landmarks: Option<PathBuf>,
    /// Morph: landmarks of B, same scheme as A's.
    #[arg(long, value_name = "LB")]
    morph_landmarks: Option<PathBuf>,
    #[command(flatten)]
    map: MapOptions,
    /// Output canvas [default: the image's size].
    #[arg(long, value_name = "WxH", value_parser = size)]
    size: Option<(u32, u32)>,
    /// Time per frame in milliseconds.
    #[arg(long, value_name = "MS", default_value = "200")]
    delay: u32,
    /// Folder for the frame PNGs [default: STEM_EXT_frames beside OUT, e.g. anim_gif_frames].
    #[arg(long, value_name = "DIR")]
    frames_dir: Option<PathBuf>,
    /// Background the animation's frames are shown over (GIF has no partial alpha).
    #[arg(long, value_name = "COLOUR", value_parser = background, default_value = "white")]
    background: Background,
    /// Output animation: .gif, or .png / .apng for APNG.
    #[arg(long)]
    out: PathBuf,
}

/// Refuses a frames folder that holds an input named as a frame
/// (`frame_NNN.png`): writing the frames would overwrite it, or remove it
/// as a frame a longer animation left there.
fn frames_spare_inputs(dir: &Path, inputs: &[&Path]) -> Result<()> {
    // A folder that does not exist yet holds no input.
    let Ok(dir_c) = std::fs::canonicalize(dir) else {
        return Ok(());
    };
    for i in inputs {
        let Ok(c) = std::fs::canonicalize(i) else {
            continue;
        };
        let is_frame = c
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(frame_index)
            .is_some();
        if is_frame && c.parent() == Some(dir_c.as_path()) {
            return Err(usage(format!(
                "the frames folder {} holds the input {}: writing the frames there would overwrite or remove it; choose another --frames-dir",
                dir.display(),
                i.display()
            )));
        }
    }
    Ok(())
}

pub fn run(a: AnimateArgs) -> Result<Outcome> {
    let ext = a
        .out
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if !matches!(ext.as_str(), "gif" | "png" | "apng") {
        return Err(usage(format!(
            "--out {}: write the animation as .gif, .png or .apng",
            a.out.display()
        )));
    }
    // Every file read, so that neither the animation nor a frame replaces
    // one (face B and its landmarks included).
    let mut inputs = vec![a.image.as_path()];
    inputs.extend(a.morph.as_deref());
    inputs.extend(a.landmarks.as_deref());
    inputs.extend(a.morph_landmarks.as_deref());
    inputs.extend(a.anchors.files());
    inputs.extend(a.map.files());
    not_an_input(&a.out, &inputs)?;
    let dir = a
        .frames_dir
        .clone()
        .unwrap_or_else(|| frames_dir_for(&a.out));
    frames_spare_inputs(&dir, &inputs)?;
    if a.delay == 0 {
        return Err(usage("--delay must be at least 1 ms"));
    }
    let img = load_image(&a.image)?;
    let (w, h) = a.size.unwrap_or((img.width(), img.height()));
    let spec = a.map.spec(w, h)?;
    // Every frame is held until the animation is written, three times over
    // (the warped frame, over its background, and as the encoder's RGBA).
    let n_frames = a.frames.unwrap_or(5);
    let count = a.lambdas.as_ref().map_or(n_frames, Vec::len) as u64;
    facenorm::mem::check_fits_or(
        count.saturating_mul(w as u64 * h as u64 * 12),
        &format!("an animation of {count} frames of {w}×{h}"),
        "choose fewer frames or a smaller --size",
    )
    .map_err(|e| usage(e.to_string()))?;
    let fr: Vec<DynamicImage> = if let Some(b_path) = &a.morph {
        if a.lambdas.is_some() {
            return Err(usage("a morph takes --frames N, not --lambdas"));
        }
        if a.anchors.from.is_some() || a.anchors.pairs.is_some() {
            return Err(usage(
                "a morph uses --landmarks and --morph-landmarks, not --from/--to/--pairs",
            ));
        }
        let n = n_frames;
        if n < 2 {
            return Err(usage("--frames must be at least 2"));
        }
        let (Some(la), Some(lb)) = (&a.landmarks, &a.morph_landmarks) else {
            return Err(usage(
                "a morph needs --landmarks LA and --morph-landmarks LB",
            ));
        };
        let b = load_image(b_path)?;
        let (la_path, lb_path) = (la, lb);
        let (la, lb) = (read_shape(la)?, read_shape(lb)?);
        // Landmarks of another image (another size, say) would morph
        // nonsense without complaint: as in `run`, far outside is an error.
        for (path, shape, image, which) in
            [(la_path, &la, &img, "IMAGE"), (lb_path, &lb, &b, "--morph")]
        {
            if let Some(m) = far_outside_message(shape, image.width(), image.height()) {
                anyhow::bail!(
                    "{}: {m}, of {which}: are these its landmarks?",
                    path.display()
                );
            }
        }
        let pair = MorphPair {
            a: &img,
            la: &la,
            b: &b,
            lb: &lb,
        };
        // The user's --merge-distance, as warp takes it (it was raised to
        // 0.5 without a word); its default 0.5 merges the closed lips and
        // covered irises many schemes put on top of each other.
        let merge = a.map.merge_distance;
        (0..n)
            .map(|k| {
                let t = k as f64 / (n - 1) as f64;
                morph(&pair, t, &spec.model, w, h, &spec.opts, merge)
                    .with_context(|| format!("morph frame {k} (t = {t})"))
            })
            .collect::<Result<_>>()?
    } else {
        let sweep = match (&a.lambdas, a.frames) {
            (Some(l), None) => {
                if let Some(v) = l.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
                    return Err(usage(format!(
                        "--lambdas: λ = {v}; each must be finite and ≥ 0"
                    )));
                }
                Sweep::Lambdas(l.clone())
            }
            (None, Some(n)) => Sweep::Frames(n),
            _ => return Err(usage("give --lambdas L,L,... or --frames N")),
        };
        if let Sweep::Frames(n) = sweep {
            if n < 2 {
                return Err(usage("--frames must be at least 2"));
            }
        }
        let anchors = a.anchors.read()?;
        frames(&img, &anchors, &spec, &sweep)?
    };
    let paths = write_frames(&dir, &fr)?;
    // Shown over the background: GIF transparency is all or nothing.
    let shown: Vec<DynamicImage> = fr
        .iter()
        .map(|f| flatten(f, a.background).map(|i| DynamicImage::ImageRgba8(i.to_rgba8())))
        .collect::<Result<_, _>>()?;
    write_animation(&a.out, &shown, a.delay)?;
    println!(
        "{} ({} frames in {})",
        a.out.display(),
        paths.len(),
        dir.display()
    );
    Ok(Outcome::Ok)
}
