//! The paper's figures, regenerated from `data/synthetic` and the London
//! faces of `../shared/data/faces` (`facenorm figures`):
//!
//! - Figure 1: a checkerboard warped by six anchors (four fixed, two
//!   moved) by thin-plate splines with increasing λ and by Gaussians of
//!   three σ;
//! - Figure 2 (Galton): two faces superimposed after alignment by
//!   similarity on the pupils, affine on pupils and mouth, and thin-plate
//!   with a chin point;
//! - Figure 6: a λ animation of one face whose mouth and brow anchors move
//!   (Gaussian radials, forward mapping as in the paper), with the
//!   thin-plate counterpart of Figure 7;
//! - extras: a morph continuum between two faces, and a landmark overlay
//!   with a warped grid on the synthetic face.
//!
//! Each figure's parameters are listed in `README.md`, written beside them.

use super::anchors::Anchors;
use super::animate::{frames, write_animation, Sweep};
use super::blend::blend;
use super::grid::{self, Pattern};
use super::image_warp::{fit_warp, warp_image, WarpSpec};
use super::morph::{morph, MorphPair};
use super::overlay::{self, draw_text, Style};
use crate::error::{Error, Result};
use crate::landmarks::{read_shape, Point, Shape};
use crate::pipeline::image_io::{load, save, LoadOptions};
use crate::pipeline::{align_face, AlignConfig};
use crate::template::Template;
use crate::transform::{Kernel, Model, PerAnchor, RbfParams, Units};
use crate::warp::{Direction, WarpOptions};
use image::{imageops, DynamicImage, Rgba, RgbaImage};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Where the figures come from and go.
#[derive(Debug, Clone)]
pub struct FigureOptions {
    /// Output folder (created).
    pub out: PathBuf,
    /// The synthetic example set (`data/synthetic`).
    pub synthetic: PathBuf,
    /// The real faces (`../shared/data/faces`); `None` skips the face figures.
    pub faces: Option<PathBuf>,
}

/// One file written, with what it shows.
#[derive(Debug, Clone)]
pub struct Written {
    /// The file.
    pub path: PathBuf,
    /// Its caption and parameters, one line of Markdown.
    pub caption: String,
}

/// One panel of Figure 1.
#[derive(Debug, Clone)]
pub struct Panel {
    /// File stem (`fig1_c_tps_exact`).
    pub name: String,
    /// Short label drawn on the montage.
    pub label: String,
    /// Parameters in words, for the README.
    pub params: String,
    /// The warped board (RGBA, alpha = coverage), without markings.
    pub image: DynamicImage,
}

/// Figure 1's canvas side, margin and checkerboard cell (px).
pub const FIG1_SIZE: u32 = 256;
/// Grey margin around the board in Figure 1 (px).
pub const FIG1_MARGIN: u32 = 32;
/// Checkerboard cell of Figure 1 (px).
pub const FIG1_CELL: u32 = 24;

/// Figure 1's anchors: four fixed near the board's corners, two near the
/// centre moved moderately (a twist).
pub fn fig1_anchors() -> Anchors {
    let p = Point::new;
    let src = vec![
        p(72.0, 72.0),
        p(184.0, 72.0),
        p(72.0, 184.0),
        p(184.0, 184.0),
        p(104.0, 128.0),
        p(152.0, 128.0),
    ];
    let mut dst = src.clone();
    dst[4] = p(100.0, 108.0);
    dst[5] = p(156.0, 148.0);
    // Anchors are fixed by construction for 0..4.
    Anchors { src, dst }
}

fn rbf(kernel: Kernel, lambda: f64, sigma: f64) -> Model {
    Model::Rbf(RbfParams {
        kernel,
        sigma: PerAnchor::Global(sigma),
        lambda: PerAnchor::Global(lambda),
        units: Units::Normalized { w: 1.0, h: 1.0 },
    })
}

/// The thin-plate λ values of Figure 1 (normalised units), increasing.
pub const FIG1_LAMBDAS: [f64; 3] = [10.0, 100.0, 1000.0];
/// "Almost affine": a λ large enough that the map is nearly the
/// least-squares affine fit.
pub const FIG1_ALMOST_AFFINE: f64 = 1e6;
/// The Gaussian σ values of Figure 1 (normalised units), decreasing (the
/// warp gets more local).
pub const FIG1_SIGMAS: [f64; 3] = [0.2, 0.1, 0.05];

/// The panels of Figure 1 (the source board first), warped backward and
/// bilinear on the 256 × 256 canvas.
pub fn figure1_panels() -> Result<Vec<Panel>> {
    let a = fig1_anchors();
    let pat = Pattern::Checkerboard { cell: FIG1_CELL };
    let board = grid::pattern(FIG1_SIZE, FIG1_SIZE, pat, FIG1_MARGIN)?;
    let mut out = vec![Panel {
        name: "fig1_a_source".into(),
        label: "A SOURCE".into(),
        params: "the board, 4 fixed anchors (crosses) and 2 moved ones (cross → box)".into(),
        image: DynamicImage::ImageRgb8(board).to_rgba8().into(),
    }];
    let mut runs: Vec<(String, String, String, Model)> = vec![(
        "fig1_b_tps_exact".into(),
        "B TPS L=0".into(),
        "thin-plate, λ = 0 (exact interpolation)".into(),
        rbf(Kernel::ThinPlate, 0.0, 0.1),
    )];
    for (k, l) in FIG1_LAMBDAS.iter().enumerate() {
        let c = (b'C' + k as u8) as char;
        runs.push((
            format!("fig1_{}_tps_lambda_{l}", c.to_ascii_lowercase()),
            format!("{c} TPS L={l}"),
            format!("thin-plate, λ = {l}"),
            rbf(Kernel::ThinPlate, *l, 0.1),
        ));
    }
    runs.push((
        "fig1_f_almost_affine".into(),
        "F ALMOST AFFINE".into(),
        format!("thin-plate, λ = {FIG1_ALMOST_AFFINE:e}: almost the least-squares affine map"),
        rbf(Kernel::ThinPlate, FIG1_ALMOST_AFFINE, 0.1),
    ));
    for (k, s) in FIG1_SIGMAS.iter().enumerate() {
        let c = (b'G' + k as u8) as char;
        runs.push((
            format!("fig1_{}_gauss_sigma_{s}", c.to_ascii_lowercase()),
            format!("{c} GAUSS S={s}"),
            format!("Gaussian, σ = {s} ({:.0} px), λ = 0", s * FIG1_SIZE as f64),
            rbf(Kernel::Gaussian, 0.0, *s),
        ));
    }
    for (name, label, params, model) in runs {
        let mut spec = WarpSpec::new(model);
        spec.size = Some((FIG1_SIZE, FIG1_SIZE));
        let image = grid::render(&a, &spec, pat, FIG1_MARGIN)?;
        out.push(Panel {
            name,
            label,
            params,
            image,
        });
    }
    Ok(out)
}

/// Puts `tiles` (all the same size) in a grid of `cols` columns with a
/// white gap, each labelled at its top-left corner.
pub fn montage(tiles: &[(RgbaImage, String)], cols: u32, font: u32) -> Result<RgbaImage> {
    let (tw, th) = tiles
        .first()
        .map(|(t, _)| t.dimensions())
        .ok_or_else(|| Error::Invalid("montage of no tiles".into()))?;
    let cols = cols.clamp(1, tiles.len() as u32);
    let rows = (tiles.len() as u32).div_ceil(cols);
    let gap = 6;
    let mut m = RgbaImage::from_pixel(
        cols * (tw + gap) + gap,
        rows * (th + gap) + gap,
        Rgba([255, 255, 255, 255]),
    );
    for (k, (t, label)) in tiles.iter().enumerate() {
        if t.dimensions() != (tw, th) {
            return Err(Error::Invalid(format!("montage tile {k} has another size")));
        }
        let (c, r) = (k as u32 % cols, k as u32 / cols);
        let (x, y) = (gap + c * (tw + gap), gap + r * (th + gap));
        let mut tile = RgbaImage::from_pixel(tw, th, Rgba([255, 255, 255, 255]));
        imageops::overlay(&mut tile, t, 0, 0);
        if !label.is_empty() {
            draw_text(
                &mut tile,
                2 * font as i64,
                2 * font as i64,
                label,
                font,
                Rgba([255, 255, 255, 255]),
            );
        }
        imageops::replace(&mut m, &tile, x as i64, y as i64);
    }
    Ok(m)
}

/// Crops the square `[x0, x0 + side) × [y0, y0 + side)` of `img` and
/// scales it to `out × out`, carrying `shape` along (pixel centres:
/// `p' = (p − o + ½)·s − ½`).
pub fn crop_scale(
    img: &DynamicImage,
    shape: &Shape,
    x0: u32,
    y0: u32,
    side: u32,
    out: u32,
) -> Result<(DynamicImage, Shape)> {
    if x0 + side > img.width() || y0 + side > img.height() || side == 0 || out == 0 {
        return Err(Error::Invalid(format!(
            "crop {side}×{side} at ({x0}, {y0}) does not fit a {}×{} image",
            img.width(),
            img.height()
        )));
    }
    let c = img.crop_imm(x0, y0, side, side);
    let r = c.resize_exact(out, out, imageops::FilterType::Triangle);
    let s = out as f64 / side as f64;
    let pts = shape
        .points
        .iter()
        .map(|p| {
            Point::new(
                (p.x - x0 as f64 + 0.5) * s - 0.5,
                (p.y - y0 as f64 + 0.5) * s - 0.5,
            )
        })
        .collect();
    Ok((r, Shape::new(pts)))
}

/// The London crop used by the face figures: a 700 px square around the
/// face of the 1350 px photographs, scaled to 350 px.
const CROP: (u32, u32, u32, u32) = (325, 330, 700, 350);

fn london_face(dir: &Path, id: &str) -> Result<(DynamicImage, Shape)> {
    let img_path = dir.join(format!("{id}.jpg"));
    let (img, _) = load(&img_path, &LoadOptions::default())?;
    let shape = read_shape(&dir.join(format!("{id}.tem")))?;
    crop_scale(&img, &shape, CROP.0, CROP.1, CROP.2, CROP.3)
}

/// The frl189 template carried into the London crop's frame.
fn london_template() -> Result<Template> {
    let mut t = Template::builtin("frl189")
        .ok_or_else(|| Error::Invalid("built-in template frl189 is missing".into()))?;
    let s = CROP.3 as f64 / CROP.2 as f64;
    for p in &mut t.shape.points {
        *p = Point::new(
            (p.x - CROP.0 as f64 + 0.5) * s - 0.5,
            (p.y - CROP.1 as f64 + 0.5) * s - 0.5,
        );
    }
    t.width = CROP.3;
    t.height = CROP.3;
    Ok(t)
}

struct Out {
    dir: PathBuf,
    written: Vec<Written>,
    page: String,
}

impl Out {
    fn save(&mut self, name: &str, img: &DynamicImage, caption: &str) -> Result<()> {
        let p = self.dir.join(name);
        save(&p, img, 92)?;
        self.add(p, caption);
        Ok(())
    }
    fn add(&mut self, path: PathBuf, caption: &str) {
        self.written.push(Written {
            path,
            caption: caption.to_string(),
        });
    }
    fn image_md(&mut self, name: &str, caption: &str) {
        let _ = writeln!(self.page, "![{caption}]({name})\n\n*{name}*: {caption}\n");
    }
}

fn rgba(img: &DynamicImage) -> RgbaImage {
    // Show coverage over white, as a page would.
    let mut bg = RgbaImage::from_pixel(img.width(), img.height(), Rgba([255, 255, 255, 255]));
    imageops::overlay(&mut bg, &img.to_rgba8(), 0, 0);
    bg
}

fn figure1(o: &mut Out) -> Result<()> {
    let panels = figure1_panels()?;
    let a = fig1_anchors();
    let style = Style {
        radius: 4,
        ..Style::for_size(FIG1_SIZE)
    };
    let _ = writeln!(
        o.page,
        "## Figure 1: a checkerboard warped by six anchors\n\n\
         Canvas {s}×{s} px, board cells {c} px in a grey margin of {m} px. Anchors \
         (x,y → u,v): {list}. Backward mapping, bilinear sampling, normalised units \
         (λ_raw = λ·N·10⁻⁴·w·h, σ_raw = σ·√(w·h)). Crosses mark where the anchors \
         start, boxes where they must go. Thin-plate (B–F) is global and smooth and λ trades \
         exactness at the moved anchors for smoothness, down to the affine map (F); the \
         Gaussians (G–I) are local: the narrower σ, the wilder the warp near the moved \
         anchors and the closer to affine away from them. (Here g = exp(−r²/σ²), so narrower means smaller σ; \
         the paper's σ is its inverse. The useful λ range depends on the kernel: the thin-plate \
         G entries grow as r² log r, the Gaussian's are ≤ 1, so thin-plate needs λ ≈ 10–1000 here \
         where the Gaussian of Figure 6 needs 10⁻⁴–10⁻¹.)\n",
        s = FIG1_SIZE,
        c = FIG1_CELL,
        m = FIG1_MARGIN,
        list = a
            .src
            .iter()
            .zip(&a.dst)
            .map(|(s, d)| format!("({},{} → {},{})", s.x, s.y, d.x, d.y))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let mut tiles = Vec::new();
    for (k, p) in panels.iter().enumerate() {
        let mut im = rgba(&p.image);
        if k == 0 {
            overlay::draw_moves(&mut im, &a.src, &a.dst, &style);
        } else {
            for d in &a.dst {
                overlay::draw_box(
                    &mut im,
                    *d,
                    &Style {
                        color: Rgba([255, 40, 40, 255]),
                        ..style
                    },
                );
            }
        }
        o.save(
            &format!("{}.png", p.name),
            &DynamicImage::ImageRgba8(im.clone()),
            &p.params,
        )?;
        tiles.push((im, p.label.clone()));
    }
    let m = montage(&tiles, 3, 2)?;
    o.save(
        "fig1_montage.png",
        &DynamicImage::ImageRgba8(m),
        "Figure 1, all panels",
    )?;
    o.image_md("fig1_montage.png", "Figure 1: A source; B thin-plate exact; C–E thin-plate λ increasing; F almost affine; G–I Gaussian σ decreasing");
    let _ = writeln!(o.page, "| panel | file | parameters |\n|---|---|---|");
    for p in &panels {
        let _ = writeln!(
            o.page,
            "| {} | [{n}.png]({n}.png) | {} |",
            &p.label[..1],
            p.params,
            n = p.name
        );
    }
    let _ = writeln!(o.page);
    Ok(())
}

fn galton(o: &mut Out, faces: &Path, ids: [&str; 2]) -> Result<()> {
    let t = london_template()?;
    let a = london_face(faces, ids[0])?;
    let b = london_face(faces, ids[1])?;
    let _ = writeln!(
        o.page,
        "## Figure 2: Galton's superimposition, and its generalisations\n\n\
         London faces {} and {} (FRL 189 points), cropped to the face and scaled to \
         {s}×{s} px, aligned onto the built-in `frl189` template (carried into the same \
         frame) and superimposed 50/50 (`blend`). Red crosses: the template's alignment \
         points. Without alignment the two faces are a blur; similarity on the pupils \
         (Galton) registers the eyes only; affine on pupils and mouth registers the mouth \
         as well; the thin-plate spline through pupils, mouth and chin also matches the \
         chin (each map is exact on its points).\n",
        ids[0],
        ids[1],
        s = CROP.3
    );
    let modes: [(&str, &str, &str, Model); 3] = [
        (
            "galton_similarity",
            "SIMILARITY",
            "similarity, exact on `eyes` (pupils 0, 1)",
            Model::Similarity,
        ),
        (
            "galton_affine",
            "AFFINE",
            "affine, exact on `eyes-mouth` (pupils, mean of mouth corners 87, 93)",
            Model::Affine,
        ),
        (
            "galton_tps",
            "THIN-PLATE",
            "thin-plate, λ = 0, on `eyes-mouth-chin` (pupils, mouth centre, chin 129)",
            rbf(Kernel::ThinPlate, 0.0, 0.1),
        ),
    ];
    let sets = ["eyes", "eyes-mouth", "eyes-mouth-chin"];
    let raw = blend(&[a.0.clone(), b.0.clone()], None)?;
    let mut tiles = vec![(rgba(&raw), "NONE".to_string())];
    o.save(
        "galton_none.jpg",
        &raw,
        "the two faces superimposed without alignment",
    )?;
    let style = Style::for_size(CROP.3);
    for ((name, label, params, model), set) in modes.into_iter().zip(sets) {
        let cfg = AlignConfig {
            model,
            selection: t.selection(set)?,
            merge_distance: 0.5,
            direction: Direction::Backward,
        };
        let mut aligned = Vec::new();
        for (img, shape) in [&a, &b] {
            let al = align_face(shape, &t, &cfg)?;
            aligned.push(crate::warp::warp_backward(
                img,
                &al.map,
                t.width,
                t.height,
                &WarpOptions::default(),
            )?);
        }
        let bl = blend(&aligned, None)?;
        let mut im = rgba(&bl);
        for p in cfg.selection.apply(&t.shape)? {
            overlay::draw_cross(&mut im, p, &style);
        }
        let img = DynamicImage::ImageRgba8(im.clone());
        o.save(&format!("{name}.jpg"), &img, params)?;
        tiles.push((im, label.to_string()));
    }
    let m = montage(&tiles, 4, 3)?;
    o.save(
        "galton_montage.jpg",
        &DynamicImage::ImageRgba8(m),
        "Figure 2, all panels",
    )?;
    o.image_md("galton_montage.jpg", "no alignment; similarity (pupils); affine (pupils + mouth); thin-plate (pupils + mouth + chin)");
    let _ = writeln!(o.page, "| panel | file | parameters |\n|---|---|---|");
    let _ = writeln!(
        o.page,
        "| none | [galton_none.jpg](galton_none.jpg) | plain superimposition |"
    );
    for (name, label, params) in [
        (
            "galton_similarity",
            "similarity",
            "similarity, exact on `eyes` (pupils 0, 1)",
        ),
        (
            "galton_affine",
            "affine",
            "affine, exact on `eyes-mouth` (pupils, mean of 87, 93)",
        ),
        (
            "galton_tps",
            "thin-plate",
            "thin-plate, λ = 0, on `eyes-mouth-chin` (+ chin 129)",
        ),
    ] {
        let _ = writeln!(o.page, "| {label} | [{name}.jpg]({name}.jpg) | {params} |");
    }
    let _ = writeln!(o.page);
    Ok(())
}

/// The expression edit of the λ animation: FRL point index and move (px on
/// the 350 px crop). Mouth corners up and out (a smile), inner brows up.
pub const EXPRESSION_MOVES: &[(usize, f64, f64)] = &[
    (87, -8.0, -13.0),
    (93, 8.0, -13.0),
    (88, -2.0, -4.0),
    (92, 2.0, -4.0),
    (104, -3.0, -6.0),
    (108, 3.0, -6.0),
    (75, 0.0, -10.0),
    (76, 0.0, -10.0),
    (77, 0.0, -10.0),
    (78, 0.0, -10.0),
    (74, 0.0, -6.0),
    (79, 0.0, -6.0),
];
/// Fixed anchors of the λ animation (FRL indices): pupils, eye corners,
/// nose, lip centres, chin and jaw.
pub const EXPRESSION_FIXED: &[usize] = &[0, 1, 18, 22, 23, 27, 55, 90, 106, 129, 127, 131, 71, 82];
/// λ values of the animation (normalised units), from almost affine to exact.
pub const ANIMATION_LAMBDAS: &[f64] = &[0.1, 0.01, 0.003, 0.001, 3e-4, 1e-4, 3e-5, 0.0];
/// Gaussian σ of the animation (normalised units).
pub const ANIMATION_SIGMA: f64 = 0.06;

/// The anchors of the λ animation for a face with FRL landmarks `shape`.
pub fn expression_anchors(shape: &Shape) -> Result<Anchors> {
    let get = |i: usize| {
        shape.points.get(i).copied().ok_or_else(|| {
            Error::Invalid(format!(
                "face has no landmark {i} (need the FRL 189-point scheme)"
            ))
        })
    };
    let (mut src, mut dst) = (Vec::new(), Vec::new());
    for &i in EXPRESSION_FIXED {
        let p = get(i)?;
        src.push(p);
        dst.push(p);
    }
    for &(i, dx, dy) in EXPRESSION_MOVES {
        let p = get(i)?;
        src.push(p);
        dst.push(Point::new(p.x + dx, p.y + dy));
    }
    Anchors::new(src, dst)
}

fn lambda_animation(o: &mut Out, faces: &Path, id: &str) -> Result<()> {
    let (img, shape) = london_face(faces, id)?;
    let anchors = expression_anchors(&shape)?;
    let model = rbf(Kernel::Gaussian, 0.0, ANIMATION_SIGMA);
    let mut spec = WarpSpec::new(model);
    // The paper made Figures 6 and 7 by forward mapping.
    spec.direction = Direction::Forward;
    let fr = frames(
        &img,
        &anchors,
        &spec,
        &Sweep::Lambdas(ANIMATION_LAMBDAS.to_vec()),
    )?;
    let flat: Vec<DynamicImage> = fr
        .iter()
        .map(|f| DynamicImage::ImageRgba8(rgba(f)))
        .collect();
    let gif = o.dir.join("lambda_animation.gif");
    // Longer first and last frames would need per-frame delays; repeat them instead.
    let mut seq = vec![flat[0].clone(); 3];
    seq.extend(flat.iter().cloned());
    seq.extend(std::iter::repeat_n(flat[flat.len() - 1].clone(), 4));
    write_animation(&gif, &seq, 150)?;
    let lambdas = ANIMATION_LAMBDAS
        .iter()
        .map(|l| l.to_string())
        .collect::<Vec<_>>()
        .join(", ");
    o.add(gif, &format!("λ animation, λ = {lambdas}"));
    let style = Style::for_size(CROP.3);
    let mut src_img = rgba(&DynamicImage::ImageRgba8(img.to_rgba8()));
    overlay::draw_moves(&mut src_img, &anchors.src, &anchors.dst, &style);
    o.save(
        "lambda_anchors.jpg",
        &DynamicImage::ImageRgba8(src_img.clone()),
        "the face with its anchors: crosses fixed, lines to boxes the moves",
    )?;
    let mut tiles = vec![(src_img, "ANCHORS".to_string())];
    // Every other frame and the last: enough to see the change, a smaller file.
    let n = flat.len();
    for (k, (f, l)) in flat.iter().zip(ANIMATION_LAMBDAS).enumerate() {
        if k % 2 == 0 || k + 1 == n {
            tiles.push((f.to_rgba8(), format!("L={l}")));
        }
    }
    let m = montage(&tiles, 3, 3)?;
    o.save(
        "lambda_montage.jpg",
        &DynamicImage::ImageRgba8(m),
        "the animation's frames",
    )?;
    let last = flat[flat.len() - 1].clone();
    o.save(
        "lambda_exact.jpg",
        &last,
        "the last frame: Gaussian, λ = 0 (exact)",
    )?;
    // Figure 7: the same anchors by the thin-plate spline.
    let mut tps = WarpSpec::new(rbf(Kernel::ThinPlate, 0.0, 0.1));
    tps.direction = Direction::Forward;
    let t = warp_image(&img, &anchors, &tps)?;
    o.save(
        "lambda_tps_exact.jpg",
        &DynamicImage::ImageRgba8(rgba(&t)),
        "the same moves by the thin-plate spline (Figure 7)",
    )?;

    let _ = writeln!(
        o.page,
        "## Figure 6: an animation from one snapshot, by λ\n\n\
         London face {id}, cropped and scaled to {s}×{s} px. {nf} fixed anchors (FRL points \
         {fixed:?}) and {nm} moved ones: mouth corners 87/93 up and out by (∓8, −13) px, the upper \
         lip's sides 88/92 by (∓2, −4), the lower lip's 104/108 by (∓3, −6), inner brows 75–78 up \
         10 px and the brows above the pupils 74/79 up 6 px. Gaussian radials, σ = {sig} ({sigpx:.0} px), forward mapping as in the paper, λ (normalised) \
         sweeping {lambdas}. The first frame is close to the least-squares affine map of the anchors \
         (here nearly the identity, since most anchors are fixed); the last interpolates them exactly: \
         a smile with raised brows.\n",
        s = CROP.3,
        nf = EXPRESSION_FIXED.len(),
        fixed = EXPRESSION_FIXED,
        nm = EXPRESSION_MOVES.len(),
        sig = ANIMATION_SIGMA,
        sigpx = ANIMATION_SIGMA * CROP.3 as f64,
    );
    o.image_md("lambda_animation.gif", "the λ animation (GIF, loops)");
    o.image_md(
        "lambda_montage.jpg",
        "its frames, with the anchors (crosses fixed, boxes moved targets)",
    );
    o.image_md("lambda_tps_exact.jpg", "Figure 7's counterpart: the same anchors by the thin-plate spline (λ = 0), to compare with the Gaussian's last frame");
    Ok(())
}

fn morph_continuum(o: &mut Out, faces: &Path, ids: [&str; 2]) -> Result<()> {
    let t = london_template()?;
    let cfg = AlignConfig {
        model: Model::Similarity,
        selection: t.selection("eyes")?,
        merge_distance: 0.5,
        direction: Direction::Backward,
    };
    let mut al = Vec::new();
    for id in ids {
        let (img, shape) = london_face(faces, id)?;
        let a = align_face(&shape, &t, &cfg)?;
        let w =
            crate::warp::warp_backward(&img, &a.map, t.width, t.height, &WarpOptions::default())?;
        al.push((w, a.carried));
    }
    let pair = MorphPair {
        a: &al[0].0,
        la: &al[0].1,
        b: &al[1].0,
        lb: &al[1].1,
    };
    let model = rbf(Kernel::ThinPlate, 0.0, 0.1);
    let ts = [0.0, 0.25, 0.5, 0.75, 1.0];
    let mut tiles = Vec::new();
    let mut seq = Vec::new();
    for &tt in &ts {
        let m = morph(
            &pair,
            tt,
            &model,
            t.width,
            t.height,
            &WarpOptions::default(),
            0.5,
        )?;
        let im = rgba(&m);
        seq.push(DynamicImage::ImageRgba8(im.clone()));
        tiles.push((im, format!("T={tt}")));
    }
    let m = montage(&tiles, 5, 3)?;
    o.save(
        "morph_continuum.jpg",
        &DynamicImage::ImageRgba8(m),
        "a morph continuum",
    )?;
    let mut back = seq.clone();
    back.extend(seq.iter().rev().skip(1).take(seq.len() - 2).cloned());
    let gif = o.dir.join("morph_continuum.gif");
    write_animation(&gif, &back, 300)?;
    o.add(gif, "the morph continuum, animated");
    let _ = writeln!(
        o.page,
        "## Extra: a morph continuum (`animate --morph`)\n\n\
         London faces {} → {}, first aligned by similarity on the pupils onto the `frl189` \
         template, then morphed with all 189 landmarks (thin-plate, λ = 0, coincident \
         points merged): at t the shape is (1−t)·A + t·B and the colours are mixed (1−t) : t. \
         t = {ts:?}.\n",
        ids[0], ids[1]
    );
    o.image_md(
        "morph_continuum.jpg",
        "morph continuum, t = 0, 0.25, 0.5, 0.75, 1",
    );
    Ok(())
}

fn synthetic_overlay(o: &mut Out, dir: &Path) -> Result<()> {
    let (img, _) = load(&dir.join("face.png"), &LoadOptions::default())?;
    let shape = read_shape(&dir.join("template.csv"))?;
    let mut style = Style::for_size(img.width());
    style.numbers = true;
    let mut a = rgba(&img);
    overlay::draw_landmarks(&mut a, &shape, &style);
    // A smile on the synthetic face: mouth corners up, everything else fixed.
    let mut dst = shape.points.clone();
    dst[13].y -= 10.0;
    dst[13].x -= 4.0;
    dst[14].y -= 10.0;
    dst[14].x += 4.0;
    let anchors = Anchors::new(shape.points.clone(), dst)?;
    let spec = WarpSpec::new(rbf(Kernel::Gaussian, 0.0, 0.1));
    let warped = warp_image(&img, &anchors, &spec)?;
    let mut b = rgba(&warped);
    let fwd = fit_warp(
        &anchors,
        &spec.model,
        Direction::Forward,
        img.width(),
        img.height(),
        0.0,
    )?;
    overlay::draw_grid(
        &mut b,
        Some(&fwd),
        img.width(),
        img.height(),
        16,
        1,
        Rgba([0, 200, 255, 160]),
    );
    overlay::draw_moves(
        &mut b,
        &anchors.src,
        &anchors.dst,
        &Style::for_size(img.width()),
    );
    let m = montage(&[(a, String::new()), (b, String::new())], 2, 1)?;
    o.save("overlay_synthetic.png", &DynamicImage::ImageRgba8(m), "the synthetic face with its numbered landmarks, and warped by a smile with the grid it bent")?;
    let _ = writeln!(
        o.page,
        "## Extra: checking landmarks and warps by eye (`overlay`)\n\n\
         Left: `data/synthetic/face.png` with its 25 landmarks, numbered (built-in 3×5 font). \
         Right: the same face warped (Gaussian, σ = 0.1, λ = 0, all 25 landmarks as anchors) so \
         the mouth corners 13/14 move up 10 px and out 4 px; the blue lines are a 16 px grid \
         carried through the forward map: straight far from the mouth, bent around it.\n"
    );
    o.image_md(
        "overlay_synthetic.png",
        "landmarks numbered; a warp and its grid",
    );
    Ok(())
}

/// Regenerates every figure into `opts.out` and writes `README.md` there.
/// Returns what was written, in order. Face figures need `opts.faces`
/// (with `frl_london_neutral/`); without it only the synthetic ones are made.
pub fn make_all(opts: &FigureOptions) -> Result<Vec<Written>> {
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    let mut o = Out {
        dir: opts.out.clone(),
        written: Vec::new(),
        page: String::from(
            "# Figures after Arad, Dyn, Reisfeld & Yeshurun (1994)\n\n\
             Regenerate with `facenorm figures --out docs/figures` (from the repository root, \
             with `../shared` beside it). Every image below was made by the tools of this crate \
             (`facenorm grid`, `warp`, `animate`, `blend`, `overlay`); parameters are in \
             normalised units unless said otherwise. London faces: Face Research Lab London Set, \
             DeBruine & Jones 2017, CC BY 4.0, doi:10.6084/m9.figshare.5047666.v5.\n\n",
        ),
    };
    figure1(&mut o)?;
    match &opts.faces {
        Some(f) => {
            let london = f.join("frl_london_neutral");
            galton(&mut o, &london, ["001_03", "002_03"])?;
            lambda_animation(&mut o, &london, "001_03")?;
            morph_continuum(&mut o, &london, ["001_03", "002_03"])?;
        }
        None => {
            o.page
                .push_str("*(Face figures skipped: no faces folder.)*\n\n");
        }
    }
    synthetic_overlay(&mut o, &opts.synthetic)?;
    let readme = opts.out.join("README.md");
    crate::fsutil::write_atomic(&readme, o.page.as_bytes())?;
    o.add(readme, "this page");
    Ok(o.written)
}
