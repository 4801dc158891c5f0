//! CPU time of the calling thread, for benchmarks and per-step reports.
//!
//! Wall time on a loaded machine includes the time a thread waits for a core;
//! the thread's own CPU clock does not, so it is what the speed targets
//! ("per step ≤ 1 ms on one thread") are measured with. One place for the
//! `clock_gettime(CLOCK_THREAD_CPUTIME_ID)` call that the examples, the
//! benches and the CLI share.

/// Seconds of CPU time used by the calling thread so far, or `None` where the
/// platform has no per-thread CPU clock (non-unix).
pub fn thread_cpu_seconds() -> Option<f64> {
    #[cfg(unix)]
    {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; the call only writes it.
        let ok = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) } == 0;
        ok.then_some(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9)
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// Thread CPU seconds where available, otherwise wall seconds since the first
/// call — a clock for differences (`t1 - t0`) that always ticks.
pub fn thread_time_seconds() -> f64 {
    thread_cpu_seconds().unwrap_or_else(|| {
        use std::sync::OnceLock;
        static START: OnceLock<std::time::Instant> = OnceLock::new();
        START
            .get_or_init(std::time::Instant::now)
            .elapsed()
            .as_secs_f64()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thread_time_advances_with_work_and_never_goes_back() {
        let t0 = thread_time_seconds();
        // Busy work the optimiser cannot remove.
        let mut x = 0u64;
        for i in 0..5_000_000u64 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(i));
        }
        std::hint::black_box(x);
        let t1 = thread_time_seconds();
        assert!(t1.is_finite() && t0.is_finite());
        assert!(t1 > t0, "thread clock did not advance: {t0} -> {t1}");
    }

    #[cfg(unix)]
    #[test]
    fn unix_has_a_thread_clock() {
        assert!(thread_cpu_seconds().is_some());
    }
}
