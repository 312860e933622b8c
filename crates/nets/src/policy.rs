//! Policy files: `policy.safetensors` (weights and normaliser statistics) and
//! `policy.json` (what the weights mean), side by side in one directory.
//!
//! The safetensors file is plain: Python reads it with
//! `safetensors.numpy.load_file`; its header also carries the JSON metadata
//! under the key `qmp`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors, View};
use serde::{Deserialize, Serialize};

use crate::mlp::{Activation, Layer, Mlp};
use crate::normalizer::{InputNormalizer, Normalizer};
use crate::tensor::{from_vec, with_f32};
use crate::{NetError, Result, SwitchKernel};

/// Version of the policy file layout; bumped on any incompatible change.
pub const FORMAT_VERSION: u32 = 1;
/// File name of the weights.
pub const WEIGHTS_FILE: &str = "policy.safetensors";
/// File name of the metadata.
pub const META_FILE: &str = "policy.json";

/// What a policy's tensors mean.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyMeta {
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// Task the policy was trained on (`pick-and-place`, ...).
    pub task: String,
    /// Observation fields the network reads, in order, with their widths.
    pub obs_fields: Vec<(String, usize)>,
    /// Observation width (sum of `obs_fields`).
    pub obs_dim: usize,
    /// Goal width; the goal follows the observation in the network input.
    pub goal_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Whether the critic is included.
    pub has_critic: bool,
}

/// Why a policy cannot read an observation layout.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FieldMismatch {
    /// The layout has no field of this name.
    Missing {
        /// The field the policy reads.
        field: String,
        /// Its width in the policy's layout.
        width: usize,
    },
    /// The layout has the field, at another width.
    Width {
        /// The field the policy reads.
        field: String,
        /// Its width in the policy's layout.
        reads: usize,
        /// Its width in the other layout.
        has: usize,
    },
}

/// Where the fields a policy reads sit in another observation layout: the
/// input adapter that lets a policy trained on one task act on another
/// whose observation has every field it reads.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ObsAdapter {
    /// For each field the policy reads, in its order: (offset, width).
    cuts: Vec<(usize, usize)>,
}

impl ObsAdapter {
    /// The adapter from `layout` (fields and widths, in order) to the fields of `meta`.
    pub fn new(meta: &PolicyMeta, layout: &[(&str, usize)]) -> std::result::Result<ObsAdapter, FieldMismatch> {
        let mut cuts = Vec::with_capacity(meta.obs_fields.len());
        for (field, width) in &meta.obs_fields {
            let mut offset = 0;
            let mut found = None;
            for &(name, w) in layout {
                if name == field {
                    found = Some((offset, w));
                }
                offset += w;
            }
            match found {
                Some((o, w)) if w == *width => cuts.push((o, w)),
                Some((_, has)) => {
                    return Err(FieldMismatch::Width {
                        field: field.clone(),
                        reads: *width,
                        has,
                    });
                }
                None => {
                    return Err(FieldMismatch::Missing {
                        field: field.clone(),
                        width: *width,
                    });
                }
            }
        }
        Ok(ObsAdapter { cuts })
    }

    /// Appends the policy's observation, cut out of one observation of the layout.
    pub fn cut(&self, obs: &[f32], out: &mut Vec<f32>) {
        for &(o, w) in &self.cuts {
            out.extend_from_slice(&obs[o..o + w]);
        }
    }
}

/// The networks an actor needs to act (and, with a critic, to score candidates).
#[derive(Clone, Debug)]
pub struct Policy {
    /// The deterministic actor.
    pub actor: Mlp,
    /// The critic, if any.
    pub critic: Option<Mlp>,
    /// Input normaliser.
    pub norm: InputNormalizer,
}

/// A policy as saved: metadata and networks.
#[derive(Clone, Debug)]
pub struct SavedPolicy {
    /// Metadata.
    pub meta: PolicyMeta,
    /// The networks.
    pub policy: Policy,
}

impl Policy {
    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.norm.obs.dim()
    }

    /// Goal width.
    pub fn goal_dim(&self) -> usize {
        self.norm.goal.dim()
    }

    /// Normalised network inputs (obs ++ goal) for rows of raw observations and goals.
    pub fn inputs(&self, obs: &[f32], goals: &[f32]) -> Result<candle_core::Tensor> {
        let x = self.norm.normalize_batch(obs, goals);
        let cols = self.norm.input_dim();
        from_vec(x, &[obs.len() / self.obs_dim(), cols])
    }

    /// Deterministic actions for rows of raw observations and goals, row-major.
    pub fn act(&self, obs: &[f32], goals: &[f32]) -> Result<Vec<f32>> {
        let y = self.actor.forward(&self.inputs(obs, goals)?)?;
        Ok(y.flatten_all()?.to_vec1()?)
    }

    /// Critic values `Q(o, g, a)`, one per row; `None` without a critic.
    pub fn q_values(&self, obs: &[f32], goals: &[f32], actions: &[f32]) -> Result<Option<Vec<f32>>> {
        let Some(critic) = &self.critic else { return Ok(None) };
        let x = self.inputs(obs, goals)?;
        let n = x.dims()[0];
        let a = from_vec(actions.to_vec(), &[n, actions.len() / n.max(1)])?;
        let q = critic.forward(&candle_core::Tensor::cat(&[&x, &a], 1)?)?;
        Ok(Some(q.flatten_all()?.to_vec1()?))
    }

    /// [`Policy::act`] for the behaviour policy: on AMX tiles where the
    /// program selected an AMX kernel ([`crate::amx::select`]), else (the
    /// default) exactly `act`. Not for test episodes or training.
    pub fn act_fast(&self, obs: &[f32], goals: &[f32]) -> Result<Vec<f32>> {
        self.act_on(crate::kernel::in_use(), obs, goals)
    }

    /// [`Policy::q_values`] for scoring candidates: on AMX tiles where the
    /// program selected an AMX kernel, else (the default) exactly `q_values`.
    pub fn q_values_fast(&self, obs: &[f32], goals: &[f32], actions: &[f32]) -> Result<Option<Vec<f32>>> {
        self.q_values_on(crate::kernel::in_use(), obs, goals, actions)
    }

    /// [`Policy::act_fast`] on `kernel`, which this machine must run.
    fn act_on(&self, kernel: SwitchKernel, obs: &[f32], goals: &[f32]) -> Result<Vec<f32>> {
        if kernel == SwitchKernel::F32 {
            return self.act(obs, goals);
        }
        let x = self.norm.normalize_batch(obs, goals);
        let rows = x.len() / self.norm.input_dim();
        match crate::amx::forward_on(kernel, &self.actor, &x, rows)? {
            Some(y) => Ok(y),
            // No rows: nothing for the tiles to do.
            None => self.act(obs, goals),
        }
    }

    /// [`Policy::q_values_fast`] on `kernel`, which this machine must run.
    fn q_values_on(
        &self,
        kernel: SwitchKernel,
        obs: &[f32],
        goals: &[f32],
        actions: &[f32],
    ) -> Result<Option<Vec<f32>>> {
        let Some(critic) = &self.critic else { return Ok(None) };
        let (od, gd) = (self.obs_dim(), self.goal_dim());
        let rows = obs.len() / od;
        let ad = critic.input_dim() - od - gd;
        if kernel == SwitchKernel::F32 || rows == 0 || actions.len() != rows * ad || goals.len() != rows * gd {
            // The exact path, which also reports shapes that do not fit.
            return self.q_values(obs, goals, actions);
        }
        let mut x = Vec::with_capacity(rows * critic.input_dim());
        for (r, a) in actions.chunks_exact(ad).enumerate() {
            self.norm
                .push_row(&obs[r * od..(r + 1) * od], &goals[r * gd..(r + 1) * gd], &mut x);
            x.extend_from_slice(a);
        }
        crate::amx::forward_on(kernel, critic, &x, rows)
    }
}

/// How a policy's network parameters are stored in its safetensors file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// Exact: policy files and checkpoints.
    F32,
    /// Half the bytes, about three decimal digits: weight messages.
    F16,
}

struct Raw {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl View for &Raw {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        (&self.bytes).into()
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

fn f32_raw(data: &[f32], shape: Vec<usize>) -> Raw {
    Raw {
        dtype: Dtype::F32,
        shape,
        bytes: data.iter().flat_map(|x| x.to_le_bytes()).collect(),
    }
}

/// Rounds to the nearest f16; a value beyond f16's range becomes an
/// infinity, which [`SavedPolicy::from_bytes`] refuses.
fn f16_raw(data: &[f32], shape: Vec<usize>) -> Raw {
    Raw {
        dtype: Dtype::F16,
        shape,
        bytes: data
            .iter()
            .flat_map(|&x| half::f16::from_f32(x).to_le_bytes())
            .collect(),
    }
}

fn f64_raw(data: &[f64], shape: Vec<usize>) -> Raw {
    Raw {
        dtype: Dtype::F64,
        shape,
        bytes: data.iter().flat_map(|x| x.to_le_bytes()).collect(),
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename, so a
/// crash never leaves a half-written file behind.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(NetError::io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(NetError::io(path))
}

impl SavedPolicy {
    /// The policy as one safetensors file in memory (metadata in the header
    /// under `qmp`): what `policy.safetensors` holds, and what weight
    /// messages carry.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        self.to_bytes_as(Precision::F32)
    }

    /// [`SavedPolicy::to_bytes`] with the networks' parameters stored at
    /// `precision` (the normaliser stays exact): f16 halves a weight
    /// message. [`SavedPolicy::from_bytes`] reads either, into f32 networks.
    pub fn to_bytes_as(&self, precision: Precision) -> Result<Vec<u8>> {
        let mut raws: Vec<(String, Raw)> = Vec::new();
        let mut nets = vec![("actor", &self.policy.actor)];
        if let Some(c) = &self.policy.critic {
            nets.push(("critic", c));
        }
        for (prefix, net) in nets {
            for (name, t) in net.named_tensors(prefix) {
                let shape = t.dims().to_vec();
                raws.push((
                    name,
                    with_f32(&t, |d| match precision {
                        Precision::F32 => f32_raw(d, shape),
                        Precision::F16 => f16_raw(d, shape),
                    })?,
                ));
            }
        }
        for (part, n) in [("obs", &self.policy.norm.obs), ("goal", &self.policy.norm.goal)] {
            let d = n.dim();
            raws.push((format!("norm.{part}.mean"), f32_raw(&n.mean, vec![d])));
            raws.push((format!("norm.{part}.std"), f32_raw(&n.std, vec![d])));
            raws.push((format!("norm.{part}.sum"), f64_raw(&n.sum, vec![d])));
            raws.push((format!("norm.{part}.sumsq"), f64_raw(&n.sumsq, vec![d])));
            raws.push((format!("norm.{part}.count"), f64_raw(&[n.count], vec![1])));
        }
        let meta = serde_json::to_string(&self.meta).expect("metadata serialises");
        let header = HashMap::from([("qmp".to_string(), meta)]);
        safetensors::serialize(raws.iter().map(|(n, r)| (n.as_str(), r)), Some(header))
            .map_err(|e| NetError::bad_file(Path::new("<memory>"), format!("cannot serialise: {e}")))
    }

    /// Writes `dir/policy.safetensors` and `dir/policy.json`.
    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(NetError::io(dir))?;
        write_atomic(&dir.join(WEIGHTS_FILE), &self.to_bytes()?)?;
        let json = serde_json::to_vec_pretty(&self.meta).expect("metadata serialises");
        write_atomic(&dir.join(META_FILE), &json)
    }

    /// Reads a policy directory written by [`SavedPolicy::save`].
    pub fn load(dir: &Path) -> Result<Self> {
        let meta_path = dir.join(META_FILE);
        let text = std::fs::read_to_string(&meta_path).map_err(NetError::io(&meta_path))?;
        let meta = parse_meta(&text, &meta_path)?;
        let path: PathBuf = dir.join(WEIGHTS_FILE);
        let bytes = std::fs::read(&path).map_err(NetError::io(&path))?;
        decode(&bytes, meta, &path)
    }

    /// Reads what [`SavedPolicy::to_bytes`] wrote (`origin` names the source in errors).
    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<Self> {
        let path = Path::new(origin);
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| NetError::bad_file(path, format!("not a safetensors file: {e}")))?;
        let text = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get("qmp"))
            .ok_or_else(|| NetError::bad_file(path, "no `qmp` metadata in the safetensors header"))?;
        let meta = parse_meta(text, path)?;
        decode(bytes, meta, path)
    }
}

/// Parses policy metadata, refusing other format versions.
fn parse_meta(text: &str, path: &Path) -> Result<PolicyMeta> {
    let version: serde_json::Value =
        serde_json::from_str(text).map_err(|e| NetError::bad_file(path, format!("not JSON: {e}")))?;
    let found = version.get("format_version").and_then(|v| v.as_u64());
    if found != Some(FORMAT_VERSION as u64) {
        return Err(NetError::bad_file(
            path,
            format!(
                "policy format version {found:?}, this build reads {FORMAT_VERSION}: re-export the policy with this build"
            ),
        ));
    }
    serde_json::from_str(text).map_err(|e| NetError::bad_file(path, e.to_string()))
}

/// The networks of a safetensors file, checked against `meta`.
fn decode(bytes: &[u8], meta: PolicyMeta, path: &Path) -> Result<SavedPolicy> {
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| NetError::bad_file(path, format!("not a safetensors file: {e}")))?;
    let file = Tensors { st, path };
    let input = meta.obs_dim + meta.goal_dim;
    // Layer widths: the input, the hidden layers, the output.
    let sizes = |first: usize, last: usize| [&[first][..], &meta.hidden, &[last]].concat();
    let actor = file.mlp("actor", &sizes(input, meta.action_dim), Activation::Tanh)?;
    let critic = if meta.has_critic {
        Some(file.mlp("critic", &sizes(input + meta.action_dim, 1), Activation::Linear)?)
    } else {
        None
    };
    let norm = InputNormalizer {
        obs: file.normalizer("obs", meta.obs_dim)?,
        goal: file.normalizer("goal", meta.goal_dim)?,
    };
    Ok(SavedPolicy {
        meta,
        policy: Policy { actor, critic, norm },
    })
}

/// The tensors of a safetensors file, read by name and checked (errors name
/// `path`).
struct Tensors<'a> {
    st: SafeTensors<'a>,
    path: &'a Path,
}

impl<'a> Tensors<'a> {
    /// Tensor `name`, which must hold `dtype` values.
    fn get(&self, name: &str, dtype: Dtype) -> Result<TensorView<'a>> {
        let t = self
            .st
            .tensor(name)
            .map_err(|_| NetError::bad_file(self.path, format!("missing tensor `{name}`")))?;
        if t.dtype() != dtype {
            return Err(NetError::bad_file(
                self.path,
                format!("tensor `{name}` is {:?}, expected {dtype:?}", t.dtype()),
            ));
        }
        Ok(t)
    }

    /// The values of f32 tensor `name`, and its shape; NaN or infinity is refused.
    fn f32s(&self, name: &str) -> Result<(Vec<f32>, Vec<usize>)> {
        let t = self.get(name, Dtype::F32)?;
        let v: Vec<f32> = t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        self.finite(name, v.iter().all(|x| x.is_finite()))?;
        Ok((v, t.shape().to_vec()))
    }

    /// The values of f64 tensor `name`; NaN or infinity is refused.
    fn f64s(&self, name: &str) -> Result<Vec<f64>> {
        let v: Vec<f64> = self
            .get(name, Dtype::F64)?
            .data()
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        self.finite(name, v.iter().all(|x| x.is_finite()))?;
        Ok(v)
    }

    fn finite(&self, name: &str, ok: bool) -> Result<()> {
        if ok {
            Ok(())
        } else {
            Err(NetError::bad_file(
                self.path,
                format!("tensor `{name}` holds NaN or infinity"),
            ))
        }
    }

    /// Network `prefix` (`actor`, `critic`) with layer widths `sizes`.
    /// The values of network parameter `name` (f32, or f16 widened to f32),
    /// and its shape; NaN or infinity is refused.
    fn params(&self, name: &str) -> Result<(Vec<f32>, Vec<usize>)> {
        let t = self
            .st
            .tensor(name)
            .map_err(|_| NetError::bad_file(self.path, format!("missing tensor `{name}`")))?;
        if t.dtype() != Dtype::F16 {
            return self.f32s(name);
        }
        let v: Vec<f32> = t
            .data()
            .chunks_exact(2)
            .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect();
        self.finite(name, v.iter().all(|x| x.is_finite()))?;
        Ok((v, t.shape().to_vec()))
    }

    fn mlp(&self, prefix: &str, sizes: &[usize], out: Activation) -> Result<Mlp> {
        let mut layers = Vec::new();
        for (i, s) in sizes.windows(2).enumerate() {
            let (w, ws) = self.params(&format!("{prefix}.{i}.w"))?;
            let (b, bs) = self.params(&format!("{prefix}.{i}.b"))?;
            if ws != [s[0], s[1]] || bs != [s[1]] {
                return Err(NetError::bad_file(
                    self.path,
                    format!("{prefix} layer {i} has shape {ws:?}, metadata says {:?}", [s[0], s[1]]),
                ));
            }
            layers.push(Layer {
                w: from_vec(w, &ws)?,
                b: from_vec(b, &bs)?,
            });
        }
        Ok(Mlp { layers, out })
    }

    /// Normaliser `part` (`obs`, `goal`) of width `dim`.
    fn normalizer(&self, part: &str, dim: usize) -> Result<Normalizer> {
        let n = Normalizer {
            mean: self.f32s(&format!("norm.{part}.mean"))?.0,
            std: self.f32s(&format!("norm.{part}.std"))?.0,
            sum: self.f64s(&format!("norm.{part}.sum"))?,
            sumsq: self.f64s(&format!("norm.{part}.sumsq"))?,
            count: self
                .f64s(&format!("norm.{part}.count"))?
                .first()
                .copied()
                .unwrap_or(0.0),
        };
        if n.dim() != dim || n.mean.len() != dim || n.std.len() != dim {
            return Err(NetError::bad_file(
                self.path,
                format!("normaliser `{part}` has width {}, metadata says {dim}", n.dim()),
            ));
        }
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn policy() -> SavedPolicy {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut norm = InputNormalizer::new(3, 2);
        norm.obs.update(&[0.0, 1.0, 2.0, 3.0, 5.0, 8.0]);
        norm.goal.update(&[1.0, -1.0]);
        SavedPolicy {
            meta: PolicyMeta {
                format_version: FORMAT_VERSION,
                task: "reach".into(),
                obs_fields: vec![("grip_pos".into(), 3)],
                obs_dim: 3,
                goal_dim: 2,
                action_dim: 4,
                hidden: vec![8, 8],
                has_critic: true,
            },
            policy: Policy {
                actor: Mlp::new(&[5, 8, 8, 4], Activation::Tanh, &mut rng).unwrap(),
                critic: Some(Mlp::new(&[9, 8, 8, 1], Activation::Linear, &mut rng).unwrap()),
                norm,
            },
        }
    }

    /// Rows of raw observations, goals and actions for [`policy`]'s widths.
    const OBS: [f32; 9] = [0.3, -2.0, 7.0, 1.0, 1.0, 1.0, 4.0, 0.5, -1.0];
    const GOALS: [f32; 6] = [0.5, 0.2, -0.4, 9.0, 1.5, -0.3];
    const ACTS: [f32; 12] = [0.1, -0.7, 0.9, 0.0, 0.5, 0.5, -0.5, 0.2, 1.0, -1.0, 0.3, 0.3];

    /// Without a selected kernel the behaviour policy's passes are the f32
    /// ones, to the bit, on every CPU.
    #[test]
    fn fast_passes_are_the_f32_ones_by_default() {
        let p = policy().policy;
        assert_eq!(
            crate::kernel::in_use(),
            SwitchKernel::F32,
            "no test selects an AMX kernel"
        );
        assert_eq!(p.act_fast(&OBS, &GOALS).unwrap(), p.act(&OBS, &GOALS).unwrap());
        assert_eq!(
            p.q_values_fast(&OBS, &GOALS, &ACTS).unwrap(),
            p.q_values(&OBS, &GOALS, &ACTS).unwrap()
        );
        assert!(p.q_values_fast(&OBS, &GOALS, &ACTS[1..]).is_err());
        assert_eq!(crate::amx::kernel_name(), "f32");
    }

    /// On every kernel this CPU runs (on AMX tiles where there is AMX), the
    /// behaviour policy's passes agree with the f32 passes, and wrong shapes
    /// are errors.
    #[test]
    fn fast_passes_agree_with_the_exact_ones() {
        let p = policy().policy;
        let close = |a: &[f32], b: &[f32]| {
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() <= 0.02 * (1.0 + y.abs()), "{a:?} vs {b:?}");
            }
        };
        for k in SwitchKernel::ALL
            .into_iter()
            .filter(|&k| crate::amx::missing(k).is_none())
        {
            close(&p.act_on(k, &OBS, &GOALS).unwrap(), &p.act(&OBS, &GOALS).unwrap());
            close(
                &p.q_values_on(k, &OBS, &GOALS, &ACTS).unwrap().unwrap(),
                &p.q_values(&OBS, &GOALS, &ACTS).unwrap().unwrap(),
            );
            assert!(p.q_values_on(k, &OBS, &GOALS, &ACTS[1..]).is_err(), "{k}");
        }
    }

    #[test]
    fn save_then_load_gives_identical_actions() {
        let dir = std::env::temp_dir().join(format!("qmp-policy-{}", std::process::id()));
        let p = policy();
        p.save(&dir).unwrap();
        let q = SavedPolicy::load(&dir).unwrap();
        let (obs, goals) = ([0.3, -2.0, 7.0, 1.0, 1.0, 1.0], [0.5, 0.2, -0.4, 9.0]);
        assert_eq!(p.policy.act(&obs, &goals).unwrap(), q.policy.act(&obs, &goals).unwrap());
        let acts = [0.1; 8];
        assert_eq!(
            p.policy.q_values(&obs, &goals, &acts).unwrap(),
            q.policy.q_values(&obs, &goals, &acts).unwrap()
        );
        assert_eq!(p.policy.norm, q.policy.norm);
        assert_eq!(q.meta, p.meta);
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn bytes_round_trip_and_garbage_is_refused() {
        let p = policy();
        let q = SavedPolicy::from_bytes(&p.to_bytes().unwrap(), "msg").unwrap();
        let (obs, goals) = ([0.3, -2.0, 7.0], [0.5, 0.2]);
        assert_eq!(p.policy.act(&obs, &goals).unwrap(), q.policy.act(&obs, &goals).unwrap());
        assert_eq!(q.meta, p.meta);
        let err = SavedPolicy::from_bytes(b"garbage bytes", "msg")
            .unwrap_err()
            .to_string();
        assert!(err.contains("not a safetensors file"), "{err}");
        let mut cut = p.to_bytes().unwrap();
        cut.truncate(cut.len() / 2);
        assert!(SavedPolicy::from_bytes(&cut, "msg").is_err());
        let mut poisoned = policy();
        poisoned.policy.norm.obs.mean[1] = f32::NAN;
        let err = SavedPolicy::from_bytes(&poisoned.to_bytes().unwrap(), "msg")
            .unwrap_err()
            .to_string();
        assert!(err.contains("`norm.obs.mean` holds NaN or infinity"), "{err}");
    }

    /// f16 networks take about half the bytes, act within f16's rounding of
    /// the f32 ones, keep the normaliser exact, and an overflow is refused.
    #[test]
    fn f16_networks_are_half_the_bytes_and_round_to_three_digits() {
        let p = policy();
        let (full, half) = (p.to_bytes().unwrap(), p.to_bytes_as(Precision::F16).unwrap());
        let q = SavedPolicy::from_bytes(&half, "msg").unwrap();
        assert_eq!(q.policy.norm, p.policy.norm);
        assert_eq!(q.meta, p.meta);
        let near = |a: Vec<f32>, b: Vec<f32>| {
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() <= 2e-3 * (1.0 + y.abs()), "{a:?} vs {b:?}");
            }
            a != b
        };
        let rounded = near(q.policy.act(&OBS, &GOALS).unwrap(), p.policy.act(&OBS, &GOALS).unwrap());
        let q_rounded = near(
            q.policy.q_values(&OBS, &GOALS, &ACTS).unwrap().unwrap(),
            p.policy.q_values(&OBS, &GOALS, &ACTS).unwrap().unwrap(),
        );
        assert!(rounded && q_rounded, "f16 parameters should round the outputs");
        let params = |m: &Mlp| {
            m.to_state()
                .unwrap()
                .params
                .iter()
                .map(|(w, b)| w.len() + b.len())
                .sum::<usize>()
        };
        let n = params(&p.policy.actor) + params(p.policy.critic.as_ref().unwrap());
        // Two bytes saved per parameter, give or take the header's padding and offsets.
        assert!(
            (full.len() - half.len()).abs_diff(2 * n) <= 64,
            "{} {} {n}",
            full.len(),
            half.len()
        );

        let mut big = policy();
        let mut state = big.policy.actor.to_state().unwrap();
        state.params[0].0[3] = 1e6;
        big.policy.actor = Mlp::from_state(&state).unwrap().unwrap();
        let err = SavedPolicy::from_bytes(&big.to_bytes_as(Precision::F16).unwrap(), "msg")
            .unwrap_err()
            .to_string();
        assert!(err.contains("`actor.0.w` holds NaN or infinity"), "{err}");
    }

    #[test]
    fn networks_that_do_not_match_the_metadata_are_refused() {
        let mut p = policy();
        p.meta.hidden = vec![8, 9];
        let err = SavedPolicy::from_bytes(&p.to_bytes().unwrap(), "msg")
            .unwrap_err()
            .to_string();
        assert_eq!(err, "msg: actor layer 1 has shape [8, 8], metadata says [8, 9]");
        let mut p = policy();
        p.meta.obs_dim = 4;
        let err = SavedPolicy::from_bytes(&p.to_bytes().unwrap(), "msg")
            .unwrap_err()
            .to_string();
        assert_eq!(err, "msg: actor layer 0 has shape [5, 8], metadata says [6, 8]");
    }

    #[test]
    fn other_format_versions_are_refused() {
        let dir = std::env::temp_dir().join(format!("qmp-policy-v-{}", std::process::id()));
        policy().save(&dir).unwrap();
        let meta = dir.join(META_FILE);
        let text = std::fs::read_to_string(&meta)
            .unwrap()
            .replace("\"format_version\": 1", "\"format_version\": 99");
        std::fs::write(&meta, text).unwrap();
        let err = SavedPolicy::load(&dir).unwrap_err().to_string();
        assert!(
            err.contains("format version Some(99)") && err.contains("re-export"),
            "{err}"
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn adapter_cuts_the_fields_the_policy_reads_from_another_layout() {
        let mut meta = policy().meta;
        meta.obs_fields = vec![("b".into(), 2), ("a".into(), 1)];
        let layout = [("a", 1), ("x", 3), ("b", 2)];
        let adapter = ObsAdapter::new(&meta, &layout).unwrap();
        let mut out = Vec::new();
        adapter.cut(&[10.0, 1.0, 2.0, 3.0, 20.0, 21.0], &mut out);
        assert_eq!(out, [20.0, 21.0, 10.0]);

        let missing = ObsAdapter::new(&meta, &[("b", 2)]).unwrap_err();
        assert_eq!(
            missing,
            FieldMismatch::Missing {
                field: "a".into(),
                width: 1
            }
        );
        let wide = ObsAdapter::new(&meta, &[("a", 1), ("b", 3)]).unwrap_err();
        assert_eq!(
            wide,
            FieldMismatch::Width {
                field: "b".into(),
                reads: 2,
                has: 3
            }
        );
    }
}
