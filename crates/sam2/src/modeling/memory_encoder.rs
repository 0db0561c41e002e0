//! `sam2/modeling/memory_encoder.py`: the memory encoder (mask downsampler, pixel-feature
//! projection, CXBlock fuser, output projection, sine position encoding).

use crate::config::{CXBlockConfig, MaskDownSamplerConfig, MemoryEncoderConfig};
use crate::cpu::{self, fused_linear};
use crate::modeling::position_encoding::PositionEmbeddingSine;
use crate::modeling::sam2_utils::{conv2d, two_layers, Activation, LayerNorm2d, Linear};
use candle_core::{Device, Module, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder};

fn conv(
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    padding: usize,
    vb: VarBuilder,
) -> candle_core::Result<Conv2d> {
    Ok(Conv2d::new(
        vb.get((cout, cin, k, k), "weight")?,
        Some(vb.get(cout, "bias")?),
        Conv2dConfig {
            stride,
            padding,
            ..Default::default()
        },
    ))
}

/// `MaskDownSampler`: (conv, LayerNorm2d, GELU) x log_stride(total_stride), then a 1x1 conv.
#[derive(Debug, Clone)]
pub struct MaskDownSampler {
    /// `encoder.{3i}` convs and `encoder.{3i+1}` norms.
    pub layers: Vec<(Conv2d, LayerNorm2d)>,
    /// The final 1x1 conv `encoder.{3n}`.
    pub out: Conv2d,
    // Every conv's weight as `[C * k * k, Co]` (the out conv's last): on the CPU the layers
    // run channels-last as im2col rows times these, with the norms on rows and no transposes.
    weights_t: Vec<Tensor>,
    kernel_size: usize,
    stride: usize,
    padding: usize,
}

// `[Co, C, k, k]` -> `[C * k * k, Co]`.
fn conv_weight_t(conv: &Conv2d) -> candle_core::Result<Tensor> {
    let w = conv.weight();
    let co = w.dim(0)?;
    w.reshape((co, w.elem_count() / co.max(1)))?
        .t()?
        .contiguous()
}

impl MaskDownSampler {
    fn new(c: &MaskDownSamplerConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let num_layers = ((c.total_stride as f64).log2() / (c.stride as f64).log2()).floor() as u32;
        if c.stride.pow(num_layers) != c.total_stride {
            candle_core::bail!(
                "mask_downsampler: stride {} does not divide total_stride {} into whole layers",
                c.stride,
                c.total_stride
            );
        }
        let vb = vb.pp("encoder");
        let (mut cin, mut cout) = (1, 1);
        let mut layers = Vec::new();
        for i in 0..num_layers as usize {
            cout = cin * c.stride * c.stride;
            layers.push((
                conv(
                    cin,
                    cout,
                    c.kernel_size,
                    c.stride,
                    c.padding,
                    vb.pp(format!("{}", 3 * i)),
                )?,
                LayerNorm2d::new(cout, vb.pp(format!("{}", 3 * i + 1)))?,
            ));
            cin = cout;
        }
        let out = conv(
            cout,
            c.embed_dim,
            1,
            1,
            0,
            vb.pp(format!("{}", 3 * num_layers)),
        )?;
        let weights_t = layers
            .iter()
            .map(|(c, _)| c)
            .chain(std::iter::once(&out))
            .map(conv_weight_t)
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(MaskDownSampler {
            layers,
            out,
            weights_t,
            kernel_size: c.kernel_size,
            stride: c.stride,
            padding: c.padding,
        })
    }

    // The CPU form: channels-last from the first conv to the last (a 1-channel mask is the
    // same in both layouts), BCHW once at the end.
    fn forward_channels_last(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let mut x = x.reshape((b, h, w, c))?;
        for ((conv, norm), wt) in self.layers.iter().zip(&self.weights_t) {
            let bias = conv.bias().ok_or_else(|| {
                candle_core::Error::Msg("mask downsampler conv without bias".into())
            })?;
            let cols = cpu::im2col_channels_last(&x, self.kernel_size, self.stride, self.padding)?;
            let (_, oh, ow, kk) = cols.dims4()?;
            let y = fused_linear::linear(&cols.reshape((b * oh * ow, kk))?, wt, bias, None)?;
            let y = cpu::gelu(&norm.forward_channels_last(&y)?)?;
            x = y.reshape((b, oh, ow, wt.dim(1)?))?;
        }
        let out_t = self
            .weights_t
            .last()
            .ok_or_else(|| candle_core::Error::Msg("mask downsampler without out conv".into()))?;
        let bias = self.out.bias().ok_or_else(|| {
            candle_core::Error::Msg("mask downsampler out conv without bias".into())
        })?;
        let (_, h, w, c) = x.dims4()?;
        let y = fused_linear::linear(&x.reshape((b * h * w, c))?, out_t, bias, None)?;
        cpu::bhwc_to_bchw(&y.reshape((b, h, w, out_t.dim(1)?))?)
    }
}

impl Module for MaskDownSampler {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let cpu = x.device().is_cpu() && x.dtype() == candle_core::DType::F32;
        if cpu && self.out.weight().dim(2)? == 1 {
            return self.forward_channels_last(x);
        }
        let mut x = x.clone();
        for (c, n) in &self.layers {
            x = Activation::Gelu.apply(&n.forward(&c.forward(&x)?)?)?;
        }
        conv2d(&self.out, &x)
    }
}

/// Depthwise 2-D convolution (`groups = channels`) of a `[1, C, H, W]` map, stride 1.
///
/// candle runs a grouped conv as one conv per group (256 tiny convs here); a direct loop over
/// the channels is much faster on the CPU. Other devices use candle's grouped conv.
pub(crate) fn depthwise_conv2d(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    padding: usize,
) -> candle_core::Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    let k = weight.dim(2)?;
    if !matches!(x.device(), Device::Cpu) {
        let cfg = Conv2dConfig {
            padding,
            groups: c,
            ..Default::default()
        };
        return Conv2d::new(weight.clone(), Some(bias.clone()), cfg).forward(x);
    }
    let oh = h + 2 * padding + 1 - k;
    let ow = w + 2 * padding + 1 - k;
    let ws = weight.flatten_all()?.to_vec1::<f32>()?;
    let bs = bias.to_vec1::<f32>()?;
    // One (image, channel) plane per task; the input is read in place.
    let out = cpu::with_cpu_f32(x, |xs| {
        cpu::par_build(b * c * oh * ow, oh * ow, |plane, dst| {
            let ch = plane % c;
            let src = &xs[plane * h * w..(plane + 1) * h * w];
            let kw = &ws[ch * k * k..(ch + 1) * k * k];
            dst.iter_mut().for_each(|v| *v = bs[ch]);
            for ky in 0..k {
                for kx in 0..k {
                    let wv = kw[ky * k + kx];
                    for oy in 0..oh {
                        let iy = oy as isize + ky as isize - padding as isize;
                        if iy < 0 || iy >= h as isize {
                            continue;
                        }
                        let row = &src[iy as usize * w..(iy as usize + 1) * w];
                        let drow = &mut dst[oy * ow..(oy + 1) * ow];
                        // Output columns whose input column ox + kx - padding is inside.
                        let lo = padding.saturating_sub(kx);
                        let hi = (w + padding).saturating_sub(kx).min(ow);
                        for ox in lo..hi {
                            drow[ox] += wv * row[ox + kx - padding];
                        }
                    }
                }
            }
        })
    })?;
    Tensor::from_vec(out, (b, c, oh, ow), x.device())
}

/// `CXBlock` (ConvNeXt block): depthwise conv, LayerNorm2d, pointwise MLP with GELU, layer
/// scale, residual.
#[derive(Debug, Clone)]
pub struct CXBlock {
    /// `dwconv.weight`, `[C, 1 or C, k, k]`.
    pub dwconv_weight: Tensor,
    /// `dwconv.bias`.
    pub dwconv_bias: Tensor,
    /// Whether the conv is depthwise.
    pub use_dwconv: bool,
    /// Padding of the conv.
    pub padding: usize,
    /// `norm`.
    pub norm: LayerNorm2d,
    /// `pwconv1`.
    pub pwconv1: Linear,
    /// `pwconv2`.
    pub pwconv2: Linear,
    /// `gamma` (layer scale), absent when `layer_scale_init_value <= 0`.
    pub gamma: Option<Tensor>,
}

impl CXBlock {
    fn new(c: &CXBlockConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let cin = if c.use_dwconv { 1 } else { c.dim };
        Ok(CXBlock {
            dwconv_weight: vb.get((c.dim, cin, c.kernel_size, c.kernel_size), "dwconv.weight")?,
            dwconv_bias: vb.get(c.dim, "dwconv.bias")?,
            use_dwconv: c.use_dwconv,
            padding: c.padding,
            norm: LayerNorm2d::new(c.dim, vb.pp("norm"))?,
            pwconv1: Linear::new(c.dim, 4 * c.dim, vb.pp("pwconv1"))?,
            pwconv2: Linear::new(4 * c.dim, c.dim, vb.pp("pwconv2"))?,
            gamma: if c.layer_scale_init_value > 0.0 {
                Some(vb.get(c.dim, "gamma")?)
            } else {
                None
            },
        })
    }
}

impl Module for CXBlock {
    fn forward(&self, input: &Tensor) -> candle_core::Result<Tensor> {
        let x = if self.use_dwconv {
            depthwise_conv2d(input, &self.dwconv_weight, &self.dwconv_bias, self.padding)?
        } else {
            Conv2d::new(
                self.dwconv_weight.clone(),
                Some(self.dwconv_bias.clone()),
                Conv2dConfig {
                    padding: self.padding,
                    ..Default::default()
                },
            )
            .forward(input)?
        };
        // Channels-last once: the norm runs on its rows, the pointwise convs are linears.
        let x = self.norm.forward_channels_last(&cpu::bchw_to_bhwc(&x)?)?;
        let mut x = two_layers(&x, &self.pwconv1, Activation::Gelu, &self.pwconv2)?;
        if let Some(g) = &self.gamma {
            x = x.broadcast_mul(g)?;
        }
        cpu::add(input, &cpu::bhwc_to_bchw(&x)?)
    }
}

/// What the memory encoder returns.
#[derive(Debug, Clone)]
pub struct MemoryEncoderOutput {
    /// `vision_features`, `[B, M, h, w]`.
    pub vision_features: Tensor,
    /// `vision_pos_enc[0]`, `[1, M, h, w]`.
    pub vision_pos_enc: Tensor,
    /// Mask downsampler output (for parity checks).
    pub mask_ds: Tensor,
    /// Pixel-feature projection (for parity checks).
    pub pix_proj: Tensor,
    /// Fuser output (for parity checks).
    pub fused: Tensor,
}

/// `MemoryEncoder`.
#[derive(Debug, Clone)]
pub struct MemoryEncoder {
    /// `mask_downsampler`.
    pub mask_downsampler: MaskDownSampler,
    /// `pix_feat_proj`.
    pub pix_feat_proj: Conv2d,
    /// `fuser.proj` (optional input projection).
    pub fuser_proj: Option<Conv2d>,
    /// `fuser.layers`.
    pub fuser_layers: Vec<CXBlock>,
    /// `out_proj` (when out_dim != in_dim).
    pub out_proj: Option<Conv2d>,
    /// `position_encoding`.
    pub position_encoding: PositionEmbeddingSine,
    /// The encoding for the model's memory size, built once.
    pub pos: Tensor,
}

impl MemoryEncoder {
    /// Loads under `vb` (`memory_encoder`); `side` is the memory map size (image_size / 16).
    pub fn new(c: &MemoryEncoderConfig, side: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let position_encoding = PositionEmbeddingSine::new(&c.position_encoding);
        let pos = position_encoding.encode(side, side, vb.device())?;
        Ok(MemoryEncoder {
            mask_downsampler: MaskDownSampler::new(&c.mask_downsampler, vb.pp("mask_downsampler"))?,
            pix_feat_proj: conv(c.in_dim, c.in_dim, 1, 1, 0, vb.pp("pix_feat_proj"))?,
            fuser_proj: match (c.fuser.input_projection, c.fuser.dim) {
                (true, Some(d)) => Some(conv(d, d, 1, 1, 0, vb.pp("fuser.proj"))?),
                _ => None,
            },
            fuser_layers: (0..c.fuser.num_layers)
                .map(|i| CXBlock::new(&c.fuser.layer, vb.pp(format!("fuser.layers.{i}"))))
                .collect::<candle_core::Result<Vec<_>>>()?,
            out_proj: if c.out_dim != c.in_dim {
                Some(conv(c.in_dim, c.out_dim, 1, 1, 0, vb.pp("out_proj"))?)
            } else {
                None
            },
            position_encoding,
            pos,
        })
    }

    /// `forward(pix_feat, masks, skip_mask_sigmoid)`.
    pub fn forward(
        &self,
        pix_feat: &Tensor,
        masks: &Tensor,
        skip_mask_sigmoid: bool,
    ) -> candle_core::Result<MemoryEncoderOutput> {
        let masks = if skip_mask_sigmoid {
            masks.clone()
        } else {
            candle_nn::ops::sigmoid(masks)?
        };
        let mask_ds = self.mask_downsampler.forward(&masks)?;
        let pix_proj = conv2d(&self.pix_feat_proj, pix_feat)?;
        let mut x = (&pix_proj + &mask_ds)?;
        if let Some(p) = &self.fuser_proj {
            x = conv2d(p, &x)?;
        }
        for l in &self.fuser_layers {
            x = l.forward(&x)?;
        }
        let fused = x.clone();
        if let Some(o) = &self.out_proj {
            x = conv2d(o, &x)?;
        }
        let (_, _, h, w) = x.dims4()?;
        let pos = if self.pos.dim(2)? == h && self.pos.dim(3)? == w {
            self.pos.clone()
        } else {
            self.position_encoding.encode(h, w, x.device())?
        };
        Ok(MemoryEncoderOutput {
            vision_features: x,
            vision_pos_enc: pos,
            mask_ds,
            pix_proj,
            fused,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::max_abs_diff;

    #[test]
    fn channels_last_mask_downsampler_equals_the_conv_form() {
        let dev = Device::Cpu;
        let c = MaskDownSamplerConfig {
            embed_dim: 24,
            kernel_size: 3,
            stride: 2,
            padding: 1,
            total_stride: 4,
            ..Default::default()
        };
        // Random weights under the official key names (encoder.0, .1, .3, .4, .6).
        let mut ts = std::collections::HashMap::new();
        let mut put = |name: &str, shape: &[usize], std: f32| {
            let t = crate::test_util::randn(701, 0f32, std, shape, &dev).unwrap();
            ts.insert(format!("encoder.{name}"), t);
        };
        put("0.weight", &[4, 1, 3, 3], 0.5);
        put("0.bias", &[4], 0.1);
        put("1.weight", &[4], 1.0);
        put("1.bias", &[4], 0.1);
        put("3.weight", &[16, 4, 3, 3], 0.2);
        put("3.bias", &[16], 0.1);
        put("4.weight", &[16], 1.0);
        put("4.bias", &[16], 0.1);
        put("6.weight", &[24, 16, 1, 1], 0.2);
        put("6.bias", &[24], 0.1);
        let vb = VarBuilder::from_tensors(ts, candle_core::DType::F32, &dev);
        let ds = MaskDownSampler::new(&c, vb).unwrap();
        let x = crate::test_util::randn(702, 0f32, 1.0, (1, 1, 36, 28), &dev).unwrap();
        let got = ds.forward(&x).unwrap();
        // The reference form, layer by layer with candle's conv.
        let mut want = x.clone();
        for (conv, norm) in &ds.layers {
            want = Activation::Gelu
                .apply(&norm.forward(&conv.forward(&want).unwrap()).unwrap())
                .unwrap();
        }
        let want = ds.out.forward(&want).unwrap();
        assert_eq!(got.dims(), &[1, 24, 9, 7]);
        let d = max_abs_diff(&got, &want).unwrap();
        assert!(d < 1e-5, "{d}");
    }

    #[test]
    fn depthwise_conv_equals_candle_grouped_conv() {
        let dev = Device::Cpu;
        let x = crate::test_util::randn(703, 0f32, 1.0, (1, 5, 9, 11), &dev).unwrap();
        let w = crate::test_util::randn(704, 0f32, 1.0, (5, 1, 7, 7), &dev).unwrap();
        let b = crate::test_util::randn(705, 0f32, 1.0, 5, &dev).unwrap();
        let got = depthwise_conv2d(&x, &w, &b, 3).unwrap();
        let cfg = Conv2dConfig {
            padding: 3,
            groups: 5,
            ..Default::default()
        };
        let want = Conv2d::new(w, Some(b), cfg).forward(&x).unwrap();
        let d = max_abs_diff(&got, &want).unwrap();
        assert!(d < 1e-5, "{d}");
    }
}
