//! Data parallelism: rayon natively and in the threaded wasm build (`threads`: a pool of Web
//! Workers), a plain loop in the plain wasm build. Callers write one body; results are identical
//! either way (each chunk is computed independently).

/// The number of threads the parallel calls below run on (1 in the plain wasm build).
pub fn threads() -> usize {
    #[cfg(any(not(target_arch = "wasm32"), feature = "threads"))]
    {
        rayon::current_num_threads()
    }
    #[cfg(all(target_arch = "wasm32", not(feature = "threads")))]
    {
        1
    }
}

/// Maps `0..n` to a vector, in parallel natively.
pub fn map_range<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync + Send) -> Vec<T> {
    #[cfg(not(target_arch = "wasm32"))]
    {
        use rayon::prelude::*;
        (0..n).into_par_iter().map(f).collect()
    }
    #[cfg(all(target_arch = "wasm32", feature = "threads"))]
    {
        use rayon::prelude::*;
        // Many pieces, each a call of its own on a worker (see `serial` on V8's tiers).
        (0..n).into_par_iter().with_max_len(CALL_CHUNK).map(f).collect()
    }
    #[cfg(all(target_arch = "wasm32", not(feature = "threads")))]
    {
        let mut out = Vec::with_capacity(n);
        for start in (0..n).step_by(CALL_CHUNK) {
            serial::map_chunk(start..(start + CALL_CHUNK).min(n), &f, &mut out);
        }
        out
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
    #[cfg(not(target_arch = "wasm32"))]
    {
        use rayon::prelude::*;
        a.par_chunks_mut(c).zip(b.par_chunks_mut(cb)).enumerate().for_each(|(k, (x, y))| f(k, x, y));
    }
    #[cfg(all(target_arch = "wasm32", feature = "threads"))]
    {
        use rayon::prelude::*;
        a.par_chunks_mut(c).zip(b.par_chunks_mut(cb)).enumerate().with_max_len(1).for_each(|(k, (x, y))| f(k, x, y));
    }
    #[cfg(all(target_arch = "wasm32", not(feature = "threads")))]
    {
        a.chunks_mut(c).zip(b.chunks_mut(cb)).enumerate().for_each(|(k, (x, y))| serial::call3(&f, k, x, y));
    }
}

/// Calls `f` on every item (each one a disjoint piece of work), in parallel natively.
pub fn for_each_item<T: Send>(items: Vec<T>, f: impl Fn(T) + Sync + Send) {
    #[cfg(not(target_arch = "wasm32"))]
    {
        use rayon::prelude::*;
        items.into_par_iter().for_each(f);
    }
    #[cfg(all(target_arch = "wasm32", feature = "threads"))]
    {
        use rayon::prelude::*;
        items.into_par_iter().with_max_len(1).for_each(f);
    }
    #[cfg(all(target_arch = "wasm32", not(feature = "threads")))]
    {
        items.into_iter().for_each(|item| serial::call1(&f, item));
    }
}

/// Items of [`map_range`] per call in the wasm builds (see `serial`).
#[cfg(target_arch = "wasm32")]
const CALL_CHUNK: usize = 2048;

/// The plain wasm build's loops, each chunk of work one call of a function of its own. V8 runs a
/// wasm function on its baseline compiler's code until the function has used up a budget, then
/// compiles it optimised in the background, and the optimised code serves the *next* call: a
/// call already running stays on the baseline code (there is no on-stack replacement). A pass
/// written as one loop in one call, as the graph build of a level is, ran unoptimised to its end
/// (Node, `--no-liftoff`: the three graphs in 1.7-2.0 s instead of 3.1 s). The functions below
/// keep the inliner from folding a chunk's body back into the loop; wasm-opt, which inlines a
/// function of one caller whatever its size, is told not to (scripts/build_wasm.sh,
/// `--no-inline`). In the threaded build rayon's pieces are those calls: each parallel call
/// above is cut into many pieces there (`with_max_len`), so that the first pieces to run are
/// not a level's whole pass.
#[cfg(all(target_arch = "wasm32", not(feature = "threads")))]
mod serial {
    #[inline(never)]
    pub fn map_chunk<T>(range: std::ops::Range<usize>, f: &impl Fn(usize) -> T, out: &mut Vec<T>) {
        out.extend(range.map(f));
    }

    #[inline(never)]
    pub fn call3<X, Y, Z>(f: &impl Fn(X, Y, Z), x: X, y: Y, z: Z) {
        f(x, y, z)
    }

    #[inline(never)]
    pub fn call1<X>(f: &impl Fn(X), x: X) {
        f(x)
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
