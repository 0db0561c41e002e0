//! The `gemm` products every fused kernel is built on: `out += x w` over row-major slices, with
//! the parallelism the caller asks for, and one linear layer on a block of rows.

/// `out += x w` for row-major `x` (n x k), `w` (k x m) and `out` (n x m), with gemm's
/// `parallelism` (`None` inside a task that is itself one of many in parallel). Panics if a
/// slice is shorter than its matrix (a bug in the caller, not bad input).
pub(crate) fn gemm_rows(
    out: &mut [f32],
    x: &[f32],
    w: &[f32],
    (n, k, m): (usize, usize, usize),
    parallelism: gemm::Parallelism,
) {
    assert!(
        out.len() >= n * m && x.len() >= n * k && w.len() >= k * m,
        "gemm_rows: slices of {}, {}, {} floats for {n} x {k} x {m}",
        out.len(),
        x.len(),
        w.len()
    );
    if n == 0 || k == 0 || m == 0 {
        return;
    }
    // SAFETY: checked above: x is n x k, w is k x m and out n x m, row-major, in bounds.
    unsafe {
        gemm::gemm(
            n,
            m,
            k,
            out.as_mut_ptr(),
            1,
            m as isize,
            true,
            x.as_ptr(),
            1,
            k as isize,
            w.as_ptr(),
            1,
            m as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// `out = b + x w` for `n` rows on this thread: the rows start as the bias `b` (m values) and
/// gemm adds `x w` (shapes as for [`gemm_rows`]): one linear layer inside a parallel task, into
/// a given output slice (a fresh buffer starts as `b.repeat(n)` instead, with no zeroing pass).
pub(crate) fn linear_block(
    out: &mut [f32],
    x: &[f32],
    w: &[f32],
    b: &[f32],
    (n, k, m): (usize, usize, usize),
) {
    for row in out.chunks_exact_mut(m.max(1)).take(n) {
        row.copy_from_slice(b);
    }
    gemm_rows(out, x, w, (n, k, m), gemm::Parallelism::None);
}
