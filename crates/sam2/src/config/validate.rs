//! The checks the Python constructors assert on, and the ones this port needs.

use super::Sam2Config;
use crate::error::Sam2Error;

impl Sam2Config {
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
        let trunk_channels = t.channel_list();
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
}
