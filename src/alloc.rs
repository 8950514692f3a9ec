//! A global allocator for programs that run the pipeline: mimalloc for
//! small blocks, the system allocator for large ones.
//!
//! Building a thin-plate map's adaptive grid makes and drops thousands of
//! small vectors per face (node tables, anchor lists, test points), and
//! glibc's `malloc` and `free` took about a fifth of the build; with
//! mimalloc the build is 6–16% faster (side by side on two cores /
//! interleaved; fifteenth session, bench/HISTORY.md).
//! Large blocks (decoded photographs, canvases, the sums) stay with the
//! system allocator, which hands them back to the kernel when they are
//! freed and whose pages [`crate::mem`] advises for huge pages: mimalloc
//! alone keeps freed large blocks for reuse, which doubled the peak RSS of
//! a London run (62 → 124 MB) and made it grow with the batch (+14%).
//!
//! The `facenorm` binary installs it; a program built on the library may
//! do the same:
//!
//! ```
//! #[global_allocator]
//! static GLOBAL: facenorm::alloc::Allocator = facenorm::alloc::Allocator;
//! # fn main() {}
//! ```

use mimalloc::MiMalloc;
use std::alloc::{GlobalAlloc, Layout, System};

/// Blocks of at least this many bytes go to the system allocator: above
/// the small vectors that churn (a tile's nodes are 784 bytes, a row
/// of coordinates 8 KiB), below the image buffers (a 1024-px band of 16
/// rows is 64 KiB; a decoded photograph 5.5 MB).
pub const LARGE: usize = 32 << 10;

/// The allocator: each block goes to mimalloc or to the system allocator by
/// its size, which `dealloc` and `realloc` are given again (the layout a
/// block was allocated with), so every block returns to the allocator that
/// made it.
#[derive(Debug, Clone, Copy, Default)]
pub struct Allocator;

fn is_large(size: usize) -> bool {
    size >= LARGE
}

/// `$method($args)` on the allocator that a block of `$size` bytes belongs
/// to: the system's for large blocks, mimalloc's for the others.
macro_rules! by_size {
    ($size:expr, $method:ident($($arg:expr),*)) => {
        if is_large($size) {
            System.$method($($arg),*)
        } else {
            MiMalloc.$method($($arg),*)
        }
    };
}

// SAFETY: every call is forwarded to one of two allocators that uphold the
// `GlobalAlloc` contract, chosen by the block's size, which the caller
// passes unchanged to `dealloc` and `realloc`; a `realloc` that crosses
// `LARGE` allocates in the other allocator, copies the smaller of the two
// sizes and frees the old block in its own.
unsafe impl GlobalAlloc for Allocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's layout has a non-zero size (GlobalAlloc's contract).
        unsafe { by_size!(layout.size(), alloc(layout)) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as for `alloc`.
        unsafe { by_size!(layout.size(), alloc_zeroed(layout)) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated with `layout`, so by the allocator
        // that its size picks.
        unsafe { by_size!(layout.size(), dealloc(ptr, layout)) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: `ptr` was allocated with `layout` by the allocator its
        // size picks; `new_size` is non-zero and, rounded up to the
        // alignment, does not overflow `isize` (the caller's contract), so
        // the new layout is valid.
        unsafe {
            match (is_large(layout.size()), is_large(new_size)) {
                (false, false) => MiMalloc.realloc(ptr, layout, new_size),
                (true, true) => System.realloc(ptr, layout, new_size),
                _ => {
                    let new_layout = Layout::from_size_align_unchecked(new_size, layout.align());
                    let new = self.alloc(new_layout);
                    if !new.is_null() {
                        std::ptr::copy_nonoverlapping(ptr, new, layout.size().min(new_size));
                        self.dealloc(ptr, layout);
                    }
                    new
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A block of `n` bytes filled with a pattern, grown or shrunk through
    /// `sizes` (across [`LARGE`] both ways), keeps its common prefix.
    #[test]
    fn realloc_keeps_the_contents_across_the_threshold() {
        let a = Allocator;
        let sizes = [100, LARGE + 4096, LARGE - 1, 3 * LARGE, 64, LARGE, 10];
        let align = 16;
        let mut size = 40;
        // SAFETY: every layout is non-zero and valid; each block is freed
        // with the layout of its last (re)allocation.
        unsafe {
            let mut p = a.alloc(Layout::from_size_align(size, align).unwrap());
            assert!(!p.is_null());
            for i in 0..size {
                *p.add(i) = i as u8;
            }
            for &n in &sizes {
                let layout = Layout::from_size_align(size, align).unwrap();
                p = a.realloc(p, layout, n);
                assert!(!p.is_null(), "realloc {size} → {n}");
                assert_eq!(p as usize % align, 0, "alignment after {size} → {n}");
                for i in 0..size.min(n) {
                    assert_eq!(*p.add(i), i as u8, "byte {i} after {size} → {n}");
                }
                for i in size.min(n)..n {
                    *p.add(i) = i as u8;
                }
                size = n;
            }
            a.dealloc(p, Layout::from_size_align(size, align).unwrap());
        }
    }

    /// Zeroed blocks are zero on both sides of the threshold.
    #[test]
    fn alloc_zeroed_is_zero_small_and_large() {
        let a = Allocator;
        for n in [1, 4096, LARGE - 1, LARGE, 2 * LARGE] {
            let layout = Layout::from_size_align(n, 8).unwrap();
            // SAFETY: a valid non-zero layout, freed with itself.
            unsafe {
                let p = a.alloc_zeroed(layout);
                assert!(!p.is_null());
                assert!(std::slice::from_raw_parts(p, n).iter().all(|&b| b == 0));
                a.dealloc(p, layout);
            }
        }
    }
}
