//! The `facenorm` command: a thin layer over the library (see `cli`).

mod cli;

/// mimalloc for small blocks, the system's for large ones (see
/// `facenorm::alloc`).
#[global_allocator]
static GLOBAL: facenorm::alloc::Allocator = facenorm::alloc::Allocator;

fn main() -> std::process::ExitCode {
    cli::main()
}
