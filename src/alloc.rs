//! Keep freed memory in the process. Every training step allocates and frees tensors of the
//! network's size; glibc returns large blocks to the kernel at once, and faulting the pages
//! back in cost about a quarter of an epoch's time (measured with perf, benches/NOTES.md).

use std::sync::Once;

/// Raise glibc's mmap threshold to its maximum and never trim the heap. Idempotent.
pub fn retain_freed_memory() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        // SAFETY: mallopt only changes allocator tuning parameters; called once, before the
        // training allocations it affects.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 32 * 1024 * 1024);
            libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
            libc::mallopt(libc::M_TOP_PAD, 64 * 1024 * 1024);
        }
    });
}
