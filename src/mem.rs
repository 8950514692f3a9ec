//! Large buffers on transparent huge pages.
//!
//! A run touches about 65 MB of fresh memory in its first faces (the
//! workers' sums, held images and decoded photographs), 16 000 page faults
//! of 4 KiB that cost ~40 ms of kernel time, and the bilinear sampler's
//! reads across a 5.5 MB photograph miss the TLB at every few rows. Linux
//! commonly leaves transparent huge pages to programs that ask
//! (`/sys/kernel/mm/transparent_hugepage/enabled` = `madvise`): buffers made
//! here ask, before their first touch, so that they are backed by 2 MiB
//! pages where the kernel has them. Elsewhere, and on other systems, they
//! are plain vectors.

use crate::error::{Error, Result};

/// Fails with [`Error::Invalid`] when `bytes` of new buffers for `what`
/// (say, "a 38400×38400 composite") are more than the memory this machine
/// has available (Linux: `MemAvailable` plus free swap), so that an
/// oversized canvas is an error a user can act on, not an aborted
/// allocation or a process killed for memory minutes later. Where the
/// available memory is unknown, nothing is checked.
pub fn check_fits(bytes: u64, what: &str) -> Result<()> {
    check_fits_or(bytes, what, "choose a smaller --size (or fewer --threads)")
}

/// [`check_fits`] with the remedy the message suggests (`fix`, say
/// "choose fewer --frames or a smaller --size").
pub fn check_fits_or(bytes: u64, what: &str, fix: &str) -> Result<()> {
    // Ordinary canvases are not worth a read of /proc per buffer.
    if bytes < UNCHECKED {
        return Ok(());
    }
    match available() {
        Some(free) if bytes > free => Err(Error::Invalid(format!(
            "{what} needs about {} of memory, more than the {} this machine has available: {fix}",
            gigabytes(bytes),
            gigabytes(free)
        ))),
        _ => Ok(()),
    }
}

/// Buffers below this size (256 MiB, a 8192² RGBA8 image) are not
/// checked.
const UNCHECKED: u64 = 1 << 28;

fn gigabytes(b: u64) -> String {
    format!("{:.1} GB", b as f64 / 1e9)
}

/// Bytes of memory available for new buffers: `MemAvailable` plus
/// `SwapFree` from `/proc/meminfo`; `None` elsewhere.
fn available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let field = |name: &str| -> Option<u64> {
        let line = text.lines().find(|l| l.starts_with(name))?;
        let kb: u64 = line[name.len()..]
            .trim()
            .trim_end_matches("kB")
            .trim()
            .parse()
            .ok()?;
        Some(kb * 1024)
    };
    Some(field("MemAvailable:")? + field("SwapFree:").unwrap_or(0))
}

/// Buffers smaller than a huge page are left alone.
const HUGE_PAGE: usize = 2 << 20;

/// A vector of `n` zeros written once, its memory advised for huge pages
/// before the zeros are written.
///
/// Written, not only allocated zeroed: the pages of a fresh zeroed
/// allocation are mapped to the shared zero page on the first read, and
/// the write that follows costs a copy-on-write fault and a TLB shootdown
/// across the cores per page (measured: 2.4% of a similarity run, when the
/// narrow sums were read before they were ever written).
pub fn zeroed<T: Copy + Default>(n: usize) -> Vec<T> {
    let mut v = Vec::with_capacity(n);
    advise_huge(&mut v);
    v.resize(n, T::default());
    v
}

/// Makes `v` `n` elements long for a caller that overwrites them all: in
/// place when its capacity holds them (the old values kept, any growth
/// zeroed), else in fresh zeroed memory advised for huge pages (the old
/// values are not copied).
pub fn resize_for_overwrite<T: Copy + Default>(v: &mut Vec<T>, n: usize) {
    if v.capacity() < n {
        *v = zeroed(n);
    }
    v.resize(n, T::default());
}

/// An empty vector with room for `n` elements, its memory advised for
/// huge pages (for buffers filled by appending).
pub fn with_capacity<T>(n: usize) -> Vec<T> {
    let mut v = Vec::with_capacity(n);
    advise_huge(&mut v);
    v
}

/// Asks the kernel to back the pages of `v`'s allocation with transparent
/// huge pages (`MADV_HUGEPAGE`), for allocations of at least one huge page.
/// Only advice: a kernel without them, or with none free, maps ordinary
/// pages, and the contents are unchanged either way.
fn advise_huge<T>(v: &mut Vec<T>) {
    let bytes = v.capacity() * std::mem::size_of::<T>();
    if bytes < HUGE_PAGE {
        return;
    }
    #[cfg(target_os = "linux")]
    {
        // SAFETY: sysconf has no preconditions.
        let page = match unsafe { libc::sysconf(libc::_SC_PAGESIZE) } {
            p if p > 0 => p as usize,
            _ => return,
        };
        // The whole pages that hold the allocation, its first one
        // included: a huge page must lie wholly inside the advised range,
        // and a large allocation that is a mapping of its own (glibc's, at
        // first) starts a page with the allocator's header.
        let start = v.as_mut_ptr() as usize;
        let (a, b) = (start / page * page, (start + bytes).next_multiple_of(page));
        if b > a {
            // SAFETY: MADV_HUGEPAGE changes how the pages of [a, b) are
            // backed, never what they hold (the parts of the first and last
            // page outside `v` included), and a failure (an old kernel)
            // leaves them as they are, which is why the result is not
            // checked.
            unsafe {
                libc::madvise(a as *mut libc::c_void, b - a, libc::MADV_HUGEPAGE);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_beyond_the_machine_are_refused_by_name() {
        assert!(check_fits(1 << 20, "a small canvas").is_ok());
        if available().is_none() {
            eprintln!("skipped the refusal: available memory unknown here");
            return;
        }
        let e = check_fits(u64::MAX / 2, "a 4000000×4000000 composite").unwrap_err();
        let m = e.to_string();
        assert!(m.contains("a 4000000×4000000 composite needs about"), "{m}");
        assert!(m.contains("--size"), "{m}");
    }

    #[test]
    fn zeroed_vectors_are_zeros_of_the_length_asked() {
        for n in [0, 1, 1000, HUGE_PAGE / 4 + 3, 3 * HUGE_PAGE] {
            let v: Vec<u32> = zeroed(n);
            assert_eq!(v.len(), n);
            assert!(v.iter().all(|&x| x == 0));
        }
    }

    #[test]
    fn resizing_for_overwrite_gives_the_length_asked() {
        // In place: the old values stay, the growth is zeros.
        let mut v: Vec<u8> = Vec::with_capacity(300);
        v.extend((0..100).map(|i| i as u8));
        resize_for_overwrite(&mut v, 300);
        assert_eq!(v.len(), 300);
        assert!(v[..100].iter().enumerate().all(|(i, &x)| x == i as u8));
        assert!(v[100..].iter().all(|&x| x == 0));
        // Reallocated: fresh zeros.
        resize_for_overwrite(&mut v, 3 * HUGE_PAGE);
        assert_eq!(v.len(), 3 * HUGE_PAGE);
        assert!(v.iter().all(|&x| x == 0));
        let cap = v.capacity();
        resize_for_overwrite(&mut v, 50);
        assert_eq!((v.len(), v.capacity()), (50, cap), "shrinks in place");
    }
}
