//! The benchmark harness behind `facenorm bench` and `cargo bench`.
