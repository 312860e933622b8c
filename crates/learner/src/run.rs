//! A run of the paper's protocol, from the learner's side: warm-up until
//! `warmup_steps` environment steps are stored; then cycles of
//! `episodes_per_cycle` episodes, each stored and followed by
//! `batches_per_episode` updates and a target update; after each cycle the
//! run's tester measures deterministic success, a progress row is recorded
//! and the run is checkpointed.
//!
//! Who collects the episodes is not this module's business: the embedded
//! run's loop in the `qmp` CLI or remote actors through [`crate::net`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use qmp_nets::Policy;
use qmp_proto::{Method, ProgressRow, RunRecord};
use qmp_sim::Task;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::{
    AgentState, CHECKPOINT_VERSION, CheckpointError, EpisodeLog, RunEnv, TrainState, read_episodes,
};
use crate::config::LearnerConfig;
use crate::goals::{GoalDistance, Goals, TargetPairs};
use crate::learner::{LearnError, Learner};
use qmp_proto::GoalPlan;

/// Errors of a training run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Learning failed.
    #[error(transparent)]
    Learn(#[from] LearnError),
    /// The test episodes failed.
    #[error("test episodes: {0}")]
    Test(String),
    /// Checkpoint trouble.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// Writing outputs failed.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        cause: std::io::Error,
    },
    /// A run directory that does not fit the request.
    #[error("{0}")]
    Usage(String),
    /// The network edge failed.
    #[error(transparent)]
    Session(#[from] qmp_proto::session::NetError),
}

impl From<zenoh::Error> for TrainError {
    fn from(e: zenoh::Error) -> Self {
        TrainError::Session(e.into())
    }
}

/// What a new run is.
#[derive(Clone, Debug)]
pub struct StartOptions {
    /// The environment: a qmp task, or a Gymnasium env stepped from Python.
    pub env: RunEnv,
    /// The learner's hyperparameters.
    pub config: LearnerConfig,
    /// The actor's configuration as TOML (kept for actors and resumes).
    pub actor_config: String,
    /// What makes the run (its seed is the run seed).
    pub record: RunRecord,
    /// `--primitive` choices (empty: the configuration's list).
    pub primitive_choices: Vec<String>,
    /// Run directory.
    pub out: PathBuf,
}

/// Measures a cycle's deterministic test success: the learner decides when,
/// the actor's code how (the wiring passes it in).
pub trait Tester {
    /// Success of `policy` over `episodes` test episodes after cycle `cycle`
    /// of a run in `env` seeded `seed`.
    fn success(&mut self, env: &RunEnv, seed: u64, cycle: u64, episodes: usize, policy: &Policy)
    -> Result<f64, String>;
}

/// Hooks for progress display; all default to doing nothing.
pub trait Observer {
    /// A warm-up or training episode finished (`done` of `total` in this phase).
    fn episode(&mut self, _phase: Phase, _done: u64, _total: u64) {}
    /// A cycle finished and was checkpointed.
    fn cycle(&mut self, _row: &ProgressRow, _state: &TrainState) {}
}

/// Which part of the protocol is running.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Random-action warm-up.
    Warmup,
    /// Training cycle `n`.
    Cycle(u64),
}

/// Observer that ignores everything.
pub struct Quiet;
impl Observer for Quiet {}

/// Statistics of the cycle in progress (not checkpointed: a resumed run
/// restarts the cycle its last checkpoint ended).
struct CycleAcc {
    /// When the cycle began: its plan (HGG), first episode or first update,
    /// whichever came first; not at warm-up or start-up.
    start: Option<Instant>,
    episodes: usize,
    trains: usize,
    q_loss: f64,
    pi_loss: f64,
    mean_q: f64,
    /// Executed actions per source name, in first-seen order.
    shares: Vec<(String, u64)>,
    /// HGG: the mean distance of the cycle's generated goals to their targets.
    goal_distance: Option<f64>,
}

impl CycleAcc {
    fn new() -> CycleAcc {
        CycleAcc {
            start: None,
            episodes: 0,
            trains: 0,
            q_loss: 0.0,
            pi_loss: 0.0,
            mean_q: 0.0,
            shares: Vec::new(),
            goal_distance: None,
        }
    }
}

/// What [`Run::receive`] did with an episode.
#[derive(Clone, Debug, PartialEq)]
pub enum Received {
    /// Stored as warm-up experience; no update.
    Warmup,
    /// Stored and trained on.
    Trained,
    /// Stored and trained on, and it completed a cycle (tested and checkpointed).
    Cycle(ProgressRow),
}

/// A run in progress: learner, counters, logs.
pub struct Run {
    /// The learner.
    pub learner: Learner,
    /// Counters, progress and randomness (its `agent` field is refreshed on save).
    pub state: TrainState,
    log: EpisodeLog,
    dir: PathBuf,
    acc: CycleAcc,
    /// HGG's goal generator, for runs whose method generates goals.
    goals: Option<Goals>,
    /// The plan of the cycle in progress (HGG), made at its first episode.
    plan: Option<GoalPlan>,
}

impl Run {
    /// Starts a new run in `opts.out`, which must not hold a run already.
    pub fn start(opts: &StartOptions) -> Result<Run, TrainError> {
        let dir = &opts.out;
        if dir.join(crate::checkpoint::STATE_FILE).exists() {
            return Err(TrainError::Usage(format!(
                "{} already holds a run: continue it with `qmp train --resume {}` or choose another --out",
                dir.display(),
                dir.display()
            )));
        }
        std::fs::create_dir_all(dir).map_err(|source| TrainError::Io {
            path: dir.display().to_string(),
            cause: source,
        })?;
        let seed = opts.record.seed;
        let shape = opts.env.shape();
        shape.check().map_err(TrainError::Usage)?;
        let learner = Learner::new(shape, opts.config.clone(), seed ^ 0x5eed_1ea4)?;
        let state = TrainState {
            version: CHECKPOINT_VERSION,
            env: opts.env.clone(),
            record: opts.record.clone(),
            primitive_choices: opts.primitive_choices.clone(),
            config: opts.config.clone(),
            actor_config: opts.actor_config.clone(),
            cycle: 0,
            episodes: 0,
            env_steps: 0,
            episodes_logged: 0,
            actor_rng: ChaCha8Rng::seed_from_u64(seed),
            learner_rng: learner.rng.clone(),
            agent: AgentState::capture(learner.agent.as_ref())?,
            progress: Vec::new(),
            hgg_stopped: false,
        };
        state.save_record(dir)?;
        Ok(Run {
            log: EpisodeLog::open(dir, 0)?,
            goals: goal_generator(&state)?,
            plan: None,
            learner,
            state,
            dir: dir.clone(),
            acc: CycleAcc::new(),
        })
    }

    /// Reopens a run from its last checkpoint.
    pub fn resume(dir: &Path, expect_task: Option<Task>) -> Result<Run, TrainError> {
        let state = TrainState::load(dir, expect_task)?;
        let mut learner = Learner::new(state.env.shape(), state.config.clone(), 0)?;
        state
            .agent
            .restore(learner.agent.as_mut(), &dir.join(crate::checkpoint::STATE_FILE))?;
        learner.rng = state.learner_rng.clone();
        for ep in read_episodes(dir, state.episodes_logged, state.config.buffer_episodes)? {
            learner
                .replay
                .store(&ep, state.config.energy_clip)
                .map_err(LearnError::from)?;
        }
        let log = EpisodeLog::open(dir, state.episodes_logged)?;
        Ok(Run {
            goals: goal_generator(&state)?,
            plan: None,
            learner,
            state,
            log,
            dir: dir.to_path_buf(),
            acc: CycleAcc::new(),
        })
    }

    /// The run directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn store(&mut self, ep: &qmp_proto::Episode) -> Result<(), TrainError> {
        self.learner.store(ep)?;
        self.log.append(ep)?;
        self.state.episodes += 1;
        self.state.env_steps += ep.len as u64;
        Ok(())
    }

    /// Whether the run is still collecting random warm-up experience.
    pub fn in_warmup(&self) -> bool {
        self.state.env_steps < self.learner.config.warmup_steps as u64
    }

    /// The learner's side of the protocol, whoever collected `ep` (this
    /// process or a remote actor): store it; past warm-up, run
    /// `batches_per_episode` updates; every `episodes_per_cycle` trained
    /// episodes, test, record a progress row and checkpoint.
    /// `source_names` names the ids in `ep.sources`. Without `train` the
    /// episode is stored and counted but no update runs (free-running actors:
    /// the caller trains with [`Run::train_once`] at its own pace). `tester`
    /// runs the test episodes when the episode completes a cycle.
    pub fn receive(
        &mut self,
        ep: &qmp_proto::Episode,
        source_names: &[String],
        train: bool,
        tester: &mut dyn Tester,
        obs: &mut dyn Observer,
    ) -> Result<Received, TrainError> {
        if self.in_warmup() {
            self.store(ep)?;
            let total = (self.learner.config.warmup_steps as u64).div_ceil(ep.len.max(1) as u64);
            obs.episode(Phase::Warmup, self.state.episodes, total);
            return Ok(Received::Warmup);
        }
        self.acc.start.get_or_insert_with(Instant::now);
        for name in source_names {
            if !self.acc.shares.iter().any(|(n, _)| n == name) {
                self.acc.shares.push((name.clone(), 0));
            }
        }
        for &s in &ep.sources {
            if let Some(slot) = source_names
                .get(s as usize)
                .and_then(|name| self.acc.shares.iter_mut().find(|(n, _)| n == name))
            {
                slot.1 += 1;
            }
        }
        self.store(ep)?;
        if train {
            self.train_once()?;
        }
        self.acc.episodes += 1;
        let per_cycle = self.learner.config.episodes_per_cycle;
        let n = self.state.cycle + 1;
        obs.episode(Phase::Cycle(n), self.acc.episodes as u64, per_cycle as u64);
        if self.acc.episodes < per_cycle {
            return Ok(Received::Trained);
        }
        let shares = self.cycle_shares();
        let acc = std::mem::replace(&mut self.acc, CycleAcc::new());
        let k = acc.trains.max(1) as f64;
        let cfg = &self.learner.config;
        let success_rate = tester
            .success(
                &self.state.env,
                self.state.record.seed,
                n,
                cfg.test_episodes,
                &self.learner.agent.policy(),
            )
            .map_err(TrainError::Test)?;
        let row = ProgressRow {
            cycle: n,
            episodes: self.state.episodes,
            env_steps: self.state.env_steps,
            success_rate,
            q_loss: acc.q_loss / k,
            pi_loss: acc.pi_loss / k,
            mean_q: acc.mean_q / k,
            seconds: acc.start.map_or(0.0, |s| s.elapsed().as_secs_f64()),
            shares,
            goal_distance: acc.goal_distance,
        };
        self.state.cycle = n;
        self.state.progress.push(row.clone());
        self.checkpoint()?;
        obs.cycle(&row, &self.state);
        Ok(Received::Cycle(row))
    }

    /// `batches_per_episode` updates and a target update (past warm-up only).
    pub fn train_once(&mut self) -> Result<bool, TrainError> {
        if self.in_warmup() {
            return Ok(false);
        }
        self.acc.start.get_or_insert_with(Instant::now);
        let s = self.learner.train()?;
        self.acc.q_loss += s.q_loss as f64;
        self.acc.pi_loss += s.pi_loss as f64;
        self.acc.mean_q += s.mean_q as f64;
        self.acc.trains += 1;
        Ok(true)
    }

    /// The plan [`Run::goal_plan`] last made, if it is still in force.
    pub fn current_plan(&self) -> Option<&GoalPlan> {
        self.plan.as_ref().filter(|p| p.cycle == self.state.cycle + 1)
    }

    /// HGG and G-HGG: the plan of the cycle in progress (a seed and an
    /// exploration goal per episode), made from replay and critic when the
    /// cycle's first episode is due; `None` for other methods, in warm-up,
    /// and once the stop rule (`hgg_stop`) has ended goal generation. The
    /// plan's seeds and noise come from `state.actor_rng`, so a resumed run
    /// plans as an uninterrupted one.
    pub fn goal_plan(&mut self) -> Result<Option<&GoalPlan>, TrainError> {
        if self.goals.is_none() {
            if goal_distance(self.state.record.method).is_some() {
                return Err(TrainError::Usage(format!(
                    "{} in `{}` plans from the environment's resets: give the run its target pairs (Run::plan_from)",
                    self.state.record.method,
                    self.state.env.name()
                )));
            }
            return Ok(None);
        }
        if self.in_warmup() {
            return Ok(None);
        }
        if self.state.hgg_stopped {
            self.acc.goal_distance = Some(0.0);
            return Ok(None);
        }
        let cycle = self.state.cycle + 1;
        if self.plan.as_ref().is_none_or(|p| p.cycle != cycle) {
            let Some(goals) = self.goals.as_mut() else {
                return Ok(None);
            };
            self.acc.start.get_or_insert_with(Instant::now);
            let started = Instant::now();
            let n = self.learner.config.episodes_per_cycle;
            let rng = &mut self.state.actor_rng;
            let seeds = (0..n).map(|_| rng.random()).collect();
            let plan = goals.plan(&self.learner, seeds, rng)?;
            tracing::debug!(
                cycle,
                seconds = started.elapsed().as_secs_f64(),
                mean_distance = plan.mean_distance,
                "HGG plan"
            );
            let stop = self.learner.config.hgg_stop;
            if cycle > 1 && plan.inside > f64::from(stop) {
                // G-HGG's stop rule: the generated goals are the targets' by now.
                self.state.hgg_stopped = true;
                self.acc.goal_distance = Some(0.0);
                self.plan = None;
                tracing::info!(
                    cycle,
                    "goal generation stops: {:.0}% of the generated goals lie at target goals (hgg_stop {stop})",
                    100.0 * plan.inside
                );
                return Ok(None);
            }
            self.acc.goal_distance = Some(plan.mean_distance);
            self.plan = Some(GoalPlan {
                cycle,
                seeds: plan.seeds,
                goals: plan.goals,
            });
        }
        Ok(self.plan.as_ref())
    }

    /// HGG and G-HGG in an environment qmp does not sample (a Gymnasium env):
    /// target pairs from `pairs`, the environment's resets; G-HGG's grid is
    /// the geometry of the qmp task the environment reproduces. Other methods
    /// and qmp's own tasks ignore it.
    pub fn plan_from(&mut self, pairs: Box<dyn TargetPairs>) -> Result<(), TrainError> {
        let (Some(distance), RunEnv::Gym(_)) = (goal_distance(self.state.record.method), &self.state.env) else {
            return Ok(());
        };
        let threshold = self.state.env.shape().threshold;
        let like = self.state.env.task();
        self.goals = Some(Goals::from_env(pairs, like, threshold, distance, &self.state.config)?);
        Ok(())
    }

    /// Gradient updates so far (continues across resumes).
    pub fn updates(&self) -> u64 {
        self.learner.agent.updates()
    }

    /// Shares of executed actions per source in the cycle so far.
    pub fn cycle_shares(&self) -> Vec<(String, f64)> {
        let counted: u64 = self.acc.shares.iter().map(|s| s.1).sum();
        self.acc
            .shares
            .iter()
            .map(|(name, c)| (name.clone(), *c as f64 / counted.max(1) as f64))
            .collect()
    }

    /// Saves the state (the observer's `cycle` then writes the tables).
    pub fn checkpoint(&mut self) -> Result<(), TrainError> {
        self.log.flush()?;
        self.state.episodes_logged = self.state.episodes;
        self.state.learner_rng = self.learner.rng.clone();
        self.state.agent = AgentState::capture(self.learner.agent.as_ref())?;
        self.state.save(&self.dir)?;
        Ok(())
    }
}

/// The goal distance a method plans with; `None` for methods without goal generation.
fn goal_distance(method: Method) -> Option<GoalDistance> {
    match method {
        Method::Hgg => Some(GoalDistance::Euclidean),
        Method::GHgg => Some(GoalDistance::Graph),
        Method::Her | Method::Qmp | Method::Curriculum => None,
    }
}

/// The run's goal generator: HGG's and G-HGG's in qmp's tasks, `None` for
/// other methods and for runs in a Gymnasium env (whose target pairs come
/// from its resets: [`Run::plan_from`]).
pub(crate) fn goal_generator(state: &TrainState) -> Result<Option<Goals>, TrainError> {
    let (Some(distance), RunEnv::Fetch(task)) = (goal_distance(state.record.method), &state.env) else {
        return Ok(None);
    };
    Ok(Some(Goals::new(*task, distance, &state.config)?))
}

/// What the policy files of a run in `env` with `config` mean. An env of
/// its own (no qmp task shares its layout) has one observation field,
/// `observation`, as wide as its observations.
pub fn policy_meta(env: &RunEnv, config: &LearnerConfig, has_critic: bool) -> qmp_nets::PolicyMeta {
    let shape = env.shape();
    let obs_fields = match env.task() {
        Some(task) => task
            .observation_fields()
            .iter()
            .map(|(n, w)| (n.to_string(), *w))
            .collect(),
        None => vec![("observation".to_string(), shape.obs_dim)],
    };
    qmp_nets::PolicyMeta {
        format_version: qmp_nets::FORMAT_VERSION,
        task: env.name(),
        obs_fields,
        obs_dim: shape.obs_dim,
        goal_dim: shape.goal_dim,
        action_dim: shape.action_dim,
        hidden: config.hidden.clone(),
        has_critic,
    }
}
