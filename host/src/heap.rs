//! How the process's allocator treats the big buffers of a scene's
//! preparation (glibc on Linux; elsewhere these do nothing).
//!
//! Preparing a scene allocates and frees buffers of tens to hundreds of
//! megabytes one after another: the triangles, the binary tree, its
//! collapse, the kernel's arrays, the arena. glibc maps each allocation
//! over its threshold (32 MiB at most) afresh and unmaps it when it is
//! freed, so the kernel faults in and zeroes every page of every buffer
//! again: 2.3 GB of fresh mappings and 456,000 page faults for a 270 MiB
//! arena (2.7 M triangles). Served from the heap and kept there once
//! freed, the buffers reuse the pages of those before them: 263,000
//! faults, a fifth less CPU time and 16% more peak memory
//! (`docs/benchmarks.md`, preparation). [`release_free_pages`] hands the
//! free pages back once the scene is prepared, so a render does not hold
//! on to them.

/// Serve big allocations from the heap (no mapping of their own), and keep
/// freed memory at the heap's top for the allocations that follow. For
/// the program to call once, before it prepares scenes; process-wide.
pub fn reuse_freed_pages() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only sets the allocator's parameters (under its
    // own lock); both are valid parameters with valid values.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

/// Return the heap's free pages to the system (after a scene's
/// preparation has freed its buffers).
pub fn release_free_pages() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `malloc_trim` only releases free memory the allocator holds.
    unsafe {
        libc::malloc_trim(0);
    }
}

#[cfg(all(test, target_os = "linux", target_env = "gnu"))]
mod tests {
    use super::*;

    /// Page faults this thread has taken.
    fn faults() -> i64 {
        let mut usage = std::mem::MaybeUninit::<libc::rusage>::zeroed();
        // SAFETY: `getrusage` writes the structure it is given, which is
        // valid for writes and zero-initialised.
        let usage = unsafe {
            assert_eq!(libc::getrusage(libc::RUSAGE_THREAD, usage.as_mut_ptr()), 0);
            usage.assume_init()
        };
        usage.ru_minflt
    }

    #[test]
    fn a_freed_buffer_is_reused_without_page_faults() {
        reuse_freed_pages();
        // On a new thread, which glibc gives an allocator arena of its own
        // while there are fewer than eight per core.
        let refaults = std::thread::spawn(|| {
            const BYTES: usize = 16 << 20;
            let fill = || std::hint::black_box(vec![1u8; BYTES]);
            drop(fill());
            let before = faults();
            drop(fill());
            faults() - before
        })
        .join()
        .unwrap();
        // Fresh pages would fault 4,096 times; the reused ones not at all.
        assert!(refaults < 256, "{refaults} page faults to fill a freed buffer's pages again");
        release_free_pages();
    }
}
