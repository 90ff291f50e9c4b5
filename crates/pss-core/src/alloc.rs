//! A global allocator for the binaries: the system allocator, asking Linux
//! for transparent huge pages on large blocks.
//!
//! The volume paths allocate a few blocks of tens to hundreds of megabytes
//! (decoded values, weights, candidates, outputs) and touch every page once.
//! With 4 KiB pages, Marschner-Lobb 256^3 took 92,900 page faults for its
//! 330 MB, about a tenth of the predictor's process time on 2 cores;
//! `MADV_HUGEPAGE` on the blocks of [`THRESHOLD`] bytes and more (the system
//! default of `transparent_hugepage` is `madvise`) takes 13,000 (BENCHMARKS.md).
//! Small blocks, and every other system, go to the system allocator as they are.

use std::alloc::{GlobalAlloc, Layout, System};

/// The system allocator, with `madvise(MADV_HUGEPAGE)` on large blocks.
pub struct HugePages;

/// Blocks of this many bytes and more get the advice (two huge pages).
pub const THRESHOLD: usize = 4 << 20;

#[cfg(target_os = "linux")]
fn advise(p: *mut u8, len: usize) {
    const HUGE: usize = 2 << 20;
    if p.is_null() || len < THRESHOLD {
        return;
    }
    // the huge pages that lie wholly inside the block
    let start = (p as usize).div_ceil(HUGE) * HUGE;
    let end = (p as usize + len) / HUGE * HUGE;
    if end > start {
        // SAFETY: the range lies inside a block this allocator just handed
        // out; the advice changes no contents, and a refusal is harmless
        unsafe {
            libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
        }
    }
}

#[cfg(not(target_os = "linux"))]
fn advise(_: *mut u8, _: usize) {}

// SAFETY: every call is the system allocator's, with the same layouts; the
// advice only follows a successful allocation.
unsafe impl GlobalAlloc for HugePages {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        advise(p, layout.size());
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(layout) };
        advise(p, layout.size());
        p
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        unsafe { System.dealloc(p, layout) }
    }

    unsafe fn realloc(&self, p: *mut u8, layout: Layout, size: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, layout, size) };
        advise(q, size);
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_and_small_blocks_keep_their_contents() {
        for size in [64, THRESHOLD - 1, THRESHOLD, 3 * THRESHOLD + 12345] {
            let layout = Layout::from_size_align(size, 64).unwrap();
            unsafe {
                let p = HugePages.alloc_zeroed(layout);
                assert!(!p.is_null());
                assert!(std::slice::from_raw_parts(p, size).iter().all(|&b| b == 0));
                p.write_bytes(7, size);
                let q = HugePages.realloc(p, layout, 2 * size);
                assert!(std::slice::from_raw_parts(q, size).iter().all(|&b| b == 7));
                HugePages.dealloc(q, Layout::from_size_align(2 * size, 64).unwrap());
            }
        }
    }
}
