//! `sam2/modeling/backbones/image_encoder.py`: the image encoder (Hiera trunk + FPN neck).

use super::hieradet::Hiera;
use crate::config::{FpnNeckConfig, ImageEncoderConfig};
use crate::cpu::interpolate::{interpolate, Mode};
use crate::modeling::position_encoding::PositionEmbeddingSine;
use crate::modeling::sam2_utils::conv2d;
use candle_core::Tensor;
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder};

/// `FpnNeck`: 1x1 lateral convs, top-down upsampling on the configured levels, a sine position
/// encoding per level (precomputed for the model's input size).
#[derive(Debug, Clone)]
pub struct FpnNeck {
    /// `convs.{i}.conv`, lowest resolution first.
    pub convs: Vec<Conv2d>,
    /// Levels that receive top-down features.
    pub fpn_top_down_levels: Vec<usize>,
    /// Top-down mode.
    pub bilinear: bool,
    /// `fuse_type == "avg"`.
    pub fuse_avg: bool,
    /// `position_encoding`.
    pub position_encoding: PositionEmbeddingSine,
    /// Precomputed encodings per level (highest resolution first), for the model's input size.
    pub pos: Vec<Tensor>,
}

impl FpnNeck {
    fn new(c: &FpnNeckConfig, image_size: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let mut convs = Vec::new();
        for (i, &dim) in c.backbone_channel_list.iter().enumerate() {
            let v = vb.pp(format!("convs.{i}.conv"));
            let w = v.get((c.d_model, dim, c.kernel_size, c.kernel_size), "weight")?;
            let b = v.get(c.d_model, "bias")?;
            convs.push(Conv2d::new(
                w,
                Some(b),
                Conv2dConfig {
                    padding: c.padding,
                    stride: c.stride,
                    ..Default::default()
                },
            ));
        }
        let n = convs.len();
        let position_encoding = PositionEmbeddingSine::new(&c.position_encoding);
        let pos = (0..n)
            .map(|l| {
                let s = image_size >> (l + 2);
                position_encoding.encode(s, s, vb.device())
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(FpnNeck {
            convs,
            fpn_top_down_levels: c.fpn_top_down_levels.clone().unwrap_or((0..n).collect()),
            bilinear: c.fpn_interp_model == "bilinear",
            fuse_avg: c.fuse_type == "avg",
            position_encoding,
            pos,
        })
    }

    /// Features and position encodings per level, highest resolution first.
    pub fn forward(&self, xs: &[Tensor]) -> candle_core::Result<(Vec<Tensor>, Vec<Tensor>)> {
        self.forward_from(xs, 0)
    }

    /// [`FpnNeck::forward`] for levels `first..` only (top-down features flow towards the
    /// higher resolutions, so the levels below `first` feed none of these).
    pub fn forward_from(
        &self,
        xs: &[Tensor],
        first: usize,
    ) -> candle_core::Result<(Vec<Tensor>, Vec<Tensor>)> {
        let n = self.convs.len() - 1;
        if xs.len() != n + 1 || first > n {
            candle_core::bail!(
                "FPN neck: {} trunk levels for {} convs, from level {first}",
                xs.len(),
                n + 1
            );
        }
        let mut out: Vec<Option<Tensor>> = vec![None; n + 1];
        let mut prev: Option<Tensor> = None;
        for i in (first..=n).rev() {
            let lateral = conv2d(&self.convs[n - i], &xs[i])?;
            let feat = match (&prev, self.fpn_top_down_levels.contains(&i)) {
                (Some(p), true) => {
                    let (_, _, h, w) = p.dims4()?;
                    let td = if self.bilinear {
                        interpolate(p, (2 * h, 2 * w), Mode::Bilinear)?
                    } else {
                        p.upsample_nearest2d(2 * h, 2 * w)?
                    };
                    let s = (lateral + td)?;
                    if self.fuse_avg {
                        (s / 2.0)?
                    } else {
                        s
                    }
                }
                _ => lateral,
            };
            out[i] = Some(feat.clone());
            prev = Some(feat);
        }
        let feats: Vec<Tensor> = out
            .into_iter()
            .skip(first)
            .map(|t| t.expect("every level from `first` set"))
            .collect();
        let mut pos = Vec::with_capacity(feats.len());
        for (l, f) in (first..).zip(feats.iter()) {
            let (_, _, h, w) = f.dims4()?;
            match self.pos.get(l) {
                Some(p) if p.dim(2)? == h && p.dim(3)? == w => pos.push(p.clone()),
                _ => pos.push(self.position_encoding.encode(h, w, f.device())?),
            }
        }
        Ok((feats, pos))
    }
}

/// What the image encoder returns (`vision_features`, `vision_pos_enc`, `backbone_fpn`).
#[derive(Debug, Clone)]
pub struct ImageEncoderOutput {
    /// FPN features, highest resolution first, after `scalp`.
    pub backbone_fpn: Vec<Tensor>,
    /// Their position encodings.
    pub vision_pos_enc: Vec<Tensor>,
}

impl ImageEncoderOutput {
    /// `vision_features`: the last (lowest-resolution) kept level.
    pub fn vision_features(&self) -> &Tensor {
        self.backbone_fpn.last().expect("at least one level")
    }
}

/// `ImageEncoder`.
#[derive(Debug, Clone)]
pub struct ImageEncoder {
    /// `trunk`.
    pub trunk: Hiera,
    /// `neck`.
    pub neck: FpnNeck,
    /// Lowest-resolution levels dropped.
    pub scalp: usize,
}

impl ImageEncoder {
    /// Loads `trunk` and `neck` under `vb` (`image_encoder`).
    pub fn new(
        c: &ImageEncoderConfig,
        image_size: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        Ok(ImageEncoder {
            trunk: Hiera::new(&c.trunk, image_size, vb.pp("trunk"))?,
            neck: FpnNeck::new(&c.neck, image_size, vb.pp("neck"))?,
            scalp: c.scalp,
        })
    }

    /// Runs trunk and neck on a normalised `[B, 3, S, S]` batch.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<ImageEncoderOutput> {
        Ok(self.forward_from(x, 0)?.0)
    }

    /// [`ImageEncoder::forward`] with the neck run from level `first` only: the returned
    /// output holds levels `first..` (after `scalp`), and the trunk features of levels
    /// `..first` come back instead of their neck features, for a caller that projects them
    /// itself (see `compose_lateral`).
    pub fn forward_from(
        &self,
        x: &Tensor,
        first: usize,
    ) -> candle_core::Result<(ImageEncoderOutput, Vec<Tensor>)> {
        let mut trunk = self.trunk.forward(x)?;
        let (mut feats, mut pos) = self.neck.forward_from(&trunk, first)?;
        for _ in 0..self.scalp {
            feats.pop();
            pos.pop();
        }
        trunk.truncate(first);
        Ok((
            ImageEncoderOutput {
                backbone_fpn: feats,
                vision_pos_enc: pos,
            },
            trunk,
        ))
    }
}

/// `head(neck level)` as one 1x1 convolution of the trunk features of that level, where the
/// neck's level is its lateral 1x1 conv alone (no top-down features, see
/// `fpn_top_down_levels`) and `head` is a 1x1 conv too: `Wh (Wl x + bl) + bh` is
/// `(Wh Wl) x + (Wh bl + bh)`. The product is formed in f64 once at load.
///
/// Why: the mask decoder's `conv_s0` / `conv_s1` read only the two highest-resolution neck
/// levels, which nothing else uses; composed, the 96 -> 256 -> 32 projection of the
/// 256 x 256 level becomes 96 -> 32 (5.6 of the ~270 GFLOP of a 1024-px frame saved, and the
/// 64 MB level-0 map is never written). The result differs from the two convs by f32
/// rounding only.
pub(crate) fn compose_lateral(
    neck: &FpnNeck,
    level: usize,
    head: &Conv2d,
) -> candle_core::Result<Option<Conv2d>> {
    let n = neck.convs.len();
    if level >= n || neck.fpn_top_down_levels.contains(&level) {
        return Ok(None);
    }
    let lateral = &neck.convs[n - 1 - level];
    let one_by_one = |c: &Conv2d| -> candle_core::Result<bool> {
        let cfg = c.config();
        let (_, _, kh, kw) = c.weight().dims4()?;
        Ok((kh, kw) == (1, 1)
            && cfg.padding == 0
            && cfg.stride == 1
            && cfg.dilation == 1
            && cfg.groups == 1
            && c.bias().is_some())
    };
    if !one_by_one(lateral)? || !one_by_one(head)? {
        return Ok(None);
    }
    let f64_2d = |t: &Tensor| -> candle_core::Result<Tensor> {
        let (o, i, _, _) = t.dims4()?;
        t.reshape((o, i))?.to_dtype(candle_core::DType::F64)
    };
    let (wl, wh) = (f64_2d(lateral.weight())?, f64_2d(head.weight())?);
    if wh.dim(1)? != wl.dim(0)? {
        candle_core::bail!(
            "neck level {level} has {} channels, its head reads {}",
            wl.dim(0)?,
            wh.dim(1)?
        );
    }
    let bias = |c: &Conv2d| -> candle_core::Result<Tensor> {
        c.bias()
            .expect("checked by one_by_one")
            .to_dtype(candle_core::DType::F64)
    };
    let w = wh.matmul(&wl)?;
    let b = (wh.matmul(&bias(lateral)?.unsqueeze(1)?)?.squeeze(1)? + bias(head)?)?;
    let dtype = head.weight().dtype();
    let (co, ci) = w.dims2()?;
    Ok(Some(Conv2d::new(
        w.reshape((co, ci, 1, 1))?.to_dtype(dtype)?,
        Some(b.to_dtype(dtype)?),
        Conv2dConfig::default(),
    )))
}
