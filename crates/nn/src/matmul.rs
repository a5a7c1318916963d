//! The one direct `gemm` call every hand-written kernel shares (the fused layers' forward and
//! backward, the LSTM layer, the single-window inference path): strided, optionally
//! accumulating, in f32 or f64.

/// Element types `mm` supports (those gemm has kernels for), with their unit.
pub(crate) trait Unit: Copy + 'static {
    const ONE: Self;
}

impl Unit for f32 {
    const ONE: f32 = 1.0;
}

impl Unit for f64 {
    const ONE: f64 = 1.0;
}

/// `out[m, n] (+)= a[m, k] @ b[k, n]` with row stride `out_rs` for `out` and explicit row/column
/// strides for `a` and `b`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn mm<T: Unit>(
    out: &mut [T],
    out_rs: usize,
    accumulate: bool,
    m: usize,
    n: usize,
    k: usize,
    a: &[T],
    a_rs: usize,
    a_cs: usize,
    b: &[T],
    b_rs: usize,
    b_cs: usize,
) {
    assert!(m == 0 || n == 0 || (m - 1) * out_rs + n <= out.len());
    assert!(m == 0 || k == 0 || (m - 1) * a_rs + (k - 1) * a_cs < a.len());
    assert!(k == 0 || n == 0 || (k - 1) * b_rs + (n - 1) * b_cs < b.len());
    // SAFETY: the asserts above keep every index gemm touches inside the three slices; `out`
    // does not alias `a` or `b` (distinct borrows).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            out.as_mut_ptr(),
            1,
            out_rs as isize,
            accumulate,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            T::ONE,
            T::ONE,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}
