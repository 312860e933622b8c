//! Frozen primitives and who runs them.
//!
//! A [`Primitive`] is an exported policy plus the input adapter that cuts
//! its observation fields out of a task's observation. A
//! [`PrimitiveLibrary`] holds loaded primitives and answers batched
//! [`CandidateRequest`]s: in process for the embedded run, and inside the
//! primitive-server for distributed actors. The Q-switch reaches either
//! through [`PrimitiveRunner`].

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::{Arc, Mutex};

use qmp_nets::{FieldMismatch, ObsAdapter, Policy, SavedPolicy};
use qmp_proto::CandidateRequest;
use qmp_sim::Task;

use crate::{PrimitiveError, Result};

/// Computes primitive actions for candidate requests.
pub trait PrimitiveRunner: Send + Sync {
    /// Actions per query, `obs rows x per_obs` rows of 4; `Ok(None)` when the
    /// primitives cannot be reached right now (the switch then acts without them).
    fn run(&self, req: &CandidateRequest) -> Result<Option<Vec<Vec<f32>>>>;
}

/// A frozen primitive with its input adapter.
pub struct Primitive {
    /// Its name (directory).
    pub name: String,
    /// The policy (only its actor is used).
    pub policy: Policy,
    /// Cuts the primitive's observation out of the task's.
    adapter: ObsAdapter,
    /// The primitive's observation width.
    pub obs_dim: usize,
}

impl Primitive {
    /// Loads `dir` and fits its input to `task`, refusing primitives whose
    /// fields the task does not have.
    pub fn load(name: &str, dir: &Path, task: Task) -> Result<Primitive> {
        let saved = SavedPolicy::load(dir).map_err(|source| PrimitiveError::Load {
            name: name.into(),
            cause: source,
        })?;
        Self::fit(name, saved, task)
    }

    /// Fits an already loaded policy to `task`.
    pub fn fit(name: &str, saved: SavedPolicy, task: Task) -> Result<Primitive> {
        let bad = |reason: String| PrimitiveError::Primitive {
            name: name.into(),
            reason,
        };
        if saved.meta.goal_dim != 3 || saved.meta.action_dim != 4 {
            return Err(bad(format!(
                "takes a {}-d goal and gives {}-d actions; objectives are 3-d points and tasks take 4-d actions",
                saved.meta.goal_dim, saved.meta.action_dim
            )));
        }
        let adapter = ObsAdapter::new(&saved.meta, task.observation_fields()).map_err(|e| match e {
            FieldMismatch::Width { field, reads, has } => {
                bad(format!("reads `{field}` as {reads} numbers; task {task} has {has}"))
            }
            FieldMismatch::Missing { field, .. } => bad(format!(
                "was trained on {} and reads `{field}`, which task {task} does not observe; use a primitive whose inputs the task provides",
                saved.meta.task
            )),
        })?;
        Ok(Primitive {
            name: name.into(),
            obs_dim: saved.meta.obs_dim,
            policy: saved.policy,
            adapter,
        })
    }

    /// Appends this primitive's observation, cut out of a task observation.
    pub fn adapt(&self, obs: &[f32], out: &mut Vec<f32>) {
        self.adapter.cut(obs, out);
    }
}

/// Loaded primitive policies, fitted to tasks on first use.
pub struct PrimitiveLibrary {
    policies: BTreeMap<String, SavedPolicy>,
    fitted: Mutex<HashMap<(String, Task), Arc<Primitive>>>,
}

impl PrimitiveLibrary {
    /// A library of already loaded policies.
    pub fn new(policies: impl IntoIterator<Item = (String, SavedPolicy)>) -> PrimitiveLibrary {
        PrimitiveLibrary {
            policies: policies.into_iter().collect(),
            fitted: Mutex::new(HashMap::new()),
        }
    }

    /// Loads `dir/<name>` for each name, with an error that says how to make a missing one.
    pub fn load(dir: &Path, names: &[String]) -> Result<PrimitiveLibrary> {
        let mut policies = Vec::new();
        for name in names {
            let path = dir.join(name);
            if !path.join(qmp_nets::policy::META_FILE).exists() {
                return Err(PrimitiveError::Primitive {
                    name: name.clone(),
                    reason: format!(
                        "no policy at {}: train one and export it there (`qmp export-primitive RUN --out {}`), or point --primitives-dir elsewhere",
                        path.display(),
                        path.display()
                    ),
                });
            }
            let saved = SavedPolicy::load(&path).map_err(|cause| PrimitiveError::Load {
                name: name.clone(),
                cause,
            })?;
            policies.push((name.clone(), saved));
        }
        Ok(PrimitiveLibrary::new(policies))
    }

    /// Loads every policy directory directly under `dir` (the primitive-server's start-up).
    pub fn load_all(dir: &Path) -> Result<PrimitiveLibrary> {
        let entries = std::fs::read_dir(dir).map_err(|e| {
            PrimitiveError::Request(format!(
                "cannot read primitives directory {}: {e}; pass --primitives-dir",
                dir.display()
            ))
        })?;
        let mut names: Vec<String> = entries
            .filter_map(|e| e.ok())
            .filter(|e| e.path().join(qmp_nets::policy::META_FILE).exists())
            .filter_map(|e| e.file_name().to_str().map(str::to_string))
            .collect();
        names.sort();
        Self::load(dir, &names)
    }

    /// Names of the loaded primitives.
    pub fn names(&self) -> Vec<String> {
        self.policies.keys().cloned().collect()
    }

    /// Primitive `name` fitted to `task` (cached).
    pub fn fitted(&self, name: &str, task: Task) -> Result<Arc<Primitive>> {
        let key = (name.to_string(), task);
        if let Some(p) = self.fitted.lock().expect("not poisoned").get(&key) {
            return Ok(p.clone());
        }
        let saved = self.policies.get(name).ok_or_else(|| PrimitiveError::Primitive {
            name: name.into(),
            reason: format!("not loaded here (loaded: {})", self.names().join(", ")),
        })?;
        let p = Arc::new(Primitive::fit(name, saved.clone(), task)?);
        self.fitted.lock().expect("not poisoned").insert(key, p.clone());
        Ok(p)
    }

    /// Answers a batched request: one forward pass per primitive.
    pub fn answer(&self, req: &CandidateRequest) -> Result<Vec<Vec<f32>>> {
        let task: Task = req
            .task
            .parse()
            .map_err(|_| PrimitiveError::Request(format!("unknown task `{}` in a candidate request", req.task)))?;
        let od = task.spec().obs_dim;
        if req.obs_dim as usize != od {
            return Err(PrimitiveError::Request(format!(
                "{task} observations have {od} numbers, request says {}",
                req.obs_dim
            )));
        }
        let mut out = Vec::with_capacity(req.queries.len());
        for q in &req.queries {
            let p = self.fitted(&q.primitive, task)?;
            let m = q.per_obs as usize;
            let rows = q.obs.len() / od;
            if q.obs.len() != rows * od || q.goals.len() != rows * m * 3 {
                return Err(PrimitiveError::Request(format!(
                    "query for `{}`: array lengths do not agree",
                    q.primitive
                )));
            }
            let mut x_obs = Vec::with_capacity(rows * m * p.obs_dim);
            for o in q.obs.chunks_exact(od) {
                for _ in 0..m {
                    p.adapt(o, &mut x_obs);
                }
            }
            out.push(p.policy.act_fast(&x_obs, &q.goals)?);
        }
        Ok(out)
    }
}

impl PrimitiveRunner for PrimitiveLibrary {
    fn run(&self, req: &CandidateRequest) -> Result<Option<Vec<Vec<f32>>>> {
        self.answer(req).map(Some)
    }
}
