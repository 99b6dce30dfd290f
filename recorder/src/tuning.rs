//! Process and thread settings for recording large messages on a busy
//! machine.
//!
//! A 720p ZED frame is 3.7 MB and arrives 60 times a second. The DDS stack
//! receives it on one thread per participant; when that thread waits for the
//! CPU longer than its socket buffer lasts (about 40 ms of such a stream),
//! the kernel drops datagrams and whole frames are lost. On a two-core
//! machine it shares the CPU with the session writer and, in the benchmark
//! and the demos, the simulator's renderer. Two settings help it
//! (`selfsense bench record` measures the result; BENCHMARKS.md,
//! "Recorder"):
//!
//! * [`keep_large_blocks_in_heap`]: glibc hands out blocks this large as
//!   fresh memory maps, so every frame the DDS stack assembles or
//!   serialises costs page faults and zeroing of 3.7 MB;
//! * [`lower_thread_priority`]: the simulator's renderer, which runs ahead
//!   of its clock, yields the CPU to the publishing and DDS threads. (The
//!   session writer keeps its priority: lowered, it fell behind its queue
//!   when reliable repair traffic kept the CPU busy.)

/// Nice levels the simulator's renderer gives up: a quarter of a default
/// thread's CPU share under contention, the whole CPU when nothing else
/// wants it.
pub const BACKGROUND_NICE: i32 = 5;

/// Blocks up to this size are served from the heap and reused (glibc's
/// ceiling for the setting).
const HEAP_BLOCK_LIMIT: i32 = 32 << 20;

/// Freed memory above this much is returned to the system.
const TRIM_THRESHOLD: i32 = 512 << 20;

/// Asks the C allocator to serve blocks of up to 32 MiB from its heap and
/// keep up to 512 MiB of freed memory for reuse, instead of mapping and
/// unmapping every large block (glibc on Linux; elsewhere nothing). Call it
/// once, first thing in `main`.
pub fn keep_large_blocks_in_heap() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    #[allow(
        unsafe_code,
        reason = "mallopt is glibc's documented way to tune its allocator"
    )]
    // SAFETY: mallopt takes two integers and only changes allocator
    // parameters; it is safe to call at any time.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, HEAP_BLOCK_LIMIT);
        libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD);
    }
}

/// Lowers the calling thread's CPU priority by `steps` nice levels (Linux,
/// where every thread has its own; elsewhere nothing). Any process may lower
/// its own priority; failure is not an error, the thread just keeps its
/// priority.
pub fn lower_thread_priority(steps: i32) {
    #[cfg(target_os = "linux")]
    {
        let me = rustix::thread::gettid();
        let lowered = rustix::process::getpriority_process(Some(me))
            .and_then(|now| rustix::process::setpriority_process(Some(me), (now + steps).min(19)));
        if let Err(e) = lowered {
            tracing::debug!("could not lower this thread's priority: {e}");
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = steps;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_os = "linux")]
    #[test]
    fn lowers_only_the_calling_threads_priority() {
        let me = || rustix::process::getpriority_process(Some(rustix::thread::gettid())).unwrap();
        let before = me();
        let inside = std::thread::spawn(move || {
            lower_thread_priority(3);
            me()
        })
        .join()
        .unwrap();
        assert_eq!(inside, (before + 3).min(19));
        assert_eq!(me(), before, "the spawning thread keeps its priority");
    }
}
