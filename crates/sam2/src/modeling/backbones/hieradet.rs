//! `sam2/modeling/backbones/hieradet.py`: the Hiera (HieraDet) trunk with query pooling at
//! stage transitions, windowed and global attention, and the windowed positional embedding
//! (a bicubic-resized background embedding plus a tiled per-window embedding, arXiv 2311.05613).

use super::utils::{window_partition, window_unpartition, PatchEmbed};
use crate::config::HieraConfig;
use crate::cpu::interpolate::{interpolate, Mode};
use crate::cpu::{self, flash_attention, fused_linear, max_pool_bhwc};
use crate::modeling::sam2_utils::{sdpa, Activation, LayerNorm, Linear, Mlp};
use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

/// `MultiScaleAttention`.
#[derive(Debug, Clone)]
pub struct MultiScaleAttention {
    /// Output channels.
    pub dim_out: usize,
    /// Heads.
    pub num_heads: usize,
    /// Query pooling stride (stage transitions).
    pub q_pool: Option<(usize, usize)>,
    /// `qkv`.
    pub qkv: Linear,
    /// `proj`.
    pub proj: Linear,
}

impl MultiScaleAttention {
    // `forward` on `[nW, ws, ws, dim]` windows: in one pass per group of windows
    // (`flash_attention::window_attention`) on CPU f32 tensors with square pooling that tiles
    // the window, layer by layer otherwise.
    fn forward_windows(&self, windows: &Tensor, ws: usize) -> candle_core::Result<Tensor> {
        let pool = match self.q_pool {
            None => Some(1),
            Some((sh, sw)) if sh == sw && sh > 0 && ws.is_multiple_of(sh) => Some(sh),
            Some(_) => None,
        };
        let cpu = |l: &Linear| fused_linear::supported(windows, l.weight_t(), l.bias.as_ref());
        match (pool, &self.qkv.bias, &self.proj.bias) {
            (Some(pool), Some(qkv_b), Some(proj_b)) if cpu(&self.qkv) && cpu(&self.proj) => {
                flash_attention::window_attention(
                    windows,
                    (self.qkv.weight_t(), qkv_b),
                    self.num_heads,
                    pool,
                    (self.proj.weight_t(), proj_b),
                )
            }
            _ => self.forward(windows),
        }
    }

    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (b, h, w, _) = x.dims4()?;
        let hd = self.dim_out / self.num_heads;
        // [B, HW, 3, heads, hd]
        let qkv_flat = self.qkv.forward(x)?;
        let qkv = qkv_flat.reshape((b, h * w, 3, self.num_heads, hd))?;
        let mut q = qkv.narrow(2, 0, 1)?.squeeze(2)?;
        let k = qkv.narrow(2, 1, 1)?.squeeze(2)?;
        let v = qkv.narrow(2, 2, 1)?.squeeze(2)?;
        let (mut h, mut w) = (h, w);
        if let Some(stride) = self.q_pool {
            // The queries as a strided [B, H, W, dim] view of the packed projection: the
            // pooling reads it in place.
            let q_map =
                qkv_flat
                    .reshape((b, h, w, 3 * self.dim_out))?
                    .narrow(3, 0, self.dim_out)?;
            let qp = max_pool_bhwc(&q_map, stride)?;
            (h, w) = (qp.dim(1)?, qp.dim(2)?);
            q = qp.reshape((b, h * w, self.num_heads, hd))?;
        }
        let o = sdpa(
            &q.transpose(1, 2)?,
            &k.transpose(1, 2)?,
            &v.transpose(1, 2)?,
        )?;
        let o = o.transpose(1, 2)?.reshape((b, h, w, self.dim_out))?;
        self.proj.forward(&o)
    }
}

/// `MultiScaleBlock`.
#[derive(Debug, Clone)]
pub struct MultiScaleBlock {
    /// Input channels.
    pub dim: usize,
    /// Output channels.
    pub dim_out: usize,
    /// `norm1`.
    pub norm1: LayerNorm,
    /// Window size (0 = global attention).
    pub window_size: usize,
    /// Query pooling stride.
    pub q_stride: Option<(usize, usize)>,
    /// `attn`.
    pub attn: MultiScaleAttention,
    /// `norm2`.
    pub norm2: LayerNorm,
    /// `mlp`.
    pub mlp: Mlp,
    /// `proj` (only when dim != dim_out).
    pub proj: Option<Linear>,
}

impl MultiScaleBlock {
    #[allow(clippy::too_many_arguments)]
    fn new(
        dim: usize,
        dim_out: usize,
        num_heads: usize,
        mlp_ratio: f64,
        q_stride: Option<(usize, usize)>,
        window_size: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let attn = MultiScaleAttention {
            dim_out,
            num_heads,
            q_pool: q_stride,
            qkv: Linear::new(dim, dim_out * 3, vb.pp("attn.qkv"))?,
            proj: Linear::new(dim_out, dim_out, vb.pp("attn.proj"))?,
        };
        let hidden = (dim_out as f64 * mlp_ratio) as usize;
        Ok(MultiScaleBlock {
            dim,
            dim_out,
            norm1: LayerNorm::new(dim, 1e-6, vb.pp("norm1"))?,
            window_size,
            q_stride,
            attn,
            norm2: LayerNorm::new(dim_out, 1e-6, vb.pp("norm2"))?,
            mlp: Mlp::new(
                dim_out,
                hidden,
                dim_out,
                2,
                Activation::Gelu,
                false,
                vb.pp("mlp"),
            )?,
            proj: if dim != dim_out {
                Some(Linear::new(dim, dim_out, vb.pp("proj"))?)
            } else {
                None
            },
        })
    }

    /// `[B, H, W, dim]` -> `[B, H', W', dim_out]`.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut shortcut = x.clone();
        let xn = self.norm1.forward(x)?;
        if let Some(proj) = &self.proj {
            shortcut = proj.forward(&xn)?;
            if let Some(s) = self.q_stride {
                shortcut = max_pool_bhwc(&shortcut, s)?;
            }
        }
        let mut window_size = self.window_size;
        let (mut h, mut w) = (xn.dim(1)?, xn.dim(2)?);
        let mut pad_hw = (h, w);
        let xa = if window_size > 0 {
            let (win, p) = window_partition(&xn, window_size)?;
            pad_hw = p;
            win
        } else {
            xn
        };
        let mut y = if window_size > 0 {
            self.attn.forward_windows(&xa, window_size)?
        } else {
            self.attn.forward(&xa)?
        };
        if let Some(s) = self.q_stride {
            window_size = self.window_size / s.0;
            (h, w) = (shortcut.dim(1)?, shortcut.dim(2)?);
            if window_size > 0 {
                let pad_h = (window_size - h % window_size) % window_size;
                let pad_w = (window_size - w % window_size) % window_size;
                pad_hw = (h + pad_h, w + pad_w);
            }
        }
        if self.window_size > 0 {
            y = window_unpartition(&y, window_size, pad_hw, (h, w))?;
        }
        let x = cpu::add(&shortcut, &y)?;
        let m = self.mlp.forward(&self.norm2.forward(&x)?)?;
        cpu::add(&x, &m)
    }
}

/// `Hiera`.
#[derive(Debug, Clone)]
pub struct Hiera {
    /// `patch_embed`.
    pub patch_embed: PatchEmbed,
    /// `pos_embed`, `[1, C, bh, bw]`.
    pub pos_embed: Tensor,
    /// `pos_embed_window`, `[1, C, ws0, ws0]`.
    pub pos_embed_window: Tensor,
    /// `blocks`.
    pub blocks: Vec<MultiScaleBlock>,
    /// Last block of each stage.
    pub stage_ends: Vec<usize>,
    /// The positional embedding for the model's input size, `[1, H, W, C]`, built once.
    pub cached_pos_embed: Option<((usize, usize), Tensor)>,
}

impl Hiera {
    /// Loads the trunk under `vb` (`image_encoder.trunk`) and precomputes the positional
    /// embedding for a `image_size` input.
    pub fn new(c: &HieraConfig, image_size: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let depth: usize = c.stages.iter().sum();
        let stage_ends: Vec<usize> = (1..=c.stages.len())
            .map(|i| c.stages[..i].iter().sum::<usize>() - 1)
            .collect();
        let q_pool_blocks: Vec<usize> = stage_ends[..stage_ends.len() - 1]
            .iter()
            .map(|x| x + 1)
            .take(c.q_pool)
            .collect();
        let patch_embed = PatchEmbed::new(3, c.embed_dim, vb.pp("patch_embed"))?;
        let (bh, bw) = c.window_pos_embed_bkg_spatial_size;
        let pos_embed = vb.get((1, c.embed_dim, bh, bw), "pos_embed")?;
        let ws0 = c.window_spec[0];
        let pos_embed_window = vb.get((1, c.embed_dim, ws0, ws0), "pos_embed_window")?;
        let mut embed_dim = c.embed_dim;
        let mut num_heads = c.num_heads;
        let mut cur_stage = 1;
        let mut blocks = Vec::with_capacity(depth);
        for i in 0..depth {
            let mut dim_out = embed_dim;
            // The window size lags by a block: the first block of a stage still uses the
            // previous stage's window (it pools its queries into the new one).
            let mut window_size = c.window_spec[cur_stage - 1];
            if c.global_att_blocks.contains(&i) {
                window_size = 0;
            }
            if i > 0 && stage_ends.contains(&(i - 1)) {
                dim_out = (embed_dim as f64 * c.dim_mul) as usize;
                num_heads = (num_heads as f64 * c.head_mul) as usize;
                cur_stage += 1;
            }
            let q_stride = q_pool_blocks.contains(&i).then_some(c.q_stride);
            blocks.push(MultiScaleBlock::new(
                embed_dim,
                dim_out,
                num_heads,
                4.0,
                q_stride,
                window_size,
                vb.pp(format!("blocks.{i}")),
            )?);
            embed_dim = dim_out;
        }
        let mut h = Hiera {
            patch_embed,
            pos_embed,
            pos_embed_window,
            blocks,
            stage_ends,
            cached_pos_embed: None,
        };
        let side = image_size / 4;
        let pe = h.pos_embed_for((side, side))?;
        h.cached_pos_embed = Some(((side, side), pe));
        Ok(h)
    }

    /// `_get_pos_embed(hw)`: bicubic-resized background plus the tiled window embedding,
    /// channels-last `[1, h, w, C]`.
    pub fn pos_embed_for(&self, (h, w): (usize, usize)) -> candle_core::Result<Tensor> {
        if let Some((hw, t)) = &self.cached_pos_embed {
            if *hw == (h, w) {
                return Ok(t.clone());
            }
        }
        let pe = interpolate(&self.pos_embed, (h, w), Mode::Bicubic)?;
        let (_, _, wh, ww) = self.pos_embed_window.dims4()?;
        if h % wh != 0 || w % ww != 0 {
            candle_core::bail!(
                "Hiera positional embedding: feature map {h}x{w} is not a multiple of the window embedding {wh}x{ww}"
            );
        }
        let tiled = self.pos_embed_window.repeat((1, 1, h / wh, w / ww))?;
        (pe + tiled)?.permute((0, 2, 3, 1))?.contiguous()
    }

    /// The patch embedding plus positional embedding (`[B, H/4, W/4, C]`).
    pub fn embed(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let x = self.patch_embed.forward(x)?;
        let pe = self.pos_embed_for((x.dim(1)?, x.dim(2)?))?;
        x.broadcast_add(&pe)
    }

    /// Features at the end of every stage, BCHW, highest resolution first.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Vec<Tensor>> {
        let mut x = self.embed(x)?;
        let mut outputs = Vec::with_capacity(self.stage_ends.len());
        for (i, blk) in self.blocks.iter().enumerate() {
            x = blk.forward(&x)?;
            if self.stage_ends.contains(&i) {
                outputs.push(cpu::bhwc_to_bchw(&x)?);
            }
        }
        Ok(outputs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::max_abs_diff;

    fn attention(
        dim: usize,
        dim_out: usize,
        heads: usize,
        q_pool: Option<(usize, usize)>,
    ) -> MultiScaleAttention {
        let dev = candle_core::Device::Cpu;
        let mut ts = std::collections::HashMap::new();
        let mut put = |name: &str, shape: (usize, usize)| {
            ts.insert(
                format!("{name}.weight"),
                crate::test_util::randn(401, 0f32, 0.2, shape, &dev).unwrap(),
            );
            ts.insert(
                format!("{name}.bias"),
                crate::test_util::randn(402, 0f32, 0.2, shape.0, &dev).unwrap(),
            );
        };
        put("qkv", (3 * dim_out, dim));
        put("proj", (dim_out, dim_out));
        let vb = VarBuilder::from_tensors(ts, candle_core::DType::F32, &dev);
        MultiScaleAttention {
            dim_out,
            num_heads: heads,
            q_pool,
            qkv: Linear::new(dim, 3 * dim_out, vb.pp("qkv")).unwrap(),
            proj: Linear::new(dim_out, dim_out, vb.pp("proj")).unwrap(),
        }
    }

    #[test]
    fn fused_window_attention_equals_the_layer_by_layer_form() {
        let dev = candle_core::Device::Cpu;
        // Window counts that split unevenly into groups; pooled (stage transition) and not;
        // one and several heads.
        for (nw, ws, dim, dim_out, heads, pool) in [
            (37, 8, 12, 12, 1, None),
            (29, 4, 12, 24, 2, Some((2, 2))),
            (6, 14, 16, 16, 4, None),
            (5, 14, 16, 32, 2, Some((2, 2))),
        ] {
            let a = attention(dim, dim_out, heads, pool);
            let x = crate::test_util::randn(403, 0f32, 1.0, (nw, ws, ws, dim), &dev).unwrap();
            let want = a.forward(&x).unwrap();
            let bias = |l: &Linear| l.bias.clone().unwrap();
            let got = flash_attention::window_attention(
                &x,
                (a.qkv.weight_t(), &bias(&a.qkv)),
                heads,
                pool.map_or(1, |p| p.0),
                (a.proj.weight_t(), &bias(&a.proj)),
            )
            .unwrap();
            assert_eq!(got.dims(), want.dims());
            let d = max_abs_diff(&got, &want).unwrap();
            assert!(
                d < 1e-5,
                "{nw} windows of {ws}, {heads} heads, pool {pool:?}: {d}"
            );
        }
        // A window the pooling does not tile is an error, not a wrong answer.
        let a = attention(8, 8, 1, None);
        let x = crate::test_util::randn(404, 0f32, 1.0, (2, 5, 5, 8), &dev).unwrap();
        let bias = |l: &Linear| l.bias.clone().unwrap();
        assert!(flash_attention::window_attention(
            &x,
            (a.qkv.weight_t(), &bias(&a.qkv)),
            1,
            2,
            (a.proj.weight_t(), &bias(&a.proj)),
        )
        .is_err());
    }
}
