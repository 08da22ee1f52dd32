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
//! A library cannot choose its users' allocator, so the binary and the examples declare
//! `#[global_allocator] static A: mimalloc::MiMalloc = mimalloc::MiMalloc;` and call
//! [`keep_freed_memory`] first thing.

/// `mi_option_purge_delay` in mimalloc's option enum (the same index in its v2 and v3 headers; the sys
/// crate names no constant for it).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Tells mimalloc never to return freed memory to the system (harmless when it is not the allocator).
pub fn keep_freed_memory() {
    // SAFETY: mi_option_set only stores an integer in mimalloc's option table.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}
