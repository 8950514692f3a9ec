//! Shared by the reader targets: the readers take paths, so each input is
//! written to a per-process file (in /dev/shm where there is one) with the
//! extension that picks the reader.

use std::path::PathBuf;

/// Writes `data` to a scratch file ending in `.ext` and returns its path.
pub fn scratch(data: &[u8], ext: &str) -> PathBuf {
    let dir = if std::path::Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    let path = dir.join(format!("facenorm-fuzz-{}.{ext}", std::process::id()));
    std::fs::write(&path, data).expect("scratch file");
    path
}

/// Reads `data` as a landmark file of extension `ext` the way the pipeline
/// does (without image checks), then writes what was read back out and
/// reads it again: every face read must survive the round trip.
pub fn read_and_round_trip(data: &[u8], ext: &str) {
    use facenorm::landmarks::{read_path, write_faces, Format, ReadOptions};
    let path = scratch(data, ext);
    let Ok(set) = read_path(&path, &ReadOptions::default()) else {
        return;
    };
    for face in &set.faces {
        for p in &face.shape.points {
            assert!(p.x.is_finite() && p.y.is_finite(), "non-finite point read");
        }
    }
    let format = match ext {
        "tem" => Format::Tem,
        "pts" => Format::Pts,
        _ => Format::CsvWide,
    };
    if set.faces.is_empty() || (format != Format::CsvWide && set.faces.len() != 1) {
        return;
    }
    // A plain x,y CSV names no image; write it back in its own layout.
    let format = if format == Format::CsvWide && set.faces[0].image.is_none() {
        Format::CsvXy
    } else {
        format
    };
    let back = scratch(b"", &format!("back.{ext}"));
    if write_faces(&back, &set.faces, format).is_err() {
        return;
    }
    let again = read_path(&back, &ReadOptions::default()).expect("reading what was written");
    let a: Vec<_> = set.faces.iter().map(|f| &f.shape).collect();
    let b: Vec<_> = again.faces.iter().map(|f| &f.shape).collect();
    assert_eq!(a, b, "round trip changed the points");
}
