//! Model configuration, field for field the constructor arguments of the official Python classes
//! (`facebookresearch/sam2`, `sam2/configs/sam2.1/*.yaml`), with the Python defaults for every
//! field a config leaves out.
//!
//! Two ways in: [`Sam2Config::preset`] (`tiny`, `small`, `base_plus`, `large`: the official
//! sam2.1 YAMLs) and [`Sam2Config::from_yaml_str`] / [`Sam2Config::from_yaml_file`], which read
//! an official-format config as `OmegaConf.to_yaml` writes it after Hydra resolved it: nested
//! mappings with `_target_` keys naming the Python class. A `_target_` this port does not
//! implement, a key the Python class does not take, or a value of the wrong type is an error
//! naming the key path, as instantiating it in Python would be.

use crate::Sam2Error;
use std::path::Path;
use yaml_rust2::{Yaml, YamlLoader};

/// `sam2.modeling.backbones.hieradet.Hiera`.
#[derive(Debug, Clone, PartialEq)]
pub struct HieraConfig {
    /// Channels of the first stage.
    pub embed_dim: usize,
    /// Heads of the first stage.
    pub num_heads: usize,
    /// Number of stage transitions with query pooling.
    pub q_pool: usize,
    /// Pooling stride at a stage transition.
    pub q_stride: (usize, usize),
    /// Blocks per stage.
    pub stages: Vec<usize>,
    /// Channel multiplier at a stage transition.
    pub dim_mul: f64,
    /// Head multiplier at a stage transition.
    pub head_mul: f64,
    /// Size of the interpolated background positional embedding.
    pub window_pos_embed_bkg_spatial_size: (usize, usize),
    /// Window size per stage (0 = global).
    pub window_spec: Vec<usize>,
    /// Blocks with global attention.
    pub global_att_blocks: Vec<usize>,
    /// Return the features of every stage (the FPN neck needs them).
    pub return_interm_layers: bool,
}

impl Default for HieraConfig {
    fn default() -> Self {
        HieraConfig {
            embed_dim: 96,
            num_heads: 1,
            q_pool: 3,
            q_stride: (2, 2),
            stages: vec![2, 3, 16, 3],
            dim_mul: 2.0,
            head_mul: 2.0,
            window_pos_embed_bkg_spatial_size: (14, 14),
            window_spec: vec![8, 4, 14, 7],
            global_att_blocks: vec![12, 16, 20],
            return_interm_layers: true,
        }
    }
}

/// `sam2.modeling.position_encoding.PositionEmbeddingSine`.
#[derive(Debug, Clone, PartialEq)]
pub struct PositionEmbeddingSineConfig {
    /// Output channels (half for y, half for x).
    pub num_pos_feats: usize,
    /// Frequency base.
    pub temperature: f64,
    /// Normalise positions to 0..scale.
    pub normalize: bool,
    /// Scale after normalisation (`None` = 2 pi).
    pub scale: Option<f64>,
}

impl PositionEmbeddingSineConfig {
    fn new(num_pos_feats: usize) -> Self {
        PositionEmbeddingSineConfig {
            num_pos_feats,
            temperature: 10000.0,
            normalize: true,
            scale: None,
        }
    }
}

/// `sam2.modeling.backbones.image_encoder.FpnNeck`.
#[derive(Debug, Clone, PartialEq)]
pub struct FpnNeckConfig {
    /// Position encoding of every output level.
    pub position_encoding: PositionEmbeddingSineConfig,
    /// Output channels.
    pub d_model: usize,
    /// Trunk channels, lowest resolution first.
    pub backbone_channel_list: Vec<usize>,
    /// Lateral conv kernel size.
    pub kernel_size: usize,
    /// Lateral conv stride.
    pub stride: usize,
    /// Lateral conv padding.
    pub padding: usize,
    /// Top-down upsampling mode (`nearest` or `bilinear`).
    pub fpn_interp_model: String,
    /// `sum` or `avg`.
    pub fuse_type: String,
    /// Levels that receive top-down features (`None` = all).
    pub fpn_top_down_levels: Option<Vec<usize>>,
}

/// `sam2.modeling.backbones.image_encoder.ImageEncoder`.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageEncoderConfig {
    /// Hiera trunk.
    pub trunk: HieraConfig,
    /// FPN neck.
    pub neck: FpnNeckConfig,
    /// Number of lowest-resolution levels discarded.
    pub scalp: usize,
}

/// `sam2.modeling.sam.transformer.RoPEAttention`.
#[derive(Debug, Clone, PartialEq)]
pub struct RoPEAttentionConfig {
    /// RoPE frequency base.
    pub rope_theta: f64,
    /// Repeat the query frequencies over the (longer) keys: cross-attention to memories.
    pub rope_k_repeat: bool,
    /// Feature map size `[w, h]` the tables are first built for.
    pub feat_sizes: (usize, usize),
    /// Query channels.
    pub embedding_dim: usize,
    /// Heads.
    pub num_heads: usize,
    /// Internal channel divisor.
    pub downsample_rate: usize,
    /// Dropout (training only; ignored here).
    pub dropout: f64,
    /// Key/value input channels (`None` = embedding_dim).
    pub kv_in_dim: Option<usize>,
}

/// `sam2.modeling.memory_attention.MemoryAttentionLayer`.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryAttentionLayerConfig {
    /// MLP activation (`relu`, `gelu`).
    pub activation: String,
    /// Cross-attention to memory.
    pub cross_attention: RoPEAttentionConfig,
    /// Channels.
    pub d_model: usize,
    /// MLP hidden channels.
    pub dim_feedforward: usize,
    /// Dropout (ignored in inference).
    pub dropout: f64,
    /// Add the query position encoding in self-attention.
    pub pos_enc_at_attn: bool,
    /// Add the memory position encoding to the cross-attention keys.
    pub pos_enc_at_cross_attn_keys: bool,
    /// Add the query position encoding to the cross-attention queries.
    pub pos_enc_at_cross_attn_queries: bool,
    /// Self-attention.
    pub self_attention: RoPEAttentionConfig,
}

/// `sam2.modeling.memory_attention.MemoryAttention`.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryAttentionConfig {
    /// Channels.
    pub d_model: usize,
    /// Add 0.1 x the position encoding to the input.
    pub pos_enc_at_input: bool,
    /// Layer template.
    pub layer: MemoryAttentionLayerConfig,
    /// Number of layers.
    pub num_layers: usize,
    /// Batch-first layout inside (only true is implemented; it does not change the numbers).
    pub batch_first: bool,
}

/// `sam2.modeling.memory_encoder.MaskDownSampler`.
#[derive(Debug, Clone, PartialEq)]
pub struct MaskDownSamplerConfig {
    /// Output channels.
    pub embed_dim: usize,
    /// Conv kernel size.
    pub kernel_size: usize,
    /// Conv stride (per layer).
    pub stride: usize,
    /// Conv padding.
    pub padding: usize,
    /// Total stride (stride^layers).
    pub total_stride: usize,
    /// Activation (`gelu`).
    pub activation: String,
}

impl Default for MaskDownSamplerConfig {
    fn default() -> Self {
        MaskDownSamplerConfig {
            embed_dim: 256,
            kernel_size: 4,
            stride: 4,
            padding: 0,
            total_stride: 16,
            activation: "gelu".into(),
        }
    }
}

/// `sam2.modeling.memory_encoder.CXBlock`.
#[derive(Debug, Clone, PartialEq)]
pub struct CXBlockConfig {
    /// Channels.
    pub dim: usize,
    /// Depthwise kernel size.
    pub kernel_size: usize,
    /// Depthwise padding.
    pub padding: usize,
    /// Drop path (training only).
    pub drop_path: f64,
    /// Layer scale init; `<= 0` means no `gamma` parameter.
    pub layer_scale_init_value: f64,
    /// Depthwise (true) or full conv.
    pub use_dwconv: bool,
}

/// `sam2.modeling.memory_encoder.Fuser`.
#[derive(Debug, Clone, PartialEq)]
pub struct FuserConfig {
    /// Layer template.
    pub layer: CXBlockConfig,
    /// Number of layers.
    pub num_layers: usize,
    /// Channels of the optional input projection.
    pub dim: Option<usize>,
    /// Whether a 1x1 input projection exists.
    pub input_projection: bool,
}

/// `sam2.modeling.memory_encoder.MemoryEncoder`.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryEncoderConfig {
    /// Memory channels.
    pub out_dim: usize,
    /// Mask downsampler.
    pub mask_downsampler: MaskDownSamplerConfig,
    /// Fuser.
    pub fuser: FuserConfig,
    /// Position encoding of the memory.
    pub position_encoding: PositionEmbeddingSineConfig,
    /// Pixel-feature channels.
    pub in_dim: usize,
}

/// `sam_mask_decoder_extra_args` of `SAM2Base` (what the official video predictor sets).
#[derive(Debug, Clone, PartialEq)]
pub struct MaskDecoderExtraArgs {
    /// Fall back to the best multimask output when the single mask is unstable.
    pub dynamic_multimask_via_stability: bool,
    /// Logit threshold offset for the stability score.
    pub dynamic_multimask_stability_delta: f64,
    /// Stability score below which the fallback happens.
    pub dynamic_multimask_stability_thresh: f64,
}

impl Default for MaskDecoderExtraArgs {
    fn default() -> Self {
        MaskDecoderExtraArgs {
            dynamic_multimask_via_stability: false,
            dynamic_multimask_stability_delta: 0.05,
            dynamic_multimask_stability_thresh: 0.98,
        }
    }
}

/// `sam2.modeling.sam2_base.SAM2Base` plus the fields of `SAM2VideoPredictor`.
#[derive(Debug, Clone, PartialEq)]
#[allow(missing_docs)] // field names and meanings are those of SAM2Base.__init__, documented there
pub struct Sam2Config {
    pub image_encoder: ImageEncoderConfig,
    pub memory_attention: MemoryAttentionConfig,
    pub memory_encoder: MemoryEncoderConfig,
    pub num_maskmem: usize,
    pub image_size: usize,
    pub backbone_stride: usize,
    pub sigmoid_scale_for_mem_enc: f64,
    pub sigmoid_bias_for_mem_enc: f64,
    pub binarize_mask_from_pts_for_mem_enc: bool,
    pub use_mask_input_as_output_without_sam: bool,
    pub max_cond_frames_in_attn: i64,
    pub directly_add_no_mem_embed: bool,
    pub use_high_res_features_in_sam: bool,
    pub multimask_output_in_sam: bool,
    pub multimask_min_pt_num: usize,
    pub multimask_max_pt_num: usize,
    pub multimask_output_for_tracking: bool,
    pub use_multimask_token_for_obj_ptr: bool,
    pub iou_prediction_use_sigmoid: bool,
    pub memory_temporal_stride_for_eval: usize,
    pub non_overlap_masks_for_mem_enc: bool,
    pub use_obj_ptrs_in_encoder: bool,
    pub max_obj_ptrs_in_encoder: usize,
    pub add_tpos_enc_to_obj_ptrs: bool,
    pub proj_tpos_enc_in_obj_ptrs: bool,
    pub use_signed_tpos_enc_to_obj_ptrs: bool,
    pub only_obj_ptrs_in_the_past_for_eval: bool,
    pub pred_obj_scores: bool,
    pub pred_obj_scores_mlp: bool,
    pub fixed_no_obj_ptr: bool,
    pub soft_no_obj_ptr: bool,
    pub use_mlp_for_obj_ptr_proj: bool,
    pub no_obj_embed_spatial: bool,
    pub sam_mask_decoder_extra_args: MaskDecoderExtraArgs,
    pub compile_image_encoder: bool,
    // SAM2VideoPredictor
    pub fill_hole_area: usize,
    pub non_overlap_masks: bool,
    pub clear_non_cond_mem_around_input: bool,
    pub add_all_frames_to_correct_as_cond: bool,
}

/// The official sam2.1 model sizes.
pub const PRESET_NAMES: &[&str] = &["tiny", "small", "base_plus", "large"];

impl Sam2Config {
    /// The official sam2.1 config `tiny` (`t`), `small` (`s`), `base_plus` (`b+`) or `large`
    /// (`l`), exactly as the YAML (no video-predictor post-processing overrides; see
    /// [`Sam2Config::with_video_postprocessing`]).
    pub fn preset(name: &str) -> Result<Self, Sam2Error> {
        let (embed_dim, num_heads, stages, global, window_spec): (_, _, &[usize], &[usize], _) =
            match name {
                "tiny" | "t" => (96, 1, &[1, 2, 7, 2], &[5, 7, 9], vec![8, 4, 14, 7]),
                "small" | "s" => (96, 1, &[1, 2, 11, 2], &[7, 10, 13], vec![8, 4, 14, 7]),
                "base_plus" | "b+" => (112, 2, &[2, 3, 16, 3], &[12, 16, 20], vec![8, 4, 14, 7]),
                "large" | "l" => (144, 2, &[2, 6, 36, 4], &[23, 33, 43], vec![8, 4, 16, 8]),
                other => {
                    return Err(Sam2Error::Config(format!(
                        "unknown preset {other:?}; expected one of {PRESET_NAMES:?}"
                    )))
                }
            };
        // b+ is the only sam2.1 YAML without `window_pos_embed_bkg_spatial_size` (class
        // default 14x14); t, s and l set 7x7.
        let bkg = if matches!(name, "base_plus" | "b+") {
            (14, 14)
        } else {
            (7, 7)
        };
        let trunk = HieraConfig {
            embed_dim,
            num_heads,
            stages: stages.to_vec(),
            global_att_blocks: global.to_vec(),
            window_pos_embed_bkg_spatial_size: bkg,
            window_spec,
            ..HieraConfig::default()
        };
        let channels: Vec<usize> = (0..4).rev().map(|i| embed_dim << i).collect();
        let rope = |kv_in_dim: Option<usize>, k_repeat: bool| RoPEAttentionConfig {
            rope_theta: 10000.0,
            rope_k_repeat: k_repeat,
            feat_sizes: (64, 64),
            embedding_dim: 256,
            num_heads: 1,
            downsample_rate: 1,
            dropout: 0.1,
            kv_in_dim,
        };
        Ok(Sam2Config {
            image_encoder: ImageEncoderConfig {
                trunk,
                neck: FpnNeckConfig {
                    position_encoding: PositionEmbeddingSineConfig::new(256),
                    d_model: 256,
                    backbone_channel_list: channels,
                    kernel_size: 1,
                    stride: 1,
                    padding: 0,
                    fpn_interp_model: "nearest".into(),
                    fuse_type: "sum".into(),
                    fpn_top_down_levels: Some(vec![2, 3]),
                },
                scalp: 1,
            },
            memory_attention: MemoryAttentionConfig {
                d_model: 256,
                pos_enc_at_input: true,
                layer: MemoryAttentionLayerConfig {
                    activation: "relu".into(),
                    cross_attention: rope(Some(64), true),
                    d_model: 256,
                    dim_feedforward: 2048,
                    dropout: 0.1,
                    pos_enc_at_attn: false,
                    pos_enc_at_cross_attn_keys: true,
                    pos_enc_at_cross_attn_queries: false,
                    self_attention: rope(None, false),
                },
                num_layers: 4,
                batch_first: true,
            },
            memory_encoder: MemoryEncoderConfig {
                out_dim: 64,
                mask_downsampler: MaskDownSamplerConfig {
                    kernel_size: 3,
                    stride: 2,
                    padding: 1,
                    ..MaskDownSamplerConfig::default()
                },
                fuser: FuserConfig {
                    layer: CXBlockConfig {
                        dim: 256,
                        kernel_size: 7,
                        padding: 3,
                        drop_path: 0.0,
                        layer_scale_init_value: 1e-6,
                        use_dwconv: true,
                    },
                    num_layers: 2,
                    dim: None,
                    input_projection: false,
                },
                position_encoding: PositionEmbeddingSineConfig::new(64),
                in_dim: 256,
            },
            num_maskmem: 7,
            image_size: 1024,
            sigmoid_scale_for_mem_enc: 20.0,
            sigmoid_bias_for_mem_enc: -10.0,
            use_mask_input_as_output_without_sam: true,
            directly_add_no_mem_embed: true,
            no_obj_embed_spatial: true,
            use_high_res_features_in_sam: true,
            multimask_output_in_sam: true,
            iou_prediction_use_sigmoid: true,
            use_obj_ptrs_in_encoder: true,
            add_tpos_enc_to_obj_ptrs: true,
            proj_tpos_enc_in_obj_ptrs: true,
            use_signed_tpos_enc_to_obj_ptrs: true,
            only_obj_ptrs_in_the_past_for_eval: true,
            pred_obj_scores: true,
            pred_obj_scores_mlp: true,
            fixed_no_obj_ptr: true,
            multimask_output_for_tracking: true,
            use_multimask_token_for_obj_ptr: true,
            multimask_min_pt_num: 0,
            multimask_max_pt_num: 1,
            use_mlp_for_obj_ptr_proj: true,
            compile_image_encoder: false,
            ..Self::base_defaults_without_modules()
        })
    }

    /// The overrides `build_sam2_video_predictor(apply_postprocessing=True)` adds: dynamic
    /// multimask fallback, binarised masks from clicks for the memory encoder, hole filling
    /// up to 8 low-resolution pixels. This is how the official predictor runs a checkpoint.
    pub fn with_video_postprocessing(mut self) -> Self {
        self.sam_mask_decoder_extra_args = MaskDecoderExtraArgs {
            dynamic_multimask_via_stability: true,
            dynamic_multimask_stability_delta: 0.05,
            dynamic_multimask_stability_thresh: 0.98,
        };
        self.binarize_mask_from_pts_for_mem_enc = true;
        self.fill_hole_area = 8;
        self
    }

    // SAM2Base defaults for every scalar field; the three module configs are placeholders that
    // every caller overwrites.
    fn base_defaults_without_modules() -> Self {
        let pe = PositionEmbeddingSineConfig::new(256);
        let rope = RoPEAttentionConfig {
            rope_theta: 10000.0,
            rope_k_repeat: false,
            feat_sizes: (64, 64),
            embedding_dim: 256,
            num_heads: 1,
            downsample_rate: 1,
            dropout: 0.0,
            kv_in_dim: None,
        };
        Sam2Config {
            image_encoder: ImageEncoderConfig {
                trunk: HieraConfig::default(),
                neck: FpnNeckConfig {
                    position_encoding: pe.clone(),
                    d_model: 256,
                    backbone_channel_list: vec![],
                    kernel_size: 1,
                    stride: 1,
                    padding: 0,
                    fpn_interp_model: "bilinear".into(),
                    fuse_type: "sum".into(),
                    fpn_top_down_levels: None,
                },
                scalp: 0,
            },
            memory_attention: MemoryAttentionConfig {
                d_model: 256,
                pos_enc_at_input: true,
                layer: MemoryAttentionLayerConfig {
                    activation: "relu".into(),
                    cross_attention: rope.clone(),
                    d_model: 256,
                    dim_feedforward: 2048,
                    dropout: 0.0,
                    pos_enc_at_attn: false,
                    pos_enc_at_cross_attn_keys: true,
                    pos_enc_at_cross_attn_queries: false,
                    self_attention: rope,
                },
                num_layers: 4,
                batch_first: true,
            },
            memory_encoder: MemoryEncoderConfig {
                out_dim: 64,
                mask_downsampler: MaskDownSamplerConfig::default(),
                fuser: FuserConfig {
                    layer: CXBlockConfig {
                        dim: 256,
                        kernel_size: 7,
                        padding: 3,
                        drop_path: 0.0,
                        layer_scale_init_value: 1e-6,
                        use_dwconv: true,
                    },
                    num_layers: 2,
                    dim: None,
                    input_projection: false,
                },
                position_encoding: pe,
                in_dim: 256,
            },
            num_maskmem: 7,
            image_size: 512,
            backbone_stride: 16,
            sigmoid_scale_for_mem_enc: 1.0,
            sigmoid_bias_for_mem_enc: 0.0,
            binarize_mask_from_pts_for_mem_enc: false,
            use_mask_input_as_output_without_sam: false,
            max_cond_frames_in_attn: -1,
            directly_add_no_mem_embed: false,
            use_high_res_features_in_sam: false,
            multimask_output_in_sam: false,
            multimask_min_pt_num: 1,
            multimask_max_pt_num: 1,
            multimask_output_for_tracking: false,
            use_multimask_token_for_obj_ptr: false,
            iou_prediction_use_sigmoid: false,
            memory_temporal_stride_for_eval: 1,
            non_overlap_masks_for_mem_enc: false,
            use_obj_ptrs_in_encoder: false,
            max_obj_ptrs_in_encoder: 16,
            add_tpos_enc_to_obj_ptrs: true,
            proj_tpos_enc_in_obj_ptrs: false,
            use_signed_tpos_enc_to_obj_ptrs: false,
            only_obj_ptrs_in_the_past_for_eval: false,
            pred_obj_scores: false,
            pred_obj_scores_mlp: false,
            fixed_no_obj_ptr: false,
            soft_no_obj_ptr: false,
            use_mlp_for_obj_ptr_proj: false,
            no_obj_embed_spatial: false,
            sam_mask_decoder_extra_args: MaskDecoderExtraArgs::default(),
            compile_image_encoder: false,
            fill_hole_area: 0,
            non_overlap_masks: false,
            clear_non_cond_mem_around_input: false,
            add_all_frames_to_correct_as_cond: false,
        }
    }

    /// Reads an official-format config file (see the module doc).
    pub fn from_yaml_file(path: &Path) -> Result<Self, Sam2Error> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Sam2Error::Config(format!("cannot read {}: {e}", path.display())))?;
        Self::from_yaml_str(&text).map_err(|e| match e {
            Sam2Error::Config(m) => Sam2Error::Config(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// Parses an official-format config (see the module doc). The document is either the
    /// whole Hydra config (with a top-level `model:`) or the model node itself.
    pub fn from_yaml_str(text: &str) -> Result<Self, Sam2Error> {
        let docs = YamlLoader::load_from_str(text)
            .map_err(|e| Sam2Error::Config(format!("not valid YAML: {e}")))?;
        let doc = docs
            .into_iter()
            .next()
            .ok_or_else(|| Sam2Error::Config("empty YAML document".into()))?;
        let root = Node::new(&doc, "")?;
        let model = match root.get("model") {
            Some(m) => m.mapping()?,
            None => root,
        };
        let cfg = parse_model(&model)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks the combinations the Python constructors assert on, and the ones this port needs.
    pub fn validate(&self) -> Result<(), Sam2Error> {
        let bad = |m: String| Err(Sam2Error::Config(m));
        let t = &self.image_encoder.trunk;
        if t.stages.is_empty() || t.stages.len() != t.window_spec.len() {
            return bad(format!(
                "trunk.stages ({:?}) and trunk.window_spec ({:?}) must have the same non-zero length",
                t.stages, t.window_spec
            ));
        }
        if t.q_pool > t.stages.len() - 1 {
            return bad(format!(
                "trunk.q_pool = {} exceeds the number of stage transitions {}",
                t.q_pool,
                t.stages.len() - 1
            ));
        }
        if self.image_size == 0 || !self.image_size.is_multiple_of(32) {
            return bad(format!(
                "image_size = {} must be a positive multiple of 32",
                self.image_size
            ));
        }
        let trunk_channels = crate::hieradet::channel_list(t);
        if trunk_channels != self.image_encoder.neck.backbone_channel_list {
            return bad(format!(
                "trunk channels {trunk_channels:?} do not match neck.backbone_channel_list {:?}",
                self.image_encoder.neck.backbone_channel_list
            ));
        }
        if self.image_encoder.neck.fuse_type != "sum" && self.image_encoder.neck.fuse_type != "avg"
        {
            return bad(format!(
                "neck.fuse_type = {:?}; expected sum or avg",
                self.image_encoder.neck.fuse_type
            ));
        }
        if !matches!(
            self.image_encoder.neck.fpn_interp_model.as_str(),
            "nearest" | "bilinear"
        ) {
            return bad(format!(
                "neck.fpn_interp_model = {:?} is not implemented (nearest, bilinear)",
                self.image_encoder.neck.fpn_interp_model
            ));
        }
        let levels = self.image_encoder.neck.backbone_channel_list.len();
        if self.image_encoder.scalp >= levels {
            return bad(format!(
                "image_encoder.scalp = {} leaves no feature level",
                self.image_encoder.scalp
            ));
        }
        let needed = if self.use_high_res_features_in_sam {
            3
        } else {
            1
        };
        if levels - self.image_encoder.scalp < needed {
            return bad(format!(
                "{needed} feature levels needed, the neck gives {}",
                levels - self.image_encoder.scalp
            ));
        }
        let d = self.image_encoder.neck.d_model;
        if !d.is_multiple_of(16) {
            return bad(format!("neck.d_model = {d} must be a multiple of 16"));
        }
        if self.memory_attention.d_model != d {
            return bad(format!(
                "memory_attention.d_model = {} differs from neck.d_model = {d}",
                self.memory_attention.d_model
            ));
        }
        for (name, a) in [
            (
                "self_attention",
                &self.memory_attention.layer.self_attention,
            ),
            (
                "cross_attention",
                &self.memory_attention.layer.cross_attention,
            ),
        ] {
            let internal = a.embedding_dim / a.downsample_rate.max(1);
            if a.num_heads == 0 || internal % a.num_heads != 0 || (internal / a.num_heads) % 4 != 0
            {
                return bad(format!(
                    "memory_attention.layer.{name}: head dim {internal}/{} must be a multiple of 4 for axial RoPE",
                    a.num_heads
                ));
            }
        }
        if !matches!(
            self.memory_attention.layer.activation.as_str(),
            "relu" | "gelu"
        ) {
            return bad(format!(
                "memory_attention.layer.activation = {:?} (relu, gelu)",
                self.memory_attention.layer.activation
            ));
        }
        if self.memory_encoder.mask_downsampler.activation != "gelu" {
            return bad("memory_encoder.mask_downsampler.activation must be gelu".into());
        }
        if self.fixed_no_obj_ptr && !(self.pred_obj_scores && self.use_obj_ptrs_in_encoder) {
            return bad(
                "fixed_no_obj_ptr needs pred_obj_scores and use_obj_ptrs_in_encoder".into(),
            );
        }
        if self.proj_tpos_enc_in_obj_ptrs && !self.add_tpos_enc_to_obj_ptrs {
            return bad("proj_tpos_enc_in_obj_ptrs needs add_tpos_enc_to_obj_ptrs".into());
        }
        if self.memory_temporal_stride_for_eval == 0 {
            return bad("memory_temporal_stride_for_eval must be >= 1".into());
        }
        if self.max_cond_frames_in_attn != -1 && self.max_cond_frames_in_attn < 2 {
            return bad(format!(
                "max_cond_frames_in_attn = {} (must be -1 or >= 2, as the reference asserts)",
                self.max_cond_frames_in_attn
            ));
        }
        if self.non_overlap_masks || self.non_overlap_masks_for_mem_enc {
            return bad("non_overlap_masks (cross-object constraints) is not implemented: each object is tracked independently".into());
        }
        if self.clear_non_cond_mem_around_input {
            return bad("clear_non_cond_mem_around_input is not implemented".into());
        }
        if !d.is_multiple_of(self.memory_encoder.out_dim) {
            return bad(format!(
                "hidden dim {d} is not a multiple of memory_encoder.out_dim = {}",
                self.memory_encoder.out_dim
            ));
        }
        Ok(())
    }

    /// Channels of the mask decoder and prompts (the neck's `d_model`).
    pub fn hidden_dim(&self) -> usize {
        self.image_encoder.neck.d_model
    }

    /// Channels of the spatial memory (`memory_encoder.out_dim`).
    pub fn mem_dim(&self) -> usize {
        self.memory_encoder.out_dim
    }

    /// Side of the lowest-resolution feature map used by the decoder (`image_size / 16`).
    pub fn embedding_size(&self) -> usize {
        self.image_size / self.backbone_stride
    }
}

// ----------------------------------------------------------------------------------------------
// YAML walking

struct Node<'a> {
    path: String,
    map: Vec<(&'a str, &'a Yaml)>,
    used: std::cell::RefCell<Vec<bool>>,
}

impl<'a> Node<'a> {
    fn new(y: &'a Yaml, path: &str) -> Result<Self, Sam2Error> {
        let Yaml::Hash(h) = y else {
            return Err(Sam2Error::Config(format!(
                "{}: expected a mapping",
                display_path(path)
            )));
        };
        let mut map = Vec::new();
        for (k, v) in h {
            let Yaml::String(k) = k else {
                return Err(Sam2Error::Config(format!(
                    "{}: non-string key {k:?}",
                    display_path(path)
                )));
            };
            map.push((k.as_str(), v));
        }
        let n = map.len();
        Ok(Node {
            path: path.to_string(),
            map,
            used: std::cell::RefCell::new(vec![false; n]),
        })
    }

    fn child_path(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.path)
        }
    }

    fn get(&self, key: &str) -> Option<Value<'a>> {
        let i = self.map.iter().position(|(k, _)| *k == key)?;
        self.used.borrow_mut()[i] = true;
        Some(Value {
            y: self.map[i].1,
            path: self.child_path(key),
        })
    }

    fn target(&self, expected: &[&str]) -> Result<(), Sam2Error> {
        let Some(t) = self.get("_target_") else {
            return Ok(()); // a node may omit _target_ when its parent implies the class
        };
        let t = t.string()?;
        if expected.iter().any(|e| *e == t) {
            Ok(())
        } else {
            Err(Sam2Error::Config(format!(
                "{}._target_ = {t:?} is not implemented here (expected {})",
                display_path(&self.path),
                expected.join(" or ")
            )))
        }
    }

    fn finish(&self) -> Result<(), Sam2Error> {
        let used = self.used.borrow();
        for (i, (k, _)) in self.map.iter().enumerate() {
            if !used[i] {
                return Err(Sam2Error::Config(format!(
                    "{}: unknown key (the Python class takes no such argument)",
                    self.child_path(k)
                )));
            }
        }
        Ok(())
    }

    fn usize_or(&self, key: &str, d: usize) -> Result<usize, Sam2Error> {
        self.get(key).map_or(Ok(d), |v| v.usize())
    }
    fn f64_or(&self, key: &str, d: f64) -> Result<f64, Sam2Error> {
        self.get(key).map_or(Ok(d), |v| v.f64())
    }
    fn bool_or(&self, key: &str, d: bool) -> Result<bool, Sam2Error> {
        self.get(key).map_or(Ok(d), |v| v.bool())
    }
    fn string_or(&self, key: &str, d: &str) -> Result<String, Sam2Error> {
        self.get(key).map_or(Ok(d.to_string()), |v| v.string())
    }
    fn list_or(&self, key: &str, d: &[usize]) -> Result<Vec<usize>, Sam2Error> {
        self.get(key).map_or(Ok(d.to_vec()), |v| v.usize_list())
    }
    fn pair_or(&self, key: &str, d: (usize, usize)) -> Result<(usize, usize), Sam2Error> {
        match self.get(key) {
            None => Ok(d),
            Some(v) => {
                let l = v.usize_list()?;
                if l.len() != 2 {
                    return Err(Sam2Error::Config(format!(
                        "{}: expected 2 values, got {l:?}",
                        v.path
                    )));
                }
                Ok((l[0], l[1]))
            }
        }
    }
    fn required(&self, key: &str) -> Result<Value<'a>, Sam2Error> {
        self.get(key).ok_or_else(|| {
            Sam2Error::Config(format!(
                "{}: required argument missing",
                self.child_path(key)
            ))
        })
    }
}

fn display_path(p: &str) -> &str {
    if p.is_empty() {
        "<root>"
    } else {
        p
    }
}

struct Value<'a> {
    y: &'a Yaml,
    path: String,
}

impl<'a> Value<'a> {
    fn err<T>(&self, what: &str) -> Result<T, Sam2Error> {
        Err(Sam2Error::Config(format!(
            "{}: expected {what}, got {:?}",
            self.path, self.y
        )))
    }
    fn mapping(&self) -> Result<Node<'a>, Sam2Error> {
        Node::new(self.y, &self.path)
    }
    fn is_null(&self) -> bool {
        matches!(self.y, Yaml::Null)
    }
    fn usize(&self) -> Result<usize, Sam2Error> {
        match self.y {
            Yaml::Integer(i) if *i >= 0 => Ok(*i as usize),
            _ => self.err("a non-negative integer"),
        }
    }
    fn i64(&self) -> Result<i64, Sam2Error> {
        match self.y {
            Yaml::Integer(i) => Ok(*i),
            _ => self.err("an integer"),
        }
    }
    fn f64(&self) -> Result<f64, Sam2Error> {
        match self.y {
            Yaml::Integer(i) => Ok(*i as f64),
            Yaml::Real(s) => s.parse::<f64>().or_else(|_| self.err("a number")),
            // OmegaConf writes some floats as strings (e.g. `1e-6` without a dot in YAML 1.1).
            Yaml::String(s) => s.parse::<f64>().or_else(|_| self.err("a number")),
            _ => self.err("a number"),
        }
    }
    fn bool(&self) -> Result<bool, Sam2Error> {
        match self.y {
            Yaml::Boolean(b) => Ok(*b),
            Yaml::String(s) if s == "True" || s == "true" => Ok(true),
            Yaml::String(s) if s == "False" || s == "false" => Ok(false),
            _ => self.err("true or false"),
        }
    }
    fn string(&self) -> Result<String, Sam2Error> {
        match self.y {
            Yaml::String(s) => Ok(s.clone()),
            _ => self.err("a string"),
        }
    }
    fn usize_list(&self) -> Result<Vec<usize>, Sam2Error> {
        match self.y {
            Yaml::Array(a) => a
                .iter()
                .enumerate()
                .map(|(i, y)| {
                    Value {
                        y,
                        path: format!("{}[{i}]", self.path),
                    }
                    .usize()
                })
                .collect(),
            _ => self.err("a list of integers"),
        }
    }
}

const T_SAM2: &[&str] = &[
    "sam2.modeling.sam2_base.SAM2Base",
    "sam2.sam2_video_predictor.SAM2VideoPredictor",
    "sam2.sam2_video_predictor.SAM2VideoPredictorVOS",
];

fn parse_model(n: &Node) -> Result<Sam2Config, Sam2Error> {
    n.target(T_SAM2)?;
    let d = Sam2Config::base_defaults_without_modules();
    let image_encoder = parse_image_encoder(&n.required("image_encoder")?.mapping()?)?;
    let memory_attention = parse_memory_attention(&n.required("memory_attention")?.mapping()?)?;
    let memory_encoder = parse_memory_encoder(&n.required("memory_encoder")?.mapping()?)?;
    let extra = match n.get("sam_mask_decoder_extra_args") {
        None => MaskDecoderExtraArgs::default(),
        Some(v) if v.is_null() => MaskDecoderExtraArgs::default(),
        Some(v) => {
            let m = v.mapping()?;
            let dd = MaskDecoderExtraArgs::default();
            let e = MaskDecoderExtraArgs {
                dynamic_multimask_via_stability: m.bool_or(
                    "dynamic_multimask_via_stability",
                    dd.dynamic_multimask_via_stability,
                )?,
                dynamic_multimask_stability_delta: m.f64_or(
                    "dynamic_multimask_stability_delta",
                    dd.dynamic_multimask_stability_delta,
                )?,
                dynamic_multimask_stability_thresh: m.f64_or(
                    "dynamic_multimask_stability_thresh",
                    dd.dynamic_multimask_stability_thresh,
                )?,
            };
            m.finish()?;
            e
        }
    };
    let cfg = Sam2Config {
        image_encoder,
        memory_attention,
        memory_encoder,
        num_maskmem: n.usize_or("num_maskmem", d.num_maskmem)?,
        image_size: n.usize_or("image_size", d.image_size)?,
        backbone_stride: n.usize_or("backbone_stride", d.backbone_stride)?,
        sigmoid_scale_for_mem_enc: n.f64_or("sigmoid_scale_for_mem_enc", 1.0)?,
        sigmoid_bias_for_mem_enc: n.f64_or("sigmoid_bias_for_mem_enc", 0.0)?,
        binarize_mask_from_pts_for_mem_enc: n
            .bool_or("binarize_mask_from_pts_for_mem_enc", false)?,
        use_mask_input_as_output_without_sam: n
            .bool_or("use_mask_input_as_output_without_sam", false)?,
        max_cond_frames_in_attn: match n.get("max_cond_frames_in_attn") {
            None => -1,
            Some(v) => v.i64()?,
        },
        directly_add_no_mem_embed: n.bool_or("directly_add_no_mem_embed", false)?,
        use_high_res_features_in_sam: n.bool_or("use_high_res_features_in_sam", false)?,
        multimask_output_in_sam: n.bool_or("multimask_output_in_sam", false)?,
        multimask_min_pt_num: n.usize_or("multimask_min_pt_num", 1)?,
        multimask_max_pt_num: n.usize_or("multimask_max_pt_num", 1)?,
        multimask_output_for_tracking: n.bool_or("multimask_output_for_tracking", false)?,
        use_multimask_token_for_obj_ptr: n.bool_or("use_multimask_token_for_obj_ptr", false)?,
        iou_prediction_use_sigmoid: n.bool_or("iou_prediction_use_sigmoid", false)?,
        memory_temporal_stride_for_eval: n.usize_or("memory_temporal_stride_for_eval", 1)?,
        non_overlap_masks_for_mem_enc: n.bool_or("non_overlap_masks_for_mem_enc", false)?,
        use_obj_ptrs_in_encoder: n.bool_or("use_obj_ptrs_in_encoder", false)?,
        max_obj_ptrs_in_encoder: n.usize_or("max_obj_ptrs_in_encoder", 16)?,
        add_tpos_enc_to_obj_ptrs: n.bool_or("add_tpos_enc_to_obj_ptrs", true)?,
        proj_tpos_enc_in_obj_ptrs: n.bool_or("proj_tpos_enc_in_obj_ptrs", false)?,
        use_signed_tpos_enc_to_obj_ptrs: n.bool_or("use_signed_tpos_enc_to_obj_ptrs", false)?,
        only_obj_ptrs_in_the_past_for_eval: n
            .bool_or("only_obj_ptrs_in_the_past_for_eval", false)?,
        pred_obj_scores: n.bool_or("pred_obj_scores", false)?,
        pred_obj_scores_mlp: n.bool_or("pred_obj_scores_mlp", false)?,
        fixed_no_obj_ptr: n.bool_or("fixed_no_obj_ptr", false)?,
        soft_no_obj_ptr: n.bool_or("soft_no_obj_ptr", false)?,
        use_mlp_for_obj_ptr_proj: n.bool_or("use_mlp_for_obj_ptr_proj", false)?,
        no_obj_embed_spatial: n.bool_or("no_obj_embed_spatial", false)?,
        sam_mask_decoder_extra_args: extra,
        compile_image_encoder: n.bool_or("compile_image_encoder", false)?,
        fill_hole_area: n.usize_or("fill_hole_area", 0)?,
        non_overlap_masks: n.bool_or("non_overlap_masks", false)?,
        clear_non_cond_mem_around_input: n.bool_or("clear_non_cond_mem_around_input", false)?,
        add_all_frames_to_correct_as_cond: n.bool_or("add_all_frames_to_correct_as_cond", false)?,
    };
    n.finish()?;
    Ok(cfg)
}

fn parse_image_encoder(n: &Node) -> Result<ImageEncoderConfig, Sam2Error> {
    n.target(&["sam2.modeling.backbones.image_encoder.ImageEncoder"])?;
    let t = n.required("trunk")?.mapping()?;
    t.target(&["sam2.modeling.backbones.hieradet.Hiera"])?;
    let d = HieraConfig::default();
    let trunk = HieraConfig {
        embed_dim: t.usize_or("embed_dim", d.embed_dim)?,
        num_heads: t.usize_or("num_heads", d.num_heads)?,
        q_pool: t.usize_or("q_pool", d.q_pool)?,
        q_stride: t.pair_or("q_stride", d.q_stride)?,
        stages: t.list_or("stages", &d.stages)?,
        dim_mul: t.f64_or("dim_mul", d.dim_mul)?,
        head_mul: t.f64_or("head_mul", d.head_mul)?,
        window_pos_embed_bkg_spatial_size: t.pair_or(
            "window_pos_embed_bkg_spatial_size",
            d.window_pos_embed_bkg_spatial_size,
        )?,
        window_spec: t.list_or("window_spec", &d.window_spec)?,
        global_att_blocks: t.list_or("global_att_blocks", &d.global_att_blocks)?,
        return_interm_layers: t.bool_or("return_interm_layers", true)?,
    };
    let drop_path = t.f64_or("drop_path_rate", 0.0)?;
    if let Some(w) = t.get("weights_path") {
        if !w.is_null() {
            return Err(Sam2Error::Config(format!(
                "{}: separate trunk weights are not supported; put them in the checkpoint",
                w.path
            )));
        }
    }
    let _ = drop_path; // stochastic depth is a training-time setting
    t.finish()?;
    let nk = n.required("neck")?.mapping()?;
    nk.target(&["sam2.modeling.backbones.image_encoder.FpnNeck"])?;
    let pe = parse_pe(&nk.required("position_encoding")?.mapping()?)?;
    let neck = FpnNeckConfig {
        position_encoding: pe,
        d_model: nk.required("d_model")?.usize()?,
        backbone_channel_list: nk.required("backbone_channel_list")?.usize_list()?,
        kernel_size: nk.usize_or("kernel_size", 1)?,
        stride: nk.usize_or("stride", 1)?,
        padding: nk.usize_or("padding", 0)?,
        fpn_interp_model: nk.string_or("fpn_interp_model", "bilinear")?,
        fuse_type: nk.string_or("fuse_type", "sum")?,
        fpn_top_down_levels: match nk.get("fpn_top_down_levels") {
            None => None,
            Some(v) if v.is_null() => None,
            Some(v) => Some(v.usize_list()?),
        },
    };
    nk.finish()?;
    let cfg = ImageEncoderConfig {
        trunk,
        neck,
        scalp: n.usize_or("scalp", 0)?,
    };
    n.finish()?;
    Ok(cfg)
}

fn parse_pe(n: &Node) -> Result<PositionEmbeddingSineConfig, Sam2Error> {
    n.target(&["sam2.modeling.position_encoding.PositionEmbeddingSine"])?;
    let num_pos_feats = n.required("num_pos_feats")?.usize()?;
    if num_pos_feats % 2 != 0 {
        return Err(Sam2Error::Config(format!(
            "{}.num_pos_feats = {num_pos_feats} must be even",
            n.path
        )));
    }
    let scale = match n.get("scale") {
        None => None,
        Some(v) if v.is_null() => None,
        Some(v) => Some(v.f64()?),
    };
    let cfg = PositionEmbeddingSineConfig {
        num_pos_feats,
        temperature: n.f64_or("temperature", 10000.0)?,
        normalize: n.bool_or("normalize", true)?,
        scale,
    };
    // Cache warm-up settings of the Python class; they do not change the values.
    let _ = n.get("warmup_cache");
    let _ = n.get("image_size");
    let _ = n.get("strides");
    if cfg.scale.is_some() && !cfg.normalize {
        return Err(Sam2Error::Config(format!(
            "{}: normalize should be True if scale is passed",
            n.path
        )));
    }
    n.finish()?;
    Ok(cfg)
}

fn parse_rope(n: &Node) -> Result<RoPEAttentionConfig, Sam2Error> {
    n.target(&["sam2.modeling.sam.transformer.RoPEAttention"])?;
    let cfg = RoPEAttentionConfig {
        rope_theta: n.f64_or("rope_theta", 10000.0)?,
        rope_k_repeat: n.bool_or("rope_k_repeat", false)?,
        feat_sizes: n.pair_or("feat_sizes", (64, 64))?,
        embedding_dim: n.required("embedding_dim")?.usize()?,
        num_heads: n.required("num_heads")?.usize()?,
        downsample_rate: n.usize_or("downsample_rate", 1)?,
        dropout: n.f64_or("dropout", 0.0)?,
        kv_in_dim: match n.get("kv_in_dim") {
            None => None,
            Some(v) if v.is_null() => None,
            Some(v) => Some(v.usize()?),
        },
    };
    n.finish()?;
    Ok(cfg)
}

fn parse_memory_attention(n: &Node) -> Result<MemoryAttentionConfig, Sam2Error> {
    n.target(&["sam2.modeling.memory_attention.MemoryAttention"])?;
    let l = n.required("layer")?.mapping()?;
    l.target(&["sam2.modeling.memory_attention.MemoryAttentionLayer"])?;
    let layer = MemoryAttentionLayerConfig {
        activation: l.required("activation")?.string()?,
        cross_attention: parse_rope(&l.required("cross_attention")?.mapping()?)?,
        d_model: l.required("d_model")?.usize()?,
        dim_feedforward: l.required("dim_feedforward")?.usize()?,
        dropout: l.required("dropout")?.f64()?,
        pos_enc_at_attn: l.required("pos_enc_at_attn")?.bool()?,
        pos_enc_at_cross_attn_keys: l.required("pos_enc_at_cross_attn_keys")?.bool()?,
        pos_enc_at_cross_attn_queries: l.required("pos_enc_at_cross_attn_queries")?.bool()?,
        self_attention: parse_rope(&l.required("self_attention")?.mapping()?)?,
    };
    l.finish()?;
    let cfg = MemoryAttentionConfig {
        d_model: n.required("d_model")?.usize()?,
        pos_enc_at_input: n.required("pos_enc_at_input")?.bool()?,
        layer,
        num_layers: n.required("num_layers")?.usize()?,
        batch_first: n.bool_or("batch_first", true)?,
    };
    n.finish()?;
    Ok(cfg)
}

fn parse_memory_encoder(n: &Node) -> Result<MemoryEncoderConfig, Sam2Error> {
    n.target(&["sam2.modeling.memory_encoder.MemoryEncoder"])?;
    let md = n.required("mask_downsampler")?.mapping()?;
    md.target(&["sam2.modeling.memory_encoder.MaskDownSampler"])?;
    let dd = MaskDownSamplerConfig::default();
    let mask_downsampler = MaskDownSamplerConfig {
        embed_dim: md.usize_or("embed_dim", dd.embed_dim)?,
        kernel_size: md.usize_or("kernel_size", dd.kernel_size)?,
        stride: md.usize_or("stride", dd.stride)?,
        padding: md.usize_or("padding", dd.padding)?,
        total_stride: md.usize_or("total_stride", dd.total_stride)?,
        activation: dd.activation.clone(),
    };
    md.finish()?;
    let f = n.required("fuser")?.mapping()?;
    f.target(&["sam2.modeling.memory_encoder.Fuser"])?;
    let l = f.required("layer")?.mapping()?;
    l.target(&["sam2.modeling.memory_encoder.CXBlock"])?;
    let layer = CXBlockConfig {
        dim: l.required("dim")?.usize()?,
        kernel_size: l.usize_or("kernel_size", 7)?,
        padding: l.usize_or("padding", 3)?,
        drop_path: l.f64_or("drop_path", 0.0)?,
        layer_scale_init_value: l.f64_or("layer_scale_init_value", 1e-6)?,
        use_dwconv: l.bool_or("use_dwconv", true)?,
    };
    l.finish()?;
    let fuser = FuserConfig {
        layer,
        num_layers: f.required("num_layers")?.usize()?,
        dim: match f.get("dim") {
            None => None,
            Some(v) if v.is_null() => None,
            Some(v) => Some(v.usize()?),
        },
        input_projection: f.bool_or("input_projection", false)?,
    };
    f.finish()?;
    if fuser.input_projection && fuser.dim.is_none() {
        return Err(Sam2Error::Config(
            "memory_encoder.fuser: input_projection needs dim".into(),
        ));
    }
    let cfg = MemoryEncoderConfig {
        out_dim: n.required("out_dim")?.usize()?,
        mask_downsampler,
        fuser,
        position_encoding: parse_pe(&n.required("position_encoding")?.mapping()?)?,
        in_dim: n.usize_or("in_dim", 256)?,
    };
    n.finish()?;
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY_YAML: &str = include_str!("../tests/data/sam2.1_hiera_t.yaml");

    #[test]
    fn official_tiny_yaml_equals_the_tiny_preset() {
        let parsed = Sam2Config::from_yaml_str(TINY_YAML).unwrap();
        assert_eq!(parsed, Sam2Config::preset("tiny").unwrap());
    }

    #[test]
    fn presets_validate_and_differ() {
        for name in PRESET_NAMES {
            let c = Sam2Config::preset(name).unwrap();
            c.validate().unwrap();
        }
        let l = Sam2Config::preset("large").unwrap();
        assert_eq!(l.image_encoder.trunk.window_spec, vec![8, 4, 16, 8]);
        assert_eq!(
            l.image_encoder.neck.backbone_channel_list,
            vec![1152, 576, 288, 144]
        );
        assert!(Sam2Config::preset("huge").is_err());
    }

    #[test]
    fn absent_fields_take_python_defaults() {
        // Dropping `num_maskmem` and `image_size` from the model node: SAM2Base's defaults.
        let text: String = TINY_YAML
            .lines()
            .filter(|l| !l.starts_with("  num_maskmem") && !l.starts_with("  image_size"))
            .map(|l| format!("{l}\n"))
            .collect();
        let c = Sam2Config::from_yaml_str(&text).unwrap();
        assert_eq!(c.num_maskmem, 7);
        assert_eq!(c.image_size, 512);
    }

    #[test]
    fn bad_configs_name_the_key() {
        let unknown = TINY_YAML.replace("  num_maskmem: 7", "  num_maskmem: 7\n  num_maskmemm: 3");
        let e = Sam2Config::from_yaml_str(&unknown).unwrap_err().to_string();
        assert!(e.contains("model.num_maskmemm"), "{e}");
        let wrong_type = TINY_YAML.replace("  image_size: 1024", "  image_size: big");
        let e = Sam2Config::from_yaml_str(&wrong_type)
            .unwrap_err()
            .to_string();
        assert!(e.contains("model.image_size"), "{e}");
        let target = TINY_YAML.replace(
            "sam2.modeling.backbones.hieradet.Hiera",
            "sam2.modeling.backbones.vit.ViT",
        );
        let e = Sam2Config::from_yaml_str(&target).unwrap_err().to_string();
        assert!(e.contains("model.image_encoder.trunk._target_"), "{e}");
        let e = Sam2Config::from_yaml_str("model: [1, 2")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not valid YAML"), "{e}");
    }
}
