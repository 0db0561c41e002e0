//! Helpers for the unit tests.

use candle_core::{DType, Device, Shape, Tensor};

/// Normal(`mean`, `std`) samples of `shape` from a fixed `seed` (splitmix64 and Box-Muller),
/// for unit tests that compare kernels on random data: candle's `randn` draws from an
/// unseeded generator, so a tolerance could pass on one run and fail on the next.
pub(crate) fn randn(
    seed: u64,
    mean: f32,
    std: f32,
    shape: impl Into<Shape>,
    dev: &Device,
) -> candle_core::Result<Tensor> {
    let shape = shape.into();
    let mut state = seed;
    let mut next = || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        // 53 random bits in (0, 1].
        (((z ^ (z >> 31)) >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    };
    let n = shape.elem_count();
    let mut v = Vec::with_capacity(n);
    while v.len() < n {
        let (u1, u2) = (next(), next());
        let r = (-2.0 * u1.ln()).sqrt();
        let a = 2.0 * std::f64::consts::PI * u2;
        v.push(mean + std * (r * a.cos()) as f32);
        v.push(mean + std * (r * a.sin()) as f32);
    }
    v.truncate(n);
    Tensor::from_vec(v, shape, dev)
}

/// Largest absolute difference between two tensors of the same element count (compared
/// flattened, in f32): the measure of the unit tests that compare a kernel with its tensor form.
pub(crate) fn max_abs_diff(a: &Tensor, b: &Tensor) -> candle_core::Result<f32> {
    let a = a.to_dtype(DType::F32)?.flatten_all()?;
    let b = b.to_dtype(DType::F32)?.flatten_all()?;
    (a - b)?.abs()?.max_all()?.to_scalar::<f32>()
}
