//! The policy's two ResNets, run side by side.
//!
//! The RGB and the mask ResNet18 share nothing until their features are concatenated, so a
//! training step runs their forward passes, and later their backward passes, at the same
//! time, each on its own half of the cores, instead of splitting every operation of one
//! network over all of them. At the laptop's sizes an operation is too small to keep two
//! threads busy (2 threads gave 1.4× one thread's training rate, not 2×); two networks on a
//! thread each are independent work. The arithmetic of each network is that of a sequential
//! run on its pool: the same seed gives the same weights, run after run.
//!
//! With one rayon thread (`RAYON_NUM_THREADS=1`, a one-core machine), or with
//! `PSI_SEQUENTIAL_BRANCHES` set (to compare), the branches run one after the other on the
//! calling thread, each operation on all threads.

use std::sync::OnceLock;

/// Two pools with half the global pool's threads each, or `None` with fewer than two.
fn pools() -> Option<&'static [rayon::ThreadPool; 2]> {
    static POOLS: OnceLock<Option<[rayon::ThreadPool; 2]>> = OnceLock::new();
    POOLS
        .get_or_init(|| {
            let n = rayon::current_num_threads();
            if n < 2 || std::env::var_os("PSI_SEQUENTIAL_BRANCHES").is_some() {
                return None;
            }
            let pool = |threads: usize, name: &'static str| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .thread_name(move |i| format!("psi-{name}-{i}"))
                    .build()
                    .ok()
            };
            Some([pool(n / 2, "rgb")?, pool(n - n / 2, "mask")?])
        })
        .as_ref()
}

/// Runs `a` and `b` at the same time, each on its own pool (see the module docs); a panic in
/// either is resumed on the caller.
pub fn join<A: Send, B: Send>(
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    let Some([pa, pb]) = pools() else {
        return (a(), b());
    };
    std::thread::scope(|s| {
        let ha = s.spawn(|| pa.install(a));
        let rb = pb.install(b);
        (
            ha.join().unwrap_or_else(|e| std::panic::resume_unwind(e)),
            rb,
        )
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn both_branches_run_and_return_in_order() {
        let (a, b) = super::join(|| (0..100u64).sum::<u64>(), || "mask".to_string());
        assert_eq!((a, b.as_str()), (4950, "mask"));
    }
}
