//! Model files: a directory with `config.json` (format version, kind, sizes, normalisation,
//! tensor list and a checksum of the weights) and `weights.safetensors`.
//!
//! Both files are written to temporary names and renamed, weights first, so a crash never leaves
//! a half-written model; the checksum makes a corrupt, truncated or mismatched weights file a
//! clear error instead of silently wrong numbers.

use crate::action::{ActionModel, ActionModelConfig, TrainedActionModel};
use crate::data::Normalizer;
use crate::detect::{DetectModel, DetectModelConfig};
use crate::detector::Detector;
use crate::error::{NnError, Result};
use crate::maml::MamlConfig;
use crate::params::{AdamState, ParamSet, ParamSpec};
use crate::view::InputView;
use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Version of the on-disk layout; bumped on any incompatible change.
pub const FORMAT_VERSION: u32 = 1;
/// Name of the JSON file in a model directory.
pub const CONFIG_FILE: &str = "config.json";
/// Name of the weights file in a model directory.
pub const WEIGHTS_FILE: &str = "weights.safetensors";

#[derive(Debug, Serialize, Deserialize)]
struct TensorEntry {
    name: String,
    shape: Vec<usize>,
}

#[derive(Debug, Serialize, Deserialize)]
struct FileConfig {
    format_version: u32,
    kind: String,
    model: serde_json::Value,
    norm: Normalizer,
    #[serde(default)]
    extra: serde_json::Value,
    weights_fnv1a64: String,
    tensors: Vec<TensorEntry>,
}

/// A meta-learned (pre-trained) Detect Model: the starting point of every Detector.
#[derive(Debug, Clone)]
pub struct MetaDetectModel {
    /// Architecture.
    pub model: DetectModel,
    /// Meta-learned weights.
    pub params: ParamSet,
    /// Input normalisation fitted on the stage-category windows of D_M.
    pub norm: Normalizer,
    /// The MAML settings it was trained with (fine-tuning reuses the inner rate).
    pub maml: MamlConfig,
    /// Outer iterations done (for resuming).
    pub iteration: usize,
    /// The outer Adam state at `iteration` (saved with the model so resuming is exact).
    pub optimizer: Option<AdamState>,
}

#[derive(Debug, Serialize, Deserialize)]
struct MetaExtra {
    maml: MamlConfig,
    iteration: usize,
    /// Adam step count when the optimiser state is stored (tensors `adam.m.*`, `adam.v.*`).
    #[serde(default)]
    adam_steps: Option<u64>,
}

#[derive(Debug, Serialize, Deserialize)]
struct DetectorExtra {
    action: String,
    threshold: f64,
    /// The detector's input view (absent in files written before views existed: identity).
    #[serde(default, skip_serializing_if = "InputView::is_plain")]
    view: InputView,
}

/// [`planguard_util::write_atomic`] with this crate's error.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(planguard_util::write_atomic(path, bytes)?)
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> NnError + '_ {
    move |error| NnError::Io {
        path: path.to_path_buf(),
        error,
    }
}

fn bad(path: &Path, reason: impl Into<String>) -> NnError {
    NnError::ModelFile {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn save(
    dir: &Path,
    kind: &str,
    model: serde_json::Value,
    norm: &Normalizer,
    extra: serde_json::Value,
    params: &ParamSet,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let mut map = HashMap::new();
    let mut tensors = Vec::new();
    for (n, t) in params.names.iter().zip(&params.tensors) {
        let t32 = t
            .to_dtype(DType::F32)
            .map_err(|e| bad(dir, format!("converting {n}: {e}")))?;
        tensors.push(TensorEntry {
            name: n.clone(),
            shape: t.dims().to_vec(),
        });
        map.insert(n.clone(), t32);
    }
    let wpath = dir.join(WEIGHTS_FILE);
    // Serialised in memory (what candle's `safetensors::save` writes, byte for byte), then
    // written like every other file: whole or not at all, and readable as the umask allows
    // (candle's own writer left weights owner-only, 0600).
    let bytes = safetensors::serialize(&map, None)
        .map_err(|e| bad(&wpath, format!("serialising weights: {e}")))?;
    write_atomic(&wpath, &bytes)?;
    let cfg = FileConfig {
        format_version: FORMAT_VERSION,
        kind: kind.to_string(),
        model,
        norm: norm.clone(),
        extra,
        weights_fnv1a64: planguard_util::fnv1a64(&bytes),
        tensors,
    };
    let json = serde_json::to_vec_pretty(&cfg)
        .map_err(|e| bad(dir, format!("serialising config: {e}")))?;
    write_atomic(&dir.join(CONFIG_FILE), &json)
}

struct Loaded {
    cpath: PathBuf,
    cfg: FileConfig,
    tensors: HashMap<String, Tensor>,
    wpath: PathBuf,
}

fn load(dir: &Path, kind: &str) -> Result<Loaded> {
    let cpath = dir.join(CONFIG_FILE);
    let text = std::fs::read(&cpath).map_err(io_err(&cpath))?;
    let value: serde_json::Value =
        serde_json::from_slice(&text).map_err(|e| bad(&cpath, format!("not valid JSON: {e}")))?;
    let found = value
        .get("format_version")
        .and_then(|v| v.as_u64())
        .ok_or_else(|| bad(&cpath, "no format_version field"))?;
    if found != FORMAT_VERSION as u64 {
        return Err(NnError::FormatVersion {
            path: cpath,
            found: found as u32,
            expected: FORMAT_VERSION,
        });
    }
    let cfg: FileConfig =
        serde_json::from_value(value).map_err(|e| bad(&cpath, format!("bad config: {e}")))?;
    if cfg.kind != kind {
        return Err(bad(
            &cpath,
            format!("holds a '{}', expected a '{kind}'", cfg.kind),
        ));
    }
    let wpath = dir.join(WEIGHTS_FILE);
    let bytes = std::fs::read(&wpath).map_err(io_err(&wpath))?;
    let sum = planguard_util::fnv1a64(&bytes);
    if sum != cfg.weights_fnv1a64 {
        return Err(bad(
            &wpath,
            format!("checksum {sum} does not match {} recorded in {}: the file is corrupt, truncated or from another model", cfg.weights_fnv1a64, cpath.display()),
        ));
    }
    let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
        .map_err(|e| bad(&wpath, format!("not a valid safetensors file: {e}")))?;
    Ok(Loaded {
        cpath,
        cfg,
        tensors,
        wpath,
    })
}

fn params_from(l: &Loaded, specs: &[ParamSpec], dtype: DType) -> Result<ParamSet> {
    params_from_n(l, specs, dtype, specs.len())
}

/// The tensors of `specs` (checked), when the file holds `total` tensors in all.
fn params_from_n(l: &Loaded, specs: &[ParamSpec], dtype: DType, total: usize) -> Result<ParamSet> {
    let mut names = Vec::new();
    let mut tensors = Vec::new();
    for s in specs {
        let t = l
            .tensors
            .get(&s.name)
            .ok_or_else(|| bad(&l.wpath, format!("missing tensor '{}'", s.name)))?;
        if t.dims() != s.shape.as_slice() {
            return Err(bad(
                &l.wpath,
                format!(
                    "tensor '{}' has shape {:?}, the config implies {:?}",
                    s.name,
                    t.dims(),
                    s.shape
                ),
            ));
        }
        let v = t
            .to_dtype(DType::F32)
            .and_then(|t| t.flatten_all()?.to_vec1::<f32>())
            .map_err(|e| bad(&l.wpath, format!("reading '{}': {e}", s.name)))?;
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(bad(
                &l.wpath,
                format!("tensor '{}' has a non-finite value at {i}", s.name),
            ));
        }
        names.push(s.name.clone());
        tensors.push(
            t.to_dtype(dtype)
                .map_err(|e| bad(&l.wpath, e.to_string()))?,
        );
    }
    if l.tensors.len() != total {
        return Err(bad(
            &l.wpath,
            format!("{} tensors, expected {total}", l.tensors.len()),
        ));
    }
    Ok(ParamSet { names, tensors })
}

fn check_norm(l: &Loaded, dim: usize) -> Result<()> {
    let n = &l.cfg.norm;
    if n.mean.len() != dim || n.std.len() != dim {
        return Err(bad(
            &l.cpath,
            format!(
                "normalisation has {} features, the model {dim}",
                n.mean.len()
            ),
        ));
    }
    if n.std.iter().any(|s| !(s.is_finite() && *s > 0.0)) || n.mean.iter().any(|m| !m.is_finite()) {
        return Err(bad(
            &l.cpath,
            "normalisation has a non-finite mean or a non-positive std",
        ));
    }
    Ok(())
}

fn parse<T: serde::de::DeserializeOwned>(
    l: &Loaded,
    v: &serde_json::Value,
    what: &str,
) -> Result<T> {
    serde_json::from_value(v.clone()).map_err(|e| bad(&l.cpath, format!("bad {what}: {e}")))
}

fn to_json<T: Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).expect("plain data serialises")
}

/// Saves a trained Action Model to `dir`.
pub fn save_action_model(m: &TrainedActionModel, dir: &Path) -> Result<()> {
    save(
        dir,
        "action_model",
        to_json(&m.model.config),
        &m.norm,
        serde_json::Value::Null,
        &m.params,
    )
}

/// Loads an Action Model saved by [`save_action_model`].
pub fn load_action_model(dir: &Path) -> Result<TrainedActionModel> {
    let l = load(dir, "action_model")?;
    let cfg: ActionModelConfig = parse(&l, &l.cfg.model, "action model config")?;
    let model = ActionModel::new(cfg, DType::F32).map_err(|e| bad(&l.cpath, e.to_string()))?;
    check_norm(&l, model.config.input_dim)?;
    let params = params_from(&l, &model.specs(), DType::F32)?;
    Ok(TrainedActionModel {
        model,
        params,
        norm: l.cfg.norm.clone(),
    })
}

/// Saves a meta-learned Detect Model (and its optimiser state, if any) to `dir`.
pub fn save_detect_model(m: &MetaDetectModel, dir: &Path) -> Result<()> {
    let mut all = m.params.clone();
    let adam_steps = match &m.optimizer {
        Some(st) if !st.m.is_empty() => {
            for (prefix, ts) in [("adam.m.", &st.m), ("adam.v.", &st.v)] {
                for (n, t) in m.params.names.iter().zip(ts.iter()) {
                    all.names.push(format!("{prefix}{n}"));
                    all.tensors.push(t.clone());
                }
            }
            Some(st.t)
        }
        _ => None,
    };
    let extra = to_json(&MetaExtra {
        maml: m.maml.clone(),
        iteration: m.iteration,
        adam_steps,
    });
    save(
        dir,
        "detect_model",
        to_json(&m.model.config),
        &m.norm,
        extra,
        &all,
    )
}

/// Loads a meta-learned Detect Model saved by [`save_detect_model`].
pub fn load_detect_model(dir: &Path) -> Result<MetaDetectModel> {
    let l = load(dir, "detect_model")?;
    let cfg: DetectModelConfig = parse(&l, &l.cfg.model, "detect model config")?;
    let extra: MetaExtra = parse(&l, &l.cfg.extra, "MAML settings")?;
    let model = DetectModel::new(cfg, DType::F32).map_err(|e| bad(&l.cpath, e.to_string()))?;
    check_norm(&l, model.config.input_dim)?;
    let specs = model.specs();
    let total = if extra.adam_steps.is_some() {
        3 * specs.len()
    } else {
        specs.len()
    };
    let params = params_from_n(&l, &specs, DType::F32, total)?;
    let optimizer = match extra.adam_steps {
        Some(t) => {
            let moments = |prefix: &str| -> Result<Vec<Tensor>> {
                let named: Vec<ParamSpec> = specs
                    .iter()
                    .map(|s| ParamSpec {
                        name: format!("{prefix}{}", s.name),
                        ..s.clone()
                    })
                    .collect();
                Ok(params_from_n(&l, &named, DType::F32, total)?.tensors)
            };
            Some(AdamState {
                m: moments("adam.m.")?,
                v: moments("adam.v.")?,
                t,
            })
        }
        None => None,
    };
    Ok(MetaDetectModel {
        model,
        params,
        norm: l.cfg.norm.clone(),
        maml: extra.maml,
        iteration: extra.iteration,
        optimizer,
    })
}

/// Saves a fine-tuned Detector to `dir`.
pub fn save_detector(d: &Detector, dir: &Path) -> Result<()> {
    let extra = to_json(&DetectorExtra {
        action: d.action.clone(),
        threshold: d.threshold,
        view: d.view().clone(),
    });
    save(
        dir,
        "detector",
        to_json(&d.model().config),
        d.norm(),
        extra,
        d.params(),
    )
}

/// Loads a Detector saved by [`save_detector`].
pub fn load_detector(dir: &Path) -> Result<Detector> {
    let l = load(dir, "detector")?;
    let cfg: DetectModelConfig = parse(&l, &l.cfg.model, "detect model config")?;
    let extra: DetectorExtra = parse(&l, &l.cfg.extra, "detector settings")?;
    if !(0.0..=1.0).contains(&extra.threshold) {
        return Err(bad(
            &l.cpath,
            format!("threshold {} is not in [0, 1]", extra.threshold),
        ));
    }
    let model = DetectModel::new(cfg, DType::F32).map_err(|e| bad(&l.cpath, e.to_string()))?;
    check_norm(&l, model.config.input_dim)?;
    let params = params_from(&l, &model.specs(), DType::F32)?;
    Detector::new(
        extra.action,
        model,
        params,
        l.cfg.norm.clone(),
        extra.threshold,
    )
    .and_then(|d| d.with_view(extra.view))
    .map_err(|e| bad(&l.cpath, e.to_string()))
}
