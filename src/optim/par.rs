//! Data parallelism: rayon natively, a plain loop in wasm (no threads there). Callers write one
//! body; results are identical either way (each chunk is computed independently).

/// Calls `f(chunk_index, chunk)` for consecutive chunks of `chunk_len` elements.
pub fn for_each_chunk_mut<T: Send>(data: &mut [T], chunk_len: usize, f: impl Fn(usize, &mut [T]) + Sync + Send) {
    #[cfg(not(target_arch = "wasm32"))]
    {
        use rayon::prelude::*;
        data.par_chunks_mut(chunk_len.max(1)).enumerate().for_each(|(k, c)| f(k, c));
    }
    #[cfg(target_arch = "wasm32")]
    {
        data.chunks_mut(chunk_len.max(1)).enumerate().for_each(|(k, c)| f(k, c));
    }
}

/// Maps `0..n` to a vector, in parallel natively.
pub fn map_range<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync + Send) -> Vec<T> {
    #[cfg(not(target_arch = "wasm32"))]
    {
        use rayon::prelude::*;
        (0..n).into_par_iter().map(f).collect()
    }
    #[cfg(target_arch = "wasm32")]
    {
        (0..n).map(f).collect()
    }
}
