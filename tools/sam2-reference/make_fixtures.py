#!/usr/bin/env python3
"""Make SAM2 parity fixtures for crates/sam2 from the official PyTorch code.

Never run by CI. Needs the venv described in README.md (torch + the PyPI `sam2==1.1.0` package,
which is the official facebookresearch/sam2 code at commit 2b90b9f).

What it does, per fixture (see FIXTURES.md for every file and key):
  * builds the official model from configs/sam2.1/sam2.1_hiera_t.yaml with Hydra `++` overrides
    (small width / image size; the predictor class the official builder uses; fill_hole_area=0;
    no CUDA extension needed), seeded;
  * perturbs EVERY state-dict tensor deterministically (a quarter of them are constant under the
    default init -- zero position embeddings, 1e-6 layer scales, LayerNorm 1/0 -- and would leave
    code paths untested) and adds a per-fixture bias to the object-score head, which decides
    presence (with the plain default init the score is negative and every mask becomes -1024;
    here multi_object is present everywhere, tiny_layout absent on frame 0 and present after);
  * renders a synthetic clip (thin dark moving curves on a sky), normalises it like
    sam2.utils.misc.load_video_frames does, and runs the official SAM2VideoPredictor twice:
    "official" (all prompts, then propagate_in_video) and "stream" (frame by frame, a prompt applied
    when its frame arrives), recording end-to-end outputs and, through forward hooks and wrappers
    that only record, the per-module intermediates of frames 0 and 1.

Usage (from the repository root):
  tools/sam2-reference/.venv/bin/python tools/sam2-reference/make_fixtures.py            # all fixtures
  tools/sam2-reference/.venv/bin/python tools/sam2-reference/make_fixtures.py --only multi_object
  tools/sam2-reference/.venv/bin/python tools/sam2-reference/make_fixtures.py --keys     # official key lists
  ... --out /tmp/fx2   (write elsewhere, e.g. to check determinism with `diff -r`)
"""

import argparse
import inspect
import io
import json
import os
import random
import re
import sys
import zipfile
import zlib
from pathlib import Path

os.environ.setdefault("TQDM_DISABLE", "1")  # propagate_in_video prints a progress bar otherwise

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
DEFAULT_OUT = REPO / "crates" / "sam2" / "tests" / "fixtures"
SAM2_COMMIT = "2b90b9f5ceec907a1c18123530e92e794ad901a4"
BASE_CONFIG = "configs/sam2.1/sam2.1_hiera_t.yaml"
# build_sam2_video_predictor prepends exactly this override; we compose the dumped config with it too.
PREDICTOR_TARGET = "++model._target_=sam2.sam2_video_predictor.SAM2VideoPredictor"
OBJ_SCORE_BIAS_KEY = "sam_mask_decoder.pred_obj_score_head.layers.2.bias"
IMG_MEAN = (0.485, 0.456, 0.406)  # sam2.utils.misc.load_video_frames defaults
IMG_STD = (0.229, 0.224, 0.225)
# Perturbation: x <- x + sigma * N(0, 1), sigma = REL * std(x) for varying tensors and CONST for
# constant ones (std 0: zeros, ones, 1e-6 layer scales, one-element tensors). N(0,1) comes from a
# torch.Generator seeded with seed * 1000003 + crc32(key), so it is independent of key order.
PERTURB_REL = 2.5
PERTURB_CONST = 0.1
STREAM_NUM_FRAMES = 10**9  # "unknown clip length" for the stream run, see FIXTURES.md


def width_overrides(image_size, embed_dim, d_model, mem_dim, dim_feedforward=64):
    """Overrides shrinking the tiny config's widths and image size consistently.

    Every place the official YAML (or a class default) hard-codes 256 / 64 / 1024 must follow,
    or the modules do not fit together: the neck's channel list is the trunk's stage widths
    (high to low stride order reversed), the memory encoder's in_dim and mask-downsampler width are
    d_model (class defaults 256), RoPE's feat_sizes is the stride-16 grid.
    """
    grid = image_size // 16
    chans = [embed_dim * 8, embed_dim * 4, embed_dim * 2, embed_dim]
    return [
        f"++model.image_size={image_size}",
        f"++model.image_encoder.trunk.embed_dim={embed_dim}",
        f"++model.image_encoder.neck.d_model={d_model}",
        f"++model.image_encoder.neck.backbone_channel_list=[{','.join(map(str, chans))}]",
        f"++model.image_encoder.neck.position_encoding.num_pos_feats={d_model}",
        f"++model.memory_attention.d_model={d_model}",
        f"++model.memory_attention.layer.d_model={d_model}",
        f"++model.memory_attention.layer.dim_feedforward={dim_feedforward}",
        f"++model.memory_attention.layer.self_attention.embedding_dim={d_model}",
        f"++model.memory_attention.layer.self_attention.feat_sizes=[{grid},{grid}]",
        f"++model.memory_attention.layer.cross_attention.embedding_dim={d_model}",
        f"++model.memory_attention.layer.cross_attention.kv_in_dim={mem_dim}",
        f"++model.memory_attention.layer.cross_attention.feat_sizes=[{grid},{grid}]",
        f"++model.memory_encoder.out_dim={mem_dim}",
        f"++model.memory_encoder.in_dim={d_model}",
        f"++model.memory_encoder.position_encoding.num_pos_feats={mem_dim}",
        f"++model.memory_encoder.mask_downsampler.embed_dim={d_model}",
        f"++model.memory_encoder.fuser.layer.dim={d_model}",
    ]


# Post-processing of build_sam2_video_predictor(apply_postprocessing=True) that needs no CUDA
# extension. (Its third item, fill_hole_area=8, needs the extension; we always set 0.)
CPU_POSTPROCESSING = [
    "++model.sam_mask_decoder_extra_args.dynamic_multimask_via_stability=true",
    "++model.sam_mask_decoder_extra_args.dynamic_multimask_stability_delta=0.05",
    "++model.sam_mask_decoder_extra_args.dynamic_multimask_stability_thresh=0.98",
    "++model.binarize_mask_from_pts_for_mem_enc=true",
]

FIXTURES = {
    # The official tiny stage layout (stages 1,2,7,2; global blocks 5,7,9; window_spec left at the
    # Hiera default 8,4,14,7 as the official YAML does) at widths 8/32/8 and 192 px: stages 1-2 are
    # split into 6x6 windows, stage 3 (12x12, window 14) and stage 4 (6x6, window 7) are padded as
    # at 1024 px. One object, one positive click on frame 0 (multimask path), 3 frames (< 16: the
    # pointer-count trap of FIXTURES.md shows). 192 rather than 256 px keeps both fixtures < 15 MB.
    "tiny_layout": {
        "seed": 4,
        "image_size": 192,
        "frames": 3,
        "curves": 3,
        # raw object score here: frame 0 -0.75, frames 1-2 +0.15/+0.23; +0.3 centres the margins,
        # so frame 0 is "object absent" (the -1024 / no_obj_ptr / no_obj_embed_spatial path) and
        # frames 1-2 are present.
        "obj_score_bias": 0.3,
        "overrides": width_overrides(192, 8, 32, 8) + ["++model.fill_hole_area=0"],
        # (frame, obj, [(curve, x_frac, label), ...]); points are put on the rendered curves.
        "prompts": [(0, 1, [(1, 0.40, 1)])],
    },
    # Several objects (non-contiguous ids), a negative point on a later frame, 12 frames > num_maskmem
    # (7) and > max_obj_ptrs_in_encoder (6 here), so both memory windows slide. Also exercises
    # fields the official configs never vary: Hiera heads 2 / other layout / explicit window_spec /
    # smaller background pos-embed, memory attention 2 heads and 2 layers, mem_dim = d_model / 2,
    # and the CPU post-processing options (stability selection, binarised memory masks).
    "multi_object": {
        "seed": 4,
        "image_size": 96,
        "frames": 12,
        "curves": 3,
        # raw object score here is +3.1..+3.6 everywhere; the bias keeps all objects present.
        "obj_score_bias": 1.0,
        "overrides": width_overrides(96, 8, 16, 8)
        + [
            "++model.image_encoder.trunk.num_heads=2",
            "++model.image_encoder.trunk.stages=[1,2,3,1]",
            "++model.image_encoder.trunk.global_att_blocks=[4]",
            "++model.image_encoder.trunk.window_spec=[8,4,4,2]",
            "++model.image_encoder.trunk.window_pos_embed_bkg_spatial_size=[4,4]",
            "++model.memory_attention.num_layers=2",
            "++model.memory_attention.layer.self_attention.num_heads=2",
            "++model.memory_attention.layer.cross_attention.num_heads=2",
            "++model.max_obj_ptrs_in_encoder=6",
            "++model.fill_hole_area=0",
        ]
        + CPU_POSTPROCESSING,
        "prompts": [
            (0, 1, [(0, 0.35, 1)]),
            (0, 2, [(1, 0.30, 1), (1, 0.70, 1)]),
            (0, 5, [(2, 0.55, 1), (1, 0.55, 0)]),
            (8, 2, [(1, 0.45, 1), (0, 0.45, 0)]),
        ],
        "save_pt": True,
    },
}

OFFICIAL_MODELS = {
    "sam2.1_hiera_tiny": "configs/sam2.1/sam2.1_hiera_t.yaml",
    "sam2.1_hiera_small": "configs/sam2.1/sam2.1_hiera_s.yaml",
    "sam2.1_hiera_base_plus": "configs/sam2.1/sam2.1_hiera_b+.yaml",
    "sam2.1_hiera_large": "configs/sam2.1/sam2.1_hiera_l.yaml",
}


# ----------------------------------------------------------------------------- setup


def setup_torch(threads):
    import torch

    torch.set_num_threads(threads)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:
        pass  # already set in this process
    torch.use_deterministic_algorithms(True)
    return torch


def seed_everything(seed):
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def compose_config(config_file, overrides):
    """The config exactly as build_sam2_video_predictor composes and resolves it."""
    import sam2  # noqa: F401  (initialises Hydra's config module)
    from hydra import compose
    from omegaconf import OmegaConf

    cfg = compose(config_name=config_file, overrides=[PREDICTOR_TARGET] + list(overrides))
    OmegaConf.resolve(cfg)
    return cfg, OmegaConf.to_yaml(cfg)


def build_model(config_file, overrides, seed):
    from sam2.build_sam import build_sam2_video_predictor

    seed_everything(seed)
    return build_sam2_video_predictor(
        config_file,
        ckpt_path=None,
        device="cpu",
        mode="eval",
        hydra_overrides_extra=list(overrides),
        apply_postprocessing=False,
    )


def perturb_state_dict(model, seed, obj_score_bias):
    """Perturb every tensor (see PERTURB_*); returns (state dict, stats)."""
    import torch

    sd = model.state_dict()
    out = {}
    n_const = 0
    for name, v in sd.items():
        if not v.is_floating_point():
            raise RuntimeError(f"unexpected non-float state-dict entry {name} {v.dtype}")
        g = torch.Generator().manual_seed(seed * 1000003 + zlib.crc32(name.encode()))
        eps = torch.randn(v.shape, generator=g, dtype=torch.float32)
        v32 = v.detach().float()
        const = v32.numel() == 1 or bool(v32.max() == v32.min())
        n_const += const
        sigma = PERTURB_CONST if const else PERTURB_REL * v32.std().item()
        out[name] = (v32 + sigma * eps).contiguous()
    # The last layer of the object-score MLP decides presence (score > 0); its bias is shifted per
    # fixture (with the plain default init the score is negative and every mask would be -1024).
    out[OBJ_SCORE_BIAS_KEY] = out[OBJ_SCORE_BIAS_KEY] + obj_score_bias
    unchanged = [k for k in sd if torch.equal(sd[k].float(), out[k])]
    if unchanged:
        raise RuntimeError(f"perturbation left tensors unchanged: {unchanged}")
    model.load_state_dict(out, strict=True)
    return out, {"tensors": len(sd), "constant_under_default_init": int(n_const)}


# ----------------------------------------------------------------------------- synthetic clip


class Scene:
    """Thin dark curves (sagging, galloping conductors) over a sky gradient with soft clouds."""

    def __init__(self, size, frames, n_curves, seed):
        rng = np.random.RandomState(1000 + seed)
        self.size, self.frames = size, frames
        self.curves = []
        for c in range(n_curves):
            self.curves.append(
                {
                    "y0": size * (0.22 + 0.5 * c / max(n_curves - 1, 1)) + rng.uniform(-2, 2),
                    "tilt": rng.uniform(-0.06, 0.06) * size,
                    "sag": rng.uniform(0.06, 0.12) * size,
                    "amp": rng.uniform(0.03, 0.06) * size,
                    "cycles_per_frame": rng.uniform(0.05, 0.12),
                    "phase": rng.uniform(0, 2 * np.pi),
                    "half_width": rng.uniform(1.0, 1.6),
                    "shade": rng.uniform(0.08, 0.22),
                }
            )
        self.cloud = [
            (
                rng.uniform(0, size),
                rng.uniform(0, size),
                rng.uniform(0.1, 0.3) * size,
                rng.uniform(0.03, 0.08),
            )
            for _ in range(4)
        ]
        self.noise_seed = 2000 + seed

    def curve_y(self, c, t, x):
        p = self.curves[c]
        u = np.asarray(x, dtype=np.float64) / (self.size - 1)
        return (
            p["y0"]
            + p["tilt"] * (u - 0.5)
            + p["sag"] * 4 * u * (1 - u)
            + p["amp"] * np.sin(2 * np.pi * p["cycles_per_frame"] * t + p["phase"]) * np.sin(np.pi * u)
        )

    def render(self, t):
        """RGB in 0..1, [3, S, S], quantised to 8 bits like a decoded frame."""
        s = self.size
        yy, xx = np.mgrid[0:s, 0:s].astype(np.float64)
        v = yy / (s - 1)
        img = np.stack([0.55 + 0.25 * v, 0.66 + 0.18 * v, 0.86 + 0.08 * v])
        for cx, cy, r, a in self.cloud:
            img += a * np.exp(-((xx - cx - 0.7 * t) ** 2 + (yy - cy) ** 2) / (2 * r * r))
        x = np.arange(s, dtype=np.float64)
        for c, p in enumerate(self.curves):
            y = self.curve_y(c, t, x)
            slope = np.gradient(y)
            dist = np.abs(yy - y[None, :]) / np.sqrt(1 + slope[None, :] ** 2)
            alpha = np.clip(p["half_width"] + 0.5 - dist, 0.0, 1.0)  # ~1 px antialiased edge
            img = img * (1 - alpha) + p["shade"] * alpha
        img += np.random.RandomState(self.noise_seed + t).normal(0, 0.015, img.shape)
        return np.round(np.clip(img, 0, 1) * 255) / 255

    def normalised_frames(self):
        mean = np.array(IMG_MEAN)[:, None, None]
        std = np.array(IMG_STD)[:, None, None]
        return np.stack([(self.render(t) - mean) / std for t in range(self.frames)]).astype(np.float32)


def make_prompts(scene, spec):
    out = []
    for frame, obj, pts in spec["prompts"]:
        points, labels = [], []
        for curve, x_frac, label in pts:
            x = float(round(x_frac * (scene.size - 1)))
            y = float(np.round(scene.curve_y(curve, frame, x)))
            points.append([x, y])
            labels.append(int(label))
        out.append({"frame": frame, "obj": obj, "points": points, "labels": labels})
    return {"prompts": out}


# ----------------------------------------------------------------------------- running the predictor


def patch_loader(torch, frames):
    """Make init_state take our normalised frames: the official loader reads JPEG/MP4 from disk."""
    import sam2.sam2_video_predictor as svp

    images = torch.from_numpy(frames)
    size = frames.shape[-1]

    def load_video_frames(**_kwargs):
        return images, size, size

    svp.load_video_frames = load_video_frames


def collect(state, obj_ids, frames):
    """End-to-end per-object outputs from the predictor's output dicts (see FIXTURES.md)."""
    res = {}
    for idx, oid in enumerate(state["obj_ids"]):
        assert oid == obj_ids[idx]
        od = state["output_dict_per_obj"][idx]
        rows = {k: [] for k in ("obj", "score", "ptr", "maskmem", "maskmempos", "iscond")}
        for t in range(frames):
            out = od["cond_frame_outputs"].get(t)
            cond = out is not None
            if out is None:
                out = od["non_cond_frame_outputs"][t]
            rows["obj"].append(out["pred_masks"][0, 0].float().numpy())
            rows["score"].append(np.float32(out["object_score_logits"].reshape(-1)[0].item()))
            rows["ptr"].append(out["obj_ptr"][0].float().numpy())
            rows["maskmem"].append(out["maskmem_features"][0].float().numpy())
            rows["maskmempos"].append(out["maskmem_pos_enc"][-1][0].float().numpy())
            rows["iscond"].append(np.float32(cond))
        for k, v in rows.items():
            res[f"{k}{oid}"] = np.stack(v).astype(np.float32)
    return res


def add_prompts(model, state, prompts, frame=None):
    for p in prompts["prompts"]:
        if frame is None or p["frame"] == frame:
            model.add_new_points_or_box(
                state, frame_idx=p["frame"], obj_id=p["obj"], points=p["points"], labels=p["labels"]
            )


def run_official(torch, model, frames, prompts, obj_ids):
    state = model.init_state(video_path="<synthetic>")
    add_prompts(model, state, prompts)
    video_res = {}
    for t, ids, masks in model.propagate_in_video(state):
        video_res[t] = {oid: masks[i, 0].float().numpy() for i, oid in enumerate(ids)}
    assert sorted(video_res) == list(range(frames.shape[0]))
    return collect(state, obj_ids, frames.shape[0]), video_res


def run_stream(torch, model, frames, prompts, obj_ids):
    state = model.init_state(video_path="<synthetic>")
    state["num_frames"] = STREAM_NUM_FRAMES
    for t in range(frames.shape[0]):
        add_prompts(model, state, prompts, frame=t)
        done = [f for f, _, _ in model.propagate_in_video(state, start_frame_idx=t, max_frame_num_to_track=0)]
        assert done == [t], done
    res = collect(state, obj_ids, frames.shape[0])
    # maskmempos is the same constant in both runs; not repeated
    return {f"stream.{k}": v for k, v in res.items() if not k.startswith("maskmempos")}


class Recorder:
    """Forward hooks and method wrappers that only record (clones) what the official code computes."""

    def __init__(self, torch, model, keep_frames=(0, 1)):
        self.torch, self.model = torch, model
        self.keep = set(keep_frames)
        self.data = {}
        self.img_frame = None  # frame whose image features are being computed
        self.obj_ctx = None  # (frame, obj_id) whose decoder / memory step is running
        self.margins = {"iou_gap": [], "stability": [], "binarize_min_abs": []}
        self.handles = []
        self.dec_multimask = None
        self._install()

    def put(self, key, tensor):
        arr = tensor.detach().float().cpu().clone().numpy().astype(np.float32)
        if key in self.data:
            if self.data[key].shape != arr.shape or not np.array_equal(self.data[key], arr):
                raise RuntimeError(f"recomputed {key} differs from the first computation")
            return
        self.data[key] = arr

    def img_key(self, name):
        t = self.img_frame
        return None if t is None or t not in self.keep else f"f{t}.{name}"

    def obj_key(self, name):
        if self.obj_ctx is None or self.obj_ctx[0] not in self.keep:
            return None
        return f"f{self.obj_ctx[0]}.obj{self.obj_ctx[1]}.{name}"

    def hook(self, module, fn, with_kwargs=False):
        if with_kwargs:
            h = module.register_forward_hook(lambda m, a, kw, o: fn(a, kw, o), with_kwargs=True)
        else:
            h = module.register_forward_hook(lambda m, a, o: fn(a, o))
        self.handles.append(h)

    def wrap(self, owner, name, before=None, after=None):
        orig = getattr(owner, name)
        sig = inspect.signature(orig)

        def wrapper(*args, **kwargs):
            bound = sig.bind(*args, **kwargs)
            bound.apply_defaults()
            saved = before(bound.arguments) if before else None
            try:
                result = orig(*args, **kwargs)
                if after:
                    after(bound.arguments, result)
                return result
            finally:
                if before:
                    self._restore(saved)

        setattr(owner, name, wrapper)

    def _restore(self, saved):
        self.img_frame, self.obj_ctx = saved

    def _install(self):
        m = self.model
        trunk, neck = m.image_encoder.trunk, m.image_encoder.neck
        dec = m.sam_mask_decoder
        me = m.memory_encoder

        def ctx_image(a):
            saved = (self.img_frame, self.obj_ctx)
            self.img_frame = a["frame_idx"]
            return saved

        def obj_id_of(state, obj_idx):
            return state["obj_idx_to_id"][obj_idx]

        def ctx_single_frame(a):
            saved = (self.img_frame, self.obj_ctx)
            state = a["inference_state"]
            idx = [i for i, d in state["output_dict_per_obj"].items() if d is a["output_dict"]]
            assert len(idx) == 1
            self.obj_ctx = (a["frame_idx"], obj_id_of(state, idx[0]))
            return saved

        def ctx_memory_encoder(a):
            saved = (self.img_frame, self.obj_ctx)
            state, t, score = a["inference_state"], a["frame_idx"], a["object_score_logits"]
            idx = [
                i
                for i, d in state["temp_output_dict_per_obj"].items()
                for key in ("cond_frame_outputs", "non_cond_frame_outputs")
                if t in d[key] and d[key][t]["object_score_logits"] is score
            ]
            assert len(idx) == 1, idx
            self.obj_ctx = (t, obj_id_of(state, idx[0]))
            return saved

        self.wrap(m, "_get_image_feature", before=ctx_image)
        self.wrap(m, "_run_single_frame_inference", before=ctx_single_frame)
        self.wrap(m, "_run_memory_encoder", before=ctx_memory_encoder)

        def after_forward_image(a, out):
            if (k := self.img_key("feat_s0")) is not None:
                self.put(k, out["backbone_fpn"][0][0])
                self.put(self.img_key("feat_s1"), out["backbone_fpn"][1][0])

        self.wrap(m, "forward_image", after=after_forward_image)

        def on_patch_embed(a, o):
            if self.img_frame == 0:
                self.put("f0.patch_embed", o[0])

        self.hook(trunk.patch_embed, on_patch_embed)
        for j, blk in enumerate(trunk.blocks):

            def on_block(a, o, j=j):
                if self.img_frame == 0:
                    self.put(f"f0.block.{j}", o[0])

            self.hook(blk, on_block)

        def on_trunk(a, o):
            if self.img_key("x") is not None:
                for i, x in enumerate(o):
                    self.put(self.img_key(f"trunk.{i}"), x[0])

        self.hook(trunk, on_trunk)

        def on_neck(a, o):
            if self.img_key("x") is not None:
                feats, pos = o
                for i, x in enumerate(feats):
                    self.put(self.img_key(f"fpn.{i}"), x[0])
                for i, x in enumerate(pos):
                    self.put(f"pos.{i}", x[0])

        self.hook(neck, on_neck)

        def on_prompt_encoder(a, o):
            if (k := self.obj_key("sparse")) is not None:
                self.put(k, o[0][0])
                self.put(self.obj_key("dense"), o[1][0])

        self.hook(m.sam_prompt_encoder, on_prompt_encoder)

        def on_decoder(a, kw, o):
            if (k := self.obj_key("dec.masks")) is not None:
                self.put(k, o[0][0])
                self.put(self.obj_key("dec.iou"), o[1][0])
                self.put(self.obj_key("dec.tokens"), o[2][0])
                self.put(self.obj_key("dec.score"), o[3][0])
                self.put(self.obj_key("dec.multimask"), self.torch.tensor([float(kw["multimask_output"])]))

        self.hook(dec, on_decoder, with_kwargs=True)

        def pre_decoder(module, args, kwargs):
            self.dec_multimask = bool(kwargs["multimask_output"])

        self.handles.append(dec.register_forward_pre_hook(pre_decoder, with_kwargs=True))

        def after_predict_masks(a, o):
            masks, iou = o[0], o[1]
            if (k := self.obj_key("dec.all_masks")) is not None:
                self.put(k, masks[0])
                self.put(self.obj_key("dec.all_iou"), iou[0])
            if dec.dynamic_multimask_via_stability and not self.dec_multimask:
                # the single-mask path consults the stability score, and its fallback takes the
                # argmax over the 3 multimask IoUs: record both distances to a decision flip
                st = dec._get_stability_scores(masks[:, 0:1])
                self.margins["stability"].append(abs(st.item() - dec.dynamic_multimask_stability_thresh))
                top = self.torch.topk(iou[0, 1:], 2).values
                self.margins["iou_gap"].append((top[0] - top[1]).item())

        self.wrap(dec, "predict_masks", after=after_predict_masks)

        def on_transformer(a, o):
            if (k := self.obj_key("dec.hs")) is not None:
                self.put(k, o[0][0])
                self.put(self.obj_key("dec.src"), o[1][0])

        self.hook(dec.transformer, on_transformer)
        for i, layer in enumerate(dec.transformer.layers):

            def on_twoway_layer(a, o, i=i):
                if (k := self.obj_key(f"dec.layer.{i}.queries")) is not None:
                    self.put(k, o[0][0])
                    self.put(self.obj_key(f"dec.layer.{i}.keys"), o[1][0])

            self.hook(layer, on_twoway_layer)

        def on_upscaled(a, o):
            if (k := self.obj_key("dec.upscaled")) is not None:
                self.put(k, o[0])

        self.hook(dec.output_upscaling[4], on_upscaled)

        def after_sam_heads(a, o):
            low_multi, _high_multi, ious, low, high, obj_ptr, score = o
            if ious.shape[-1] > 1:
                top = self.torch.topk(ious[0], 2).values
                self.margins["iou_gap"].append((top[0] - top[1]).item())
            if (k := self.obj_key("lowres_multimasks")) is not None:
                self.put(k, low_multi[0])
                self.put(self.obj_key("ious"), ious[0])
                self.put(self.obj_key("lowres"), low[0, 0])
                self.put(self.obj_key("hires"), high[0, 0])
                self.put(self.obj_key("obj_ptr"), obj_ptr[0])

        self.wrap(m, "_forward_sam_heads", after=after_sam_heads)

        def after_prepare_mem(a, o):
            if (k := self.obj_key("pix_feat_with_mem")) is not None:
                self.put(k, o[0])

        self.wrap(m, "_prepare_memory_conditioned_features", after=after_prepare_mem)

        def on_memattn(a, kw, o):
            if (k := self.obj_key("memattn.curr")) is not None:
                curr, curr_pos = kw["curr"], kw["curr_pos"]
                curr = curr[0] if isinstance(curr, list) else curr
                curr_pos = curr_pos[0] if isinstance(curr_pos, list) else curr_pos
                self.put(k, curr[:, 0])
                self.put(self.obj_key("memattn.curr_pos"), curr_pos[:, 0])
                self.put(self.obj_key("memattn.memory"), kw["memory"][:, 0])
                self.put(self.obj_key("memattn.memory_pos"), kw["memory_pos"][:, 0])
                self.put(
                    self.obj_key("memattn.num_obj_ptr_tokens"),
                    self.torch.tensor([float(kw["num_obj_ptr_tokens"])]),
                )

        self.hook(m.memory_attention, on_memattn, with_kwargs=True)
        for k_, layer in enumerate(m.memory_attention.layers):

            def on_memattn_layer(a, o, k_=k_):
                if (k := self.obj_key(f"memattn.layer.{k_}")) is not None:
                    self.put(k, o[0])

            self.hook(layer, on_memattn_layer)

        for name, mod in (
            ("mem.mask_ds", me.mask_downsampler),
            ("mem.pix_proj", me.pix_feat_proj),
            ("mem.fused", me.fuser),
        ):

            def on_mem_part(a, o, name=name):
                if (k := self.obj_key(name)) is not None:
                    self.put(k, o[0])

            self.hook(mod, on_mem_part)

        def on_mem(a, o):
            # clone now: _encode_new_memory adds the no-object embedding in place afterwards
            if (k := self.obj_key("mem.out")) is not None:
                self.put(k, o["vision_features"][0])
                self.put(self.obj_key("mem.pos"), o["vision_pos_enc"][0][0])

        self.hook(me, on_mem)

        def after_encode_new_memory(a, o):
            if m.binarize_mask_from_pts_for_mem_enc and a["is_mask_from_pts"]:
                self.margins["binarize_min_abs"].append(a["pred_masks_high_res"].abs().min().item())
            if (k := self.obj_key("mem.features")) is not None:
                self.put(k, o[0][0])

        self.wrap(m, "_encode_new_memory", after=after_encode_new_memory)


# ----------------------------------------------------------------------------- writing


def save_npz(path, arrays):
    """Uncompressed npz with a fixed zip timestamp (np.savez stamps the current time)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for key in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[key]), allow_pickle=False)
            info = zipfile.ZipInfo(key + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_STORED
            zf.writestr(info, buf.getvalue())


def documented_key_patterns():
    """Key patterns of FIXTURES.md's tables, as regexes (every written key must match one)."""
    text = (HERE / "FIXTURES.md").read_text()
    pats = []
    section = None
    for line in text.splitlines():
        if line.startswith("## "):
            section = line
        if not line.startswith("| `"):
            continue
        first = line.split("|")[1]
        for key in re.findall(r"`([^`]+)`", first):
            if "." not in key and "<" not in key and section and "Files" in section:
                continue
            if "Per-object" in (section or ""):
                key = "f<t>.obj<ID>." + key
            rx = re.escape(key)
            for ph in ("<t>", "<ID>", "<j>", "<i>", "<l>", "<k>"):
                rx = rx.replace(re.escape(ph), r"\d+")
            pats.append(re.compile(rx + "$"))
    return pats


def check_documented(keys):
    pats = documented_key_patterns()
    missing = [k for k in keys if not any(p.match(k) for p in pats)]
    if missing:
        raise RuntimeError(f"keys not documented in FIXTURES.md: {missing}")


def versions():
    import torch

    from importlib.metadata import version

    return {
        "sam2_pypi": version("sam2"),
        "sam2_commit": SAM2_COMMIT,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "python": sys.version.split()[0],
    }


def make_fixture(name, spec, out_root, threads):
    torch = setup_torch(threads)
    from safetensors.torch import save_file

    seed = spec["seed"]
    cfg, cfg_yaml = compose_config(BASE_CONFIG, spec["overrides"])
    model = build_model(BASE_CONFIG, spec["overrides"], seed)
    assert cfg.model.image_size == spec["image_size"]
    sd, pstats = perturb_state_dict(model, seed, spec["obj_score_bias"])

    scene = Scene(spec["image_size"], spec["frames"], spec["curves"], seed)
    frames = scene.normalised_frames()
    prompts = make_prompts(scene, spec)
    obj_ids = []
    for p in prompts["prompts"]:
        if p["obj"] not in obj_ids:
            obj_ids.append(p["obj"])
    patch_loader(torch, frames)

    # The stream run first, with no hooks installed; then the recorded official run.
    seed_everything(seed)
    stream = run_stream(torch, model, frames, prompts, obj_ids)
    rec = Recorder(torch, model)
    seed_everything(seed)
    golden, video_res = run_official(torch, model, frames, prompts, obj_ids)
    golden.update(stream)
    golden.update(rec.data)
    golden["pos_embed"] = (
        model.image_encoder.trunk._get_pos_embed((spec["image_size"] // 4, spec["image_size"] // 4))[0]
        .detach()
        .float()
        .numpy()
    )
    golden["image_pe"] = model.sam_prompt_encoder.get_dense_pe()[0].detach().float().numpy()

    # Self-checks: recorded intermediates agree with the end-to-end outputs.
    for oid in obj_ids:
        for t in sorted(rec.keep):
            pre = f"f{t}.obj{oid}."
            assert np.array_equal(golden[pre + "lowres"], golden[f"obj{oid}"][t]), pre
            assert np.array_equal(golden[pre + "obj_ptr"], golden[f"ptr{oid}"][t]), pre
            np.testing.assert_allclose(golden[pre + "hires"], video_res[t][oid], rtol=0, atol=1e-5)
            bf = torch.from_numpy(golden[pre + "mem.features"]).to(torch.bfloat16).float().numpy()
            assert np.array_equal(bf, golden[f"maskmem{oid}"][t]), pre
    # Objects prompted only on frame 0 cannot be influenced by a later prompt (objects are tracked
    # independently), so both runs must agree bit for bit unless the clip is shorter than the
    # pointer window (then only num_frames differs, FIXTURES.md "official" point 2).
    if frames.shape[0] >= model.max_obj_ptrs_in_encoder:
        for oid in obj_ids:
            if all(p["frame"] == 0 for p in prompts["prompts"] if p["obj"] == oid):
                assert np.array_equal(golden[f"obj{oid}"], golden[f"stream.obj{oid}"]), oid
    check_documented(golden)

    scores = np.concatenate(
        [golden[f"score{o}"] for o in obj_ids] + [golden[f"stream.score{o}"] for o in obj_ids]
    )
    meta = {
        "fixture": name,
        **versions(),
        "seed": seed,
        "threads": threads,
        "interop_threads": torch.get_num_interop_threads(),
        "base_config": BASE_CONFIG,
        "overrides": [PREDICTOR_TARGET] + spec["overrides"],
        "apply_postprocessing": False,
        "perturbation": {
            "rule": "x + sigma * N(0,1); sigma = rel * std(x) if x varies, else const",
            "rel": PERTURB_REL,
            "const": PERTURB_CONST,
            "noise": "torch.randn(shape, generator=torch.Generator().manual_seed(seed * 1000003 + zlib.crc32(key)))",
            "obj_score_bias": {"key": OBJ_SCORE_BIAS_KEY, "added_after_perturbation": spec["obj_score_bias"]},
            **pstats,
        },
        "frames": int(frames.shape[0]),
        "image_size": spec["image_size"],
        "objects": obj_ids,
        "prompt_frames": sorted({p["frame"] for p in prompts["prompts"]}),
        "official_num_frames": int(frames.shape[0]),
        "stream_num_frames": STREAM_NUM_FRAMES,
        "intermediate_frames": sorted(rec.keep),
        "margins": {
            "min_abs_object_score": float(np.abs(scores).min()),
            "object_score_range": [float(scores.min()), float(scores.max())],
            "negative_object_scores": int((scores <= 0).sum()),
            "min_iou_gap_at_multimask_selection": min(rec.margins["iou_gap"], default=None),
            "min_abs_stability_minus_thresh": min(rec.margins["stability"], default=None),
            "min_abs_hires_logit_binarized": min(rec.margins["binarize_min_abs"], default=None),
        },
        "params": int(sum(v.numel() for v in sd.values())),
        "golden_keys": len(golden),
    }

    out = out_root / name
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(cfg_yaml)
    save_file(
        {k: v.contiguous() for k, v in sd.items()},
        str(out / "weights.safetensors"),
        metadata={"format": "pt"},
    )
    if spec.get("save_pt"):
        torch.save({"model": sd}, out / "weights.pt")
    np.save(out / "frames.npy", frames)
    (out / "prompts.json").write_text(json.dumps(prompts, indent=1) + "\n")
    save_npz(out / "golden.npz", golden)
    (out / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")

    verify_config_roundtrip(out / "config.yaml", sd)
    sizes = {p.name: p.stat().st_size for p in sorted(out.iterdir())}
    print(f"{name}: {sum(sizes.values()) / 1e6:.2f} MB {sizes}")
    print(f"  margins {json.dumps(meta['margins'])}")
    return meta


def verify_config_roundtrip(path, sd):
    """config.yaml alone must rebuild a model expecting exactly the saved keys and shapes."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(path)
    model = instantiate(cfg.model, _recursive_=True)
    got = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    want = {k: tuple(v.shape) for k, v in sd.items()}
    if got != want:
        raise RuntimeError(f"{path}: rebuilt model's keys/shapes differ from the weights")


def write_key_lists(out_root, threads):
    torch = setup_torch(threads)
    for name, config in OFFICIAL_MODELS.items():
        model = build_model(config, [], 0)
        lines = [f"{k}\t{','.join(str(d) for d in v.shape)}" for k, v in model.state_dict().items()]
        path = out_root / f"{name}.keys.txt"
        path.write_text("\n".join(lines) + "\n")
        n = sum(v.numel() for v in model.state_dict().values())
        print(f"{path.name}: {len(lines)} keys, {n / 1e6:.2f} M values")
        del model
        torch.cuda.empty_cache() if torch.cuda.is_available() else None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="fixture root (default: %(default)s)")
    ap.add_argument("--only", choices=sorted(FIXTURES), action="append", help="make only these fixtures")
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default: %(default)s)")
    ap.add_argument("--keys", action="store_true", help="write the official t/s/b+/l key lists instead")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.keys:
        write_key_lists(args.out, args.threads)
        return
    total = 0
    for name in args.only or list(FIXTURES):
        make_fixture(name, FIXTURES[name], args.out, args.threads)
        total += sum(p.stat().st_size for p in (args.out / name).iterdir())
    print(f"total {total / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
