//! `sam2/modeling/sam/mask_decoder.py`: the mask decoder (two-way transformer over the image
//! embedding and prompt tokens, upscaling with the high-resolution features, hypernetwork
//! mask heads, IoU head, object-score head, multimask output and the stability fallback).

use super::transformer::TwoWayTransformer;
use crate::config::MaskDecoderExtraArgs;
use crate::cpu;
use crate::modeling::sam2_utils::{argmax_first, Activation, LayerNorm2d, Linear, Mlp};
use candle_core::{Module, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder};

/// `nn.ConvTranspose2d(cin, cout, kernel_size=2, stride=2)`, as one matmul: with kernel = stride
/// every output pixel comes from exactly one input pixel, so the transposed conv is a per-pixel
/// linear map to `cout * 4` values followed by a pixel shuffle (candle's generic transposed
/// convolution is a much slower direct loop on the CPU).
#[derive(Debug, Clone)]
pub struct ConvTranspose2x2 {
    /// `weight`, `[cin, cout, 2, 2]`, kept as `[cin, cout * 4]`.
    pub weight: Tensor,
    /// `bias`, `[cout]`.
    pub bias: Tensor,
    /// Output channels.
    pub cout: usize,
}

impl ConvTranspose2x2 {
    /// Loads under `vb`.
    pub fn new(cin: usize, cout: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let w = vb.get((cin, cout, 2, 2), "weight")?;
        Ok(ConvTranspose2x2 {
            weight: w.reshape((cin, cout * 4))?,
            bias: vb.get(cout, "bias")?,
            cout,
        })
    }
}

impl Module for ConvTranspose2x2 {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (b, cin, h, w) = x.dims4()?;
        let c = self.cout;
        if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
            // The per-pixel products as rows, then the pixel shuffle and the bias in one
            // parallel pass (candle's permute + contiguous is a serial strided copy).
            let rows = cpu::bchw_to_bhwc(x)?.reshape((b * h * w, cin))?;
            let y = rows.matmul(&self.weight)?; // [b h w, c * 4]
            let bias = self.bias.to_vec1::<f32>()?;
            let (oh, ow) = (2 * h, 2 * w);
            // One output row (image, channel, oy) per task, reading the product in place.
            let out = cpu::with_cpu_f32(&y, |yv| {
                cpu::par_build(b * c * oh * ow, ow, |r, dst| {
                    let (bi, ch, oy) = (r / (c * oh), (r / oh) % c, r % oh);
                    let (iy, dy) = (oy / 2, oy % 2);
                    for (ox, o) in dst.iter_mut().enumerate() {
                        let (ix, dx) = (ox / 2, ox % 2);
                        let pix = (bi * h + iy) * w + ix;
                        *o = yv[pix * c * 4 + ch * 4 + dy * 2 + dx] + bias[ch];
                    }
                })
            })?;
            return Tensor::from_vec(out, (b, c, oh, ow), x.device());
        }
        let mut outs = Vec::with_capacity(b);
        for i in 0..b {
            let xi = x.get(i)?.reshape((cin, h * w))?.t()?;
            let y = xi.matmul(&self.weight)?; // [hw, c*4]
            let y = y
                .reshape((h, w, c, 2, 2))?
                .permute((2, 0, 3, 1, 4))?
                .contiguous()?
                .reshape((c, 2 * h, 2 * w))?;
            outs.push(y.broadcast_add(&self.bias.reshape((c, 1, 1))?)?);
        }
        Tensor::stack(&outs, 0)
    }
}

/// What [`MaskDecoder::predict_masks`] returns.
#[derive(Debug, Clone)]
pub struct DecoderRaw {
    /// All mask logits `[B, num_mask_tokens, 4h, 4w]` (token 0 = single mask).
    pub masks: Tensor,
    /// IoU predictions `[B, num_mask_tokens]`.
    pub iou_pred: Tensor,
    /// Mask tokens out `[B, num_mask_tokens, C]`.
    pub mask_tokens_out: Tensor,
    /// Object score logits `[B, 1]`.
    pub object_score_logits: Tensor,
    /// Final tokens of the transformer `[B, T, C]`.
    pub hs: Tensor,
    /// Final image tokens `[B, hw, C]`.
    pub src: Tensor,
    /// Upscaled embedding `[B, C/8, 4h, 4w]`.
    pub upscaled: Tensor,
    /// Each transformer layer's (queries, keys).
    pub layers: Vec<(Tensor, Tensor)>,
}

/// What [`MaskDecoder::forward`] returns.
#[derive(Debug, Clone)]
pub struct DecoderOut {
    /// Selected mask logits `[B, m, 4h, 4w]`.
    pub masks: Tensor,
    /// Their IoU predictions `[B, m]`.
    pub iou_pred: Tensor,
    /// SAM output tokens for the object pointer `[B, m', C]`.
    pub sam_tokens_out: Tensor,
    /// Object score logits `[B, 1]`.
    pub object_score_logits: Tensor,
    /// The raw outputs.
    pub raw: DecoderRaw,
}

/// `MaskDecoder`.
#[derive(Debug, Clone)]
pub struct MaskDecoder {
    /// Channels.
    pub transformer_dim: usize,
    /// `transformer`.
    pub transformer: TwoWayTransformer,
    /// `iou_token.weight`, `[1, C]`.
    pub iou_token: Tensor,
    /// `mask_tokens.weight`, `[num_mask_tokens, C]`.
    pub mask_tokens: Tensor,
    /// `obj_score_token.weight`, `[1, C]` (when predicting object scores).
    pub obj_score_token: Option<Tensor>,
    /// Number of mask tokens (multimask outputs + 1).
    pub num_mask_tokens: usize,
    /// `output_upscaling.0`.
    pub dc1: ConvTranspose2x2,
    /// `output_upscaling.1`.
    pub ln1: LayerNorm2d,
    /// `output_upscaling.3`.
    pub dc2: ConvTranspose2x2,
    /// `conv_s0`, `conv_s1` (high-resolution feature projections).
    pub conv_s: Option<(Conv2d, Conv2d)>,
    /// `output_hypernetworks_mlps`.
    pub output_hypernetworks_mlps: Vec<Mlp>,
    /// `iou_prediction_head`.
    pub iou_prediction_head: Mlp,
    /// `pred_obj_score_head` (an MLP, or a single linear layer as a 1-layer MLP).
    pub pred_obj_score_head: Option<Mlp>,
    /// Use the multimask tokens for the object pointer when multimask output is on.
    pub use_multimask_token_for_obj_ptr: bool,
    /// Stability fallback settings.
    pub extra: MaskDecoderExtraArgs,
}

fn conv1x1(cin: usize, cout: usize, vb: VarBuilder) -> candle_core::Result<Conv2d> {
    Ok(Conv2d::new(
        vb.get((cout, cin, 1, 1), "weight")?,
        Some(vb.get(cout, "bias")?),
        Conv2dConfig::default(),
    ))
}

impl MaskDecoder {
    /// Loads under `vb` (`sam_mask_decoder`) with SAM2Base's hyperparameters (3 multimask
    /// outputs, IoU head depth 3 / width 256, transformer depth 2, 8 heads, MLP 2048).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        transformer_dim: usize,
        use_high_res_features: bool,
        iou_prediction_use_sigmoid: bool,
        pred_obj_scores: bool,
        pred_obj_scores_mlp: bool,
        use_multimask_token_for_obj_ptr: bool,
        extra: MaskDecoderExtraArgs,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let d = transformer_dim;
        let num_mask_tokens = 4;
        let transformer = TwoWayTransformer::new(2, d, 8, 2048, vb.pp("transformer"))?;
        let relu = Activation::Relu;
        Ok(MaskDecoder {
            transformer_dim: d,
            transformer,
            iou_token: vb.get((1, d), "iou_token.weight")?,
            mask_tokens: vb.get((num_mask_tokens, d), "mask_tokens.weight")?,
            obj_score_token: if pred_obj_scores {
                Some(vb.get((1, d), "obj_score_token.weight")?)
            } else {
                None
            },
            num_mask_tokens,
            dc1: ConvTranspose2x2::new(d, d / 4, vb.pp("output_upscaling.0"))?,
            ln1: LayerNorm2d::new(d / 4, vb.pp("output_upscaling.1"))?,
            dc2: ConvTranspose2x2::new(d / 4, d / 8, vb.pp("output_upscaling.3"))?,
            conv_s: if use_high_res_features {
                Some((
                    conv1x1(d, d / 8, vb.pp("conv_s0"))?,
                    conv1x1(d, d / 4, vb.pp("conv_s1"))?,
                ))
            } else {
                None
            },
            output_hypernetworks_mlps: (0..num_mask_tokens)
                .map(|i| {
                    Mlp::new(
                        d,
                        d,
                        d / 8,
                        3,
                        relu,
                        false,
                        vb.pp(format!("output_hypernetworks_mlps.{i}")),
                    )
                })
                .collect::<candle_core::Result<Vec<_>>>()?,
            iou_prediction_head: Mlp::new(
                d,
                256,
                num_mask_tokens,
                3,
                relu,
                iou_prediction_use_sigmoid,
                vb.pp("iou_prediction_head"),
            )?,
            pred_obj_score_head: if !pred_obj_scores {
                None
            } else if pred_obj_scores_mlp {
                Some(Mlp::new(
                    d,
                    d,
                    1,
                    3,
                    relu,
                    false,
                    vb.pp("pred_obj_score_head"),
                )?)
            } else {
                let l = Linear::new(d, 1, vb.pp("pred_obj_score_head"))?;
                Some(Mlp {
                    layers: vec![l],
                    sigmoid_output: false,
                    act: relu,
                })
            },
            use_multimask_token_for_obj_ptr,
            extra,
        })
    }

    /// `predict_masks` (batch 1). `high_res_features` are the already projected
    /// (`conv_s0`, `conv_s1`) level-0 and level-1 maps.
    pub fn predict_masks(
        &self,
        image_embeddings: &Tensor,
        image_pe: &Tensor,
        sparse: &Tensor,
        dense: &Tensor,
        high_res_features: Option<(&Tensor, &Tensor)>,
    ) -> candle_core::Result<DecoderRaw> {
        let mut toks = Vec::with_capacity(3);
        let s = if let Some(o) = &self.obj_score_token {
            toks.push(o.clone());
            1
        } else {
            0
        };
        toks.push(self.iou_token.clone());
        toks.push(self.mask_tokens.clone());
        let output_tokens = Tensor::cat(&toks, 0)?.unsqueeze(0)?;
        let tokens = Tensor::cat(&[output_tokens, sparse.clone()], 1)?;
        let src = (image_embeddings + dense)?;
        let (b, c, h, w) = src.dims4()?;
        let (hs, src_out, layers) = self.transformer.forward(&src, image_pe, &tokens)?;
        let iou_token_out = hs.narrow(1, s, 1)?.squeeze(1)?;
        let mask_tokens_out = hs.narrow(1, s + 1, self.num_mask_tokens)?;
        let src_img = cpu::bhwc_to_bchw(&src_out.reshape((b, h, w, c))?)?;
        let g = Activation::Gelu;
        let upscaled = match high_res_features {
            None => {
                let x = g.apply(&self.ln1.forward(&self.dc1.forward(&src_img)?)?)?;
                g.apply(&self.dc2.forward(&x)?)?
            }
            Some((feat_s0, feat_s1)) => {
                let x = (self.dc1.forward(&src_img)? + feat_s1)?;
                let x = g.apply(&self.ln1.forward(&x)?)?;
                g.apply(&(self.dc2.forward(&x)? + feat_s0)?)?
            }
        };
        let hyper_in = self
            .output_hypernetworks_mlps
            .iter()
            .enumerate()
            .map(|(i, mlp)| mlp.forward(&mask_tokens_out.narrow(1, i, 1)?))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let hyper_in = Tensor::cat(&hyper_in, 1)?; // [B, 4, C/8]
        let (_, cu, hu, wu) = upscaled.dims4()?;
        let masks = hyper_in
            .matmul(&upscaled.reshape((b, cu, hu * wu))?)?
            .reshape((b, self.num_mask_tokens, hu, wu))?;
        let iou_pred = self.iou_prediction_head.forward(&iou_token_out)?;
        let object_score_logits = match &self.pred_obj_score_head {
            Some(head) => head.forward(&hs.narrow(1, 0, 1)?.squeeze(1)?)?,
            // Default 10: the object is assumed present (sigmoid(10) ~ 1).
            None => (Tensor::ones((b, 1), candle_core::DType::F32, hs.device())? * 10.0)?,
        };
        Ok(DecoderRaw {
            masks,
            iou_pred,
            mask_tokens_out,
            object_score_logits,
            hs,
            src: src_out,
            upscaled,
            layers,
        })
    }

    /// `forward(..., multimask_output, repeat_image=False, high_res_features)` (batch 1).
    pub fn forward(
        &self,
        image_embeddings: &Tensor,
        image_pe: &Tensor,
        sparse: &Tensor,
        dense: &Tensor,
        multimask_output: bool,
        high_res_features: Option<(&Tensor, &Tensor)>,
    ) -> candle_core::Result<DecoderOut> {
        let raw =
            self.predict_masks(image_embeddings, image_pe, sparse, dense, high_res_features)?;
        let n = self.num_mask_tokens;
        let (masks, iou_pred) = if multimask_output {
            (
                raw.masks.narrow(1, 1, n - 1)?,
                raw.iou_pred.narrow(1, 1, n - 1)?,
            )
        } else if self.extra.dynamic_multimask_via_stability {
            self.dynamic_multimask_via_stability(&raw.masks, &raw.iou_pred)?
        } else {
            (raw.masks.narrow(1, 0, 1)?, raw.iou_pred.narrow(1, 0, 1)?)
        };
        let sam_tokens_out = if multimask_output && self.use_multimask_token_for_obj_ptr {
            raw.mask_tokens_out.narrow(1, 1, n - 1)?
        } else {
            raw.mask_tokens_out.narrow(1, 0, 1)?
        };
        Ok(DecoderOut {
            masks,
            iou_pred,
            sam_tokens_out,
            object_score_logits: raw.object_score_logits.clone(),
            raw,
        })
    }

    /// `_get_stability_scores` of one mask: |logits > delta| / |logits > -delta| (1 if empty).
    pub fn stability_score(&self, logits: &[f32]) -> f32 {
        let delta = self.extra.dynamic_multimask_stability_delta as f32;
        let area_i = logits.iter().filter(|&&v| v > delta).count() as f32;
        let area_u = logits.iter().filter(|&&v| v > -delta).count() as f32;
        if area_u > 0.0 {
            area_i / area_u
        } else {
            1.0
        }
    }

    /// `_dynamic_multimask_via_stability` (batch 1): the single mask if stable, else the
    /// multimask output with the highest predicted IoU.
    pub fn dynamic_multimask_via_stability(
        &self,
        all_masks: &Tensor,
        all_iou: &Tensor,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let n = self.num_mask_tokens;
        let ious = all_iou.flatten_all()?.to_vec1::<f32>()?;
        let best = 1 + argmax_first(&ious[1..n]);
        let single = all_masks.narrow(1, 0, 1)?;
        let v = single.flatten_all()?.to_vec1::<f32>()?;
        let stable =
            self.stability_score(&v) >= self.extra.dynamic_multimask_stability_thresh as f32;
        Ok(if stable {
            (single, all_iou.narrow(1, 0, 1)?)
        } else {
            (all_masks.narrow(1, best, 1)?, all_iou.narrow(1, best, 1)?)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::max_abs_diff;
    use candle_core::Device;

    #[test]
    fn conv_transpose_2x2_equals_candle_transposed_conv() {
        let dev = Device::Cpu;
        let (cin, cout) = (6, 5);
        let w = crate::test_util::randn(601, 0f32, 0.3, (cin, cout, 2, 2), &dev).unwrap();
        let b = crate::test_util::randn(602, 0f32, 0.3, cout, &dev).unwrap();
        let mut ts = std::collections::HashMap::new();
        ts.insert("weight".to_string(), w.clone());
        ts.insert("bias".to_string(), b.clone());
        let vb = VarBuilder::from_tensors(ts, candle_core::DType::F32, &dev);
        let ct = ConvTranspose2x2::new(cin, cout, vb).unwrap();
        let x = crate::test_util::randn(603, 0f32, 1.0, (2, cin, 3, 4), &dev).unwrap();
        let want = x
            .conv_transpose2d(&w, 0, 0, 2, 1)
            .unwrap()
            .broadcast_add(&b.reshape((1, cout, 1, 1)).unwrap())
            .unwrap();
        let got = ct.forward(&x).unwrap();
        assert_eq!(got.dims(), &[2, cout, 6, 8]);
        let d = max_abs_diff(&got, &want).unwrap();
        assert!(d < 1e-5, "{d}");
    }
}
