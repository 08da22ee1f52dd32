//! The allocator the binaries use: mimalloc, told to keep the memory it frees.
//!
//! glibc's malloc returns every block above its mmap threshold (at most 32 MiB) to the system, and the
//! network's activations and im2col buffers are that large, so each training step paid page faults and
//! TLB shootdowns for memory it had just freed. mimalloc keeps freed blocks for reuse, but by default it
//! still hands them back 10 ms after they are freed (its purge delay), slower than a training step
//! frees and re-allocates the same buffers: each step faulted the pages back in and the kernel zeroed
//! them (a fifth of a `cfra bench` profile; 60,000 page faults, 1,300 without purging). With
//! [`keep_freed_memory`] the process keeps its high-water mark instead.
//!
//! The binary and the examples also take their memory in 4 KiB pages ([`small_pages`]). With the
//! kernel's transparent huge pages on (`always`, the default of many distributions), the first touch of
//! each 2 MiB of fresh memory faults in and zeroes a whole huge page, and on the virtual machines these
//! figures come from, that zeroing is at times very slow: `cfra eval --model` on cornell-80 spent 0.1
//! to 2.3 s of system time on its 120 to 135 huge-page faults (250 MiB), in runs a minute apart. In 4
//! KiB pages the same run takes 55,000 faults and 0.2 to 0.3 s, and the training step is no slower
//! (measured on 2 cores of an AMD EPYC, Zen 3, in a shared virtual machine). A long run keeps its high-water mark, so it pays the faults
//! once either way.
//!
//! A library cannot choose its users' allocator, or its process's pages, so the binary and the
//! examples declare `#[global_allocator] static A: mimalloc::MiMalloc = mimalloc::MiMalloc;` and call
//! both first thing, through `cfra::prepare_own_process`; the Python module (inside the user's
//! interpreter) calls only [`keep_freed_memory`].

/// `mi_option_purge_delay` in mimalloc's option enum (the same index in its v2 and v3 headers; the sys
/// crate names no constant for it).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Tells mimalloc never to return freed memory to the system (harmless when it is not the allocator).
pub fn keep_freed_memory() {
    // SAFETY: mi_option_set only stores an integer in mimalloc's option table.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}

/// Turns transparent huge pages off for this process (`prctl(PR_SET_THP_DISABLE)`; inherited by the
/// processes it starts). Does nothing where the kernel has no such call.
pub fn small_pages() {
    #[cfg(target_os = "linux")]
    // SAFETY: PR_SET_THP_DISABLE takes integer arguments only and changes no memory of ours; a failure
    // (a kernel older than 3.15) leaves the process as it was, which is harmless.
    unsafe {
        libc::prctl(libc::PR_SET_THP_DISABLE, 1, 0, 0, 0);
    }
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    #[test]
    fn small_pages_turns_transparent_huge_pages_off_for_the_process() {
        super::small_pages();
        // SAFETY: PR_GET_THP_DISABLE only reads the process's flag.
        let flag = unsafe { libc::prctl(libc::PR_GET_THP_DISABLE, 0, 0, 0, 0) };
        assert_eq!(flag, 1);
    }
}
