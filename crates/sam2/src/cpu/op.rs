//! What every CPU kernel here shares: the custom-op plumbing (one [`F32Kernel`] trait in place
//! of a `cpu_fwd` per kernel that reads its inputs and checks their shapes), reading a tensor's
//! f32 values in place, and output buffers filled in parallel.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Shape, Tensor};
use rayon::prelude::*;

/// A CPU kernel on `N` contiguous f32 tensors. [`apply1`], [`apply2`] and [`apply3`] run it as
/// a candle custom op: they make the inputs contiguous, read their values in place, and turn
/// shapes that do not fit together into one error naming the op and every input's shape.
pub(crate) trait F32Kernel<const N: usize> {
    /// The op's name in candle (and in its errors).
    const NAME: &'static str;
    /// What each input is, for the shape error.
    const INPUTS: [&'static str; N];

    /// The output values and shape from the inputs' values and shapes, or `None` when the
    /// shapes do not fit together (a rank error included).
    fn forward(&self, x: [&[f32]; N], shapes: [&Shape; N]) -> Option<(Vec<f32>, Shape)>;

    /// Settings to report beside the shapes when they do not fit (heads, pooling, ...).
    fn settings(&self) -> String {
        String::new()
    }
}

// Adapts an `F32Kernel` to candle's custom-op traits.
struct Op<'a, K>(&'a K);

fn run<K: F32Kernel<N>, const N: usize>(
    kernel: &K,
    inputs: [(&CpuStorage, &Layout); N],
) -> candle_core::Result<(CpuStorage, Shape)> {
    let mut x: [&[f32]; N] = [&[]; N];
    for (x, (s, l)) in x.iter_mut().zip(inputs) {
        *x = contiguous_f32(s, l)?;
    }
    let shapes = inputs.map(|(_, l)| l.shape());
    match kernel.forward(x, shapes) {
        Some((out, shape)) => Ok((CpuStorage::F32(out), shape)),
        None => {
            let listed: Vec<String> = K::INPUTS
                .iter()
                .zip(shapes)
                .map(|(what, s)| format!("{what} {s:?}"))
                .collect();
            candle_core::bail!(
                "{}: shapes do not fit: {}{}",
                K::NAME,
                listed.join(", "),
                kernel.settings()
            )
        }
    }
}

impl<K: F32Kernel<1>> CustomOp1 for Op<'_, K> {
    fn name(&self) -> &'static str {
        K::NAME
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        run(self.0, [(s, l)])
    }
}

impl<K: F32Kernel<2>> CustomOp2 for Op<'_, K> {
    fn name(&self) -> &'static str {
        K::NAME
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        run(self.0, [(s1, l1), (s2, l2)])
    }
}

impl<K: F32Kernel<3>> CustomOp3 for Op<'_, K> {
    fn name(&self) -> &'static str {
        K::NAME
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        run(self.0, [(s1, l1), (s2, l2), (s3, l3)])
    }
}

/// `kernel` on `x` (CPU, f32; made contiguous first).
pub(crate) fn apply1<K: F32Kernel<1>>(x: &Tensor, kernel: &K) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op1_no_bwd(&Op(kernel))
}

/// `kernel` on `a`, `b` (CPU, f32; made contiguous first).
pub(crate) fn apply2<K: F32Kernel<2>>(
    a: &Tensor,
    b: &Tensor,
    kernel: &K,
) -> candle_core::Result<Tensor> {
    a.contiguous()?
        .apply_op2_no_bwd(&b.contiguous()?, &Op(kernel))
}

/// `kernel` on `a`, `b`, `c` (CPU, f32; made contiguous first).
pub(crate) fn apply3<K: F32Kernel<3>>(
    a: &Tensor,
    b: &Tensor,
    c: &Tensor,
    kernel: &K,
) -> candle_core::Result<Tensor> {
    a.contiguous()?
        .apply_op3_no_bwd(&b.contiguous()?, &c.contiguous()?, &Op(kernel))
}

/// Whether the kernels here run on `t` (a CPU f32 tensor); elsewhere candle's ops do.
pub(crate) fn cpu_f32(t: &Tensor) -> bool {
    t.device().is_cpu() && t.dtype() == candle_core::DType::F32
}

/// The f32 values of a contiguous CPU tensor, as a custom op receives it.
pub(crate) fn contiguous_f32<'a>(
    storage: &'a CpuStorage,
    layout: &Layout,
) -> candle_core::Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else {
        candle_core::bail!("kernel expects f32 data");
    };
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("kernel expects a contiguous tensor"),
    }
}

/// `f` over the f32 values of a CPU tensor (made contiguous first), read in place: outside a
/// custom op this saves the copy `to_vec1` makes.
pub(crate) fn with_cpu_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> candle_core::Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let candle_core::Storage::Cpu(cpu) = &*storage else {
        candle_core::bail!("kernel expects a CPU tensor");
    };
    Ok(f(contiguous_f32(cpu, layout)?))
}

/// Floats per parallel task of the element-wise kernels.
pub(crate) const CHUNK: usize = 1 << 14;

/// A zeroed `len`-float buffer, zeroed in parallel: `vec![0.0; len]` zeroes on the calling
/// thread while the pool waits, and the kernels' outputs are 10-100 MB at 1024 px.
pub(crate) fn zeros_par(len: usize) -> Vec<f32> {
    par_build(len, CHUNK, |_, _| {})
}

/// A `len`-float buffer whose chunks of `chunk` floats (the last may be shorter) are written
/// in parallel by `f(chunk_index, chunk)`, which must write every element of its chunk.
/// Each chunk is zeroed by its own task first, in cache just before `f` writes it.
pub(crate) fn par_build(
    len: usize,
    chunk: usize,
    f: impl Fn(usize, &mut [f32]) + Sync + Send,
) -> Vec<f32> {
    let mut out: Vec<f32> = Vec::with_capacity(len);
    out.spare_capacity_mut()[..len]
        .par_chunks_mut(chunk.max(1))
        .enumerate()
        .for_each(|(i, c)| {
            c.iter_mut().for_each(|v| {
                v.write(0.0);
            });
            // SAFETY: all of `c` was initialised just above.
            let c = unsafe { &mut *(c as *mut [std::mem::MaybeUninit<f32>] as *mut [f32]) };
            f(i, c);
        });
    // SAFETY: the chunks cover the first `len` elements and each was initialised.
    unsafe { out.set_len(len) };
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn par_build_writes_every_chunk_once() {
        let v = par_build(10_001, 100, |i, c| {
            for (j, x) in c.iter_mut().enumerate() {
                *x = (i * 100 + j) as f32;
            }
        });
        assert_eq!(v.len(), 10_001);
        assert!(v.iter().enumerate().all(|(i, &x)| x == i as f32));
        assert!(zeros_par(CHUNK * 3 + 1).iter().all(|&x| x == 0.0));
    }
}
