//! Parity with the official SAM2 code on the committed fixtures
//! (`tests/fixtures/<name>/`, made by `tools/sam2-reference/make_fixtures.py`; keys described in
//! `tools/sam2-reference/FIXTURES.md`): module by module with the reference's own inputs, and
//! end to end through the predictor in both modes.
//!
//! Tolerances: f32 results of a faithful port agree with PyTorch to ~1e-5 here (1 vs 2 torch
//! threads already differ by 2e-5); the checks use 1e-4 absolute, scaled by the magnitude of
//! the reference values where those are large (upsampled logits reach a few hundred).
//! Memory features are compared after the bf16 rounding the predictor applies, where one
//! last-bit difference before rounding can move a value by one bf16 step: 2^-7 relative.

#![allow(clippy::needless_range_loop)] // frame loops index several per-frame arrays at once

use candle_core::{DType, Device, Module, Tensor};
use gallop_sam2::load::expected_keys;
use gallop_sam2::predict::{self, Mode};
use gallop_sam2::{
    Checkpoint, FrameFeatures, ObjectTracker, PointInputs, Sam2Base, Sam2Config, TrackerOptions,
};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

struct Fixture {
    dir: PathBuf,
    model: Arc<Sam2Base>,
    golden: HashMap<String, Tensor>,
    frames: Tensor,
}

impl Fixture {
    fn load(name: &str) -> Fixture {
        let dir = fixtures().join(name);
        let cfg = Sam2Config::from_yaml_file(&dir.join("config.yaml")).unwrap();
        let ck = Checkpoint::open(&dir.join("weights.safetensors")).unwrap();
        let model = Arc::new(Sam2Base::from_checkpoint(&cfg, &ck, &Device::Cpu).unwrap());
        let golden = Tensor::read_npz(dir.join("golden.npz"))
            .unwrap()
            .into_iter()
            .collect();
        let frames = predict::read_frames(&dir.join("frames.npy"), cfg.image_size).unwrap();
        Fixture {
            dir,
            model,
            golden,
            frames,
        }
    }

    fn g(&self, key: &str) -> Tensor {
        self.golden
            .get(key)
            .unwrap_or_else(|| panic!("golden.npz has no key {key}"))
            .to_dtype(DType::F32)
            .unwrap()
    }

    fn frame(&self, t: usize) -> Tensor {
        self.frames.get(t).unwrap().unsqueeze(0).unwrap()
    }

    fn prompts(&self) -> Vec<predict::PromptEntry> {
        predict::read_prompts(
            &self.dir.join("prompts.json"),
            self.frames.dim(0).unwrap(),
            self.model.cfg.image_size,
        )
        .unwrap()
    }
}

/// Largest absolute difference between two tensors of the same element count (compared
/// flattened, in f32): the measure of every parity check against the reference.
fn max_abs_diff(a: &Tensor, b: &Tensor) -> candle_core::Result<f32> {
    let a = a.to_dtype(DType::F32)?.flatten_all()?;
    let b = b.to_dtype(DType::F32)?.flatten_all()?;
    (a - b)?.abs()?.max_all()?.to_scalar::<f32>()
}

fn squeeze_ones(d: &[usize]) -> Vec<usize> {
    d.iter().copied().filter(|&x| x != 1).collect()
}

/// Max |got - want|, after checking the shapes agree up to size-1 dimensions.
fn max_abs(got: &Tensor, want: &Tensor) -> f32 {
    assert_eq!(
        squeeze_ones(got.dims()),
        squeeze_ones(want.dims()),
        "shape {:?} vs reference {:?}",
        got.dims(),
        want.dims()
    );
    max_abs_diff(got, want).unwrap()
}

fn max_val(t: &Tensor) -> f32 {
    t.abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

/// Asserts `got` matches the reference within 1e-4 x max(1, |reference|_max); prints the error.
fn check(label: &str, got: &Tensor, want: &Tensor) -> f32 {
    let e = max_abs(got, want);
    let tol = 1e-4 * max_val(want).max(1.0);
    println!("{label:<44} max |err| = {e:.3e} (tol {tol:.1e})");
    assert!(e <= tol, "{label}: max abs error {e} > {tol}");
    e
}

/// Asserts max |got - want| <= `tol` (an explained bound); prints the error.
fn check_abs(label: &str, got: &Tensor, want: &Tensor, tol: f32) -> f32 {
    let e = max_abs(got, want);
    println!("{label:<44} max |err| = {e:.3e} (bound {tol:.1e})");
    assert!(e <= tol, "{label}: max abs error {e} > {tol}");
    e
}

/// Memory features: after bf16 rounding, within one bf16 step (2^-7 relative to each value).
fn check_bf16(label: &str, got: &Tensor, want: &Tensor) {
    let a = got.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let b = want.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(a.len(), b.len(), "{label}: sizes");
    let mut worst = 0f32;
    for (x, y) in a.iter().zip(&b) {
        let rel = (x - y).abs() / y.abs().max(1e-6);
        if (x - y).abs() > 1e-6 {
            worst = worst.max(rel);
        }
    }
    println!(
        "{label:<44} max rel err = {worst:.3e} (tol {:.1e})",
        1.0 / 128.0
    );
    assert!(worst <= 1.0 / 128.0, "{label}: relative error {worst}");
}

#[test]
fn config_yaml_of_each_fixture_parses_with_its_overrides() {
    let t = Sam2Config::from_yaml_file(&fixtures().join("tiny_layout/config.yaml")).unwrap();
    assert_eq!(t.image_size, 192);
    assert_eq!(
        t.image_encoder.trunk.window_spec,
        vec![8, 4, 14, 7],
        "class default"
    );
    assert_eq!(t.image_encoder.trunk.stages, vec![1, 2, 7, 2]);
    let m = Sam2Config::from_yaml_file(&fixtures().join("multi_object/config.yaml")).unwrap();
    assert_eq!(m.max_obj_ptrs_in_encoder, 6);
    assert!(
        m.sam_mask_decoder_extra_args
            .dynamic_multimask_via_stability
    );
    assert!(m.binarize_mask_from_pts_for_mem_enc);
    assert_eq!(m.memory_attention.num_layers, 2);
}

fn read_keys(file: &str) -> std::collections::BTreeMap<String, Vec<usize>> {
    let text = std::fs::read_to_string(fixtures().join(file)).unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let (k, s) = l.split_once('\t').unwrap();
            let shape = s.split(',').map(|d| d.parse().unwrap()).collect();
            (k.to_string(), shape)
        })
        .collect()
}

#[test]
fn presets_expect_exactly_the_official_keys_and_shapes() {
    for (preset, file) in [
        ("tiny", "sam2.1_hiera_tiny.keys.txt"),
        ("small", "sam2.1_hiera_small.keys.txt"),
        ("base_plus", "sam2.1_hiera_base_plus.keys.txt"),
        ("large", "sam2.1_hiera_large.keys.txt"),
    ] {
        let want = read_keys(file);
        let got = expected_keys(&Sam2Config::preset(preset).unwrap()).unwrap();
        let missing: Vec<_> = want.keys().filter(|k| !got.contains_key(*k)).collect();
        let extra: Vec<_> = got.keys().filter(|k| !want.contains_key(*k)).collect();
        assert!(missing.is_empty(), "{preset}: keys not built: {missing:?}");
        assert!(
            extra.is_empty(),
            "{preset}: keys not in the official model: {extra:?}"
        );
        for (k, s) in &want {
            assert_eq!(&got[k], s, "{preset}: shape of {k}");
        }
        println!("{preset}: {} keys match", want.len());
    }
}

#[test]
fn image_encoder_matches_module_by_module() {
    for name in ["tiny_layout", "multi_object"] {
        let f = Fixture::load(name);
        let trunk = &f.model.image_encoder.trunk;
        let x = f.frame(0);
        let pe = trunk
            .pos_embed_for((x.dim(2).unwrap() / 4, x.dim(3).unwrap() / 4))
            .unwrap();
        check(
            &format!("{name} pos_embed (bicubic)"),
            &pe,
            &f.g("pos_embed"),
        );
        let patch = trunk.patch_embed.forward(&x).unwrap();
        check(
            &format!("{name} f0.patch_embed"),
            &patch,
            &f.g("f0.patch_embed"),
        );
        // Each block fed the reference's own input.
        let mut input = (patch.broadcast_add(&pe)).unwrap();
        for (j, blk) in trunk.blocks.iter().enumerate() {
            let want = f.g(&format!("f0.block.{j}"));
            let got = blk.forward(&input).unwrap();
            check(&format!("{name} f0.block.{j}"), &got, &want);
            input = want.unsqueeze(0).unwrap();
        }
        for t in 0..2 {
            let feats_trunk = trunk.forward(&f.frame(t)).unwrap();
            for (i, ft) in feats_trunk.iter().enumerate() {
                check(
                    &format!("{name} f{t}.trunk.{i}"),
                    ft,
                    &f.g(&format!("f{t}.trunk.{i}")),
                );
            }
            // Neck from the reference trunk outputs.
            let ref_trunk: Vec<Tensor> = (0..feats_trunk.len())
                .map(|i| f.g(&format!("f{t}.trunk.{i}")).unsqueeze(0).unwrap())
                .collect();
            let (fpn, pos) = f.model.image_encoder.neck.forward(&ref_trunk).unwrap();
            for (l, x) in fpn.iter().enumerate() {
                check(
                    &format!("{name} f{t}.fpn.{l}"),
                    x,
                    &f.g(&format!("f{t}.fpn.{l}")),
                );
                check(
                    &format!("{name} pos.{l}"),
                    &pos[l],
                    &f.g(&format!("pos.{l}")),
                );
            }
            // Through conv_s0 / conv_s1 composed with the neck laterals (every official
            // config allows it), which the trunk-to-decoder path then uses.
            assert!(f.model.high_res_direct.is_some(), "{name}");
            let feats = f.model.forward_image(&f.frame(t)).unwrap();
            let (s0, s1) = feats.high_res.as_ref().unwrap();
            check(
                &format!("{name} f{t}.feat_s0"),
                s0,
                &f.g(&format!("f{t}.feat_s0")),
            );
            check(
                &format!("{name} f{t}.feat_s1"),
                s1,
                &f.g(&format!("f{t}.feat_s1")),
            );
        }
        check(
            &format!("{name} image_pe"),
            f.model.sam_prompt_encoder.get_dense_pe(),
            &f.g("image_pe"),
        );
    }
}

fn golden_features(f: &Fixture, t: usize) -> FrameFeatures {
    let n = f.model.image_encoder.neck.convs.len() - f.model.image_encoder.scalp;
    FrameFeatures {
        vision_feats: f.g(&format!("f{t}.fpn.{}", n - 1)).unsqueeze(0).unwrap(),
        vision_pos: f.g(&format!("pos.{}", n - 1)).unsqueeze(0).unwrap(),
        high_res: Some((
            f.g(&format!("f{t}.feat_s0")).unsqueeze(0).unwrap(),
            f.g(&format!("f{t}.feat_s1")).unsqueeze(0).unwrap(),
        )),
    }
}

fn first_prompt(f: &Fixture, obj: i64) -> PointInputs {
    let p = f
        .prompts()
        .into_iter()
        .find(|p| p.obj == obj && p.frame == 0)
        .unwrap();
    PointInputs {
        coords: p.points,
        labels: p.labels,
    }
}

fn objects(name: &str) -> Vec<i64> {
    if name == "tiny_layout" {
        vec![1]
    } else {
        vec![1, 2, 5]
    }
}

#[test]
fn prompt_encoder_decoder_and_memory_encoder_match_on_the_prompted_frame() {
    for name in ["tiny_layout", "multi_object"] {
        let f = Fixture::load(name);
        let m = &f.model;
        let feats = golden_features(&f, 0);
        for obj in objects(name) {
            let k = |s: &str| format!("f0.obj{obj}.{s}");
            let against =
                |key: &str, got: &Tensor| check(&format!("{name} {}", k(key)), got, &f.g(&k(key)));
            let pts = first_prompt(&f, obj);
            let (sparse, dense) = m
                .sam_prompt_encoder
                .forward(Some((&pts.coords, &pts.labels)), None, None)
                .unwrap();
            against("sparse", &sparse);
            against("dense", &dense);
            // Decoder from the reference's conditioned features.
            let pix = f.g(&k("pix_feat_with_mem")).unsqueeze(0).unwrap();
            let want_pix = feats
                .vision_feats
                .broadcast_add(&m.no_mem_embed.reshape((1, (), 1, 1)).unwrap())
                .unwrap();
            against("pix_feat_with_mem", &want_pix);
            let multimask = m.use_multimask(true, Some(&pts));
            assert_eq!(
                multimask,
                f.g(&k("dec.multimask"))
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()[0]
                    == 1.0
            );
            let hr = feats.high_res.as_ref().map(|(a, b)| (a, b));
            let sam = m
                .forward_sam_heads(&pix, Some(&pts), None, hr, multimask)
                .unwrap();
            let d = &sam.decoder;
            for (i, (q, kk)) in d.raw.layers.iter().enumerate() {
                against(&format!("dec.layer.{i}.queries"), q);
                against(&format!("dec.layer.{i}.keys"), kk);
            }
            against("dec.hs", &d.raw.hs);
            against("dec.src", &d.raw.src);
            against("dec.upscaled", &d.raw.upscaled);
            against("dec.all_masks", &d.raw.masks);
            against("dec.all_iou", &d.raw.iou_pred);
            against("dec.masks", &d.masks);
            against("dec.iou", &d.iou_pred);
            against("dec.tokens", &d.sam_tokens_out);
            against("dec.score", &d.object_score_logits);
            against("lowres_multimasks", &sam.low_res_multimasks);
            against("ious", &sam.ious);
            against("lowres", &sam.low_res_masks);
            against("hires", &sam.high_res_masks);
            against("obj_ptr", &sam.obj_ptr);
            // Memory encoder from the reference's high-res mask (prompted frame: from points).
            let hires = f
                .g(&k("hires"))
                .reshape((1, 1, m.cfg.image_size, m.cfg.image_size))
                .unwrap();
            let score = f
                .g(&k("dec.score"))
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()[0];
            let (features, enc) = m.encode_new_memory(&feats, &hires, score, true).unwrap();
            against("mem.mask_ds", &enc.mask_ds);
            against("mem.pix_proj", &enc.pix_proj);
            against("mem.fused", &enc.fused);
            against("mem.out", &enc.vision_features);
            against("mem.pos", &enc.vision_pos_enc);
            against("mem.features", &features);
        }
    }
}

#[test]
fn memory_attention_matches_with_the_reference_memory() {
    for name in ["tiny_layout", "multi_object"] {
        let f = Fixture::load(name);
        let m = &f.model;
        for obj in objects(name) {
            let k = |s: &str| format!("f1.obj{obj}.{s}");
            let against =
                |key: &str, got: &Tensor| check(&format!("{name} {}", k(key)), got, &f.g(&k(key)));
            let curr = f.g(&k("memattn.curr")).unsqueeze(0).unwrap();
            let curr_pos = f.g(&k("memattn.curr_pos")).unsqueeze(0).unwrap();
            let memory = f.g(&k("memattn.memory")).unsqueeze(0).unwrap();
            let memory_pos = f.g(&k("memattn.memory_pos")).unsqueeze(0).unwrap();
            let nptr = f
                .g(&k("memattn.num_obj_ptr_tokens"))
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()[0] as usize;
            let (out, layers) = m
                .memory_attention
                .forward(&curr, &memory, &curr_pos, &memory_pos, nptr)
                .unwrap();
            for (i, l) in layers.iter().enumerate() {
                against(&format!("memattn.layer.{i}"), l);
            }
            let (_, c, h, w) = f
                .g(&k("pix_feat_with_mem"))
                .unsqueeze(0)
                .unwrap()
                .dims4()
                .unwrap();
            let pix = out.transpose(1, 2).unwrap().reshape((1, c, h, w)).unwrap();
            against("pix_feat_with_mem", &pix);
        }
    }
}

/// The official flow with intermediates: all prompts first, then frames 0 and 1.
#[test]
fn tracking_step_matches_on_the_first_tracked_frame() {
    for name in ["tiny_layout", "multi_object"] {
        let f = Fixture::load(name);
        let m = &f.model;
        let t_len = f.frames.dim(0).unwrap();
        let prompts = f.prompts();
        for obj in objects(name) {
            let mut tr = ObjectTracker::new(
                m.clone(),
                TrackerOptions {
                    num_frames: Some(t_len),
                    ..TrackerOptions::default()
                },
            )
            .unwrap();
            for p in prompts.iter().filter(|p| p.obj == obj) {
                let feats = m.forward_image(&f.frame(p.frame)).unwrap();
                let pts = PointInputs {
                    coords: p.points.clone(),
                    labels: p.labels.clone(),
                };
                tr.add_points(p.frame, &feats, pts).unwrap();
            }
            let f0 = m.forward_image(&f.frame(0)).unwrap();
            let r0 = tr.track(0, &f0).unwrap();
            check(
                &format!("{name} obj{obj} frame 0 pred_masks"),
                &r0.pred_masks,
                &f.g(&format!("f0.obj{obj}.lowres")),
            );
            check_bf16(
                &format!("{name} obj{obj} frame 0 maskmem (bf16)"),
                r0.maskmem_features.as_ref().unwrap(),
                &f.g(&format!("maskmem{obj}")).get(0).unwrap(),
            );
            let f1 = m.forward_image(&f.frame(1)).unwrap();
            let (r1, detail) = tr.track_detailed(1, &f1).unwrap();
            let d = detail.unwrap();
            let k = |s: &str| format!("f1.obj{obj}.{s}");
            let against =
                |key: &str, got: &Tensor| check(&format!("{name} {}", k(key)), got, &f.g(&k(key)));
            let mi = d.memory_inputs.as_ref().unwrap();
            let nptr = f
                .g(&k("memattn.num_obj_ptr_tokens"))
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()[0] as usize;
            assert_eq!(
                mi.num_obj_ptr_tokens, nptr,
                "{name} obj{obj}: pointer tokens"
            );
            // The stored memory is bf16-rounded on both sides: compare with the bf16 tolerance.
            check_bf16(
                &format!("{name} {}", k("memattn.memory")),
                &mi.memory,
                &f.g(&k("memattn.memory")),
            );
            against("memattn.memory_pos", &mi.memory_pos);
            // Downstream of the stored (bf16) memory: in tiny_layout one memory value of frame 0
            // sits on a bf16 rounding boundary and rounds one step apart (see
            // `stored_memory_differs_from_the_reference_by_at_most_one_bf16_step`); with the
            // reference's memory the same step matches to 2.5e-5
            // (`memory_attention_matches_with_the_reference_memory`). Bounds: what that one
            // step moves, measured.
            let (b_pix, b_mask) = if name == "tiny_layout" {
                (3e-2, 2e-2)
            } else {
                (1e-4, 2e-4)
            };
            check_abs(
                &format!("{name} {}", k("pix_feat_with_mem")),
                &d.pix_feat_with_mem,
                &f.g(&k("pix_feat_with_mem")),
                b_pix,
            );
            check_abs(
                &format!("{name} {}", k("dec.masks")),
                &d.sam.decoder.masks,
                &f.g(&k("dec.masks")),
                b_mask,
            );
            check_abs(
                &format!("{name} {}", k("lowres")),
                &r1.pred_masks,
                &f.g(&k("lowres")),
                b_mask,
            );
            check_abs(
                &format!("{name} {}", k("obj_ptr")),
                &r1.obj_ptr,
                &f.g(&k("obj_ptr")),
                b_pix,
            );
            let enc = d.memory_encoder.as_ref().unwrap();
            check_abs(
                &format!("{name} {}", k("mem.out")),
                &enc.vision_features,
                &f.g(&k("mem.out")),
                10.0 * b_mask,
            );
            check_abs(
                &format!("{name} {}", k("mem.features")),
                d.maskmem_features.as_ref().unwrap(),
                &f.g(&k("mem.features")),
                10.0 * b_mask,
            );
        }
    }
}

/// End-to-end bounds on the mask logits and object scores (absolute).
///
/// multi_object: 2.5e-4 on logits of magnitude 70-90 (3e-6 relative); frames 0-8 stay under
/// 6e-5, frames 9-11 of objects 1 and 5 reach 2e-4 after a bf16 step in a stored memory.
/// tiny_layout: one memory value of frame 0 rounds to the neighbouring bf16 value (the
/// reference's own rounding of a value on a boundary; see
/// `stored_memory_differs_from_the_reference_by_at_most_one_bf16_step`), which moves the
/// logits of frames 1-2 (magnitude ~28) by up to 1e-2; with the reference memory the step
/// matches to 2.5e-5.
fn end_to_end(name: &str, mode: Mode, prefix: &str) {
    let (b_mask, b_score) = if name == "tiny_layout" {
        (2e-2, 5e-4)
    } else {
        (2.5e-4, 5e-5)
    };
    let f = Fixture::load(name);
    let outs = predict::run(&f.model, &f.frames, &f.prompts(), mode, |_, _| {}).unwrap();
    assert_eq!(outs.len(), objects(name).len());
    for o in &outs {
        let want = f.g(&format!("{prefix}obj{}", o.obj));
        check_abs(
            &format!("{name} {prefix}obj{} (all frames)", o.obj),
            &o.masks,
            &want,
            b_mask,
        );
        let s = Tensor::new(o.scores.as_slice(), &Device::Cpu).unwrap();
        check_abs(
            &format!("{name} {prefix}score{}", o.obj),
            &s,
            &f.g(&format!("{prefix}score{}", o.obj)),
            b_score,
        );
        // Presence decisions (score sign) and -1024 frames agree exactly.
        let ws = f
            .g(&format!("{prefix}score{}", o.obj))
            .to_vec1::<f32>()
            .unwrap();
        for (t, (a, b)) in o.scores.iter().zip(&ws).enumerate() {
            assert_eq!(
                *a > 0.0,
                *b > 0.0,
                "{name} {prefix}obj{} frame {t}: presence",
                o.obj
            );
        }
    }
}

#[test]
fn stored_memory_differs_from_the_reference_by_at_most_one_bf16_step() {
    for name in ["tiny_layout", "multi_object"] {
        let f = Fixture::load(name);
        let t_len = f.frames.dim(0).unwrap();
        let prompts = f.prompts();
        for obj in objects(name) {
            let mut tr = ObjectTracker::new(
                f.model.clone(),
                TrackerOptions {
                    num_frames: Some(t_len),
                    ..TrackerOptions::default()
                },
            )
            .unwrap();
            for p in prompts.iter().filter(|p| p.obj == obj) {
                let feats = f.model.forward_image(&f.frame(p.frame)).unwrap();
                tr.add_points(
                    p.frame,
                    &feats,
                    PointInputs {
                        coords: p.points.clone(),
                        labels: p.labels.clone(),
                    },
                )
                .unwrap();
            }
            let want = f.g(&format!("maskmem{obj}"));
            let iscond = f.g(&format!("iscond{obj}")).to_vec1::<f32>().unwrap();
            let (mut equal, mut one_step) = (0usize, 0usize);
            for t in 0..t_len {
                let feats = f.model.forward_image(&f.frame(t)).unwrap();
                let r = tr.track(t, &feats).unwrap();
                assert_eq!(
                    r.is_cond,
                    iscond[t] == 1.0,
                    "{name} obj{obj} frame {t}: conditioning"
                );
                // Prompted frames read no stored memory: their memory is computed from f32
                // values that agree to ~1e-5, so after rounding each value is identical or one
                // bf16 step away. Later frames read memory and are covered end to end.
                if !r.is_cond {
                    continue;
                }
                let a = r
                    .maskmem_features
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap();
                let b = want
                    .get(t)
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap();
                for (x, y) in a.iter().zip(&b) {
                    if x == y {
                        equal += 1;
                    } else {
                        // Adjacent bf16 values: the f32 bit patterns differ by 2^16.
                        let d = (x.to_bits() as i64 - y.to_bits() as i64).abs();
                        assert_eq!(
                            d,
                            1 << 16,
                            "{name} obj{obj} frame {t}: {x} vs {y} is more than one bf16 step"
                        );
                        one_step += 1;
                    }
                }
            }
            println!(
                "{name} obj{obj}: {equal} memory values identical, {one_step} one bf16 step apart"
            );
            assert!(
                one_step * 100 <= equal + one_step,
                "{name} obj{obj}: more than 1% rounding differences"
            );
        }
    }
}

#[test]
fn official_mode_matches_propagate_in_video_on_tiny_layout() {
    end_to_end("tiny_layout", Mode::Official, "");
}

#[test]
fn official_mode_matches_propagate_in_video_on_multi_object() {
    end_to_end("multi_object", Mode::Official, "");
}

#[test]
fn streaming_mode_matches_the_causal_reference_run() {
    end_to_end("tiny_layout", Mode::Streaming, "stream.");
    end_to_end("multi_object", Mode::Streaming, "stream.");
}

#[test]
fn pt_and_safetensors_checkpoints_load_the_same_tensors() {
    let dir = fixtures().join("multi_object");
    let pt = Checkpoint::open(&dir.join("weights.pt")).unwrap();
    let st = Checkpoint::open(&dir.join("weights.safetensors")).unwrap();
    assert_eq!(pt.shapes(), st.shapes());
    let cfg = Sam2Config::from_yaml_file(&dir.join("config.yaml")).unwrap();
    let a = Sam2Base::from_checkpoint(&cfg, &pt, &Device::Cpu).unwrap();
    let b = Sam2Base::from_checkpoint(&cfg, &st, &Device::Cpu).unwrap();
    let d = max_abs(&a.maskmem_tpos_enc, &b.maskmem_tpos_enc)
        + max_abs(
            &a.image_encoder.trunk.pos_embed,
            &b.image_encoder.trunk.pos_embed,
        )
        + max_abs(
            &a.sam_mask_decoder.mask_tokens,
            &b.sam_mask_decoder.mask_tokens,
        );
    assert_eq!(d, 0.0);
}
