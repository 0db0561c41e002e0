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
//! Numerics: `exp` is the Cephes polynomial of [`super::math`], and probabilities more than 69
//! below the row maximum are cut to 0 (see `SOFTMAX_CUTOFF` for why: subnormals);
//! the normalisation by the row sum is applied once at the end instead of to every
//! probability, and sums are formed in another order, so results agree with the unfused form to
//! f32 rounding (a few ulp), not bit for bit.

use super::gemm::{gemm_rows, linear_block};
use super::layout::max_pool_cell;
use super::math::exp_f32_with;
use super::op::{apply3, cpu_f32, par_build, zeros_par, F32Kernel};
use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Tensor};
use rayon::prelude::*;

// Queries per task and keys per chunk: a 512 x 512 score tile (1 MB), a 512-key chunk of a
// 256-wide head (512 KB) and the accumulator stay in a core's L2 (2 MB on the machines here).
// gemm packs every key chunk again for each query block, so taller blocks pack less: 512 rows
// ran memory attention's shapes at 270-280 GFLOP/s on 2 cores against 233-250 with 128.
const BLOCK_Q: usize = 512;
const BLOCK_K: usize = 512;

// Scores more than 69 below the row maximum (exp < 1e-30) give probability 0 instead of
// exp(d) / sum. Their true values are below 1e-30 (the sum is >= 1), so no probability and no
// output of `P x V` changes by a representable amount (f32 epsilon is 1.2e-7). Kept, they
// reach the subnormal range (< 1.2e-38) in exp, in the division and in the products of the
// following matmul, and on x86 every arithmetic operation with a subnormal operand or result
// takes a microcode assist (~100x slower). Peaked attention over a long memory bank (trained
// or perturbed weights, 28k keys at 1024 px) has millions of such scores per frame: they made
// a tracked frame cost 160-470 s of CPU instead of ~10, growing with every memory frame.
const SOFTMAX_CUTOFF: f32 = -69.0;

struct Flash {
    scale: f32,
}

// A `[B, H, N, D]` operand whose rows (the last dimension) are contiguous, in any other
// layout: the transposed views of a packed `qkv` projection are read in place, not copied.
struct Operand<'a> {
    data: &'a [f32],
    offset: usize,
    stride_b: usize,
    stride_h: usize,
    stride_n: usize,
    dims: (usize, usize, usize, usize),
}

impl<'a> Operand<'a> {
    fn new(storage: &'a CpuStorage, layout: &Layout, what: &str) -> candle_core::Result<Self> {
        let CpuStorage::F32(data) = storage else {
            candle_core::bail!("flash attention expects f32 {what}");
        };
        let dims = layout.shape().dims4()?;
        let st = layout.stride();
        if dims.3 > 1 && st[3] != 1 {
            candle_core::bail!("flash attention expects {what} with contiguous rows");
        }
        let op = Operand {
            data,
            offset: layout.start_offset(),
            stride_b: st[0],
            stride_h: st[1],
            stride_n: st[2],
            dims,
        };
        let (b, h, n, d) = dims;
        let last = op.offset
            + b.saturating_sub(1) * op.stride_b
            + h.saturating_sub(1) * op.stride_h
            + n.saturating_sub(1) * op.stride_n
            + d;
        if b * h * n * d > 0 && last > data.len() {
            candle_core::bail!("flash attention: {what} layout runs past its storage");
        }
        Ok(op)
    }

    // Rows `n0..n0 + rows` of head (b, h), from the first element of row n0 to the last of the
    // last row (rows `stride_n` apart).
    fn rows(&self, b: usize, h: usize, n0: usize, rows: usize) -> &'a [f32] {
        let start = self.offset + b * self.stride_b + h * self.stride_h + n0 * self.stride_n;
        &self.data[start..start + (rows - 1) * self.stride_n + self.dims.3]
    }
}

// The output buffer, written by the tasks at disjoint rows.
struct OutPtr(*mut f32);
// SAFETY: every task writes only the rows of its own (batch, head, query block).
unsafe impl Sync for OutPtr {}

impl OutPtr {
    fn at(&self, offset: usize) -> *mut f32 {
        self.0.wrapping_add(offset)
    }
}

// Per-thread scratch, reused across the tasks a thread runs.
struct Scratch {
    scores: Vec<f32>,
    acc: Vec<f32>,
    row_max: Vec<f32>,
    row_sum: Vec<f32>,
    out: Vec<f32>,
}

impl Scratch {
    // Sized to the call's blocks, not the largest ones: rayon runs the initialiser once per
    // split of the task list, and Hiera's windowed attention (64 x 64 per window) would
    // otherwise allocate and zero a 1 MB score tile each time.
    fn new(rows: usize, keys: usize, dv: usize) -> Self {
        Scratch {
            scores: vec![0.0; rows * keys],
            acc: vec![0.0; rows * dv],
            row_max: vec![0.0; rows],
            row_sum: vec![0.0; rows],
            out: vec![0.0; rows * dv],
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
        let q = Operand::new(s1, l1, "queries")?;
        let k = Operand::new(s2, l2, "keys")?;
        let v = Operand::new(s3, l3, "values")?;
        let (b, h, nq, d) = q.dims;
        let (bk, hk, nk, dk) = k.dims;
        let (bv, hv, nv, dv) = v.dims;
        if (bk, hk, dk) != (b, h, d) || (bv, hv, nv) != (b, h, nk) || nk == 0 || d == 0 || dv == 0 {
            candle_core::bail!(
                "flash attention shapes: q {:?}, k {:?}, v {:?}",
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        // Written as [B, Nq, H, dv] (returned as its [B, H, Nq, dv] transpose), the order in
        // which every caller recombines the heads, so that needs no copy either.
        let mut out = zeros_par(b * nq * h * dv);
        let out_ptr = OutPtr(out.as_mut_ptr());
        let tasks: Vec<(usize, usize, usize)> = (0..b)
            .flat_map(|bi| (0..h).map(move |hi| (bi, hi)))
            .flat_map(|(bi, hi)| (0..nq).step_by(BLOCK_Q).map(move |q0| (bi, hi, q0)))
            .collect();
        let scale = self.scale;
        tasks.into_par_iter().for_each_init(
            || Scratch::new(BLOCK_Q.min(nq), BLOCK_K.min(nk), dv),
            |scr, (bi, hi, q0)| {
                let rows = BLOCK_Q.min(nq - q0);
                let operands = Operands {
                    q: q.rows(bi, hi, q0, rows),
                    q_stride: q.stride_n,
                    k: k.rows(bi, hi, 0, nk),
                    k_stride: k.stride_n,
                    v: v.rows(bi, hi, 0, nk),
                    v_stride: v.stride_n,
                    nk,
                    d,
                    dv,
                };
                attend_block(&operands, rows, scale, scr);
                for (r, o) in scr.out[..rows * dv].chunks_exact(dv).enumerate() {
                    let at = ((bi * nq + q0 + r) * h + hi) * dv;
                    // SAFETY: `at..at + dv` is inside `out` (bi < b, q0 + r < nq, hi < h) and
                    // belongs to this task alone; `out` outlives the parallel loop.
                    unsafe { std::ptr::copy_nonoverlapping(o.as_ptr(), out_ptr.at(at), dv) };
                }
            },
        );
        Ok((CpuStorage::F32(out), Shape::from((b, nq, h, dv))))
    }
}

// One head's operands: rows `*_stride` apart.
struct Operands<'a> {
    q: &'a [f32],
    q_stride: usize,
    k: &'a [f32],
    k_stride: usize,
    v: &'a [f32],
    v_stride: usize,
    nk: usize,
    d: usize,
    dv: usize,
}

// One block of `rows` queries against all keys; writes `rows x dv` outputs to `scr.out`.
fn attend_block(o: &Operands, rows: usize, scale: f32, scr: &mut Scratch) {
    let (nk, d, dv) = (o.nk, o.d, o.dv);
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
        // SAFETY: `o.q` holds `rows` rows of d values `q_stride` apart, `o.k` holds nk rows of
        // d values `k_stride` apart (keys k0..k0+n read as the columns of K^T), and `s` is
        // rows x n row-major: every access is inside those slices.
        unsafe {
            gemm::gemm(
                rows,
                n,
                d,
                s.as_mut_ptr(),
                1,
                n as isize,
                false,
                o.q.as_ptr(),
                1,
                o.q_stride as isize,
                o.k[k0 * o.k_stride..].as_ptr(),
                o.k_stride as isize,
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
        // SAFETY: `s` is rows x n, values k0..k0+n of `o.v` are n rows of dv values
        // `v_stride` apart, `acc` is rows x dv.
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
                o.v[k0 * o.v_stride..].as_ptr(),
                1,
                o.v_stride as isize,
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
    for ((out, a), &l) in scr.out[..rows * dv]
        .chunks_exact_mut(dv)
        .zip(acc.chunks_exact(dv))
        .zip(row_sum.iter())
    {
        let inv = 1.0 / l;
        for (out, &a) in out.iter_mut().zip(a) {
            *out = a * inv;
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

avx512_dispatch! {
    // Online-softmax step on one tile: turns the scores into unnormalised probabilities against
    // the updated row maxima, adds them to the row sums, and rescales the accumulated outputs
    // of earlier chunks to the new maxima.
    fn softmax_update(t: &mut Tile) => softmax_update_generic
}

const LANES: usize = 16;

#[inline(always)]
fn softmax_update_generic<const FMA: bool>(t: &mut Tile) {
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
            exp_f32_with::<FMA>(diff)
        };
        t.row_max[r] = new;
        let mut sums = [0f32; LANES];
        let split = n - n % LANES;
        for c in row[..split].chunks_exact_mut(LANES) {
            for (x, sum) in c.iter_mut().zip(sums.iter_mut()) {
                let e = *x - new;
                *x = if e < SOFTMAX_CUTOFF {
                    0.0
                } else {
                    exp_f32_with::<FMA>(e)
                };
                *sum += *x;
            }
        }
        let mut tail = 0f32;
        for x in row[split..].iter_mut() {
            let e = *x - new;
            *x = if e < SOFTMAX_CUTOFF {
                0.0
            } else {
                exp_f32_with::<FMA>(e)
            };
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

/// `softmax(q k^T * scale) v` on `[B, H, N, d]` f32 CPU tensors (`v` may have another last
/// dimension than `q` and `k`; any layout whose rows are contiguous is read in place).
/// Returns `[B, H, Nq, dv]`, laid out as the transpose of a contiguous `[B, Nq, H, dv]`.
pub(crate) fn flash_attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    scale: f64,
) -> candle_core::Result<Tensor> {
    let rows_contiguous = |t: &Tensor| -> candle_core::Result<Tensor> {
        if t.dim(3)? <= 1 || t.stride()[3] == 1 {
            Ok(t.clone())
        } else {
            t.contiguous()
        }
    };
    rows_contiguous(q)?
        .apply_op3_no_bwd(
            &rows_contiguous(k)?,
            &rows_contiguous(v)?,
            &Flash {
                scale: scale as f32,
            },
        )?
        .transpose(1, 2)
}

/// Whether [`flash_attention`] can run on these tensors (CPU, f32).
pub(crate) fn supported(q: &Tensor) -> bool {
    cpu_f32(q)
}

// Rows of windows per task of `window_attention`: the group's qkv projection (512 x 3C)
// stays in the core's cache through the attention and the output projection.
const WINDOW_ROWS: usize = 512;

struct WindowAttention {
    qkv_b: Vec<f32>,
    proj_b: Vec<f32>,
    heads: usize,
    q_pool: usize,
}

impl F32Kernel<3> for WindowAttention {
    const NAME: &'static str = "sam2-window-attention";
    const INPUTS: [&'static str; 3] = ["windows", "qkv", "proj"];

    fn forward(
        &self,
        [x, qkv_t, proj_t]: [&[f32]; 3],
        [xs, qkv_s, proj_s]: [&Shape; 3],
    ) -> Option<(Vec<f32>, Shape)> {
        let (nw, ws, ws2, c) = xs.dims4().ok()?;
        let (c1, d3) = qkv_s.dims2().ok()?;
        let (d, d2) = proj_s.dims2().ok()?;
        let (heads, s) = (self.heads, self.q_pool);
        if ws != ws2
            || c1 != c
            || d3 != 3 * d
            || d2 != d
            || self.qkv_b.len() != d3
            || self.proj_b.len() != d
            || heads == 0
            || !d.is_multiple_of(heads)
            || s == 0
            || !ws.is_multiple_of(s)
        {
            return None;
        }
        let (t, wq) = (ws * ws, ws / s);
        let tq = wq * wq;
        let hd = d / heads;
        let scale = (1.0 / (hd as f64).sqrt()) as f32;
        // Windows per task: about WINDOW_ROWS rows, and at least four tasks per thread.
        let threads = rayon::current_num_threads().max(1);
        let group = (WINDOW_ROWS / t.max(1)).min(nw / (4 * threads)).max(1);
        let out = par_build(nw * tq * d, group * tq * d, |g, out| {
            let wins = out.len() / (tq * d).max(1);
            let x = &x[g * group * t * c..(g * group + wins) * t * c];
            // Bias rows (no zeroing pass first), then the product.
            let mut qkv = self.qkv_b.repeat(wins * t);
            gemm_rows(
                &mut qkv,
                x,
                qkv_t,
                (wins * t, c, d3),
                gemm::Parallelism::None,
            );
            // Query pooling as `max_pool_bhwc` does it, window by window.
            let pooled;
            let (q, q_stride) = if s > 1 {
                let mut p = vec![0f32; wins * tq * d];
                for (cell, dst) in p.chunks_exact_mut(d).enumerate() {
                    let (win, oy, ox) = (cell / tq, cell % tq / wq, cell % wq);
                    max_pool_cell(dst, (s, s), |sy, sx| {
                        let row = win * t + (oy * s + sy) * ws + ox * s + sx;
                        &qkv[row * d3..row * d3 + d]
                    });
                }
                pooled = p;
                (&pooled[..], d)
            } else {
                (&qkv[..], d3)
            };
            let mut attn = vec![0f32; wins * tq * d];
            let mut scr = Scratch::new(BLOCK_Q.min(tq), BLOCK_K.min(t), hd);
            for win in 0..wins {
                for h in 0..heads {
                    for q0 in (0..tq).step_by(BLOCK_Q) {
                        let rows = BLOCK_Q.min(tq - q0);
                        let kv = &qkv[win * t * d3..(win + 1) * t * d3];
                        let operands = Operands {
                            q: &q[(win * tq + q0) * q_stride + h * hd..],
                            q_stride,
                            k: &kv[d + h * hd..],
                            k_stride: d3,
                            v: &kv[2 * d + h * hd..],
                            v_stride: d3,
                            nk: t,
                            d: hd,
                            dv: hd,
                        };
                        attend_block(&operands, rows, scale, &mut scr);
                        for (r, o) in scr.out[..rows * hd].chunks_exact(hd).enumerate() {
                            let at = (win * tq + q0 + r) * d + h * hd;
                            attn[at..at + hd].copy_from_slice(o);
                        }
                    }
                }
            }
            linear_block(out, &attn, proj_t, &self.proj_b, (wins * tq, d, d));
        });
        Some((out, Shape::from((nw, wq, wq, d))))
    }

    fn settings(&self) -> String {
        format!("; {} heads, q pool {}", self.heads, self.q_pool)
    }
}

/// Hiera's windowed attention layer (`MultiScaleAttention` on window-partitioned input) in
/// one pass over groups of windows: `[nW, ws, ws, C]` windows, the `qkv` projection
/// (`qkv_t` `[C, 3D]`, transposed as the model's `sam2_utils::Linear` keeps it, and `qkv_b`), `heads`
/// heads, queries max-pooled `q_pool x q_pool` within each window, and the output projection
/// (`proj_t` `[D, D]`, `proj_b`). Returns `[nW, ws/q_pool, ws/q_pool, D]` (CPU, f32: see
/// [`supported`]).
///
/// Why fused: a task takes ~512 rows of windows through the qkv product, the pooling, the
/// per-window attention and the output projection on one thread, so the qkv rows (3 x the
/// layer's width) are used while in cache. Layer by layer, Hiera's first two stages wrote
/// and re-read 75-150 MB qkv tensors per block at 1024 px. The attention is the kernel of
/// [`flash_attention`]; the products are the same `gemm` sums per row.
pub(crate) fn window_attention(
    x: &Tensor,
    (qkv_t, qkv_b): (&Tensor, &Tensor),
    heads: usize,
    q_pool: usize,
    (proj_t, proj_b): (&Tensor, &Tensor),
) -> candle_core::Result<Tensor> {
    let kernel = WindowAttention {
        qkv_b: qkv_b.to_vec1()?,
        proj_b: proj_b.to_vec1()?,
        heads,
        q_pool,
    };
    apply3(x, qkv_t, proj_t, &kernel)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::max_abs_diff;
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
        let q = crate::test_util::randn(201, 0f32, 1.0, (2, 2, 300, 24), &dev).unwrap();
        let k = crate::test_util::randn(202, 0f32, 1.0, (2, 2, 1100, 24), &dev).unwrap();
        let v = crate::test_util::randn(203, 0f32, 1.0, (2, 2, 1100, 8), &dev).unwrap();
        let got = flash_attention(&q, &k, &v, 0.3).unwrap();
        assert_eq!(got.dims(), &[2, 2, 300, 8]);
        // Sums of 1100 terms formed in another order: a few 1e-6 on outputs of order 1 (2e-6
        // was exceeded by some unseeded draws); a block-edge bug would be off by far more.
        let d = max_abs_diff(&got, &unfused(&q, &k, &v, 0.3)).unwrap();
        assert!(d < 1e-5, "{d}");
        // The same operands as transposed views of [B, N, H, d] buffers (Hiera's packed qkv)
        // are read in place and give the same numbers.
        let view = |t: &Tensor| {
            t.transpose(1, 2)
                .unwrap()
                .contiguous()
                .unwrap()
                .transpose(1, 2)
        };
        let (qv, kv, vv) = (view(&q).unwrap(), view(&k).unwrap(), view(&v).unwrap());
        assert!(!qv.is_contiguous());
        let strided = flash_attention(&qv, &kv, &vv, 0.3).unwrap();
        assert_eq!(max_abs_diff(&strided, &got).unwrap(), 0.0);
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
        let v = crate::test_util::randn(204, 0f32, 1.0, (1, 1, nk, 3), &dev).unwrap();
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
    fn a_peaked_row_loses_nothing_to_the_subnormal_cut() {
        // Scores 0 .. -400 after scaling: exp underflows past the subnormal range. Those
        // probabilities are cut to 0 and the output still equals exact (f64) attention.
        let dev = Device::Cpu;
        let nk = 4000;
        let kv: Vec<f32> = (0..nk).map(|i| -0.1 * i as f32).collect();
        let vv: Vec<f32> = (0..nk).map(|i| (i * 37 % 11) as f32 - 5.0).collect();
        let k = Tensor::from_slice(&kv, (1, 1, nk, 1), &dev).unwrap();
        let v = Tensor::from_slice(&vv, (1, 1, nk, 1), &dev).unwrap();
        let q = Tensor::new(&[1f32], &dev)
            .unwrap()
            .reshape((1, 1, 1, 1))
            .unwrap();
        let got = flash_attention(&q, &k, &v, 1.0)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()[0] as f64;
        let w: Vec<f64> = kv.iter().map(|&s| (s as f64).exp()).collect();
        let want =
            w.iter().zip(&vv).map(|(w, &v)| w * v as f64).sum::<f64>() / w.iter().sum::<f64>();
        assert!(
            (got - want).abs() <= 1e-6 * want.abs().max(1.0),
            "{got} vs {want}"
        );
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
