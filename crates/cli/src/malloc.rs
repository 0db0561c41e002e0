//! Process-wide allocator policy.
//!
//! The SAM2 backend allocates and frees tens of tensors of 4-30 MB per frame (candle gives every
//! op a fresh output). glibc serves such blocks with `mmap` and gives freed heap tops back with
//! `trim`, so each frame touched its working set anew: 6.7 million minor page faults and 12 s
//! of kernel time in an 8-frame 1024-px run (of 66 s user), which PyTorch avoids with its own
//! caching allocator. Serving blocks up to glibc's ceiling (32 MiB) from the heap and never
//! trimming keeps that memory mapped between frames: 0.55 million faults, 1.1 s kernel time,
//! ~12 % less CPU per frame, for ~100 MB more peak RSS (`gallop bench sam2`, measured on the
//! 2-core dev machine). The heap still does not grow with clip length: it is reused, frame
//! after frame, at the peak of one frame.
//!
//! Blocks above that ceiling (Hiera's first-stage qkv and MLP outputs are 75-150 MB at 1024 px)
//! were still mapped fresh for every frame; their page faults made the 151 MB qkv projection of
//! the second block take 98-259 ms instead of 41-50 ms (same build, `GLIBC_TUNABLES` with
//! `mmap_max=0`, instrumented timings). So `mmap` is not used at all: every block comes from
//! the heap and stays mapped for the next frame.

/// Applies the policy above; a no-op where the C library is not glibc.
pub fn keep_freed_memory_mapped() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only sets allocator parameters; it is called once, before any thread
    // starts. A rejected value leaves glibc's default, which is only slower.
    #[allow(unsafe_code)]
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        // Grow the heap in large steps: fewer, larger `brk` extensions.
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
}
