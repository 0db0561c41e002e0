//! A wrong, truncated or foreign checkpoint is a clear error naming the file and the key, at
//! load time.

use candle_core::{Device, Tensor};
use gallop_sam2::{Checkpoint, Sam2Base, Sam2Config};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/multi_object")
}

fn cfg() -> Sam2Config {
    Sam2Config::from_yaml_file(&dir().join("config.yaml")).unwrap()
}

fn tensors() -> HashMap<String, Tensor> {
    candle_core::safetensors::load(dir().join("weights.safetensors"), &Device::Cpu).unwrap()
}

fn load_err(ck: &Checkpoint) -> String {
    Sam2Base::from_checkpoint(&cfg(), ck, &Device::Cpu)
        .unwrap_err()
        .to_string()
}

#[test]
fn a_missing_key_is_named() {
    let mut t = tensors();
    t.remove("memory_attention.layers.1.cross_attn_image.k_proj.weight");
    let e = load_err(&Checkpoint::from_tensors("cut.safetensors", t));
    assert!(
        e.contains("missing key memory_attention.layers.1.cross_attn_image.k_proj.weight"),
        "{e}"
    );
    assert!(e.contains("cut.safetensors"), "{e}");
}

#[test]
fn a_wrong_shape_is_named_with_both_shapes() {
    let mut t = tensors();
    t.insert(
        "sam_mask_decoder.iou_token.weight".into(),
        Tensor::zeros((1, 17), candle_core::DType::F32, &Device::Cpu).unwrap(),
    );
    let e = load_err(&Checkpoint::from_tensors("w.safetensors", t));
    assert!(
        e.contains("sam_mask_decoder.iou_token.weight has shape [1, 17], the config needs [1, 16]"),
        "{e}"
    );
}

#[test]
fn a_checkpoint_for_another_config_lists_its_problems() {
    // The multi_object weights against the official tiny config: everything mismatches.
    let ck = Checkpoint::open(&dir().join("weights.safetensors")).unwrap();
    let e = Sam2Base::from_checkpoint(&Sam2Config::preset("tiny").unwrap(), &ck, &Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(e.contains("does not match the config"), "{e}");
    assert!(
        e.contains("key image_encoder.neck.convs.0.conv.weight has shape [16, 64, 1, 1], the config needs [256, 768, 1, 1]"),
        "{e}"
    );
    assert!(e.contains("more"), "long lists are cut: {e}");
}

#[test]
fn an_unexpected_key_is_an_error_as_in_strict_loading() {
    let mut t = tensors();
    t.insert(
        "image_encoder.trunk.extra".into(),
        Tensor::zeros(3, candle_core::DType::F32, &Device::Cpu).unwrap(),
    );
    let e = load_err(&Checkpoint::from_tensors("w.safetensors", t));
    assert!(
        e.contains("unexpected key image_encoder.trunk.extra"),
        "{e}"
    );
}

fn truncated_copy(src: &Path, name: &str) -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(src).unwrap();
    let p = tmp.path().join(name);
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    (tmp, p)
}

#[test]
fn truncated_files_fail_at_open_with_the_reason() {
    let (_t1, pt) = truncated_copy(&dir().join("weights.pt"), "half.pt");
    let e = Checkpoint::open(&pt).unwrap_err().to_string();
    assert!(
        e.contains("half.pt") && e.contains("truncated or corrupt"),
        "{e}"
    );
    let (_t2, st) = truncated_copy(&dir().join("weights.safetensors"), "half.safetensors");
    let e = Checkpoint::open(&st).unwrap_err().to_string();
    assert!(
        e.contains("half.safetensors") && e.contains("truncated or corrupt"),
        "{e}"
    );
}

#[test]
fn a_file_that_is_no_checkpoint_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("notes.pt");
    std::fs::write(&p, "these are not weights\n").unwrap();
    let e = Checkpoint::open(&p).unwrap_err().to_string();
    assert!(e.contains("not a checkpoint"), "{e}");
    let e = Checkpoint::open(&tmp.path().join("absent.pt"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("absent.pt") && e.contains("cannot read"), "{e}");
}
