//! The library's error type. Every message names what the user must look at:
//! the file and line, the image, or the anchors that make a system singular.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in an input a problem sits: a file, and a 1-based line where one applies.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// The file (landmark file, image, template).
    pub path: PathBuf,
    /// 1-based line number, where the problem has one.
    pub line: Option<usize>,
}

impl Location {
    /// A whole file.
    pub fn file(path: impl AsRef<Path>) -> Self {
        Location {
            path: path.as_ref().to_path_buf(),
            line: None,
        }
    }
    /// One line of a file (1-based).
    pub fn line(path: impl AsRef<Path>, line: usize) -> Self {
        Location {
            path: path.as_ref().to_path_buf(),
            line: Some(line),
        }
    }
}

/// A point `(x, y)` in a message, with the third field's decimals, or
/// in scientific notation from 10⁹ px up: a wild coordinate (1e300 in a
/// landmark file) would otherwise print as a 300-digit number.
pub struct At(pub f64, pub f64, pub usize);

impl fmt::Display for At {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let one = |f: &mut fmt::Formatter<'_>, v: f64| {
            if v.abs() >= 1e9 {
                write!(f, "{v:.3e}")
            } else {
                write!(f, "{v:.*}", self.2)
            }
        };
        write!(f, "(")?;
        one(f, self.0)?;
        write!(f, ", ")?;
        one(f, self.1)?;
        write!(f, ")")
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{}", self.path.display(), l),
            None => write!(f, "{}", self.path.display()),
        }
    }
}

/// Everything that can go wrong in facenorm's library.
///
/// Each message is complete on its own: [`Error::Io`]'s includes the
/// operating system's text, which is also its `source()` for callers that
/// need the [`std::io::ErrorKind`]. Print an error with `{e}`; a reporter
/// that walks the chain (anyhow's `{:#}`) shows that text twice unless it
/// leaves out causes the message already holds, as the CLI does.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written. The message is `PATH: OS
    /// message`; the OS error is also the source.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A landmark, template or parameter file is malformed.
    #[error("{at}: {msg}")]
    Parse {
        /// File and line.
        at: Location,
        /// What is wrong, in words a user can act on.
        msg: String,
    },
    /// An image could not be decoded or encoded.
    #[error("{}: {msg}", path.display())]
    Image {
        /// The image file.
        path: PathBuf,
        /// What went wrong.
        msg: String,
    },
    /// The geometry cannot define the requested map: too few points,
    /// coincident or collinear anchors, zero scale.
    #[error("degenerate geometry: {0}")]
    Degenerate(String),
    /// The linear system of a radial-basis fit is numerically singular or
    /// too badly conditioned to trust.
    #[error("singular system: {0}")]
    Singular(String),
    /// Newton inversion of a map did not converge.
    #[error("inverse did not converge: {0}")]
    NotConverged(String),
    /// A parameter or option value is out of range or inconsistent.
    #[error("invalid parameter: {0}")]
    Invalid(String),
}

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }
    /// A parse error at `at`.
    pub fn parse(at: Location, msg: impl Into<String>) -> Self {
        Error::Parse {
            at,
            msg: msg.into(),
        }
    }
    /// An image error on `path`.
    pub fn image(path: impl AsRef<Path>, msg: impl Into<String>) -> Self {
        Error::Image {
            path: path.as_ref().to_path_buf(),
            msg: msg.into(),
        }
    }
    /// The file the error names, if it names one.
    pub fn path(&self) -> Option<&Path> {
        match self {
            Error::Io { path, .. } | Error::Image { path, .. } => Some(path),
            Error::Parse { at, .. } => Some(&at.path),
            _ => None,
        }
    }
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
