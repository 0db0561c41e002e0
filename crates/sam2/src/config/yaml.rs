//! Reading official-format configs: the YAML `OmegaConf.to_yaml` writes after Hydra resolved
//! it, walked node by node by `_target_` (see the module doc of `config`).

use super::{
    CXBlockConfig, FpnNeckConfig, FuserConfig, HieraConfig, ImageEncoderConfig,
    MaskDecoderExtraArgs, MaskDownSamplerConfig, MemoryAttentionConfig, MemoryAttentionLayerConfig,
    MemoryEncoderConfig, PositionEmbeddingSineConfig, RoPEAttentionConfig, Sam2Config,
};
use crate::error::Sam2Error;
use std::path::Path;
use yaml_rust2::{Yaml, YamlLoader};

impl Sam2Config {
    /// Reads an official-format config file (see the module doc).
    pub fn from_yaml_file(path: &Path) -> Result<Self, Sam2Error> {
        let text = std::fs::read_to_string(path).map_err(|source| Sam2Error::Read {
            path: path.to_path_buf(),
            source,
        })?;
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
}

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
