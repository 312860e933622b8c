//! QMP's behaviour policy: frozen primitives propose, the learner's critic picks.
//!
//! Primitives and objectives are data. An *objective* is a rule that computes
//! a goal from the current observation and episode goal (the goal itself, the
//! block, the block plus an offset, a fixed point, or any mix per axis). A
//! *primitive* is an exported policy plus an input adapter that copies the
//! observation fields it was trained on out of the current task's
//! observation, by name. Each (primitive, objective) pair is one candidate
//! source; the target actor is one more. See [`QmpSwitch::choose`].

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use qmp_nets::Policy;
use qmp_proto::{CandidateRequest, PrimitiveQuery, SourceId};
use qmp_sim::Task;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::Result;
use crate::behaviour::random_action;

pub use qmp_primitive_server::{Primitive, PrimitiveLibrary, PrimitiveRunner};

/// One coordinate of an objective: a number, or `"<source>.<axis>"` such as
/// `"block_pos.x"` or `"goal.z"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Coord {
    /// A fixed value, metres.
    Value(f32),
    /// A component of an observation field or of the goal.
    Ref(String),
}

/// How an objective computes a goal (TOML: `[qmp.objectives.NAME]`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectiveSpec {
    /// Base point: `"goal"` or an observation field of width 3 (e.g. `"block_pos"`).
    pub from: Option<String>,
    /// Added to the base point.
    pub offset: Option<[f32; 3]>,
    /// Per-axis override of x.
    pub x: Option<Coord>,
    /// Per-axis override of y.
    pub y: Option<Coord>,
    /// Per-axis override of z.
    pub z: Option<Coord>,
}

/// One primitive and the objectives it is asked about (TOML: `[[qmp.primitives]]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrimitiveSpec {
    /// Directory name under the primitives directory.
    pub name: String,
    /// Objective names, each defined under `[qmp.objectives]`.
    pub objectives: Vec<String>,
}

/// A hand-made schedule of sources (the "PickPlace&HER" baseline):
/// stage after stage, each for `steps` steps, then the learning actor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurriculumStage {
    /// Steps this stage lasts.
    pub steps: usize,
    /// Primitive that acts.
    pub primitive: String,
    /// Its objective.
    pub objective: String,
}

/// The QMP section of a task configuration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QmpConfig {
    /// Primitives and their objectives, in candidate order.
    pub primitives: Vec<PrimitiveSpec>,
    /// Objective definitions by name.
    pub objectives: BTreeMap<String, ObjectiveSpec>,
    /// Keep the target actor among the candidates during warm-up (tasks
    /// whose primitives cannot do everything, e.g. work the fingers).
    pub actor_in_warmup: bool,
    /// The curriculum baseline's schedule (`--method curriculum`).
    pub curriculum: Vec<CurriculumStage>,
}

/// A set-up error, reported at start-up.
#[derive(Debug, thiserror::Error)]
pub enum QmpError {
    /// Configuration refers to something undefined.
    #[error("qmp config: {0}")]
    Config(String),
    /// A primitive cannot be loaded or used in this task.
    #[error(transparent)]
    Primitives(#[from] qmp_primitive_server::PrimitiveError),
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Rule {
    Const(f32),
    Obs(usize),
    Goal(usize),
}

/// A compiled objective: per axis, where the value comes from plus an offset.
#[derive(Clone, Debug, PartialEq)]
pub struct Objective {
    /// Its name.
    pub name: String,
    axes: [(Rule, f32); 3],
}

impl Objective {
    /// Compiles `spec` against `task`'s observation layout.
    pub fn compile(name: &str, spec: &ObjectiveSpec, task: Task) -> std::result::Result<Objective, QmpError> {
        let err = |m: String| QmpError::Config(format!("objective `{name}`: {m}"));
        let field = |f: &str| -> std::result::Result<(usize, usize), QmpError> {
            let mut off = 0;
            for (n, w) in task.observation_fields() {
                if *n == f {
                    return Ok((off, *w));
                }
                off += w;
            }
            let known: Vec<&str> = task.observation_fields().iter().map(|f| f.0).collect();
            Err(err(format!(
                "task {task} has no observation field `{f}` (it has goal, {})",
                known.join(", ")
            )))
        };
        let point = |src: &str, axis: usize| -> std::result::Result<Rule, QmpError> {
            if src == "goal" {
                return Ok(Rule::Goal(axis));
            }
            let (off, w) = field(src)?;
            if axis >= w {
                return Err(err(format!("field `{src}` has {w} components, not {}", axis + 1)));
            }
            Ok(Rule::Obs(off + axis))
        };
        let mut axes = [(Rule::Const(0.0), 0.0); 3];
        match &spec.from {
            Some(src) => {
                for (i, a) in axes.iter_mut().enumerate() {
                    *a = (point(src, i)?, spec.offset.map_or(0.0, |o| o[i]));
                }
            }
            None if spec.offset.is_some() => return Err(err("`offset` needs `from`".into())),
            None => {}
        }
        for (i, c) in [&spec.x, &spec.y, &spec.z].into_iter().enumerate() {
            match c {
                Some(Coord::Value(v)) => axes[i] = (Rule::Const(*v), 0.0),
                Some(Coord::Ref(r)) => {
                    let (src, ax) = r
                        .rsplit_once('.')
                        .ok_or_else(|| err(format!("`{r}`: expected <source>.<x|y|z>")))?;
                    let axis = match ax {
                        "x" => 0,
                        "y" => 1,
                        "z" => 2,
                        _ => return Err(err(format!("`{r}`: axis must be x, y or z"))),
                    };
                    axes[i] = (point(src, axis)?, 0.0);
                }
                None if spec.from.is_none() => {
                    return Err(err(format!(
                        "axis {} is undefined: give `from` or x, y and z",
                        ["x", "y", "z"][i]
                    )));
                }
                None => {}
            }
        }
        Ok(Objective {
            name: name.to_string(),
            axes,
        })
    }

    /// The goal this objective gives for one observation and episode goal.
    pub fn goal(&self, obs: &[f32], goal: &[f32]) -> [f32; 3] {
        self.axes.map(|(rule, add)| {
            add + match rule {
                Rule::Const(v) => v,
                Rule::Obs(i) => obs[i],
                Rule::Goal(i) => goal[i],
            }
        })
    }
}

/// Where an executed action came from: names of the candidate sources.
#[derive(Clone, Debug, PartialEq)]
pub struct Sources {
    /// Names by [`SourceId`]: `primitive/objective`..., then `actor`, then `random`.
    pub names: Vec<String>,
}

impl Sources {
    /// Id of the learning actor's candidate.
    pub fn actor(&self) -> SourceId {
        (self.names.len() - 2) as SourceId
    }

    /// Id of uniform random actions.
    pub fn random(&self) -> SourceId {
        (self.names.len() - 1) as SourceId
    }
}

/// The candidate set of a task: primitives, objectives, and their pairs.
pub struct QmpSwitch {
    task: Task,
    /// Computes the primitives' actions (in process or on a primitive-server).
    runner: Arc<dyn PrimitiveRunner>,
    objectives: Vec<Objective>,
    /// (primitive name, objective indices) in candidate order.
    pairs: Vec<(String, Vec<usize>)>,
    /// Candidate source names.
    pub sources: Sources,
    /// Keep the actor's candidate during warm-up.
    pub actor_in_warmup: bool,
    /// Probability of a uniform random action instead of the switch.
    pub random_eps: f32,
}

/// Candidate actions of the primitives for a batch of environments.
#[derive(Debug)]
pub struct Candidates {
    /// Per environment, `pairs` rows of 4 numbers.
    pub actions: Vec<f32>,
    /// Candidates per environment.
    pub per_env: usize,
}

impl QmpSwitch {
    /// The primitives to use and their objectives: `config`'s list, or the
    /// `only` names (a name the config does not list gets every objective).
    pub fn specs(config: &QmpConfig, task: Task, only: &[String]) -> std::result::Result<Vec<PrimitiveSpec>, QmpError> {
        let specs: Vec<PrimitiveSpec> = if only.is_empty() {
            config.primitives.clone()
        } else {
            only.iter()
                .map(|n| {
                    config
                        .primitives
                        .iter()
                        .find(|p| &p.name == n)
                        .cloned()
                        .unwrap_or_else(|| PrimitiveSpec {
                            name: n.clone(),
                            objectives: config.objectives.keys().cloned().collect(),
                        })
                })
                .collect()
        };
        if specs.is_empty() {
            return Err(QmpError::Config(format!(
                "no primitives for {task}: list them under [[qmp.primitives]] in the task's config or pass --primitive NAME"
            )));
        }
        Ok(specs)
    }

    /// Builds the switch for `task` from `config`, loading primitives from
    /// `dir/<name>`; `only` restricts (or extends) the primitives by name.
    pub fn load(
        config: &QmpConfig,
        task: Task,
        dir: &Path,
        only: &[String],
        random_eps: f32,
    ) -> std::result::Result<QmpSwitch, QmpError> {
        let specs = Self::specs(config, task, only)?;
        let names: Vec<String> = specs.iter().map(|s| s.name.clone()).collect();
        let library = PrimitiveLibrary::load(dir, &names)?;
        // Refuse primitives the task cannot feed now, not at the first step.
        for n in &names {
            library.fitted(n, task)?;
        }
        Self::build(config, task, Arc::new(library), &specs, random_eps)
    }

    /// The primitives and objectives of `config` for `task` (`specs`: which
    /// primitives, in candidate order), their actions computed by `runner`.
    pub fn build(
        config: &QmpConfig,
        task: Task,
        runner: Arc<dyn PrimitiveRunner>,
        specs: &[PrimitiveSpec],
        random_eps: f32,
    ) -> std::result::Result<QmpSwitch, QmpError> {
        let mut objectives: Vec<Objective> = Vec::new();
        let mut pairs = Vec::new();
        let mut names = Vec::new();
        for s in specs {
            let mut idx = Vec::new();
            for o in &s.objectives {
                let spec = config.objectives.get(o).ok_or_else(|| {
                    QmpError::Config(format!(
                        "primitive `{}` uses objective `{o}`, which [qmp.objectives] does not define",
                        s.name
                    ))
                })?;
                let i = match objectives.iter().position(|x| &x.name == o) {
                    Some(i) => i,
                    None => {
                        objectives.push(Objective::compile(o, spec, task)?);
                        objectives.len() - 1
                    }
                };
                idx.push(i);
                names.push(format!("{}/{o}", s.name));
            }
            pairs.push((s.name.clone(), idx));
        }
        names.push("actor".into());
        names.push("random".into());
        Ok(QmpSwitch {
            task,
            runner,
            objectives,
            pairs,
            sources: Sources { names },
            actor_in_warmup: config.actor_in_warmup,
            random_eps,
        })
    }

    /// The batched request for every (primitive, objective) pair of every environment.
    pub fn request(&self, obs: &[f32], goals: &[f32], obs_dim: usize) -> CandidateRequest {
        let n = goals.len() / 3;
        let queries = self
            .pairs
            .iter()
            .map(|(name, objs)| {
                let mut g = Vec::with_capacity(n * objs.len() * 3);
                for e in 0..n {
                    let (o, eg) = (&obs[e * obs_dim..(e + 1) * obs_dim], &goals[e * 3..(e + 1) * 3]);
                    for &j in objs {
                        g.extend(self.objectives[j].goal(o, eg));
                    }
                }
                PrimitiveQuery {
                    primitive: name.clone(),
                    obs: obs.to_vec(),
                    goals: g,
                    per_obs: objs.len() as u32,
                }
            })
            .collect();
        CandidateRequest {
            task: self.task.name().to_string(),
            obs_dim: obs_dim as u32,
            queries,
        }
    }

    /// Every primitive candidate for every environment (one batched forward
    /// pass per primitive); `None` when the runner cannot reach the primitives.
    pub fn candidates(&self, obs: &[f32], goals: &[f32], obs_dim: usize) -> Result<Option<Candidates>> {
        let n = goals.len() / 3;
        let per_env: usize = self.pairs.iter().map(|(_, o)| o.len()).sum();
        let Some(answers) = self.runner.run(&self.request(obs, goals, obs_dim))? else {
            return Ok(None);
        };
        let mut actions = vec![0.0; n * per_env * 4];
        let mut col = 0;
        for ((_, objs), a) in self.pairs.iter().zip(&answers) {
            if a.len() != n * objs.len() * 4 {
                return Err(QmpError::Config(format!(
                    "primitive answer of {} numbers, expected {}",
                    a.len(),
                    n * objs.len() * 4
                ))
                .into());
            }
            for e in 0..n {
                for m in 0..objs.len() {
                    let src = (e * objs.len() + m) * 4;
                    let dst = (e * per_env + col + m) * 4;
                    actions[dst..dst + 4].copy_from_slice(&a[src..src + 4]);
                }
            }
            col += objs.len();
        }
        Ok(Some(Candidates { actions, per_env }))
    }

    /// One action per environment and its source: with probability
    /// `random_eps` a uniform random action; otherwise the candidate with the
    /// highest Q under `learner` (its actor's action is a candidate too,
    /// except in warm-up unless `actor_in_warmup`).
    ///
    /// Ties go to the earliest candidate (primitives in configuration order,
    /// then the actor). Non-finite Q values never win; if no candidate has a
    /// finite Q, the action is uniform random and counted as `random`. When
    /// the primitives cannot be reached, the actor is the only candidate.
    pub fn choose<R: Rng>(
        &self,
        learner: &Policy,
        obs: &[f32],
        goals: &[f32],
        warmup: bool,
        rng: &mut R,
    ) -> Result<(Vec<f32>, Vec<SourceId>)> {
        let od = learner.obs_dim();
        let n = goals.len() / 3;
        // The random steps are drawn first so that only the others pay for
        // candidates and scoring (about 30% of the switch's work saved).
        let random: Vec<bool> = (0..n).map(|_| rng.random::<f32>() < self.random_eps).collect();
        let switched: Vec<usize> = (0..n).filter(|&e| !random[e]).collect();
        let picks = if switched.is_empty() {
            Vec::new()
        } else if switched.len() == n {
            self.switch(learner, obs, goals, warmup)?
        } else {
            let sub_obs: Vec<f32> = switched
                .iter()
                .flat_map(|&e| &obs[e * od..(e + 1) * od])
                .copied()
                .collect();
            let sub_goals: Vec<f32> = switched
                .iter()
                .flat_map(|&e| &goals[e * 3..(e + 1) * 3])
                .copied()
                .collect();
            self.switch(learner, &sub_obs, &sub_goals, warmup)?
        };
        let mut picks = picks.into_iter();
        let mut actions = Vec::with_capacity(n * 4);
        let mut sources = Vec::with_capacity(n);
        for &r in &random {
            let pick = if r { None } else { picks.next().flatten() };
            match pick {
                Some((action, id)) => {
                    actions.extend_from_slice(&action);
                    sources.push(id);
                }
                None => {
                    actions.extend(random_action(rng, 4));
                    sources.push(self.sources.random());
                }
            }
        }
        Ok((actions, sources))
    }

    /// The argmax candidate and its source for every environment, `None`
    /// where no candidate has a finite Q.
    fn switch(&self, learner: &Policy, obs: &[f32], goals: &[f32], warmup: bool) -> Result<Vec<Option<Pick>>> {
        let od = learner.obs_dim();
        let n = goals.len() / 3;
        let (mut cands, reached) = match self.candidates(obs, goals, od)? {
            Some(c) => (c, true),
            None => (
                Candidates {
                    actions: Vec::new(),
                    per_env: 0,
                },
                false,
            ),
        };
        let with_actor = !warmup || self.actor_in_warmup || !reached;
        let mut k = cands.per_env;
        if with_actor {
            let own = learner.act_fast(obs, goals)?;
            let mut merged = Vec::with_capacity(n * (k + 1) * 4);
            for e in 0..n {
                merged.extend_from_slice(&cands.actions[e * k * 4..(e + 1) * k * 4]);
                merged.extend_from_slice(&own[e * 4..(e + 1) * 4]);
            }
            cands.actions = merged;
            k += 1;
        }
        if k == 0 {
            return Ok(vec![None; n]);
        }
        // Score all candidates of all environments in one critic pass.
        let mut rep_obs = Vec::with_capacity(n * k * od);
        let mut rep_goal = Vec::with_capacity(n * k * 3);
        for e in 0..n {
            for _ in 0..k {
                rep_obs.extend_from_slice(&obs[e * od..(e + 1) * od]);
                rep_goal.extend_from_slice(&goals[e * 3..(e + 1) * 3]);
            }
        }
        let q = learner
            .q_values_fast(&rep_obs, &rep_goal, &cands.actions)?
            .expect("the learner's policy has a critic");
        Ok((0..n)
            .map(|e| {
                argmax(&q[e * k..(e + 1) * k]).map(|best| {
                    let at = (e * k + best) * 4;
                    let id = if with_actor && best == k - 1 {
                        self.sources.actor()
                    } else {
                        best as SourceId
                    };
                    let a = &cands.actions[at..at + 4];
                    ([a[0], a[1], a[2], a[3]], id)
                })
            })
            .collect())
    }

    /// The action of primitive `name` for objective `objective` (curriculum
    /// stages); `None` if the pair is not configured, `Ok(None)` if the
    /// primitives cannot be reached.
    pub fn act_with(
        &self,
        name: &str,
        objective: &str,
        obs: &[f32],
        goals: &[f32],
        obs_dim: usize,
    ) -> Option<Result<Option<Vec<f32>>>> {
        let (_, objs) = self.pairs.iter().find(|(k, _)| k == name)?;
        let j = *objs.iter().find(|&&j| self.objectives[j].name == objective)?;
        let n = goals.len() / 3;
        let mut xg = Vec::with_capacity(n * 3);
        for e in 0..n {
            xg.extend(self.objectives[j].goal(&obs[e * obs_dim..(e + 1) * obs_dim], &goals[e * 3..(e + 1) * 3]));
        }
        let req = CandidateRequest {
            task: self.task.name().to_string(),
            obs_dim: obs_dim as u32,
            queries: vec![PrimitiveQuery {
                primitive: name.to_string(),
                obs: obs.to_vec(),
                goals: xg,
                per_obs: 1,
            }],
        };
        Some(
            self.runner
                .run(&req)
                .map(|a| a.map(|mut a| a.remove(0)))
                .map_err(Into::into),
        )
    }

    /// Source id of a (primitive, objective) pair.
    pub fn source_of(&self, name: &str, objective: &str) -> Option<SourceId> {
        let key = format!("{name}/{objective}");
        self.sources.names.iter().position(|n| *n == key).map(|i| i as SourceId)
    }
}

/// A switched step's executed action and the source it came from.
type Pick = ([f32; 4], SourceId);

/// Index of the largest finite value, the first on ties; `None` if none is finite.
pub fn argmax(q: &[f32]) -> Option<usize> {
    let mut best: Option<(usize, f32)> = None;
    for (i, &v) in q.iter().enumerate() {
        if v.is_finite() && best.is_none_or(|(_, b)| v > b) {
            best = Some((i, v));
        }
    }
    best.map(|(i, _)| i)
}

#[cfg(test)]
mod tests;
