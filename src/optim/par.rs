//! Data parallelism: rayon natively and in the threaded wasm build (`threads`: a pool of Web
//! Workers), a plain loop in the plain wasm build. Callers write one body; results are identical
//! either way (each chunk is computed independently).

/// Maps `0..n` to a vector, in parallel natively.
pub fn map_range<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync + Send) -> Vec<T> {
    #[cfg(any(not(target_arch = "wasm32"), feature = "threads"))]
    {
        use rayon::prelude::*;
        (0..n).into_par_iter().map(f).collect()
    }
    #[cfg(all(target_arch = "wasm32", not(feature = "threads")))]
    {
        (0..n).map(f).collect()
    }
}

/// Calls `f(chunk_index, a_chunk, b_chunk)` over two slices cut into the same number of chunks:
/// `a` in chunks of `chunk_len`, `b` in chunks of `chunk_len * b_per_a` (b holds `b_per_a`
/// elements per element of a).
pub fn for_each_chunk_pair_mut<A: Send, B: Send>(
    a: &mut [A],
    b: &mut [B],
    chunk_len: usize,
    b_per_a: usize,
    f: impl Fn(usize, &mut [A], &mut [B]) + Sync + Send,
) {
    let c = chunk_len.max(1);
    let cb = c * b_per_a.max(1);
    #[cfg(any(not(target_arch = "wasm32"), feature = "threads"))]
    {
        use rayon::prelude::*;
        a.par_chunks_mut(c).zip(b.par_chunks_mut(cb)).enumerate().for_each(|(k, (x, y))| f(k, x, y));
    }
    #[cfg(all(target_arch = "wasm32", not(feature = "threads")))]
    {
        a.chunks_mut(c).zip(b.chunks_mut(cb)).enumerate().for_each(|(k, (x, y))| f(k, x, y));
    }
}

/// Calls `f` on every item (each one a disjoint piece of work), in parallel natively.
pub fn for_each_item<T: Send>(items: Vec<T>, f: impl Fn(T) + Sync + Send) {
    #[cfg(any(not(target_arch = "wasm32"), feature = "threads"))]
    {
        use rayon::prelude::*;
        items.into_par_iter().for_each(f);
    }
    #[cfg(all(target_arch = "wasm32", not(feature = "threads")))]
    {
        items.into_iter().for_each(f);
    }
}

/// Runs `f` on a thread of the pool (rayon's global pool natively and in the threaded wasm; the
/// calling thread in the plain wasm build), so that the parallel calls inside `f` start from a
/// worker. From a thread outside the pool each call is queued to the pool and its caller sent to
/// sleep until the call is done: two thread wake-ups per call, which on a small level cost
/// about as much as the work (the solver's coarsest level makes three calls per iteration).
pub fn on_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    #[cfg(any(not(target_arch = "wasm32"), feature = "threads"))]
    {
        rayon::scope(|_| f())
    }
    #[cfg(all(target_arch = "wasm32", not(feature = "threads")))]
    {
        f()
    }
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    #[test]
    fn on_pool_runs_on_a_worker_and_returns_the_value() {
        assert_eq!(rayon::current_thread_index(), None, "the test starts outside the pool");
        let (inside, value) = super::on_pool(|| (rayon::current_thread_index(), 41 + 1));
        assert!(inside.is_some(), "on_pool ran its closure outside rayon's pool");
        assert_eq!(value, 42);
        // Nested: already on a worker, it runs in place.
        let nested = super::on_pool(|| {
            let outer = rayon::current_thread_index();
            (outer, super::on_pool(rayon::current_thread_index))
        });
        assert_eq!(nested.0, nested.1);
    }
}
