//! Loading weights: the official `.pt` checkpoint (`torch.save({"model": state_dict})`, zip
//! format) read directly, or a safetensors file with the same key names.
//!
//! Every key the config needs is checked against the file, names and shapes, before any
//! weight is read, and all problems are reported at once, each naming its key: a truncated,
//! wrong-model or wrong-size checkpoint fails at load, never mid-clip. Keys the model does not
//! use are an error too, as `load_state_dict(strict=True)` in `build_sam.py` makes them.

use crate::config::Sam2Config;
use crate::error::{Result, Sam2Error};
use crate::modeling::sam2_base::Sam2Base;
use candle_core::{DType, Device, Shape, Tensor};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder};
use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// A checkpoint file opened and indexed (names and shapes), ready to build a model from.
pub struct Checkpoint {
    path: PathBuf,
    shapes: BTreeMap<String, Vec<usize>>,
    store: Store,
}

enum Store {
    Map(HashMap<String, Tensor>),
    Pth(candle_core::pickle::PthTensors),
    // A memory-mapped safetensors file: each tensor is copied out once when the model reads
    // it, and the file never becomes one big heap buffer (the binary's allocator keeps freed
    // heap memory for reuse, so a read-in 900 MB large checkpoint would stay resident).
    Mmap(candle_core::safetensors::MmapedSafetensors),
}

impl std::fmt::Debug for Checkpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Checkpoint")
            .field("path", &self.path)
            .field("tensors", &self.shapes.len())
            .finish()
    }
}

fn ckpt_err(path: &Path, message: impl Into<String>) -> Sam2Error {
    Sam2Error::Checkpoint {
        path: path.display().to_string(),
        message: message.into(),
    }
}

impl Checkpoint {
    /// Opens a `.pt`/`.pth` (zip) or `.safetensors` file, recognised by its content.
    pub fn open(path: &Path) -> Result<Self> {
        let mut head = [0u8; 16];
        let n = std::fs::File::open(path)
            .and_then(|mut f| f.read(&mut head))
            .map_err(|source| Sam2Error::Read {
                path: path.to_path_buf(),
                source,
            })?;
        let head = &head[..n];
        if head.starts_with(b"PK\x03\x04") {
            Self::open_pth(path)
        } else if head.len() >= 9 && head[8] == b'{' {
            Self::open_safetensors(path)
        } else if head.first() == Some(&0x80) {
            Err(ckpt_err(
                path,
                "a legacy (pre-1.6, non-zip) PyTorch pickle; re-save it with torch.save (zip format) or as safetensors",
            ))
        } else {
            Err(ckpt_err(
                path,
                "not a checkpoint: neither a PyTorch zip archive (.pt) nor a safetensors file",
            ))
        }
    }

    fn open_pth(path: &Path) -> Result<Self> {
        // Official checkpoints hold {"model": state_dict}; a bare state dict is accepted too.
        let pth = candle_core::pickle::PthTensors::new(path, Some("model"))
            .or_else(|_| candle_core::pickle::PthTensors::new(path, None))
            .map_err(|e| {
                ckpt_err(
                    path,
                    format!("not a readable PyTorch zip checkpoint (truncated or corrupt?): {e}"),
                )
            })?;
        let shapes: BTreeMap<String, Vec<usize>> = pth
            .tensor_infos()
            .iter()
            .map(|(k, v)| (k.clone(), v.layout.dims().to_vec()))
            .collect();
        if shapes.is_empty() {
            return Err(ckpt_err(
                path,
                "the archive holds no tensors under \"model\" (not a SAM2 checkpoint?)",
            ));
        }
        Ok(Checkpoint {
            path: path.to_path_buf(),
            shapes,
            store: Store::Pth(pth),
        })
    }

    fn open_safetensors(path: &Path) -> Result<Self> {
        // SAFETY: the map is read only while the model loads (the checkpoint is dropped after
        // `build`); a file changed underneath by another process during that time is the same
        // hazard as for any reader of it, and its header and offsets were validated here.
        #[allow(unsafe_code)]
        let st =
            unsafe { candle_core::safetensors::MmapedSafetensors::new(path) }.map_err(|e| {
                ckpt_err(
                    path,
                    format!("not a valid safetensors file (truncated or corrupt?): {e}"),
                )
            })?;
        let shapes = st
            .tensors()
            .into_iter()
            .map(|(k, v)| (k, v.shape().to_vec()))
            .collect();
        Ok(Checkpoint {
            path: path.to_path_buf(),
            shapes,
            store: Store::Mmap(st),
        })
    }

    /// A checkpoint held in memory (tests, random weights).
    pub fn from_tensors(name: &str, tensors: HashMap<String, Tensor>) -> Self {
        let shapes = tensors
            .iter()
            .map(|(k, v)| (k.clone(), v.dims().to_vec()))
            .collect();
        Checkpoint {
            path: PathBuf::from(name),
            shapes,
            store: Store::Map(tensors),
        }
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every tensor name with its shape.
    pub fn shapes(&self) -> &BTreeMap<String, Vec<usize>> {
        &self.shapes
    }

    /// Checks the file against the keys and shapes `cfg` needs; all problems in one error.
    pub fn check(&self, cfg: &Sam2Config) -> Result<()> {
        let expected = expected_keys(cfg)?;
        let mut problems = Vec::new();
        for (k, shape) in &expected {
            match self.shapes.get(k) {
                None => problems.push(format!("missing key {k} (shape {shape:?})")),
                Some(s) if s != shape => problems.push(format!(
                    "key {k} has shape {s:?}, the config needs {shape:?}"
                )),
                Some(_) => {}
            }
        }
        for k in self.shapes.keys() {
            if !expected.contains_key(k) {
                problems.push(format!("unexpected key {k} (not in this config's model)"));
            }
        }
        if problems.is_empty() {
            return Ok(());
        }
        Err(Sam2Error::CheckpointMismatch {
            path: self.path.display().to_string(),
            problems,
        })
    }

    /// A `VarBuilder` over this checkpoint (f32, on `dev`). Call [`Checkpoint::check`] first.
    pub fn var_builder(&self, dev: &Device) -> VarBuilder<'_> {
        VarBuilder::from_backend(Box::new(CkptBackend { ck: self }), DType::F32, dev.clone())
    }

    fn read(&self, name: &str) -> candle_core::Result<Tensor> {
        let t = match &self.store {
            Store::Map(m) => m.get(name).cloned(),
            Store::Pth(p) => p.get(name)?,
            Store::Mmap(m) => match m.get(name) {
                Ok(_) => Some(m.load(name, &Device::Cpu)?),
                Err(_) => None,
            },
        };
        t.ok_or_else(|| candle_core::Error::Msg(format!("missing key {name}")))
    }
}

impl Sam2Base {
    /// Opens a checkpoint, checks every key and shape, and builds the model on `dev`.
    pub fn from_checkpoint(cfg: &Sam2Config, ck: &Checkpoint, dev: &Device) -> Result<Self> {
        cfg.validate()?;
        ck.check(cfg)?;
        Self::build(cfg, ck.var_builder(dev)).map_err(|e| Sam2Error::Checkpoint {
            path: ck.path().display().to_string(),
            message: e.to_string(),
        })
    }
}

struct CkptBackend<'a> {
    ck: &'a Checkpoint,
}

impl SimpleBackend for CkptBackend<'_> {
    fn get(
        &self,
        s: Shape,
        name: &str,
        _: Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let t = self.ck.read(name).map_err(|e| {
            candle_core::Error::Msg(format!("{}: {name}: {e}", self.ck.path.display()))
        })?;
        if t.shape() != &s {
            candle_core::bail!(
                "{}: key {name} has shape {:?}, expected {:?}",
                self.ck.path.display(),
                t.dims(),
                s.dims()
            );
        }
        t.to_dtype(dtype)?.to_device(dev)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        self.ck.read(name)?.to_dtype(dtype)?.to_device(dev)
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.ck.shapes.contains_key(name)
    }
}

/// Records every key a model asks for and hands out generated values.
struct Recorder {
    keys: Arc<Mutex<BTreeMap<String, Vec<usize>>>>,
    fill: Fill,
}

#[derive(Clone, Copy)]
enum Fill {
    Zeros,
    Random(u64),
}

// SplitMix64: a tiny, well-known deterministic generator, so random test weights do not depend
// on a crate's stream staying the same across versions.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn name_hash(name: &str) -> u64 {
    // FNV-1a.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

impl SimpleBackend for Recorder {
    fn get(
        &self,
        s: Shape,
        name: &str,
        _: Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        self.keys
            .lock()
            .map_err(|_| candle_core::Error::Msg("recorder lock poisoned".into()))?
            .insert(name.to_string(), s.dims().to_vec());
        match self.fill {
            Fill::Zeros => Tensor::zeros(s, dtype, dev),
            Fill::Random(seed) => {
                let n = s.elem_count();
                let dims = s.dims();
                // Uniform(-a, a), a = 1/sqrt(fan_in); norms and layer scales around 1 so
                // activations stay in a sensible range through deep stacks.
                let fan_in: usize = if dims.len() >= 2 {
                    dims[1..].iter().product()
                } else {
                    dims[0].max(1)
                };
                let a = 1.0 / (fan_in as f64).sqrt();
                let is_scale = name.ends_with("norm1.weight")
                    || name.ends_with("norm2.weight")
                    || name.ends_with("norm3.weight")
                    || name.ends_with("norm4.weight")
                    || name.ends_with("norm.weight")
                    || name.ends_with("norm_final_attn.weight")
                    || (name.contains("output_upscaling.1") && name.ends_with("weight"))
                    || (name.contains("mask_downscaling") && name.ends_with(".1.weight"))
                    || (name.contains("mask_downscaling") && name.ends_with(".4.weight"));
                let mut st = seed ^ name_hash(name);
                let v: Vec<f32> = (0..n)
                    .map(|_| {
                        let u = (splitmix(&mut st) >> 11) as f64 / (1u64 << 53) as f64;
                        let r = (2.0 * u - 1.0) * a;
                        (if is_scale { 1.0 + 0.1 * r } else { r }) as f32
                    })
                    .collect();
                Tensor::from_vec(v, s, dev)?.to_dtype(dtype)
            }
        }
    }

    fn get_unchecked(&self, name: &str, _: DType, _: &Device) -> candle_core::Result<Tensor> {
        candle_core::bail!("{name}: the model must ask for a shape")
    }

    fn contains_tensor(&self, _name: &str) -> bool {
        true
    }
}

/// The state-dict keys and shapes a model with this config has (what `model.state_dict()`
/// of the official model holds).
pub fn expected_keys(cfg: &Sam2Config) -> Result<BTreeMap<String, Vec<usize>>> {
    let keys = Arc::new(Mutex::new(BTreeMap::new()));
    let vb = VarBuilder::from_backend(
        Box::new(Recorder {
            keys: keys.clone(),
            fill: Fill::Zeros,
        }),
        DType::F32,
        Device::Cpu,
    );
    Sam2Base::new(cfg, vb)?;
    let out = keys
        .lock()
        .map_err(|_| Sam2Error::Config("recorder lock poisoned".into()))?
        .clone();
    Ok(out)
}

/// A `VarBuilder` with deterministic random weights for `seed` (benchmarks, smoke tests).
pub fn random_var_builder(seed: u64, dev: &Device) -> VarBuilder<'static> {
    VarBuilder::from_backend(
        Box::new(Recorder {
            keys: Arc::new(Mutex::new(BTreeMap::new())),
            fill: Fill::Random(seed),
        }),
        DType::F32,
        dev.clone(),
    )
}

/// The device the CPU build runs on; with the `cuda` feature, the first GPU if there is one.
pub fn default_device() -> Device {
    #[cfg(feature = "cuda")]
    {
        if let Ok(d) = Device::new_cuda(0) {
            return d;
        }
    }
    Device::Cpu
}
