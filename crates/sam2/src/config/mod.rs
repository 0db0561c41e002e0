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

/// `sam2.modeling.sam2_base.SAM2Base` plus the fields of `SAM2VideoPredictor`: each field is
/// the constructor argument of that name (same meaning, same default).
#[derive(Debug, Clone, PartialEq)]
pub struct Sam2Config {
    /// Hiera trunk and FPN neck.
    pub image_encoder: ImageEncoderConfig,
    /// Attention of the current frame to the memory bank.
    pub memory_attention: MemoryAttentionConfig,
    /// Encoder of a frame's mask and features into a memory.
    pub memory_encoder: MemoryEncoderConfig,
    /// Spatial memories attended to: the conditioning frames plus `num_maskmem - 1` recent
    /// frames (the number of temporal encodings).
    pub num_maskmem: usize,
    /// Model input side, px (frames are resized to `image_size x image_size`).
    pub image_size: usize,
    /// Input pixels per feature of the lowest-resolution level the decoder reads.
    pub backbone_stride: usize,
    /// Scale of the mask's sigmoid before the memory encoder.
    pub sigmoid_scale_for_mem_enc: f64,
    /// Bias added to the mask's sigmoid before the memory encoder.
    pub sigmoid_bias_for_mem_enc: f64,
    /// Binarise (> 0) the masks of prompted frames for the memory encoder instead of the sigmoid.
    pub binarize_mask_from_pts_for_mem_enc: bool,
    /// Use a mask input directly as the output, without the SAM heads.
    pub use_mask_input_as_output_without_sam: bool,
    /// Conditioning frames attended to, closest first (-1 = all).
    pub max_cond_frames_in_attn: i64,
    /// Add `no_mem_embed` to the features of an initial conditioning frame instead of
    /// attending to it as a memory.
    pub directly_add_no_mem_embed: bool,
    /// Feed the trunk's two highest-resolution levels to the mask decoder.
    pub use_high_res_features_in_sam: bool,
    /// Predict several candidate masks (and keep the best) on frames with few points.
    pub multimask_output_in_sam: bool,
    /// Fewest points for a multimask prediction.
    pub multimask_min_pt_num: usize,
    /// Most points for a multimask prediction.
    pub multimask_max_pt_num: usize,
    /// Multimask predictions on tracked frames too (not only on initial conditioning frames).
    pub multimask_output_for_tracking: bool,
    /// Take the object pointer from the selected multimask token.
    pub use_multimask_token_for_obj_ptr: bool,
    /// Sigmoid on the IoU head's output.
    pub iou_prediction_use_sigmoid: bool,
    /// Frame stride between the recent memories at evaluation.
    pub memory_temporal_stride_for_eval: usize,
    /// Non-overlapping object masks before the memory encoder (not implemented: must be false).
    pub non_overlap_masks_for_mem_enc: bool,
    /// Attend to object pointers as well as spatial memories.
    pub use_obj_ptrs_in_encoder: bool,
    /// Object pointers attended to (conditioning frames plus the last frames).
    pub max_obj_ptrs_in_encoder: usize,
    /// Add a temporal position encoding to the object pointers.
    pub add_tpos_enc_to_obj_ptrs: bool,
    /// Project that encoding with a linear layer (`obj_ptr_tpos_proj`).
    pub proj_tpos_enc_in_obj_ptrs: bool,
    /// Signed frame offsets in that encoding (future frames negative).
    pub use_signed_tpos_enc_to_obj_ptrs: bool,
    /// Only object pointers of past frames at evaluation.
    pub only_obj_ptrs_in_the_past_for_eval: bool,
    /// Predict an object score (is the object in the frame).
    pub pred_obj_scores: bool,
    /// An MLP (not a linear layer) for the object score head.
    pub pred_obj_scores_mlp: bool,
    /// An absent object's pointer is the learnt `no_obj_ptr` alone (else `no_obj_ptr` is added
    /// to the predicted pointer).
    pub fixed_no_obj_ptr: bool,
    /// Blend the pointer with `no_obj_ptr` by the score's sigmoid instead of a hard switch.
    pub soft_no_obj_ptr: bool,
    /// A 3-layer MLP (not a linear layer) for the object pointer projection.
    pub use_mlp_for_obj_ptr_proj: bool,
    /// Add the learnt `no_obj_embed_spatial` to the memory of a frame without the object.
    pub no_obj_embed_spatial: bool,
    /// Options of the mask decoder.
    pub sam_mask_decoder_extra_args: MaskDecoderExtraArgs,
    /// `torch.compile` the image encoder (no effect here).
    pub compile_image_encoder: bool,
    /// `SAM2VideoPredictor`: fill background holes up to this many low-resolution pixels in
    /// output masks (0 = off).
    pub fill_hole_area: usize,
    /// `SAM2VideoPredictor`: non-overlapping masks across objects (not implemented: must be
    /// false).
    pub non_overlap_masks: bool,
    /// `SAM2VideoPredictor`: drop memories around a corrected frame (not implemented: must be
    /// false).
    pub clear_non_cond_mem_around_input: bool,
    /// `SAM2VideoPredictor`: store every corrected frame as a conditioning frame.
    pub add_all_frames_to_correct_as_cond: bool,
}

/// The official sam2.1 model sizes.
pub const PRESET_NAMES: &[&str] = &["tiny", "small", "base_plus", "large"];

impl HieraConfig {
    /// Output channels of every stage, lowest resolution first (`Hiera.channel_list`).
    pub fn channel_list(&self) -> Vec<usize> {
        let mut dims = Vec::with_capacity(self.stages.len());
        let mut d = self.embed_dim;
        for i in 0..self.stages.len() {
            if i > 0 {
                d = (d as f64 * self.dim_mul) as usize;
            }
            dims.push(d);
        }
        dims.reverse();
        dims
    }
}

impl Sam2Config {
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

mod presets;
mod validate;
mod yaml;

#[cfg(test)]
mod tests {
    use super::*;

    const TINY_YAML: &str = include_str!("../../tests/data/sam2.1_hiera_t.yaml");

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
