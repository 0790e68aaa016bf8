//! How the CPU's cores are shared. Inference runs its per-face stages chunk by chunk on
//! rayon's pool ([`crate::nn::model::FACE_CHUNK`]), its matrix products at that pool's
//! thread count ([`crate::nn::layers::MatMul`]), and the engine runs characters side by
//! side on its workers: an engine needs to set nothing. Training still goes through candle's
//! own matmul, which asks the OS for the number of physical cores before every product unless
//! `RAYON_NUM_THREADS` is set; the `trj` tool and the benches call [`prefer_rayon_threads`]
//! at the top of their `main` for that.

/// Makes candle leave the parallelism to rayon, unless the variables are already set:
///
/// - `CANDLE_NUM_THREADS=1`: candle's shared pool for element-wise operations takes one
///   operation at a time, so parallel face chunks or characters wait on each other's
///   operations (on 2 cores, a 4,800-face residual stage took 24 ms with it, 18 ms without);
/// - `RAYON_NUM_THREADS` = the available cores: without it candle asks the OS for the number
///   of physical cores (reading `/proc/cpuinfo`) before every matrix product (18 to 14 ms).
///
/// Matrix products still use every core, through rayon. Call it first thing in `main`,
/// before candle or any thread has started.
///
/// # Safety
///
/// It sets environment variables, which is only sound while no other thread reads or writes
/// the environment: true at the top of `main`.
pub unsafe fn prefer_rayon_threads() {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        // SAFETY: the caller guarantees no other thread touches the environment now.
        unsafe { std::env::set_var("CANDLE_NUM_THREADS", "1") };
    }
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        // SAFETY: as above.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", cores.to_string()) };
    }
}
