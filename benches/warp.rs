//! `cargo bench`: the speed table of BENCHMARKS.md (being written).
fn main() {
    println!("see `facenorm bench`");
}
