//! Templates: the target shape every face is aligned to, on a canvas.
//!
//! A template is a shape (N points in canvas pixels, DESIGN.md §2 frame) on
//! a `w × h` canvas, with named point sets (`eyes`, `eyes-mouth`, ...) and
//! optional rules that derive its points from another landmark scheme (the
//! 5 ArcFace points from iBUG 68). Templates are built in (`templates/*.txt`,
//! compiled into the binary), read from a file, or computed from the data
//! as the generalised-Procrustes mean ([`mean`]).
//!
//! # Placement on another canvas
//! [`Template::placed`] scales a template onto a `W × H` canvas uniformly by
//! `s = min(W/w, H/h)` and centres it: the canvas *area* `[-½, w-½] × [-½, h-½]`
//! maps into the middle of the new one, `p' = s·(p + ½) + o − ½` with
//! `o = ((W − s·w)/2, (H − s·h)/2)`.

pub mod procrustes;
pub mod select;

pub use select::{Item, Selection};

use crate::error::{Error, Location, Result};
use crate::landmarks::{Point, Shape};
use crate::transform::Affine2;
use std::path::Path;

/// The built-in templates: (name, file text).
pub const BUILTIN: &[(&str, &str)] = &[
    ("frl189", include_str!("../../templates/frl189.txt")),
    ("ibug68", include_str!("../../templates/ibug68.txt")),
    ("fpp106", include_str!("../../templates/fpp106.txt")),
    ("arcface", include_str!("../../templates/arcface.txt")),
];

/// A rule deriving a template's points from faces of another scheme.
#[derive(Debug, Clone, PartialEq)]
pub struct Derive {
    /// The other scheme's name (e.g. `ibug68`).
    pub scheme: String,
    /// Its number of points, by which faces are recognised.
    pub points: usize,
    /// One item per template point, in the other scheme's indices.
    pub rule: Selection,
}

/// A target shape on a canvas, with its named point sets.
#[derive(Debug, Clone, PartialEq)]
pub struct Template {
    /// Name (built-in name, file stem, or `mean`).
    pub name: String,
    /// The landmark scheme of its points (`frl189`, `ibug68`, ...).
    pub scheme: String,
    /// Canvas size in pixels.
    pub width: u32,
    /// Canvas height in pixels.
    pub height: u32,
    /// The target points, canvas pixels.
    pub shape: Shape,
    /// One label per point (may be empty strings).
    pub labels: Vec<String>,
    /// Named point sets in this template's indices.
    pub sets: Vec<(String, Selection)>,
    /// Rules that derive this template's points from other schemes.
    pub derive: Vec<Derive>,
    /// Free-text notes (provenance, licence, placement).
    pub notes: Vec<String>,
}

impl Template {
    /// A built-in template by name.
    pub fn builtin(name: &str) -> Option<Template> {
        BUILTIN
            .iter()
            .find(|(n, _)| *n == name)
            .and_then(|(n, text)| Template::parse(text, Path::new(&format!("<built-in {n}>"))).ok())
    }

    /// The built-in template whose scheme has `n` points, used to give
    /// templates from files and from the data their named point sets.
    pub fn scheme_for(n: usize) -> Option<Template> {
        BUILTIN
            .iter()
            .filter_map(|(name, _)| Template::builtin(name))
            .find(|t| t.shape.len() == n && t.scheme != "arcface5")
    }

    /// Parses the template text format (see `templates/README.md`). A `#`
    /// at the start of a line or after a space or tab starts a comment, to
    /// the end of the line, on every kind of line: a label or note cannot
    /// hold ` #` (none of the built-in templates' does), but `a#b` stays.
    /// Errors name the file and line, also those of a `set` or `derive`
    /// rule that does not fit the points listed after it.
    pub fn parse(text: &str, path: &Path) -> Result<Template> {
        let mut t = Template {
            name: path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
            scheme: String::new(),
            width: 0,
            height: 0,
            shape: Shape::default(),
            labels: Vec::new(),
            sets: Vec::new(),
            derive: Vec::new(),
            notes: Vec::new(),
        };
        let mut in_points = false;
        // The line of each set and derive rule, checked once the points
        // are known (they come after).
        let mut set_lines = Vec::new();
        let mut derive_lines = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let at = || Location::line(path, i + 1);
            let line = without_comment(raw).trim();
            if line.is_empty() {
                continue;
            }
            if in_points {
                let mut it = line.split_whitespace();
                let mut num = |what: &str| -> Result<f64> {
                    let tok = it
                        .next()
                        .ok_or_else(|| Error::parse(at(), format!("missing {what} coordinate")))?;
                    let v: f64 = tok.parse().map_err(|_| {
                        Error::parse(at(), format!("'{tok}' is not a number ({what})"))
                    })?;
                    if v.is_finite() {
                        Ok(v)
                    } else {
                        Err(Error::parse(
                            at(),
                            format!("{what} coordinate is not finite"),
                        ))
                    }
                };
                let x = num("x")?;
                let y = num("y")?;
                t.shape.points.push(Point::new(x, y));
                t.labels.push(it.collect::<Vec<_>>().join(" "));
                continue;
            }
            let (key, value) = line.split_once(':').ok_or_else(|| {
                Error::parse(at(), format!("expected 'key: value', got '{line}'"))
            })?;
            let value = value.trim();
            match key.trim() {
                "name" => t.name = value.to_string(),
                "scheme" => t.scheme = value.to_string(),
                "canvas" => {
                    let (w, h) = parse_size(value).map_err(|e| Error::parse(at(), e))?;
                    t.width = w;
                    t.height = h;
                }
                "note" => t.notes.push(value.to_string()),
                k if k.starts_with("set ") => {
                    let sel = Selection::parse(value).map_err(|e| located(at(), e))?;
                    t.sets.push((k[4..].trim().to_string(), sel));
                    set_lines.push(i + 1);
                }
                k if k.starts_with("derive ") => {
                    let mut words = k[7..].split_whitespace();
                    let scheme = words.next().unwrap_or_default().to_string();
                    let points = words.next().and_then(|w| w.parse().ok()).ok_or_else(|| {
                        Error::parse(at(), "expected 'derive SCHEME NPOINTS: items'")
                    })?;
                    let rule = Selection::parse(value).map_err(|e| located(at(), e))?;
                    rule.check(points, &format!("scheme {scheme}"))
                        .map_err(|e| located(at(), e))?;
                    t.derive.push(Derive {
                        scheme,
                        points,
                        rule,
                    });
                    derive_lines.push(i + 1);
                }
                "points" => in_points = true,
                other => return Err(Error::parse(at(), format!("unknown key '{other}'"))),
            }
        }
        if t.shape.len() < 2 {
            return Err(Error::parse(
                Location::file(path),
                "a template needs at least 2 points",
            ));
        }
        if t.width == 0 || t.height == 0 {
            return Err(Error::parse(
                Location::file(path),
                "the template has no 'canvas: WxH' line",
            ));
        }
        for ((name, sel), &line) in t.sets.iter().zip(&set_lines) {
            sel.check(t.shape.len(), &format!("template {} (set {name})", t.name))
                .map_err(|e| located(Location::line(path, line), e))?;
        }
        for (d, &line) in t.derive.iter().zip(&derive_lines) {
            if d.rule.len() != t.shape.len() {
                return Err(Error::parse(
                    Location::line(path, line),
                    format!(
                        "derive rule for {} has {} items, the template has {} points",
                        d.scheme,
                        d.rule.len(),
                        t.shape.len()
                    ),
                ));
            }
        }
        Ok(t)
    }

    /// Writes the template in its text format (labels and notes that hold
    /// a ` #` would lose what follows it when read back: see
    /// [`Template::parse`]).
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        s.push_str(&format!(
            "name: {}\nscheme: {}\ncanvas: {}x{}\n",
            self.name, self.scheme, self.width, self.height
        ));
        for n in &self.notes {
            s.push_str(&format!("note: {n}\n"));
        }
        for (name, sel) in &self.sets {
            s.push_str(&format!("set {name}: {}\n", sel.to_text()));
        }
        for d in &self.derive {
            s.push_str(&format!(
                "derive {} {}: {}\n",
                d.scheme,
                d.points,
                d.rule.to_text()
            ));
        }
        s.push_str("points:\n");
        for (i, p) in self.shape.points.iter().enumerate() {
            let label = self.labels.get(i).map(String::as_str).unwrap_or("");
            s.push_str(&format!("{} {} {label}\n", p.x, p.y).replace(" \n", "\n"));
        }
        s
    }

    /// A template from any landmark file holding one shape, on a
    /// `width × height` canvas; a template text file keeps its own canvas
    /// unless a size is given. Named sets come from the built-in scheme with
    /// the same number of points.
    pub fn from_file(path: &Path, size: Option<(u32, u32)>) -> Result<Template> {
        let is_text = matches!(
            path.extension().and_then(|e| e.to_str()),
            Some("txt") | Some("template")
        );
        if is_text {
            let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
            let t = Template::parse(&text, path)?;
            return Ok(match size {
                Some((w, h)) if (w, h) != (t.width, t.height) => t.placed(w, h),
                _ => t,
            });
        }
        let shape = crate::landmarks::read_shape(path)?;
        let (w, h) = size.ok_or_else(|| {
            Error::Invalid(format!(
                "template {}: a landmark file has no canvas; give --size WxH (its coordinates are pixels of that canvas)",
                path.display()
            ))
        })?;
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Template::with_scheme_of(name, shape, w, h))
    }

    /// A template from a bare shape, taking named sets, labels and the scheme
    /// from the built-in template with the same number of points.
    pub fn with_scheme_of(name: String, shape: Shape, width: u32, height: u32) -> Template {
        let scheme = Template::scheme_for(shape.len());
        Template {
            name,
            scheme: scheme
                .as_ref()
                .map(|s| s.scheme.clone())
                .unwrap_or_else(|| format!("{}-point", shape.len())),
            width,
            height,
            labels: scheme
                .as_ref()
                .map(|s| s.labels.clone())
                .unwrap_or_else(|| vec![String::new(); shape.len()]),
            sets: scheme.map(|s| s.sets).unwrap_or_default(),
            derive: Vec::new(),
            notes: Vec::new(),
            shape,
        }
    }

    /// The template scaled onto a `width × height` canvas by the placement
    /// rule of the module docs.
    pub fn placed(&self, width: u32, height: u32) -> Template {
        let (w, h) = (self.width as f64, self.height as f64);
        let s = (width as f64 / w).min(height as f64 / h);
        let ox = (width as f64 - s * w) / 2.0;
        let oy = (height as f64 - s * h) / 2.0;
        let mut t = self.clone();
        for p in &mut t.shape.points {
            *p = Point::new(s * (p.x + 0.5) + ox - 0.5, s * (p.y + 0.5) + oy - 0.5);
        }
        t.width = width;
        t.height = height;
        t
    }

    /// Resolves a point-set name or an index list against this template:
    /// `all`, a named set (`eyes`, `eyes-mouth`, ...), or the selection syntax
    /// of [`select`].
    pub fn selection(&self, spec: &str) -> Result<Selection> {
        let spec = spec.trim();
        if spec == "all" {
            return Ok(Selection::all(self.shape.len()));
        }
        if let Some((_, sel)) = self.sets.iter().find(|(n, _)| n == spec) {
            return Ok(sel.clone());
        }
        if spec.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
            && !spec.starts_with("mean(")
        {
            let names: Vec<&str> = std::iter::once("all")
                .chain(self.sets.iter().map(|(n, _)| n.as_str()))
                .collect();
            return Err(Error::Invalid(format!(
                "template '{}' has no point set '{spec}'; its sets are: {}",
                self.name,
                names.join(", ")
            )));
        }
        let sel = Selection::parse(spec)?;
        sel.check(self.shape.len(), &format!("template {}", self.name))?;
        Ok(sel)
    }

    /// How a face with `n` points is carried into this template's scheme:
    /// the identity when the counts agree, else a derive rule for `n`.
    pub fn correspondence(&self, n: usize) -> Result<Option<&Derive>> {
        if n == self.shape.len() {
            return Ok(None);
        }
        self.derive
            .iter()
            .find(|d| d.points == n)
            .map(Some)
            .ok_or_else(|| {
                Error::Invalid(format!(
                    "the face has {n} points but template {} has {}{}",
                    self.name,
                    self.shape.len(),
                    if self.derive.is_empty() {
                        String::new()
                    } else {
                        format!(
                            " and derives its points only from {}",
                            self.derive
                                .iter()
                                .map(|d| format!("{} ({} points)", d.scheme, d.points))
                                .collect::<Vec<_>>()
                                .join(", ")
                        )
                    }
                ))
            })
    }

    /// The face's landmarks in this template's scheme (see [`Template::correspondence`]).
    pub fn to_scheme(&self, face: &Shape) -> Result<Shape> {
        match self.correspondence(face.len())? {
            None => Ok(face.clone()),
            Some(d) => Ok(Shape::new(d.rule.apply(face)?)),
        }
    }
}

/// `e`, an error of a rule on a line of a template file, as a parse error
/// at `at` (its message without the variant's prefix).
fn located(at: Location, e: Error) -> Error {
    match e {
        Error::Invalid(m) | Error::Degenerate(m) => Error::parse(at, m),
        e => Error::parse(at, e.to_string()),
    }
}

/// `line` without its comment: from the first `#` at its start or after
/// whitespace to the end (so a label such as `pupil#2` keeps its `#`).
fn without_comment(line: &str) -> &str {
    let b = line.as_bytes();
    let start = (0..b.len()).find(|&i| b[i] == b'#' && (i == 0 || b[i - 1].is_ascii_whitespace()));
    start.map_or(line, |i| &line[..i])
}

/// Parses `WxH` (e.g. `1024x1024`).
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .trim()
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("'{s}' is not a size like 1024x1024"))?;
    let w: u32 = w
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a size like 1024x1024"))?;
    let h: u32 = h
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a size like 1024x1024"))?;
    if w == 0 || h == 0 || w > 65_536 || h > 65_536 {
        return Err(format!("size {w}x{h} is out of range (1..65536)"));
    }
    Ok((w, h))
}

/// How [`mean`] places the Procrustes mean on its canvas.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanPlacement {
    /// The canvas (normally the input images' size).
    pub width: u32,
    /// Canvas height.
    pub height: u32,
}

/// The generalised-Procrustes mean of `shapes` as a template, placed in the
/// frame of the inputs: the mean shape is given the pose (position, size,
/// rotation) of the least-squares similarity onto the arithmetic mean of the
/// raw input shapes, then turned about the eye midpoint so the eyes are
/// level (where the scheme has an `eyes` set). Then, on a canvas of the
/// input images' size, the template sits where the average face sits in the
/// photographs; [`Template::placed`] moves it onto any other canvas.
pub fn mean(shapes: &[Shape], place: MeanPlacement) -> Result<Template> {
    let gpa = procrustes::gpa_mean(shapes)?;
    let n = gpa.len();
    let mut raw_mean = vec![nalgebra::Vector2::zeros(); n];
    for s in shapes {
        for (a, p) in raw_mean.iter_mut().zip(&s.points) {
            *a += p.coords;
        }
    }
    let raw_mean: Vec<Point> = raw_mean
        .into_iter()
        .map(|v| Point::from(v / shapes.len() as f64))
        .collect();
    let pose = Affine2::fit_similarity(&gpa.points, &raw_mean)?;
    let mut shape = Shape::new(gpa.points.iter().map(|p| pose.apply(*p)).collect());
    let mut t = Template::with_scheme_of("mean".into(), shape.clone(), place.width, place.height);
    if let Some((_, eyes)) = t.sets.iter().find(|(n, _)| n == "eyes") {
        if let Ok(e) = eyes.apply(&shape) {
            if e.len() == 2 {
                let d = e[1] - e[0];
                let angle = -d.y.atan2(d.x);
                let c = nalgebra::center(&e[0], &e[1]);
                let (sn, cs) = angle.sin_cos();
                for p in &mut shape.points {
                    let v = *p - c;
                    *p = Point::new(c.x + cs * v.x - sn * v.y, c.y + sn * v.x + cs * v.y);
                }
            }
        }
    }
    t.shape = shape;
    t.notes.push(format!(
        "generalised-Procrustes mean of {} faces, placed in the inputs' frame with level eyes",
        shapes.len()
    ));
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_parse() {
        for (name, _) in BUILTIN {
            let t =
                Template::builtin(name).unwrap_or_else(|| panic!("built-in {name} does not parse"));
            assert!(t.shape.len() >= 5, "{name}");
            assert!(t.selection("eyes").unwrap().len() == 2, "{name} eyes");
        }
        let a = Template::builtin("arcface").unwrap();
        assert_eq!((a.width, a.height, a.shape.len()), (112, 112, 5));
        assert_eq!(
            a.correspondence(68).unwrap().map(|d| d.scheme.as_str()),
            Some("ibug68")
        );
        assert!(a.correspondence(100).is_err());
    }

    #[test]
    fn text_round_trip() {
        let a = Template::builtin("arcface").unwrap();
        let b = Template::parse(&a.to_text(), Path::new("x.txt")).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn placement_scales_and_centres() {
        let a = Template::builtin("arcface").unwrap();
        let b = a.placed(224, 448);
        // s = 2, vertical offset (448 - 224) / 2 = 112.
        let p = a.shape.points[0];
        let q = b.shape.points[0];
        assert!((q.x - (2.0 * (p.x + 0.5) - 0.5)).abs() < 1e-12);
        assert!((q.y - (2.0 * (p.y + 0.5) + 112.0 - 0.5)).abs() < 1e-12);
    }

    #[test]
    fn selection_names_and_errors() {
        let t = Template::builtin("frl189").unwrap();
        assert_eq!(t.selection("all").unwrap().len(), 189);
        assert_eq!(t.selection("0-9").unwrap().len(), 10);
        let e = t.selection("nose-tip").unwrap_err().to_string();
        assert!(
            e.contains("no point set 'nose-tip'") && e.contains("eyes"),
            "{e}"
        );
        assert!(t.selection("189").is_err());
    }

    /// The first fenced block of `templates/README.md`, as it stands there.
    fn readme_example() -> &'static str {
        let readme = include_str!("../../templates/README.md");
        let start = readme.find("```\n").expect("a fenced block") + 4;
        let len = readme[start..].find("```").expect("its end");
        &readme[start..start + len]
    }

    #[test]
    fn the_readme_example_with_trailing_comments_parses() {
        let text = readme_example();
        assert!(text.contains("canvas: 112x112   "), "{text}");
        let t = Template::parse(text, Path::new("README.md")).unwrap();
        assert_eq!((t.width, t.height, t.shape.len()), (112, 112, 5));
        // The comments are not part of the label or the set.
        assert_eq!(t.labels[0], "left eye centre");
        assert_eq!(t.selection("eyes").unwrap().len(), 2);
        assert_eq!(t.selection("eyes-mouth").unwrap().len(), 3);
        assert_eq!(t.shape, Template::builtin("arcface").unwrap().shape);
        // A `#` inside a word stays; one after a space starts a comment.
        let t = Template::parse(
            "canvas: 9x9 # size\npoints:\n1 2 pupil#2\n3 4\t# none\n5 6 a # b\n",
            Path::new("t.txt"),
        )
        .unwrap();
        assert_eq!(t.labels, ["pupil#2", "", "a"]);
    }

    #[test]
    fn set_and_derive_errors_name_their_line() {
        let text = "canvas: 9x9\nset eyes: 0 7\nderive ibug68 68: 1 2\npoints:\n1 1\n2 3\n5 5\n";
        let e = Template::parse(text, Path::new("t.txt")).unwrap_err();
        let m = e.to_string();
        assert!(
            m.starts_with("t.txt:2: ") && m.contains("landmark 7") && m.contains("set eyes"),
            "{m}"
        );
        assert!(!m.contains("invalid parameter"), "{m}");
        let text = text.replace("0 7", "0 2");
        let m = Template::parse(&text, Path::new("t.txt"))
            .unwrap_err()
            .to_string();
        assert!(m.starts_with("t.txt:3: ") && m.contains("2 items"), "{m}");
    }

    #[test]
    fn sizes() {
        assert_eq!(parse_size("1024x768").unwrap(), (1024, 768));
        assert!(parse_size("0x5").is_err());
        assert!(parse_size("big").is_err());
    }
}
