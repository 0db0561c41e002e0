//! `gallop sam2`: SAM2 tools. `gallop sam2 predict` runs the Rust predictor on a parity fixture
//! (an official-format config, official-format weights, normalised frames, point prompts) and
//! writes the per-object low-resolution mask logits and object scores, so any fixture can be
//! checked against the official code without writing Rust.
//!
//! `--mode official` (default) reproduces `SAM2VideoPredictor`: all prompts added first, then
//! one `propagate_in_video`; a prompt on a later frame becomes conditioning memory that the
//! frames BEFORE it attend to as well. `--mode streaming` is causal, as a live tracker must be:
//! each prompt is applied when its frame arrives, and the clip length is unknown. With every
//! prompt on frame 0 (and a clip of at least `max_obj_ptrs_in_encoder` frames) both agree.

use anyhow::Context;
use gallop_sam2::load::Checkpoint;
use gallop_sam2::predict::{self, Mode};
use gallop_sam2::{Sam2Base, Sam2Config};
use std::path::PathBuf;
use std::sync::Arc;

/// Arguments of `gallop sam2`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Run the predictor on FRAMES.npy with PROMPTS.json and write OUT.npz
    /// (`obj<ID>`: T x S/4 x S/4 low-res mask logits, `score<ID>`: T object-score logits).
    Predict(PredictArgs),
}

/// Arguments of `gallop sam2 predict`.
#[derive(clap::Args)]
pub struct PredictArgs {
    /// Official-format SAM2 config (YAML as `OmegaConf.to_yaml` writes it, `_target_` keys).
    #[arg(long)]
    config: PathBuf,
    /// Weights: the official `.pt` checkpoint or a `.safetensors` file with the same keys.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Normalised input frames, T x 3 x S x S float32 `.npy`.
    #[arg(long)]
    frames: PathBuf,
    /// `{"prompts": [{"frame": F, "obj": ID, "points": [[x, y], ...], "labels": [1, 0, ...]}]}`,
    /// points in input pixels.
    #[arg(long)]
    prompts: PathBuf,
    /// Output `.npz`.
    #[arg(long)]
    out: PathBuf,
    /// `official` (all prompts first, then propagate) or `streaming` (causal).
    #[arg(long, default_value = "official")]
    mode: String,
}

/// Runs `gallop sam2`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Predict(a) => predict_cmd(a),
    }
}

fn predict_cmd(a: PredictArgs) -> anyhow::Result<()> {
    let mode: Mode = a.mode.parse()?;
    let cfg = Sam2Config::from_yaml_file(&a.config)?;
    let ck = Checkpoint::open(&a.checkpoint)?;
    let model = Arc::new(Sam2Base::from_checkpoint(
        &cfg,
        &ck,
        &gallop_sam2::default_device(),
    )?);
    let frames = predict::read_frames(&a.frames, cfg.image_size)?;
    let prompts = predict::read_prompts(&a.prompts, frames.dim(0)?, cfg.image_size)?;
    let outs = predict::run(&model, &frames, &prompts, mode, |done, total| {
        err!("\rframe {done}/{total}");
    })?;
    errln!();
    predict::write_npz(&outs, &a.out).with_context(|| format!("writing {}", a.out.display()))?;
    for o in &outs {
        let present = o.scores.iter().filter(|&&s| s > 0.0).count();
        outln!(
            "obj{}: {} frames, present on {present}",
            o.obj,
            o.scores.len()
        );
    }
    outln!("wrote {}", a.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_sam2::candle_core::Tensor;
    use std::collections::HashMap;

    fn fixture(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../sam2/tests/fixtures")
            .join(name)
    }

    fn run_fixture(name: &str, weights: &str, mode: &str) -> HashMap<String, Tensor> {
        let dir = fixture(name);
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out.npz");
        run(Args {
            command: Command::Predict(PredictArgs {
                config: dir.join("config.yaml"),
                checkpoint: dir.join(weights),
                frames: dir.join("frames.npy"),
                prompts: dir.join("prompts.json"),
                out: out.clone(),
                mode: mode.into(),
            }),
        })
        .unwrap();
        Tensor::read_npz(&out).unwrap().into_iter().collect()
    }

    fn max_err(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    }

    // Bounds as in crates/sam2/tests/parity.rs (explained there): 2.5e-4 on logits of 70-90.
    #[test]
    fn predict_reproduces_both_reference_runs_from_the_official_pt() {
        let golden: HashMap<String, Tensor> =
            Tensor::read_npz(fixture("multi_object").join("golden.npz"))
                .unwrap()
                .into_iter()
                .collect();
        for (mode, prefix) in [("official", ""), ("streaming", "stream.")] {
            let out = run_fixture("multi_object", "weights.pt", mode);
            assert_eq!(out.len(), 6, "obj and score for objects 1, 2, 5");
            for id in [1, 2, 5] {
                let e = max_err(
                    &out[&format!("obj{id}")],
                    &golden[&format!("{prefix}obj{id}")],
                );
                assert!(e < 2.5e-4, "{mode} obj{id}: {e}");
                let e = max_err(
                    &out[&format!("score{id}")],
                    &golden[&format!("{prefix}score{id}")],
                );
                assert!(e < 5e-5, "{mode} score{id}: {e}");
            }
        }
    }

    #[test]
    fn later_prompt_changes_earlier_frames_only_in_official_mode() {
        // multi_object: object 2 has a second prompt on frame 8. Official: frames 1-7 attend
        // to it; streaming: they cannot. Frame 8 itself is decoded from the prompt alone in both.
        let off = run_fixture("multi_object", "weights.safetensors", "official");
        let st = run_fixture("multi_object", "weights.safetensors", "streaming");
        let (a, b) = (&off["obj2"], &st["obj2"]);
        let early = max_err(&a.narrow(0, 1, 7).unwrap(), &b.narrow(0, 1, 7).unwrap());
        assert!(early > 1e-2, "frames 1-7 of obj2 must differ: {early}");
        let f8 = max_err(&a.get(8).unwrap(), &b.get(8).unwrap());
        assert!(f8 < 1e-5, "frame 8 is the same in both: {f8}");
    }

    #[test]
    fn a_bad_mode_is_rejected_by_name() {
        let dir = fixture("multi_object");
        let e = run(Args {
            command: Command::Predict(PredictArgs {
                config: dir.join("config.yaml"),
                checkpoint: dir.join("weights.pt"),
                frames: dir.join("frames.npy"),
                prompts: dir.join("prompts.json"),
                out: PathBuf::from("/nonexistent/out.npz"),
                mode: "replay".into(),
            }),
        })
        .unwrap_err();
        assert!(e.to_string().contains("\"replay\""), "{e}");
    }
}
