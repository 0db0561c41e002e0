//! Fused scaled-dot-product attention for the CPU, in the "flash attention" blocking: per block
//! of queries, the keys are visited in chunks with an online softmax (running row maximum and
//! sum, earlier partial sums rescaled when the maximum grows), so the `Nq x Nk` score matrix is
//! never written out.
//!
//! Why hand-written: candle has no fused CPU attention (candle-flash-attn is CUDA only), and the
//! unfused form `softmax(Q K^T) V` makes memory attention at 1024 px write, re-read and free a
//! 4096 x 28 736 score matrix (470 MB) per layer and frame; that traffic and its page faults, not
//! arithmetic, were half of its time. PyTorch's `scaled_dot_product_attention` on the CPU is the
//! same blocked algorithm. The tiles are multiplied by `gemm` (the crate candle's CPU matmuls
//! use), single-threaded per tile, with rayon over query blocks; only the softmax bookkeeping
//! between the two products is written here.
//!
//! Numerics: the same `exp` (Cephes) and the same cut of probabilities more than 69 below the
//! row maximum as [`crate::kernels::scaled_softmax_last_dim`] (see there for why: subnormals);
//! the normalisation by the row sum is applied once at the end instead of to every
//! probability, and sums are formed in another order, so results agree with the unfused form to
//! f32 rounding (a few ulp), not bit for bit.

use crate::kernels::{exp_f32, SOFTMAX_CUTOFF};
use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Tensor};
use rayon::prelude::*;

// Queries per task and keys per chunk: a 512 x 512 score tile (1 MB), a 512-key chunk of a
// 256-wide head (512 KB) and the accumulator stay in a core's L2 (2 MB on the machines here).
// gemm packs every key chunk again for each query block, so taller blocks pack less: 512 rows
// ran memory attention's shapes at 270-280 GFLOP/s on 2 cores against 233-250 with 128.
const BLOCK_Q: usize = 512;
const BLOCK_K: usize = 512;

struct Flash {
    scale: f32,
}

fn contiguous<'a>(
    storage: &'a CpuStorage,
    layout: &Layout,
    what: &str,
) -> candle_core::Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else {
        candle_core::bail!("flash attention expects f32 {what}");
    };
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("flash attention expects contiguous {what}"),
    }
}

// Per-thread scratch, reused across the tasks a thread runs.
struct Scratch {
    scores: Vec<f32>,
    acc: Vec<f32>,
    row_max: Vec<f32>,
    row_sum: Vec<f32>,
}

impl Scratch {
    fn new(dv: usize) -> Self {
        Scratch {
            scores: vec![0.0; BLOCK_Q * BLOCK_K],
            acc: vec![0.0; BLOCK_Q * dv],
            row_max: vec![0.0; BLOCK_Q],
            row_sum: vec![0.0; BLOCK_Q],
        }
    }
}

impl CustomOp3 for Flash {
    fn name(&self) -> &'static str {
        "sam2-flash-attention"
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
        let q = contiguous(s1, l1, "queries")?;
        let k = contiguous(s2, l2, "keys")?;
        let v = contiguous(s3, l3, "values")?;
        let (b, h, nq, d) = l1.shape().dims4()?;
        let (bk, hk, nk, dk) = l2.shape().dims4()?;
        let (bv, hv, nv, dv) = l3.shape().dims4()?;
        if (bk, hk, dk) != (b, h, d) || (bv, hv, nv) != (b, h, nk) || nk == 0 {
            candle_core::bail!(
                "flash attention shapes: q {:?}, k {:?}, v {:?}",
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        let mut out = vec![0f32; b * h * nq * dv];
        let mut tasks = Vec::new();
        for (bh, head_out) in out.chunks_mut((nq * dv).max(1)).enumerate() {
            for (blk, o) in head_out.chunks_mut(BLOCK_Q * dv).enumerate() {
                tasks.push((bh, blk * BLOCK_Q, o));
            }
        }
        let scale = self.scale;
        tasks.into_par_iter().for_each_init(
            || Scratch::new(dv),
            |scr, (bh, q0, o)| {
                let rows = o.len() / dv;
                let qb = &q[(bh * nq + q0) * d..(bh * nq + q0 + rows) * d];
                let kh = &k[bh * nk * d..(bh + 1) * nk * d];
                let vh = &v[bh * nk * dv..(bh + 1) * nk * dv];
                attend_block(qb, kh, vh, rows, d, dv, scale, scr, o);
            },
        );
        Ok((CpuStorage::F32(out), Shape::from((b, h, nq, dv))))
    }
}

// One block of `rows` queries against all keys; writes `rows x dv` outputs.
#[allow(clippy::too_many_arguments)]
fn attend_block(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    rows: usize,
    d: usize,
    dv: usize,
    scale: f32,
    scr: &mut Scratch,
    out: &mut [f32],
) {
    let nk = k.len() / d;
    let acc = &mut scr.acc[..rows * dv];
    acc.fill(0.0);
    let row_max = &mut scr.row_max[..rows];
    row_max.fill(f32::NEG_INFINITY);
    let row_sum = &mut scr.row_sum[..rows];
    row_sum.fill(0.0);
    let mut k0 = 0;
    while k0 < nk {
        let n = BLOCK_K.min(nk - k0);
        let s = &mut scr.scores[..rows * n];
        // SAFETY: every pointer/stride pair addresses a slice checked above: `q` is rows x d,
        // keys k0..k0+n of `k` (n x d, read as its transpose), `s` is rows x n; all row-major.
        unsafe {
            gemm::gemm(
                rows,
                n,
                d,
                s.as_mut_ptr(),
                1,
                n as isize,
                false,
                q.as_ptr(),
                1,
                d as isize,
                k[k0 * d..].as_ptr(),
                d as isize,
                1,
                0.0,
                scale,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
        softmax_update(&mut Tile {
            scores: s,
            n,
            row_max,
            row_sum,
            acc,
            dv,
        });
        // SAFETY: `s` is rows x n, values k0..k0+n of `v` are n x dv, `acc` is rows x dv.
        unsafe {
            gemm::gemm(
                rows,
                dv,
                n,
                acc.as_mut_ptr(),
                1,
                dv as isize,
                true,
                s.as_ptr(),
                1,
                n as isize,
                v[k0 * dv..].as_ptr(),
                1,
                dv as isize,
                1.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
        k0 += n;
    }
    for ((o, a), &l) in out
        .chunks_exact_mut(dv)
        .zip(acc.chunks_exact(dv))
        .zip(row_sum.iter())
    {
        let inv = 1.0 / l;
        for (o, &a) in o.iter_mut().zip(a) {
            *o = a * inv;
        }
    }
}

// One score tile (`rows x n`, already scaled) with the running state of its rows.
struct Tile<'a> {
    scores: &'a mut [f32],
    n: usize,
    row_max: &'a mut [f32],
    row_sum: &'a mut [f32],
    acc: &'a mut [f32],
    dv: usize,
}

// Online-softmax step on one tile: turns the scores into unnormalised probabilities against
// the updated row maxima, adds them to the row sums, and rescales the accumulated outputs of
// earlier chunks to the new maxima. Dispatched to an AVX-512 build of the same code where the
// CPU has it (the crate is compiled for baseline x86-64, whose SSE2 would run the `exp`
// polynomial at a quarter of the width).
fn softmax_update(t: &mut Tile) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("fma")
    {
        // SAFETY: the features were detected at run time.
        unsafe { softmax_update_avx512(t) };
        return;
    }
    softmax_update_generic(t);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
unsafe fn softmax_update_avx512(t: &mut Tile) {
    softmax_update_generic(t);
}

const LANES: usize = 16;

#[inline(always)]
fn softmax_update_generic(t: &mut Tile) {
    let (n, dv) = (t.n, t.dv);
    for (r, row) in t.scores.chunks_exact_mut(n).enumerate() {
        let old = t.row_max[r];
        let new = old.max(tile_max(row));
        // Rescale factor of what earlier chunks accumulated; 0 when it is below the cut (those
        // contributions are < 1e-30 of the new maximum's, see SOFTMAX_CUTOFF).
        let diff = old - new;
        let corr = if diff < SOFTMAX_CUTOFF {
            0.0
        } else {
            exp_f32(diff)
        };
        t.row_max[r] = new;
        let mut sums = [0f32; LANES];
        let split = n - n % LANES;
        for c in row[..split].chunks_exact_mut(LANES) {
            for (x, sum) in c.iter_mut().zip(sums.iter_mut()) {
                let e = *x - new;
                *x = if e < SOFTMAX_CUTOFF { 0.0 } else { exp_f32(e) };
                *sum += *x;
            }
        }
        let mut tail = 0f32;
        for x in row[split..].iter_mut() {
            let e = *x - new;
            *x = if e < SOFTMAX_CUTOFF { 0.0 } else { exp_f32(e) };
            tail += *x;
        }
        t.row_sum[r] = t.row_sum[r] * corr + sums.iter().sum::<f32>() + tail;
        if corr != 1.0 {
            for a in t.acc[r * dv..(r + 1) * dv].iter_mut() {
                let x = *a * corr;
                // Flush what the rescale pushes under the normal range (slow on x86, and below
                // 1e-38 of an output that is a weighted mean of the values).
                *a = if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x };
            }
        }
    }
}

#[inline(always)]
fn tile_max(row: &[f32]) -> f32 {
    let split = row.len() - row.len() % LANES;
    let mut m = [f32::NEG_INFINITY; LANES];
    for c in row[..split].chunks_exact(LANES) {
        for (x, m) in c.iter().zip(m.iter_mut()) {
            *m = if *x > *m { *x } else { *m };
        }
    }
    let mut best = m
        .iter()
        .fold(f32::NEG_INFINITY, |a, &b| if b > a { b } else { a });
    for &x in &row[split..] {
        best = if x > best { x } else { best };
    }
    best
}

/// `softmax(q k^T * scale) v` on contiguous-able `[B, H, N, d]` f32 CPU tensors (`v` may have
/// another last dimension than `q` and `k`). Returns `[B, H, Nq, dv]`.
pub fn flash_attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    scale: f64,
) -> candle_core::Result<Tensor> {
    q.contiguous()?.apply_op3_no_bwd(
        &k.contiguous()?,
        &v.contiguous()?,
        &Flash {
            scale: scale as f32,
        },
    )
}

/// Whether [`flash_attention`] can run on these tensors (CPU, f32).
pub fn supported(q: &Tensor) -> bool {
    q.device().is_cpu() && q.dtype() == candle_core::DType::F32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sam2_utils::max_abs_diff;
    use candle_core::Device;

    fn unfused(q: &Tensor, k: &Tensor, v: &Tensor, scale: f64) -> Tensor {
        let s = (q.matmul(&k.t().unwrap()).unwrap() * scale).unwrap();
        candle_nn::ops::softmax_last_dim(&s)
            .unwrap()
            .matmul(v)
            .unwrap()
    }

    #[test]
    fn equals_unfused_attention_across_block_edges() {
        let dev = Device::Cpu;
        // Query and key counts that are not multiples of the blocks, several chunks, a value
        // width unlike the key width, two batches of two heads.
        let q = Tensor::randn(0f32, 1.0, (2, 2, 300, 24), &dev).unwrap();
        let k = Tensor::randn(0f32, 1.0, (2, 2, 1100, 24), &dev).unwrap();
        let v = Tensor::randn(0f32, 1.0, (2, 2, 1100, 8), &dev).unwrap();
        let got = flash_attention(&q, &k, &v, 0.3).unwrap();
        assert_eq!(got.dims(), &[2, 2, 300, 8]);
        let d = max_abs_diff(&got, &unfused(&q, &k, &v, 0.3)).unwrap();
        assert!(d < 2e-6, "{d}");
    }

    #[test]
    fn a_maximum_found_in_a_late_chunk_rescales_the_earlier_ones() {
        let dev = Device::Cpu;
        // Keys grow along the bank so every later chunk raises the row maximum, by more than the
        // cut at the end: earlier chunks must fade out, not dominate.
        let nk = 2000;
        let kv: Vec<f32> = (0..nk).map(|i| i as f32 * 0.05).collect();
        let k = Tensor::from_vec(kv, (1, 1, nk, 1), &dev).unwrap();
        let q = Tensor::new(&[1f32, 0.2, -1.0], &dev)
            .unwrap()
            .reshape((1, 1, 3, 1))
            .unwrap();
        let v = Tensor::randn(0f32, 1.0, (1, 1, nk, 3), &dev).unwrap();
        let got = flash_attention(&q, &k, &v, 1.0).unwrap();
        let d = max_abs_diff(&got, &unfused(&q, &k, &v, 1.0)).unwrap();
        assert!(d < 1e-5, "{d}");
        assert!(got
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
            .iter()
            .all(|x| x.is_finite()));
    }

    #[test]
    fn mismatched_shapes_are_an_error() {
        let dev = Device::Cpu;
        let q = Tensor::zeros((1, 1, 4, 8), candle_core::DType::F32, &dev).unwrap();
        let k = Tensor::zeros((1, 1, 5, 8), candle_core::DType::F32, &dev).unwrap();
        let v = Tensor::zeros((1, 1, 6, 8), candle_core::DType::F32, &dev).unwrap();
        assert!(flash_attention(&q, &k, &v, 1.0).is_err());
    }
}
