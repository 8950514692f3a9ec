//! Drawing over images so that landmarks and warps can be checked by eye:
//! landmark markers, their numbers (a built-in 3×5 bitmap font, since the
//! project has no font dependency), anchor moves as arrows, and grid lines
//! carried through a map.

use crate::landmarks::{Point, Shape};
use crate::transform::Transform;
use image::{Rgba, RgbaImage};

/// 3×5 glyphs, one string of 15 cells (row by row, `#` = ink).
const GLYPHS: &[(char, &str)] = &[
    ('0', "####.##.##.####"),
    ('1', ".#.##..#..#.###"),
    ('2', "###..#####..###"),
    ('3', "###..####..####"),
    ('4', "#.##.####..#..#"),
    ('5', "####..###..####"),
    ('6', "####..####.####"),
    ('7', "###..#..#.#..#."),
    ('8', "####.#####.####"),
    ('9', "####.####..####"),
    ('.', ".............#."),
    ('-', "......###......"),
    ('+', "....#.###.#...."),
    ('=', "...###...###..."),
    (':', "....#.....#...."),
    (',', "..........#.#.."),
    ('(', ".#.#..#..#...#."),
    (')', ".#...#..#..#.#."),
    ('/', "..#..#.#.#..#.."),
    ('A', ".#.#.#####.##.#"),
    ('B', "##.#.###.#.###."),
    ('C', ".###..#..#...##"),
    ('D', "##.#.##.##.###."),
    ('E', "####..##.#..###"),
    ('F', "####..##.#..#.."),
    ('G', ".###..#.##.#.##"),
    ('H', "#.##.#####.##.#"),
    ('I', "###.#..#..#.###"),
    ('J', "..#..#..##.#.#."),
    ('K', "#.##.###.#.##.#"),
    ('L', "#..#..#..#..###"),
    ('M', "#.########.##.#"),
    ('N', "##.#.##.##.##.#"),
    ('O', ".#.#.##.##.#.#."),
    ('P', "##.#.###.#..#.."),
    ('Q', ".#.#.##.###..##"),
    ('R', "##.#.###.#.##.#"),
    ('S', ".###...#...###."),
    ('T', "###.#..#..#..#."),
    ('U', "#.##.##.##.####"),
    ('V', "#.##.##.##.#.#."),
    ('W', "#.##.########.#"),
    ('X', "#.##.#.#.#.##.#"),
    ('Y', "#.##.#.#..#..#."),
    ('Z', "###..#.#.#..###"),
];

fn glyph(c: char) -> Option<&'static [u8]> {
    let c = c.to_ascii_uppercase();
    GLYPHS
        .iter()
        .find(|(g, _)| *g == c)
        .map(|(_, s)| s.as_bytes())
}

/// Width in pixels of `text` drawn at `scale` (4·scale per character, the
/// last without its gap).
pub fn text_width(text: &str, scale: u32) -> u32 {
    (text.chars().count() as u32 * 4).saturating_sub(1) * scale
}

/// Blends `color` (with its alpha) into pixel `(x, y)` if it is inside.
#[inline]
fn put(img: &mut RgbaImage, x: i64, y: i64, color: Rgba<u8>) {
    if x < 0 || y < 0 || x >= img.width() as i64 || y >= img.height() as i64 {
        return;
    }
    let p = img.get_pixel_mut(x as u32, y as u32);
    let a = color[3] as u32;
    for k in 0..3 {
        p[k] = ((color[k] as u32 * a + p[k] as u32 * (255 - a) + 127) / 255) as u8;
    }
    p[3] = p[3].max(color[3]);
}

fn fill_rect(img: &mut RgbaImage, x: i64, y: i64, w: i64, h: i64, color: Rgba<u8>) {
    for yy in y..y + h {
        for xx in x..x + w {
            put(img, xx, yy, color);
        }
    }
}

/// Draws `text` with its top-left corner at `(x, y)`, each font cell
/// `scale` pixels, on a dark box one cell wide around it so it reads over
/// any image. Characters without a glyph are drawn as spaces.
pub fn draw_text(img: &mut RgbaImage, x: i64, y: i64, text: &str, scale: u32, color: Rgba<u8>) {
    let s = scale.max(1) as i64;
    let w = text_width(text, scale.max(1)) as i64;
    fill_rect(img, x - s, y - s, w + 2 * s, 7 * s, Rgba([0, 0, 0, 150]));
    for (i, c) in text.chars().enumerate() {
        let Some(g) = glyph(c) else { continue };
        let x0 = x + i as i64 * 4 * s;
        for (k, &cell) in g.iter().enumerate() {
            if cell == b'#' {
                let (gx, gy) = ((k % 3) as i64, (k / 3) as i64);
                fill_rect(img, x0 + gx * s, y + gy * s, s, s, color);
            }
        }
    }
}

/// Draws a straight segment `width` pixels thick (a square brush).
pub fn draw_line(img: &mut RgbaImage, a: Point, b: Point, width: u32, color: Rgba<u8>) {
    let d = b - a;
    let steps = d.x.abs().max(d.y.abs()).ceil().max(1.0) as usize;
    if steps > 1_000_000
        || !(a.x.is_finite() && a.y.is_finite() && b.x.is_finite() && b.y.is_finite())
    {
        return; // a wild map sent the line far off the image
    }
    let r = width.max(1) as i64;
    let half = (r - 1) / 2;
    for k in 0..=steps {
        let p = a + d * (k as f64 / steps as f64);
        let (x, y) = (p.x.round() as i64 - half, p.y.round() as i64 - half);
        fill_rect(img, x, y, r, r, color);
    }
}

/// How landmarks are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Style {
    /// Marker colour.
    pub color: Rgba<u8>,
    /// Marker half-size in pixels (a cross of arms this long).
    pub radius: u32,
    /// Line width of markers and arrows.
    pub width: u32,
    /// Write each point's 0-based index beside it.
    pub numbers: bool,
    /// Font cell size of the numbers.
    pub font_scale: u32,
}

impl Style {
    /// A style scaled for an image whose shorter side is `side` pixels.
    pub fn for_size(side: u32) -> Style {
        let s = (side / 300).max(1);
        Style {
            color: Rgba([255, 40, 40, 255]),
            radius: 3 * s,
            width: s,
            numbers: false,
            font_scale: s,
        }
    }
}

/// Draws one cross marker at `p`.
pub fn draw_cross(img: &mut RgbaImage, p: Point, style: &Style) {
    let r = style.radius as f64;
    draw_line(
        img,
        Point::new(p.x - r, p.y),
        Point::new(p.x + r, p.y),
        style.width,
        style.color,
    );
    draw_line(
        img,
        Point::new(p.x, p.y - r),
        Point::new(p.x, p.y + r),
        style.width,
        style.color,
    );
}

/// Draws a small hollow square marker at `p` (destinations).
pub fn draw_box(img: &mut RgbaImage, p: Point, style: &Style) {
    let r = style.radius as f64;
    let c = [
        Point::new(p.x - r, p.y - r),
        Point::new(p.x + r, p.y - r),
        Point::new(p.x + r, p.y + r),
        Point::new(p.x - r, p.y + r),
    ];
    for k in 0..4 {
        draw_line(img, c[k], c[(k + 1) % 4], style.width, style.color);
    }
}

/// Draws every landmark of `shape` as a cross, numbered if asked.
pub fn draw_landmarks(img: &mut RgbaImage, shape: &Shape, style: &Style) {
    for (i, p) in shape.points.iter().enumerate() {
        draw_cross(img, *p, style);
        if style.numbers {
            let off = style.radius as i64 + 2;
            draw_text(
                img,
                p.x.round() as i64 + off,
                p.y.round() as i64 - off,
                &i.to_string(),
                style.font_scale,
                Rgba([255, 255, 255, 255]),
            );
        }
    }
}

/// Draws anchor moves: a cross at each source, a box at each destination
/// and a line between them (the paper marks anchors this way).
pub fn draw_moves(img: &mut RgbaImage, src: &[Point], dst: &[Point], style: &Style) {
    let line = Style {
        color: Rgba([255, 230, 0, 255]),
        ..*style
    };
    for (s, d) in src.iter().zip(dst) {
        if (d - s).norm() > 0.5 {
            draw_line(img, *s, *d, style.width, line.color);
            draw_box(img, *d, &line);
        }
        draw_cross(img, *s, style);
    }
}

/// Draws the lines of a regular grid with `spacing` px on a `w × h` domain,
/// carried through `map` (each line is sampled every pixel and drawn as a
/// polyline through the mapped samples). With the forward map of a warp
/// the lines show where the input's straight lines went.
pub fn draw_grid(
    img: &mut RgbaImage,
    map: Option<&Transform>,
    w: u32,
    h: u32,
    spacing: u32,
    width: u32,
    color: Rgba<u8>,
) {
    let sp = spacing.max(2) as f64;
    let f = |p: Point| map.map_or(p, |m| m.apply(p));
    let (wf, hf) = ((w.max(1) - 1) as f64, (h.max(1) - 1) as f64);
    let mut x = 0.0;
    while x <= wf {
        polyline(
            img,
            (0..=h.max(1) - 1).map(|y| f(Point::new(x, y as f64))),
            width,
            color,
        );
        x += sp;
    }
    let mut y = 0.0;
    while y <= hf {
        polyline(
            img,
            (0..=w.max(1) - 1).map(|x| f(Point::new(x as f64, y))),
            width,
            color,
        );
        y += sp;
    }
}

fn polyline(img: &mut RgbaImage, pts: impl Iterator<Item = Point>, width: u32, color: Rgba<u8>) {
    let mut prev: Option<Point> = None;
    for p in pts {
        if let Some(q) = prev {
            draw_line(img, q, p, width, color);
        }
        prev = Some(p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_glyph_has_fifteen_cells_and_digits_differ() {
        for (c, g) in GLYPHS {
            assert_eq!(g.len(), 15, "glyph {c}");
        }
        let distinct: std::collections::HashSet<_> = GLYPHS.iter().map(|(_, g)| *g).collect();
        assert_eq!(distinct.len(), GLYPHS.len());
        assert!(('0'..='9').all(|c| glyph(c).is_some()));
    }

    #[test]
    fn text_lands_where_asked() {
        let mut img = RgbaImage::from_pixel(40, 20, Rgba([0, 0, 0, 255]));
        draw_text(&mut img, 5, 5, "1", 2, Rgba([255, 255, 255, 255]));
        // '1' has ink in its centre column, row 0: cell (1,0) → pixels (7..9, 5..7).
        assert_eq!(img.get_pixel(7, 5)[0], 255);
        // and none in its top-left cell.
        assert!(img.get_pixel(5, 5)[0] < 100);
        assert_eq!(text_width("12", 2), 14);
    }

    #[test]
    fn grid_through_identity_draws_straight_lines() {
        let mut img = RgbaImage::from_pixel(21, 21, Rgba([0, 0, 0, 255]));
        draw_grid(&mut img, None, 21, 21, 10, 1, Rgba([255, 0, 0, 255]));
        assert_eq!(img.get_pixel(10, 3)[0], 255);
        assert_eq!(img.get_pixel(3, 20)[0], 255);
        assert_eq!(img.get_pixel(5, 5)[0], 0);
    }

    #[test]
    fn drawing_off_the_image_is_clipped() {
        let mut img = RgbaImage::new(5, 5);
        draw_line(
            &mut img,
            Point::new(-50.0, -50.0),
            Point::new(50.0, 50.0),
            3,
            Rgba([9, 9, 9, 255]),
        );
        draw_line(
            &mut img,
            Point::new(f64::NAN, 0.0),
            Point::new(1.0, 1.0),
            1,
            Rgba([1, 1, 1, 255]),
        );
        assert_eq!(img.get_pixel(2, 2)[0], 9);
    }
}
