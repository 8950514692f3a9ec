//! The files of a comparison: `summary.csv`, `per_image.csv`, SVG plots
//! (plotters), difference images and a self-contained `index.html` (every
//! image and plot inlined as a data URI, no script or style from outside).

use super::{thumbs, CompareJob, CompareSummary, HeldOut, ImageRow, ModeSummary};
use crate::error::{Error, Result};
use crate::fsutil::write_atomic;
use crate::pipeline::image_io;
use image::DynamicImage;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Writes every report file under `job.out`; returns the paths written.
/// `composites` are the 8-bit composites, in the modes' order.
pub fn write_all(
    job: &CompareJob,
    s: &CompareSummary,
    composites: &[DynamicImage],
) -> Result<Vec<PathBuf>> {
    let out = &job.out;
    let mut written = Vec::new();
    let p = out.join("summary.csv");
    write_atomic(&p, summary_csv(s)?.as_bytes())?;
    written.push(p);
    let p = out.join("per_image.csv");
    write_atomic(&p, per_image_csv(s)?.as_bytes())?;
    written.push(p);
    let heldout = heldout_svg(s)?;
    let p = out.join("plots").join("heldout.svg");
    write_atomic(&p, heldout.as_bytes())?;
    written.push(p);
    let spread = spread_svg(s)?;
    let p = out.join("plots").join("spread.svg");
    write_atomic(&p, spread.as_bytes())?;
    written.push(p);
    let (a, b) = default_pair(s);
    let diff = thumbs::difference(&composites[a], &composites[b])?;
    let diff_path = out.join(format!(
        "diff_{}_vs_{}.png",
        s.modes[a].mode.slug(),
        s.modes[b].mode.slug()
    ));
    let diff = DynamicImage::ImageRgb8(diff);
    image_io::save(&diff_path, &diff, 92)?;
    written.push(diff_path);
    let html = html(job, s, composites, &diff, (a, b), &heldout, &spread)?;
    let p = out.join("index.html");
    write_atomic(&p, html.as_bytes())?;
    written.push(p);
    Ok(written)
}

/// The pair shown by default in the difference image: the first mode
/// against the first thin-plate mode (else the last mode).
fn default_pair(s: &CompareSummary) -> (usize, usize) {
    let n = s.modes.len();
    let b = s
        .modes
        .iter()
        .position(|m| m.mode.label.starts_with("tps"))
        .filter(|&i| i != 0)
        .unwrap_or(n - 1);
    (0, b)
}

/// Largest mean folded-area fraction (share of the canvas where the map's
/// Jacobian determinant is ≤ 0) of a mode whose numbers the report still
/// ranks. A folding map smears the face into rings, which *raises* the
/// sharpness measures, so such a mode must not be called the best.
pub const FOLDED_LIMIT: f64 = 0.01;

/// Largest share of faces a mode may fail on and still be ranked: its
/// means are over the faces that worked, which hides the failures.
pub const FAILED_LIMIT: f64 = 0.1;

/// Why a mode's numbers are not to be trusted (it folds more than
/// [`FOLDED_LIMIT`] of the canvas on average, or fails on more than
/// [`FAILED_LIMIT`] of the faces), or `None` when it is fine. Inputs that
/// could not be read are left out: they failed in every mode alike, before
/// any mode saw them.
pub fn unreliable(m: &ModeSummary) -> Option<String> {
    let mut why = Vec::new();
    let own = m.failed.saturating_sub(m.unread);
    let n = m.ok + own;
    if m.ok == 0 {
        why.push(format!("failed on all {n} faces"));
    } else if own as f64 > FAILED_LIMIT * n as f64 {
        why.push(format!("failed on {own} of {n} faces"));
    }
    if m.folded_mean > FOLDED_LIMIT {
        why.push(format!(
            "folds {:.1}% of the canvas on average (limit {}%)",
            100.0 * m.folded_mean,
            100.0 * FOLDED_LIMIT
        ));
    }
    (!why.is_empty()).then(|| why.join("; "))
}

/// A sharpness measure, or NaN when no face reached the composite (no warp
/// was timed): the measure of an empty canvas means nothing.
fn sharp(m: &ModeSummary, v: f64) -> f64 {
    if m.time_ms_mean.is_finite() {
        v
    } else {
        f64::NAN
    }
}

/// A summary-table column: value, whether higher is better, digits, scale.
type Col = (fn(&ModeSummary) -> f64, bool, usize, f64);

/// The numeric columns of the summary table, in order.
fn columns() -> [Col; 8] {
    [
        (|m| m.heldout_mean, false, 2, 1.0),
        (|m| m.heldout_median, false, 2, 1.0),
        (|m| sharp(m, m.sharpness.gradient), true, 3, 1.0),
        (|m| sharp(m, m.sharpness.laplacian_var), true, 3, 1.0),
        (|m| m.spread_mean, false, 2, 1.0),
        (|m| m.bending_mean, false, 4, 1.0),
        (|m| m.folded_mean, false, 3, 100.0),
        (|m| m.time_ms_mean, false, 1, 1.0),
    ]
}

/// Which cells of the summary table are highlighted as the best of their
/// column: `best[mode][column]`. Only modes that [`unreliable`] passes
/// compete, and nothing is highlighted with a single mode.
pub fn best_cells(modes: &[ModeSummary]) -> Vec<Vec<bool>> {
    let cols = columns();
    let ranked: Vec<bool> = modes.iter().map(|m| unreliable(m).is_none()).collect();
    let best: Vec<f64> = cols
        .iter()
        .map(|(f, hi, _, _)| {
            let v = modes
                .iter()
                .zip(&ranked)
                .filter(|(_, &r)| r)
                .map(|(m, _)| f(m))
                .filter(|v| v.is_finite());
            if *hi {
                v.fold(f64::NEG_INFINITY, f64::max)
            } else {
                v.fold(f64::INFINITY, f64::min)
            }
        })
        .collect();
    modes
        .iter()
        .zip(&ranked)
        .map(|(m, &r)| {
            cols.iter()
                .zip(&best)
                .map(|((f, ..), b)| r && modes.len() > 1 && f(m) == *b)
                .collect()
        })
        .collect()
}

fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.6}")
    } else {
        String::new()
    }
}

fn opt(v: Option<f64>) -> String {
    v.map(num).unwrap_or_default()
}

fn csv_err(e: impl std::fmt::Display) -> Error {
    Error::Invalid(format!("writing CSV: {e}"))
}

/// `summary.csv`: one row per mode.
pub fn summary_csv(s: &CompareSummary) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "mode",
        "description",
        "images_ok",
        "images_failed",
        "heldout_rms_mean_px",
        "heldout_rms_median_px",
        "sharpness_gradient_mean",
        "sharpness_laplacian_var",
        "spread_mean_px",
        "bending_energy_mean",
        "folded_fraction_mean",
        "time_ms_per_image",
        "warning",
    ])
    .map_err(csv_err)?;
    for m in &s.modes {
        w.write_record([
            m.mode.label.clone(),
            m.mode.describe(),
            m.ok.to_string(),
            m.failed.to_string(),
            num(m.heldout_mean),
            num(m.heldout_median),
            num(sharp(m, m.sharpness.gradient)),
            num(sharp(m, m.sharpness.laplacian_var)),
            num(m.spread_mean),
            num(m.bending_mean),
            num(m.folded_mean),
            num(m.time_ms_mean),
            unreliable(m).unwrap_or_default(),
        ])
        .map_err(csv_err)?;
    }
    String::from_utf8(w.into_inner().map_err(csv_err)?).map_err(csv_err)
}

/// `per_image.csv`: one row per image and mode; failed measures are empty
/// and `error` says why. The inputs that could not be read come first (as
/// in `run`'s report), with a row per mode, so that each mode's rows count
/// its `images_failed` of `summary.csv`.
pub fn per_image_csv(s: &CompareSummary) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "image",
        "mode",
        "heldout_rms_px",
        "heldout_points",
        "worst_fold",
        "heldout_lost",
        "carry_lost",
        "align_rms_px",
        "all_rms_px",
        "bending_energy",
        "folded_fraction",
        "time_ms",
        "error",
    ])
    .map_err(csv_err)?;
    let unread: Vec<ImageRow> = s
        .unread
        .iter()
        .flat_map(|u| {
            (0..s.modes.len()).map(|mode| {
                ImageRow::unmeasured(
                    u.name.clone(),
                    mode,
                    format!("could not be read: {}", u.error),
                )
            })
        })
        .collect();
    for r in unread.iter().chain(&s.rows) {
        w.write_record([
            r.image.clone(),
            s.modes[r.mode].mode.label.clone(),
            opt(r.heldout_rms),
            r.heldout_points.to_string(),
            r.worst_fold.to_string(),
            r.heldout_lost.to_string(),
            r.carry_lost.to_string(),
            opt(r.align_rms),
            opt(r.all_rms),
            opt(r.bending),
            opt(r.folded),
            opt(r.time_ms),
            r.error.clone(),
        ])
        .map_err(csv_err)?;
    }
    String::from_utf8(w.into_inner().map_err(csv_err)?).map_err(csv_err)
}

fn plot_err(e: impl std::fmt::Display) -> Error {
    Error::Invalid(format!("drawing a plot: {e}"))
}

/// Colours of the modes in the plots (Tableau 10).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn quartiles(v: &mut [f64]) -> [f64; 5] {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| {
        let x = p * (v.len() - 1) as f64;
        let (i, f) = (x.floor() as usize, x - x.floor());
        if i + 1 < v.len() {
            v[i] * (1.0 - f) + v[i + 1] * f
        } else {
            v[i]
        }
    };
    [v[0], q(0.25), q(0.5), q(0.75), v[v.len() - 1]]
}

/// A mode label broken after its `:` into lines of at most `max` characters
/// (a single option longer than that keeps its own line), so long labels
/// under neighbouring boxes do not run into each other.
pub fn label_lines(label: &str, max: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut cur = String::new();
    let parts: Vec<&str> = label.split_inclusive(':').collect();
    for part in parts {
        if !cur.is_empty() && cur.chars().count() + part.chars().count() > max {
            lines.push(std::mem::take(&mut cur));
        }
        cur.push_str(part);
    }
    if !cur.is_empty() || lines.is_empty() {
        lines.push(cur);
    }
    lines
}

/// Box and strip plot of the per-image held-out error per mode (SVG).
pub fn heldout_svg(s: &CompareSummary) -> Result<String> {
    let nm = s.modes.len();
    let per: Vec<Vec<f64>> = (0..nm)
        .map(|m| {
            s.rows
                .iter()
                .filter(|r| r.mode == m)
                .filter_map(|r| r.heldout_rms)
                .filter(|v| v.is_finite())
                .collect()
        })
        .collect();
    // A log axis: errors of different modes differ by orders of magnitude,
    // and one failing mode must not flatten the others.
    let ymax = per
        .iter()
        .flatten()
        .copied()
        .fold(0.0f64, f64::max)
        .max(1e-3)
        * 1.3;
    let ymin = per
        .iter()
        .flatten()
        .copied()
        .filter(|&v| v > 0.0)
        .fold(f64::INFINITY, f64::min)
        .min(ymax / 10.0)
        .max(1e-4)
        / 1.3;
    let width = (170 * nm as u32 + 120).max(700);
    // About 20 characters of 13 px text fit under each box.
    let labels: Vec<Vec<String>> = s
        .modes
        .iter()
        .map(|m| label_lines(&m.mode.label, 20))
        .collect();
    let extra = 16 * (labels.iter().map(Vec::len).max().unwrap_or(1) as u32 - 1);
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (width, 460 + extra)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .margin_bottom(44 + extra)
            .x_label_area_size(10)
            .y_label_area_size(64)
            .caption(
                "Held-out landmark error per image (canvas px)",
                ("sans-serif", 18),
            )
            .build_cartesian_2d(-0.5f64..nm as f64 - 0.5, (ymin..ymax).log_scale())
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc("rms error of held-out points (px, log scale)")
            .y_label_formatter(&|v| format!("{v}"))
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(plot_err)?;
        for (m, vals) in per.iter().enumerate() {
            let c = PALETTE[m % PALETTE.len()];
            let x = m as f64;
            if !vals.is_empty() {
                let mut v = vals.clone();
                let [lo, q1, med, q3, hi] = quartiles(&mut v);
                let iqr = q3 - q1;
                let wlo = v
                    .iter()
                    .copied()
                    .find(|&y| y >= q1 - 1.5 * iqr)
                    .unwrap_or(lo);
                let whi = v
                    .iter()
                    .rev()
                    .copied()
                    .find(|&y| y <= q3 + 1.5 * iqr)
                    .unwrap_or(hi);
                chart
                    .draw_series([Rectangle::new(
                        [(x - 0.3, q1), (x + 0.3, q3)],
                        c.mix(0.18).filled(),
                    )])
                    .map_err(plot_err)?;
                chart
                    .draw_series([Rectangle::new(
                        [(x - 0.3, q1), (x + 0.3, q3)],
                        c.stroke_width(2),
                    )])
                    .map_err(plot_err)?;
                let lines = [
                    vec![(x - 0.3, med), (x + 0.3, med)],
                    vec![(x, q3), (x, whi)],
                    vec![(x, q1), (x, wlo)],
                    vec![(x - 0.12, whi), (x + 0.12, whi)],
                    vec![(x - 0.12, wlo), (x + 0.12, wlo)],
                ];
                for (k, l) in lines.into_iter().enumerate() {
                    let w = if k == 0 { 3 } else { 1 };
                    chart
                        .draw_series([PathElement::new(l, c.stroke_width(w))])
                        .map_err(plot_err)?;
                }
            }
            // The strip: every image, jittered deterministically (golden ratio).
            chart
                .draw_series(vals.iter().enumerate().map(|(k, &y)| {
                    let j = ((k as f64 * 0.618_034).fract() - 0.5) * 0.5;
                    Circle::new((x + j, y.max(ymin)), 2, c.mix(0.65).filled())
                }))
                .map_err(plot_err)?;
        }
        // Mode names under the axis, in pixel coordinates of the root.
        let style = ("sans-serif", 13).into_font().color(&BLACK).pos(
            plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Top,
            ),
        );
        for (m, lines) in labels.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(m as f64, ymin));
            for (k, line) in lines.iter().enumerate() {
                root.draw(&Text::new(
                    line.clone(),
                    (px, py + 8 + 16 * k as i32),
                    style.clone(),
                ))
                .map_err(plot_err)?;
            }
        }
        root.present().map_err(plot_err)?;
    }
    Ok(buf)
}

/// A disc of radius `r` around `c` as a 64-gon clipped to the rectangle
/// `[0, w] × [0, h]` (Sutherland–Hodgman against its four edges). Plotters
/// does not clip elements to a chart's area, so an unclipped disc of a mode
/// with a huge spread would cover the neighbouring panels.
pub fn clipped_disc(c: (f64, f64), r: f64, w: f64, h: f64) -> Vec<(f64, f64)> {
    let n = 64;
    let mut poly: Vec<(f64, f64)> = (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            (c.0 + r * a.cos(), c.1 + r * a.sin())
        })
        .collect();
    // Each edge as (axis, bound, keep the side ≥ bound?).
    for (axis, bound, above) in [(0, 0.0, true), (0, w, false), (1, 0.0, true), (1, h, false)] {
        let get = |p: (f64, f64)| if axis == 0 { p.0 } else { p.1 };
        let inside = |p: (f64, f64)| {
            if above {
                get(p) >= bound
            } else {
                get(p) <= bound
            }
        };
        let mut out = Vec::with_capacity(poly.len() + 4);
        for i in 0..poly.len() {
            let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
            if inside(p) {
                out.push(p);
            }
            if inside(p) != inside(q) {
                let t = (bound - get(p)) / (get(q) - get(p));
                // On the edge exactly (no rounding past it).
                let x = (p.0 + t * (q.0 - p.0), p.1 + t * (q.1 - p.1));
                out.push(if axis == 0 {
                    (bound, x.1)
                } else {
                    (x.0, bound)
                });
            }
        }
        poly = out;
        if poly.is_empty() {
            break;
        }
    }
    poly
}

/// A pixel coordinate with one decimal and no trailing `.0`: a tenth of a
/// pixel is finer than the eye sees, and the plot's size is mostly digits.
fn px(v: f64) -> String {
    let t = format!("{:.1}", v);
    let t = t.strip_suffix(".0").unwrap_or(&t);
    if t == "-0" {
        "0".into()
    } else {
        t.to_string()
    }
}

/// Small multiples of the template, one per mode: a disc at each landmark
/// whose radius is its spread across images, at the canvas scale, clipped
/// to the panel's canvas, and a black dot at each landmark (SVG).
///
/// Plotters draws the frame, captions and panel backgrounds; the discs and
/// dots are written here: plotters rounds every vertex to a whole pixel and
/// writes a disc as a 64-gon, so a disc smaller than a few pixels became 64
/// copies of the same few points (868 KB for 7 modes of 189 landmarks). A
/// disc inside its canvas is one `<circle>` (exact, not a 64-gon); only a
/// disc that crosses the canvas's edge is a clipped polygon. Each disc stays
/// its own element, so overlapping discs still darken as before; the opaque
/// dots, which look the same merged, are one path per panel.
pub fn spread_svg(s: &CompareSummary) -> Result<String> {
    let nm = s.modes.len();
    let cols = nm.min(3);
    let rows = nm.div_ceil(cols);
    let t = &s.template;
    let (w, h) = (t.width as f64, t.height as f64);
    let pw = 330u32;
    let ph = ((pw as f64 - 20.0) * h / w + 44.0).round() as u32;
    let mut buf = String::new();
    let mut marks = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (pw * cols as u32, ph * rows as u32))
            .into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let panels = root.split_evenly((rows, cols));
        for (m, area) in panels.iter().enumerate().take(nm) {
            let ms = &s.modes[m];
            let c = PALETTE[m % PALETTE.len()];
            let chart = ChartBuilder::on(area)
                .margin(10)
                .caption(
                    format!(
                        "{}{}: {}",
                        if unreliable(ms).is_some() { "⚠ " } else { "" },
                        ms.mode.label,
                        if ms.spread_mean.is_finite() {
                            format!("mean {:.2} px", ms.spread_mean)
                        } else {
                            "no face aligned".to_string()
                        }
                    ),
                    ("sans-serif", 14),
                )
                .build_cartesian_2d(0f64..w, h..0f64)
                .map_err(plot_err)?;
            chart
                .plotting_area()
                .fill(&RGBColor(246, 246, 246))
                .map_err(plot_err)?;
            // The chart's map from canvas to SVG pixels, unrounded.
            let (x0, y0) = chart.backend_coord(&(0.0, 0.0));
            let (x1, y1) = chart.backend_coord(&(w, h));
            let k = (x1 - x0) as f64 / w;
            let ky = (y1 - y0) as f64 / h;
            let at = |x: f64, y: f64| (px(x0 as f64 + x * k), px(y0 as f64 + y * ky));
            // At least one screen pixel, so a landmark of spread 0 still shows.
            let min_r = 1.0 / k.max(1e-9);
            let _ = writeln!(
                marks,
                "<g fill=\"#{:02X}{:02X}{:02X}\" fill-opacity=\"0.35\">",
                c.0, c.1, c.2
            );
            for (p, &sd) in t.shape.points.iter().zip(&ms.spread) {
                if !(sd.is_finite() && p.x.is_finite() && p.y.is_finite()) {
                    continue;
                }
                let r = sd.max(min_r);
                if p.x - r >= 0.0 && p.x + r <= w && p.y - r >= 0.0 && p.y + r <= h {
                    let (cx, cy) = at(p.x, p.y);
                    let _ = writeln!(
                        marks,
                        "<circle cx=\"{cx}\" cy=\"{cy}\" r=\"{}\"/>",
                        px(r * k)
                    );
                    continue;
                }
                // Vertices that round to the same place are one vertex.
                let mut pts: Vec<(String, String)> = Vec::new();
                for (x, y) in clipped_disc((p.x, p.y), r, w, h) {
                    let q = at(x, y);
                    if pts.last() != Some(&q) && pts.first() != Some(&q) {
                        pts.push(q);
                    }
                }
                if pts.len() >= 3 {
                    marks.push_str("<polygon points=\"");
                    for (i, (x, y)) in pts.iter().enumerate() {
                        let sep = if i == 0 { "" } else { " " };
                        let _ = write!(marks, "{sep}{x},{y}");
                    }
                    marks.push_str("\"/>\n");
                }
            }
            marks.push_str("</g>\n");
            // A zero-length subpath with round caps is a dot of diameter
            // stroke-width: the old 1 px circles, in a few bytes each.
            let mut d = String::new();
            for p in &t.shape.points {
                if (0.0..=w).contains(&p.x) && (0.0..=h).contains(&p.y) {
                    let (x, y) = at(p.x, p.y);
                    let _ = write!(d, "M{x} {y}h0");
                }
            }
            if !d.is_empty() {
                let _ = writeln!(
                    marks,
                    "<path fill=\"none\" stroke=\"#000000\" stroke-width=\"2\" stroke-linecap=\"round\" d=\"{d}\"/>"
                );
            }
        }
        root.present().map_err(plot_err)?;
    }
    // Over everything plotters drew: the panels do not overlap, and within a
    // panel the discs and dots came last before too.
    let end = buf
        .rfind("</svg>")
        .ok_or_else(|| plot_err("the SVG backend wrote no closing tag"))?;
    buf.insert_str(end, &marks);
    Ok(buf)
}

const B64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Standard base64 with padding.
pub fn base64(data: &[u8]) -> String {
    let mut s = String::with_capacity(data.len().div_ceil(3) * 4);
    for c in data.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for k in 0..4 {
            if k <= c.len() {
                s.push(B64[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

fn png_uri(img: &DynamicImage) -> Result<String> {
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)
        .map_err(|e| Error::Invalid(format!("encoding a PNG for the report: {e}")))?;
    Ok(format!("data:image/png;base64,{}", base64(buf.get_ref())))
}

fn file_uri(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    Ok(format!("data:image/png;base64,{}", base64(&bytes)))
}

fn svg_uri(svg: &str) -> String {
    format!("data:image/svg+xml;base64,{}", base64(svg.as_bytes()))
}

/// Escapes text for HTML.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn fmt(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "–".into()
    }
}

const CSS: &str = r#"
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:24px auto;max-width:1320px;color:#222;line-height:1.45;padding:0 16px}
h1{font-size:26px;margin-bottom:4px}h2{font-size:20px;margin-top:34px;border-bottom:1px solid #ddd;padding-bottom:4px}
.meta{color:#555;font-size:14px}.grid{display:flex;flex-wrap:wrap;gap:14px}
figure{margin:0;background:#fafafa;border:1px solid #e2e2e2;border-radius:6px;padding:8px}
figure img,figure canvas{display:block}figcaption{font-size:13px;max-width:300px;margin-top:6px}
figcaption b{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:13px}
.comp img{width:300px;height:auto}
table{border-collapse:collapse;font-size:14px;margin-top:8px}th,td{border:1px solid #ddd;padding:5px 9px;text-align:right}
th{background:#f3f3f3;font-weight:600}td.l,th.l{text-align:left}td.best{font-weight:700;background:#eef7ee}
code{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:13px;background:#f3f3f3;padding:1px 4px;border-radius:3px}
.worst{display:flex;gap:10px;align-items:flex-start;margin-bottom:14px}.worst h3{flex:0 0 190px;overflow-wrap:anywhere;font-size:14px;margin:4px 0;font-family:ui-monospace,Menlo,Consolas,monospace}
.plot{max-width:100%;height:auto;border:1px solid #e2e2e2;border-radius:6px}
select{font-size:14px;padding:2px 4px}.note{font-size:13px;color:#555;max-width:960px}
tr.unreliable td{background:#fdf0ef}.warn{color:#b3261e;font-weight:600;font-size:12px}
.key span{display:inline-block;width:10px;height:10px;border-radius:5px;margin:0 4px 0 12px;vertical-align:middle}
"#;

#[allow(clippy::too_many_arguments)]
fn html(
    job: &CompareJob,
    s: &CompareSummary,
    composites: &[DynamicImage],
    diff: &DynamicImage,
    pair: (usize, usize),
    heldout_svg: &str,
    spread_svg: &str,
) -> Result<String> {
    let t = &s.template;
    let mut h = String::new();
    let w = |h: &mut String, s: &str| h.push_str(s);
    w(
        &mut h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n",
    );
    w(
        &mut h,
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n",
    );
    w(&mut h, "<title>facenorm compare</title>\n<style>");
    w(&mut h, CSS);
    w(&mut h, "</style></head><body>\n");
    let held = match &job.held_out {
        HeldOut::Split(n) => format!(
            "split <code>{}</code> → the other {} landmarks",
            esc(n),
            s.folds.first().map(|f| f.len()).unwrap_or(0)
        ),
        HeldOut::Folds(k) => format!(
            "{k}-fold over {} landmarks (landmark <i>i</i> in fold <i>i</i> mod {k})",
            s.folds.iter().map(|f| f.len()).sum::<usize>()
        ),
    };
    let _ = writeln!(
        h,
        "<h1>Comparison of alignment modes</h1>\n<p class=\"meta\">{} faces{} from <code>{}</code> · template <code>{}</code> ({} points) on a {}×{} canvas · modes without their own point set align on <code>{}</code> · held-out error: {}.</p>",
        s.faces,
        if s.unread.is_empty() {
            String::new()
        } else {
            format!(
                " (<a href=\"#unread\">{} more could not be read</a>)",
                s.unread.len()
            )
        },
        esc(&job.landmarks.display().to_string()),
        esc(&t.name),
        t.shape.len(),
        t.width,
        t.height,
        esc(&job.points),
        held
    );

    // Composites.
    w(&mut h, "<h2 id=\"composites\">Composites</h2>\n<p class=\"note\">Each mode's composite of every face, at the same scale (each image is shown at 300 px wide from its ");
    let _ = writeln!(
        h,
        "{}×{} canvas).</p>\n<div class=\"grid comp\">",
        t.width, t.height
    );
    for (m, (ms, img)) in s.modes.iter().zip(composites).enumerate() {
        let _ = writeln!(
        h,
        "<figure><img id=\"comp{m}\" src=\"{}\" alt=\"composite {}\" width=\"{}\" height=\"{}\"><figcaption><b>{}</b><br>{}<br>{} faces{}</figcaption></figure>",
            png_uri(img)?,
            esc(&ms.mode.label),
            img.width(),
            img.height(),
            esc(&ms.mode.label),
            esc(&ms.mode.describe()),
            ms.ok,
            unreliable(ms)
                .map(|w| format!("<br><span class=\"warn\">⚠ {}</span>", esc(&w)))
                .unwrap_or_default()
        );
    }
    w(&mut h, "</div>\n");

    // Difference.
    w(&mut h, "<h2 id=\"difference\">Difference between two modes</h2>\n<p class=\"note\">Luma of A minus luma of B, ×4: <span style=\"color:#d22\">red</span> where A is brighter, <span style=\"color:#22d\">blue</span> where B is, white where they agree. Pick any two modes.</p>\n<p>A <select id=\"da\">");
    let options = |sel: usize| {
        s.modes
            .iter()
            .enumerate()
            .map(|(m, ms)| {
                format!(
                    "<option value=\"{m}\"{}>{}</option>",
                    if m == sel { " selected" } else { "" },
                    esc(&ms.mode.label)
                )
            })
            .collect::<String>()
    };
    w(&mut h, &options(pair.0));
    w(&mut h, "</select> B <select id=\"db\">");
    w(&mut h, &options(pair.1));
    w(&mut h, "</select></p>\n<div class=\"grid\">");
    let _ = writeln!(
        h,
        "<figure><img id=\"diffimg\" class=\"compdiff\" src=\"{}\" alt=\"difference\" width=\"{}\" height=\"{}\" style=\"width:450px;height:auto\"><canvas id=\"diffcanvas\" width=\"{}\" height=\"{}\" style=\"width:450px;height:auto;display:none\"></canvas><figcaption id=\"diffcap\"><b>{}</b> − <b>{}</b></figcaption></figure></div>",
        png_uri(diff)?,
        diff.width(),
        diff.height(),
        diff.width(),
        diff.height(),
        esc(&s.modes[pair.0].mode.label),
        esc(&s.modes[pair.1].mode.label)
    );

    // Summary table.
    w(&mut h, "<h2 id=\"summary-table\">Summary</h2>\n<table id=\"summary\"><thead><tr><th class=\"l\">mode</th><th class=\"l\">parameters</th><th>faces</th><th>held-out rms, mean (px)</th><th>median (px)</th><th>sharpness: mean gradient</th><th>Laplacian variance</th><th>landmark spread, mean (px)</th><th>bending energy</th><th>folded area (%)</th><th>time per face (ms)</th></tr></thead><tbody>\n");
    let cols = columns();
    let best = best_cells(&s.modes);
    for (ms, best) in s.modes.iter().zip(&best) {
        let warn = unreliable(ms);
        let _ = write!(
            h,
            "<tr class=\"mode-row{}\"><td class=\"l\"><code>{}</code>{}</td><td class=\"l\">{}</td><td>{}{}</td>",
            if warn.is_some() { " unreliable" } else { "" },
            esc(&ms.mode.label),
            warn.as_deref()
                .map(|w| format!("<br><span class=\"warn\">⚠ not ranked: {}</span>", esc(w)))
                .unwrap_or_default(),
            esc(&ms.mode.describe()),
            ms.ok,
            if ms.failed > 0 {
                format!(" (+{} failed)", ms.failed)
            } else {
                String::new()
            }
        );
        for ((f, _, d, k), &b) in cols.iter().zip(best) {
            let cls = if b { " class=\"best\"" } else { "" };
            let _ = write!(h, "<td{cls}>{}</td>", fmt(f(ms) * k, *d));
        }
        w(&mut h, "</tr>\n");
    }
    let _ = write!(
        h,
        "</tbody></table>\n<p class=\"note\">Bold: the best value of each column among the ranked modes. Rows marked <span class=\"warn\">⚠ not ranked</span> are never highlighted: their map folds more than {}% of the canvas on average (a folded composite looks sharp because of the rings it draws) or they failed on more than {}% of the faces (their means cover only the faces that worked). ",
        100.0 * FOLDED_LIMIT,
        100.0 * FAILED_LIMIT
    );
    w(&mut h, "<b>Held-out rms</b>: each mode is fitted on the training points only, and the other landmarks, carried into the template frame, are compared with the template (canvas px; lower is better). <b>Sharpness</b> is measured on the composite's luma (0–255) inside the convex hull of the template; higher means a crisper average, but a map that folds (see folded area) adds spurious edges that raise it too, so read it together with the folded area. <b>Spread</b>: per-landmark standard deviation of the aligned landmarks across faces (the alignment points of interpolating modes have spread 0 by construction). <b>Bending energy</b>: ∬ u<sub>xx</sub>² + 2u<sub>xy</sub>² + u<sub>yy</sub>² (both coordinates) of the map over the canvas, in canvas units, from the Jacobian at nodes ");
    let _ = writeln!(
        h,
        "{} px apart; for piecewise-affine maps the true value is infinite (kinks at the edges) and the estimate grows as the spacing shrinks. <b>Folded area</b>: share of those nodes where the Jacobian determinant is ≤ 0. <b>Time</b>: wall time to fit, carry the landmarks and warp one face. Full numbers: <code>summary.csv</code>, <code>per_image.csv</code>.</p>", job.smooth_step);

    // Plots.
    w(&mut h, "<h2 id=\"heldout\">Held-out error per image</h2>\n");
    let _ = writeln!(
        h,
        "<img class=\"plot\" src=\"{}\" alt=\"held-out error per mode\">",
        svg_uri(heldout_svg)
    );
    w(&mut h, "<p class=\"note\">Boxes: quartiles and median; whiskers: the furthest points within 1.5 IQR; dots: one per face.</p>\n<h2 id=\"spread\">Landmark spread on the template</h2>\n");
    let _ = writeln!(
        h,
        "<img class=\"plot\" src=\"{}\" alt=\"per-landmark spread\">",
        svg_uri(spread_svg)
    );
    w(&mut h, "<p class=\"note\">Each landmark of the template (black dot) with a disc whose radius is the standard deviation of that landmark across the aligned faces, at the canvas's scale. Each disc is clipped to its panel's canvas, so a spread larger than the face fills the panel instead of covering its neighbours; ⚠ marks the modes not ranked in the summary.</p>\n");

    // Worst images.
    let _ = writeln!(
        h,
        "<h2 id=\"worst\">Worst faces per mode</h2>\n<p class=\"note key\">The {} faces with the largest held-out error for each mode, aligned by the held-out fit (of the fold where the face did worst). <span style=\"border:2px solid rgb(40,220,90);background:none;width:6px;height:6px\"></span>template position of a held-out landmark <span style=\"background:rgb(235,40,40)\"></span>where that landmark of the face landed; yellow lines join them.</p>", job.worst);
    for (m, ms) in s.modes.iter().enumerate() {
        // Break long labels after their colons to fit the heading's column.
        let _ = write!(
            h,
            "<div class=\"worst\"><h3>{}</h3>",
            esc(&ms.mode.label).replace(':', ":<wbr>")
        );
        if !s.thumbs.iter().any(|t| t.mode == m) {
            w(&mut h, "<p class=\"note\">No face could be measured.</p>");
        }
        for th in s.thumbs.iter().filter(|t| t.mode == m) {
            let fold = if s.folds.len() > 1 {
                format!(", fold {}", th.fold)
            } else {
                String::new()
            };
            let _ = write!(
                h,
                "<figure><img src=\"{}\" alt=\"{}\" width=\"{}\"><figcaption><b>{}</b><br>held-out rms {:.2} px{}</figcaption></figure>",
                file_uri(&th.path)?,
                esc(&th.image),
                job.thumb_width,
                esc(&th.image),
                th.heldout_rms,
                fold
            );
        }
        w(&mut h, "</div>\n");
    }
    if !s.unread.is_empty() {
        w(&mut h, "<h2 id=\"unread\">Inputs that could not be read</h2>\n<p class=\"note\">Failed in every mode (counted in the faces column above and in <code>images_failed</code> of <code>summary.csv</code>), left out of every measure and composite.</p>\n<ul class=\"note\">");
        for u in &s.unread {
            let _ = write!(h, "<li><b>{}</b>: {}</li>", esc(&u.name), esc(&u.error));
        }
        w(&mut h, "</ul>\n");
    }
    if !s.notes.is_empty() {
        w(&mut h, "<h2 id=\"notes\">Notes</h2>\n<ul class=\"note\">");
        for n in &s.notes {
            let _ = write!(h, "<li>{}</li>", esc(n));
        }
        w(&mut h, "</ul>\n");
    }
    w(&mut h, "<p class=\"note\">Piecewise-affine maps: one affine map per triangle of the Delaunay triangulation of the template's alignment points; outside their convex hull the map continues from the nearest hull point with the linear part of the least-squares affine fit, which keeps it continuous. Written by <code>facenorm compare</code>; this page loads nothing from the network.</p>\n");
    w(&mut h, SCRIPT);
    w(&mut h, "</body></html>\n");
    Ok(h)
}

/// The difference picker: draws both composites into canvases and writes
/// the same colour map as [`thumbs::difference`]. Data-URI images do not
/// taint a canvas, so this works from `file://`.
const SCRIPT: &str = r#"<script>
(function(){
  var da=document.getElementById('da'),db=document.getElementById('db'),
      img=document.getElementById('diffimg'),cv=document.getElementById('diffcanvas'),
      cap=document.getElementById('diffcap');
  function pix(i){var e=document.getElementById('comp'+i),c=document.createElement('canvas');
    c.width=e.naturalWidth;c.height=e.naturalHeight;var x=c.getContext('2d');x.drawImage(e,0,0);
    return x.getImageData(0,0,c.width,c.height);}
  function update(){
    try{var a=pix(da.value),b=pix(db.value),x=cv.getContext('2d'),o=x.createImageData(a.width,a.height);
      for(var i=0;i<a.data.length;i+=4){
        var la=0.2126*a.data[i]+0.7152*a.data[i+1]+0.0722*a.data[i+2];
        var lb=0.2126*b.data[i]+0.7152*b.data[i+1]+0.0722*b.data[i+2];
        var d=Math.max(-255,Math.min(255,(la-lb)*4)),f=Math.round(255-Math.abs(d));
        if(d>=0){o.data[i]=255;o.data[i+1]=f;o.data[i+2]=f;}else{o.data[i]=f;o.data[i+1]=f;o.data[i+2]=255;}
        o.data[i+3]=255;}
      x.putImageData(o,0,0);img.style.display='none';cv.style.display='block';
      cap.innerHTML='<b>'+da.options[da.selectedIndex].text+'</b> \u2212 <b>'+db.options[db.selectedIndex].text+'</b>';
    }catch(e){cap.textContent='cannot compute the difference here: '+e;}
  }
  da.addEventListener('change',update);db.addEventListener('change',update);
})();
</script>
"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648() {
        for (i, o) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(i.as_bytes()), o);
        }
        assert_eq!(esc("<a&\"b\">"), "&lt;a&amp;&quot;b&quot;&gt;");
    }

    fn summary(label: &str, heldout: f64, sharp: f64, folded: f64, ok: usize) -> ModeSummary {
        ModeSummary {
            mode: super::super::parse_mode(label).unwrap(),
            ok,
            failed: 10 - ok,
            unread: 0,
            heldout_mean: heldout,
            heldout_median: heldout,
            sharpness: super::super::measures::Sharpness {
                gradient: sharp,
                laplacian_var: 10.0 * sharp,
                pixels: 100,
            },
            spread_mean: heldout,
            spread: vec![heldout],
            bending_mean: 1.0,
            folded_mean: folded,
            time_ms_mean: 5.0,
            composite: PathBuf::new(),
        }
    }

    #[test]
    fn folding_or_failing_modes_are_never_best() {
        // The folding mode has the lowest error and the highest sharpness,
        // the failing one the lowest time: neither may be highlighted.
        let mut failing = summary("tps:lambda=1", 5.0, 1.0, 0.0, 8);
        failing.time_ms_mean = 0.1;
        let modes = vec![
            summary("affine", 3.0, 5.0, 0.0, 10),
            summary("rbf:gaussian:sigma=0.05", 1.0, 9.0, 0.195, 10),
            summary("tps", 2.0, 6.0, 0.005, 10),
            failing,
        ];
        assert_eq!(unreliable(&modes[0]), None);
        assert!(unreliable(&modes[1]).unwrap().contains("folds 19.5%"));
        assert_eq!(unreliable(&modes[2]), None, "0.5% folded is tolerated");
        assert!(unreliable(&modes[3]).unwrap().contains("failed on 2 of 10"));
        let best = best_cells(&modes);
        assert!(best[1].iter().all(|b| !b), "{:?}", best[1]);
        assert!(best[3].iter().all(|b| !b), "{:?}", best[3]);
        // Among the rest: tps has the lowest error and is the sharpest,
        // affine does not fold and (of those ranked) is the fastest.
        assert!(best[2][0] && best[2][1] && best[2][2] && best[2][3]);
        assert!(best[0][6] && !best[2][6]);
        assert!(best[0][7] && best[2][7], "equal times are both best");
        // One mode alone is never "best"; a mode with no face is unreliable.
        assert!(best_cells(&modes[..1])[0].iter().all(|b| !b));
        let none = summary("affine", f64::NAN, 0.0, f64::NAN, 0);
        assert!(unreliable(&none).unwrap().contains("all 10 faces"));
        // The CSV says why.
        let csv_row = summary_csv_rows(&modes);
        assert!(csv_row[1].ends_with("(limit 1%)"), "{}", csv_row[1]);
        assert!(csv_row[0].ends_with(','), "{}", csv_row[0]);
    }

    #[test]
    fn unreadable_inputs_do_not_unrank_a_mode() {
        // 3 of 10 inputs could not be read: failed in every mode alike, so
        // no mode's means hide them and each is still ranked.
        let mut m = summary("tps", 1.0, 1.0, 0.0, 7);
        m.unread = 3;
        assert_eq!(unreliable(&m), None);
        m.ok = 5;
        m.failed = 5;
        assert!(unreliable(&m).unwrap().contains("failed on 2 of 7 faces"));
        m.ok = 0;
        m.failed = 10;
        assert!(unreliable(&m).unwrap().contains("all 7 faces"));
    }

    /// A comparison of 10 faces on frl189 with these modes and nothing else.
    fn comparison(modes: Vec<ModeSummary>) -> CompareSummary {
        CompareSummary {
            modes,
            rows: Vec::new(),
            faces: 10,
            unread: Vec::new(),
            template: crate::template::Template::builtin("frl189").unwrap(),
            folds: Vec::new(),
            thumbs: Vec::new(),
            written: Vec::new(),
            notes: Vec::new(),
        }
    }

    /// The data rows of a summary CSV of these modes, as text.
    fn summary_csv_rows(modes: &[ModeSummary]) -> Vec<String> {
        summary_csv(&comparison(modes.to_vec()))
            .unwrap()
            .lines()
            .skip(1)
            .map(String::from)
            .collect()
    }

    #[test]
    fn discs_are_clipped_to_the_canvas() {
        let (w, h) = (100.0, 80.0);
        // Inside: untouched, 64 vertices at the radius.
        let d = clipped_disc((50.0, 40.0), 10.0, w, h);
        assert_eq!(d.len(), 64);
        assert!(d
            .iter()
            .all(|p| ((p.0 - 50.0).hypot(p.1 - 40.0) - 10.0).abs() < 1e-9));
        // Huge: the canvas rectangle itself.
        for d in [
            clipped_disc((50.0, 40.0), 1000.0, w, h),
            clipped_disc((0.0, 0.0), 30.0, w, h),
            clipped_disc((99.0, 79.0), 200.0, w, h),
        ] {
            assert!(d.len() >= 3);
            for p in &d {
                assert!(
                    (0.0..=w).contains(&p.0) && (0.0..=h).contains(&p.1),
                    "{p:?}"
                );
            }
        }
        let big = clipped_disc((50.0, 40.0), 1000.0, w, h);
        let area = big
            .iter()
            .zip(big.iter().cycle().skip(1))
            .map(|(a, b)| a.0 * b.1 - b.0 * a.1)
            .sum::<f64>()
            .abs()
            / 2.0;
        assert!((area - w * h).abs() < 1e-6, "{area}");
        // Entirely outside: nothing.
        assert!(clipped_disc((-50.0, 40.0), 10.0, w, h).is_empty());
    }

    #[test]
    fn spread_plot_is_compact_and_keeps_every_disc() {
        // 7 modes of 189 landmarks on frl189's 1350 px canvas: spreads of
        // 0 (drawn at the 1 px minimum), sub-pixel, a few px, and one mode
        // whose discs cover the canvas; one landmark with no spread.
        let n = crate::template::Template::builtin("frl189")
            .unwrap()
            .shape
            .len();
        let sds = [0.0, 0.3, 2.0, 5.0, 12.0, 40.0, 5000.0];
        let modes: Vec<ModeSummary> = sds
            .iter()
            .map(|&sd| {
                let mut m = summary("tps", 1.0, 1.0, 0.0, 10);
                m.spread = vec![sd; n];
                m.spread[7] = f64::NAN;
                m
            })
            .collect();
        let s = comparison(modes);
        let svg = spread_svg(&s).unwrap();
        // Plotters wrote each disc as a 64-gon of whole pixels: 868 KB for
        // this many discs, most of it the same few points repeated.
        assert!(svg.len() < 100_000, "{} bytes", svg.len());
        assert!(svg.trim_end().ends_with("</svg>"));
        let circles = svg.matches("<circle ").count();
        let polygons: Vec<&str> = svg
            .split("<polygon points=\"")
            .skip(1)
            .map(|p| &p[..p.find('"').unwrap()])
            .collect();
        // Every disc with a spread is drawn once: a circle inside the
        // canvas, a clipped polygon where it crosses the canvas's edge.
        assert_eq!(circles + polygons.len(), 7 * (n - 1));
        assert!(polygons.len() >= n - 1, "the covering mode is clipped");
        for p in &polygons {
            let v: Vec<&str> = p.split(' ').collect();
            assert!(v.len() >= 3, "{p}");
            assert!(v.windows(2).all(|w| w[0] != w[1]), "repeated vertex: {p}");
        }
        // One dot path per panel, a dot per landmark on the canvas.
        assert_eq!(svg.matches("stroke-linecap=\"round\"").count(), 7);
        let on = s
            .template
            .shape
            .points
            .iter()
            .filter(|p| (0.0..=1350.0).contains(&p.x) && (0.0..=1350.0).contains(&p.y))
            .count();
        assert_eq!(svg.matches("h0").count(), 7 * on);
        // The discs and dots (after plotters' part) carry one decimal at most.
        let marks = &svg[svg.find("<g ").unwrap()..].replace("0.35", "");
        for num in marks
            .split(|c: char| !(c.is_ascii_digit() || c == '.'))
            .filter(|x| x.contains('.'))
        {
            assert!(num.len() - num.find('.').unwrap() <= 2, "{num}");
        }
        assert_eq!(px(-0.04), "0");
        assert_eq!(px(12.0), "12");
        assert_eq!(px(12.345), "12.3");
    }

    #[test]
    fn long_labels_break_after_colons() {
        assert_eq!(label_lines("tps", 20), ["tps"]);
        assert_eq!(
            label_lines("rbf:gaussian:sigma=0.05:lambda=0.001", 20),
            ["rbf:gaussian:", "sigma=0.05:", "lambda=0.001"]
        );
        assert_eq!(
            label_lines("piecewise-affine-with-a-long-name", 20),
            ["piecewise-affine-with-a-long-name"]
        );
    }

    #[test]
    fn quartiles_of_a_known_set() {
        let mut v = vec![5.0, 1.0, 3.0, 2.0, 4.0];
        assert_eq!(quartiles(&mut v), [1.0, 2.0, 3.0, 4.0, 5.0]);
    }
}
