//! `sam2/modeling/sam2_utils.py` and the small layers every module shares: linear and
//! layer-norm layers applied to any leading shape, `LayerNorm2d`, `MLP`, the 1-D sine encoding of
//! object-pointer time offsets, the conditioning-frame selection, and scaled dot-product
//! attention.

pub use crate::cpu::Activation;
use crate::cpu::{flash_attention, fused_linear};
use candle_core::{DType, Module, Tensor};
use candle_nn::{Conv2d, VarBuilder};

/// `nn.Linear` applied over the last dimension of a tensor of any rank.
///
/// candle's own `Linear` broadcasts the weight over batch dimensions (a copy per batch for
/// rank > 2); flattening the leading dimensions into one matmul avoids that.
#[derive(Debug, Clone)]
pub struct Linear {
    /// `bias`, `[out]`.
    pub bias: Option<Tensor>,
    // The weight stored transposed, `[in, out]` contiguous: the matmul reads it in place
    // (the `[out, in]` layout of the checkpoint was repacked by gemm on every call).
    weight_t: Tensor,
}

impl Linear {
    /// Loads `weight` and `bias` under `vb`.
    pub fn new(in_dim: usize, out_dim: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let weight_t = vb.get((out_dim, in_dim), "weight")?.t()?.contiguous()?;
        Ok(Linear {
            bias: Some(vb.get(out_dim, "bias")?),
            weight_t,
        })
    }

    /// `weight`, `[out, in]` (a transposed view of what is stored).
    pub fn weight(&self) -> candle_core::Result<Tensor> {
        self.weight_t.t()
    }

    /// The stored transposed weight, `[in, out]` contiguous (what the CPU kernels read).
    pub fn weight_t(&self) -> &Tensor {
        &self.weight_t
    }

    /// Output channels.
    pub fn out_dim(&self) -> usize {
        self.weight_t.dim(1).unwrap_or(0)
    }
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.forward_nd(x, None)
    }
}

impl Linear {
    /// `act(self(x))` with the activation fused into the layer where it can be.
    pub fn forward_act(&self, x: &Tensor, act: Activation) -> candle_core::Result<Tensor> {
        self.forward_nd(x, Some(act))
    }

    // `[.., in]` -> `act([.., out])` through the 2-D form.
    fn forward_nd(&self, x: &Tensor, act: Option<Activation>) -> candle_core::Result<Tensor> {
        on_rows(x, self.out_dim(), |x2| self.forward_2d(x2, act))
    }

    // `[N, in]` -> `act([N, out])`: fused on the CPU (see `fused_linear`), else candle's ops.
    fn forward_2d(&self, x2: &Tensor, act: Option<Activation>) -> candle_core::Result<Tensor> {
        if let Some(b) = self.bias.as_ref() {
            if fused_linear::supported(x2, &self.weight_t, Some(b)) {
                return fused_linear::linear(x2, &self.weight_t, b, act);
            }
        }
        let mut y = x2.matmul(&self.weight_t)?;
        if let Some(b) = &self.bias {
            y = y.broadcast_add(b)?;
        }
        match act {
            Some(a) => a.apply(&y),
            None => Ok(y),
        }
    }
}

/// `nn.LayerNorm` over the last dimension.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    /// `weight`.
    pub weight: Tensor,
    /// `bias`.
    pub bias: Tensor,
    /// Epsilon.
    pub eps: f64,
}

impl LayerNorm {
    /// Loads `weight` and `bias` under `vb`.
    pub fn new(dim: usize, eps: f64, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(LayerNorm {
            weight: vb.get(dim, "weight")?,
            bias: vb.get(dim, "bias")?,
            eps,
        })
    }
}

impl Module for LayerNorm {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        crate::cpu::layer_norm(x, &self.weight, &self.bias, self.eps as f32)
    }
}

/// `LayerNorm2d`: layer norm over the channel dimension of a `[B, C, H, W]` tensor.
#[derive(Debug, Clone)]
pub struct LayerNorm2d {
    /// `weight`, `[C]`.
    pub weight: Tensor,
    /// `bias`, `[C]`.
    pub bias: Tensor,
    /// Epsilon.
    pub eps: f64,
}

impl LayerNorm2d {
    /// Loads `weight` and `bias` under `vb` (eps 1e-6 as in the reference).
    pub fn new(dim: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(LayerNorm2d {
            weight: vb.get(dim, "weight")?,
            bias: vb.get(dim, "bias")?,
            eps: 1e-6,
        })
    }
}

impl LayerNorm2d {
    /// The same normalisation of a channels-last `[B, H, W, C]` map (or `[N, C]` rows).
    pub fn forward_channels_last(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        crate::cpu::layer_norm(x, &self.weight, &self.bias, self.eps as f32)
    }
}

impl Module for LayerNorm2d {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        // Channels-last, the fused row kernel, back: two copies, but one pass for the
        // statistics instead of five broadcast passes over the whole map.
        let xl = crate::cpu::bchw_to_bhwc(x)?;
        crate::cpu::bhwc_to_bchw(&self.forward_channels_last(&xl)?)
    }
}

/// `sam2_utils.MLP`: `num_layers` linear layers, activation between them.
#[derive(Debug, Clone)]
pub struct Mlp {
    /// `layers.{i}`.
    pub layers: Vec<Linear>,
    /// Sigmoid on the output.
    pub sigmoid_output: bool,
    /// Activation between layers.
    pub act: Activation,
}

impl Mlp {
    /// Loads `layers.{i}` under `vb`.
    pub fn new(
        input_dim: usize,
        hidden_dim: usize,
        output_dim: usize,
        num_layers: usize,
        act: Activation,
        sigmoid_output: bool,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let mut layers = Vec::with_capacity(num_layers);
        for i in 0..num_layers {
            let n = if i == 0 { input_dim } else { hidden_dim };
            let k = if i + 1 == num_layers {
                output_dim
            } else {
                hidden_dim
            };
            layers.push(Linear::new(n, k, vb.pp(format!("layers.{i}")))?);
        }
        Ok(Mlp {
            layers,
            sigmoid_output,
            act,
        })
    }
}

/// `second(act(first(x)))` on `[.., in]` tensors: both linears in one pass over row blocks
/// (`fused_linear::mlp`) where the CPU kernels run, layer by layer elsewhere.
pub(crate) fn two_layers(
    x: &Tensor,
    first: &Linear,
    act: Activation,
    second: &Linear,
) -> candle_core::Result<Tensor> {
    on_rows(x, second.out_dim(), |x2| {
        match (&first.bias, &second.bias) {
            (Some(b1), Some(b2))
                if fused_linear::supported(x2, &first.weight_t, Some(b1))
                    && fused_linear::supported(x2, &second.weight_t, Some(b2)) =>
            {
                fused_linear::mlp(x2, (&first.weight_t, b1), act, (&second.weight_t, b2))
            }
            _ => second.forward_2d(&first.forward_2d(x2, Some(act))?, None),
        }
    })
}

// `f` on `x` `[.., in]` flattened to `[N, in]` rows, its `[N, out_dim]` result reshaped back
// to `[.., out_dim]`.
fn on_rows(
    x: &Tensor,
    out_dim: usize,
    f: impl FnOnce(&Tensor) -> candle_core::Result<Tensor>,
) -> candle_core::Result<Tensor> {
    let mut dims = x.dims().to_vec();
    let Some(last) = dims.last_mut() else {
        candle_core::bail!("linear input has no last dimension");
    };
    let in_dim = std::mem::replace(last, out_dim);
    let n: usize = dims[..dims.len() - 1].iter().product();
    f(&x.contiguous()?.reshape((n, in_dim))?)?.reshape(dims)
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut x = x.clone();
        let n = self.layers.len();
        if let [first, second] = &self.layers[..] {
            x = two_layers(&x, first, self.act, second)?;
        } else {
            for (i, l) in self.layers.iter().enumerate() {
                x = if i + 1 < n {
                    l.forward_act(&x, self.act)?
                } else {
                    l.forward(&x)?
                };
            }
        }
        if self.sigmoid_output {
            x = candle_nn::ops::sigmoid(&x)?;
        }
        Ok(x)
    }
}

/// `get_1d_sine_pe(pos_inds, dim, temperature=10000)`: `[N] -> [N, dim]`, values computed in
/// f32 in the reference's order.
pub(crate) fn get_1d_sine_pe(pos: &[f32], dim: usize, temperature: f32) -> Vec<f32> {
    let pe_dim = dim / 2;
    let dim_t: Vec<f32> = (0..pe_dim)
        .map(|i| temperature.powf(2.0 * ((i / 2) as f32) / pe_dim as f32))
        .collect();
    let mut out = Vec::with_capacity(pos.len() * dim);
    for &p in pos {
        for &d in &dim_t {
            out.push((p / d).sin());
        }
        for &d in &dim_t {
            out.push((p / d).cos());
        }
    }
    out
}

/// `select_closest_cond_frames`: up to `max_cond_frame_num` conditioning frames temporally
/// closest to `frame_idx` (-1 = all). Returns (selected, unselected) frame indices; `selected`
/// is in the reference's dict order (closest before, closest after, then by distance).
pub(crate) fn select_closest_cond_frames(
    frame_idx: usize,
    cond_frames: &[usize],
    max_cond_frame_num: i64,
) -> (Vec<usize>, Vec<usize>) {
    if max_cond_frame_num == -1 || cond_frames.len() as i64 <= max_cond_frame_num {
        return (cond_frames.to_vec(), Vec::new());
    }
    let mut selected = Vec::new();
    if let Some(&b) = cond_frames.iter().filter(|&&t| t < frame_idx).max() {
        selected.push(b);
    }
    if let Some(&a) = cond_frames.iter().filter(|&&t| t >= frame_idx).min() {
        selected.push(a);
    }
    let num_remain = (max_cond_frame_num as usize).saturating_sub(selected.len());
    let mut rest: Vec<usize> = cond_frames
        .iter()
        .copied()
        .filter(|t| !selected.contains(t))
        .collect();
    // Python's sorted() is stable: ties keep dict order.
    rest.sort_by_key(|&t| (t as i64 - frame_idx as i64).abs());
    selected.extend(rest.into_iter().take(num_remain));
    let unselected = cond_frames
        .iter()
        .copied()
        .filter(|t| !selected.contains(t))
        .collect();
    (selected, unselected)
}

// Above this many score elements per call, attention runs in query chunks: the full matrix of
// a global Hiera block or a memory cross-attention at 1024 px is hundreds of MB, and chunks
// that stay in cache are faster than one huge softmax.
const ATTN_CHUNK_ELEMS: usize = 1 << 22;

/// `F.scaled_dot_product_attention(q, k, v)` (no mask, no dropout, scale 1/sqrt(d)) on
/// `[B, H, N, d]` tensors.
pub(crate) fn sdpa(q: &Tensor, k: &Tensor, v: &Tensor) -> candle_core::Result<Tensor> {
    let (b, h, nq, d) = q.dims4()?;
    let nk = k.dim(2)?;
    let scale = 1.0 / (d as f64).sqrt();
    if flash_attention::supported(q) {
        return flash_attention::flash_attention(q, k, v, scale);
    }
    // A transposed view of contiguous keys, not a transposed copy: gemm packs the right-hand
    // side into its own blocks anyway, and the strided copy of a 28k-key bank cost ~10 % of
    // the attention (a no-op `contiguous` for memory attention, one copy for Hiera's views).
    let kt = k.contiguous()?.transpose(2, 3)?;
    let v = v.contiguous()?;
    let per_row = b * h * nk;
    let chunk = (ATTN_CHUNK_ELEMS / per_row.max(1)).max(1);
    if chunk >= nq {
        let s = q.contiguous()?.matmul(&kt)?;
        let p = candle_nn::ops::softmax_last_dim(&(s * scale)?)?;
        return p.matmul(&v);
    }
    let mut outs = Vec::with_capacity(nq.div_ceil(chunk));
    let mut start = 0;
    while start < nq {
        let n = chunk.min(nq - start);
        let qc = q.narrow(2, start, n)?.contiguous()?;
        let s = qc.matmul(&kt)?;
        let p = candle_nn::ops::softmax_last_dim(&(s * scale)?)?;
        outs.push(p.matmul(&v)?);
        start += n;
    }
    Tensor::cat(&outs, 2)
}

/// `conv.forward(x)`, with 1x1 stride-1 convs (FPN laterals, memory-encoder projections) run as
/// one matmul `W [Co, C] x X [C, HW]` per image: candle's CPU conv2d goes through an im2col
/// copy of the input first, which made the FPN neck ~110 ms of a 1024-px frame for ~5 GFLOP.
pub(crate) fn conv2d(conv: &Conv2d, x: &Tensor) -> candle_core::Result<Tensor> {
    let w = conv.weight();
    let (co, ci, kh, kw) = w.dims4()?;
    let cfg = conv.config();
    if (kh, kw) != (1, 1) || cfg.padding != 0 || cfg.stride != 1 || cfg.groups != 1 {
        return conv.forward(x);
    }
    let (b, c, h, wd) = x.dims4()?;
    if c != ci {
        candle_core::bail!("1x1 conv expects {ci} channels, got {c}");
    }
    if let Some(bias) = conv.bias() {
        if fused_linear::supported(x, w, Some(bias)) {
            return fused_linear::conv1x1(x, w, bias);
        }
    }
    let y = w
        .reshape((co, ci))?
        .broadcast_matmul(&x.contiguous()?.reshape((b, c, h * wd))?)?;
    let y = match conv.bias() {
        Some(bias) => y.broadcast_add(&bias.reshape((1, co, 1))?)?,
        None => y,
    };
    y.reshape((b, co, h, wd))
}

/// Rounds f32 values to bfloat16 and back (round to nearest even), as `tensor.to(torch.bfloat16)`
/// does when the predictor stores memory features.
pub(crate) fn round_to_bf16(x: &Tensor) -> candle_core::Result<Tensor> {
    x.to_dtype(DType::BF16)?.to_dtype(DType::F32)
}

/// Reads a scalar from a one-element tensor.
pub(crate) fn scalar(x: &Tensor) -> candle_core::Result<f32> {
    x.flatten_all()?
        .to_dtype(DType::F32)?
        .get(0)?
        .to_scalar::<f32>()
}

/// Index of the first maximum along the last dimension of a `[N]` tensor (torch.argmax picks
/// the first of equal maxima).
pub(crate) fn argmax_first(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::max_abs_diff;

    #[test]
    fn cond_frame_selection_matches_the_reference_rules() {
        // All kept under the limit.
        assert_eq!(
            select_closest_cond_frames(5, &[0, 3, 9], -1),
            (vec![0, 3, 9], vec![])
        );
        // Limit 2: closest before (3) and closest at/after (9).
        assert_eq!(
            select_closest_cond_frames(5, &[0, 3, 9], 2),
            (vec![3, 9], vec![0])
        );
        // Limit 3 with 4 frames: before, after, then by distance.
        assert_eq!(
            select_closest_cond_frames(10, &[0, 4, 8, 20], 3),
            (vec![8, 20, 4], vec![0])
        );
    }

    #[test]
    fn one_d_sine_pe_at_zero_is_zeros_then_ones() {
        let pe = get_1d_sine_pe(&[0.0, 1.0], 8, 10000.0);
        assert_eq!(&pe[..8], &[0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
        // pe_dim = 4, dim_t = [1, 1, 100, 100]: sin(1), sin(1), sin(0.01), sin(0.01).
        assert!((pe[8] - 1f32.sin()).abs() < 1e-7);
        assert!((pe[10] - 0.01f32.sin()).abs() < 1e-7);
        assert!((pe[12] - 1f32.cos()).abs() < 1e-7);
    }

    #[test]
    fn chunked_attention_equals_full_attention() {
        let dev = candle_core::Device::Cpu;
        let q = crate::test_util::randn(901, 0f32, 1.0, (1, 2, 300, 8), &dev).unwrap();
        let k = crate::test_util::randn(902, 0f32, 1.0, (1, 2, 50, 8), &dev).unwrap();
        let v = crate::test_util::randn(903, 0f32, 1.0, (1, 2, 50, 8), &dev).unwrap();
        let full = sdpa(&q, &k, &v).unwrap();
        // Reference by hand.
        let s = (q.matmul(&k.t().unwrap()).unwrap() / (8f64).sqrt()).unwrap();
        let p = candle_nn::ops::softmax_last_dim(&s).unwrap();
        let want = p.matmul(&v).unwrap();
        let diff = max_abs_diff(&full, &want).unwrap();
        assert!(diff < 1e-6, "{diff}");
    }

    #[test]
    fn bf16_rounding_is_round_to_nearest_even() {
        let dev = candle_core::Device::Cpu;
        // 1 + 2^-8 is halfway between two bf16 values (1 and 1 + 2^-7): ties go to even (1).
        let x = Tensor::new(&[1.0f32 + 1.0 / 256.0, 1.0 + 3.0 / 256.0], &dev).unwrap();
        let r = round_to_bf16(&x).unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(r, vec![1.0, 1.0 + 4.0 / 256.0]);
    }
}
