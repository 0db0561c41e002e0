//! The official sam2.1 model sizes and the `SAM2Base` defaults every config starts from.

use super::{
    CXBlockConfig, FpnNeckConfig, FuserConfig, HieraConfig, ImageEncoderConfig,
    MaskDecoderExtraArgs, MaskDownSamplerConfig, MemoryAttentionConfig, MemoryAttentionLayerConfig,
    MemoryEncoderConfig, PositionEmbeddingSineConfig, RoPEAttentionConfig, Sam2Config,
    PRESET_NAMES,
};
use crate::error::Sam2Error;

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
                    return Err(Sam2Error::UnknownPreset {
                        name: other.to_string(),
                        expected: PRESET_NAMES,
                    })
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
    pub(super) fn base_defaults_without_modules() -> Self {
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
}
