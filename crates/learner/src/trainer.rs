//! The single-process trainer: the paper's cycle protocol, embedded.
//!
//! Warm-up episodes of uniform random actions until `warmup_steps`
//! environment steps; then cycles of `episodes_per_cycle` episodes, each
//! stored and followed by `batches_per_episode` updates and a target update;
//! after each cycle `test_episodes` deterministic episodes measure success,
//! a progress row is written and the run is checkpointed.

use std::path::{Path, PathBuf};
use std::time::Instant;

use qmp_actor::{Behaviour, Exploration, QmpSwitch, evaluate, run_episodes};
use qmp_sim::{Task, VecEnv};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::{
    AgentState, CHECKPOINT_VERSION, CheckpointError, EpisodeLog, ProgressRow, TrainState, read_episodes,
};
use crate::config::Config;
use crate::learner::{LearnError, Learner};

/// Errors of a training run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Learning failed.
    #[error(transparent)]
    Learn(#[from] LearnError),
    /// Acting failed.
    #[error(transparent)]
    Act(#[from] qmp_actor::ActError),
    /// Checkpoint trouble.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// QMP set-up failed (primitives, objectives).
    #[error(transparent)]
    Qmp(#[from] qmp_actor::QmpError),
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
}

/// Training methods of the paper.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// DDPG + HER.
    Her,
    /// QMP-HER: the critic's Q-switch over primitive candidates.
    Qmp,
    /// "PickPlace&HER": a fixed schedule of primitive stages, then HER.
    Curriculum,
}

impl Method {
    /// Every method.
    pub const ALL: [Method; 3] = [Method::Her, Method::Qmp, Method::Curriculum];

    /// The name used on the command line and in checkpoints.
    pub fn name(self) -> &'static str {
        match self {
            Method::Her => "her",
            Method::Qmp => "qmp",
            Method::Curriculum => "curriculum",
        }
    }

    /// Parses [`Method::name`].
    pub fn from_name(s: &str) -> Option<Method> {
        [Method::Her, Method::Qmp, Method::Curriculum]
            .into_iter()
            .find(|m| m.name() == s)
    }
}

/// What to train.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// The task.
    pub task: Task,
    /// Hyperparameters.
    pub config: Config,
    /// Train until this many cycles are complete.
    pub cycles: u64,
    /// Run seed.
    pub seed: u64,
    /// Run directory.
    pub out: PathBuf,
    /// Method.
    pub method: Method,
    /// Where primitives live (`<dir>/<name>/policy.json`).
    pub primitives_dir: PathBuf,
    /// `--primitive` choices (empty: the configuration's list).
    pub primitives: Vec<String>,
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
    start: Instant,
    episodes: usize,
    trains: usize,
    q_loss: f64,
    pi_loss: f64,
    mean_q: f64,
    /// Executed actions per source name, in first-seen order.
    shares: Vec<(String, u64)>,
}

impl CycleAcc {
    fn new() -> CycleAcc {
        CycleAcc {
            start: Instant::now(),
            episodes: 0,
            trains: 0,
            q_loss: 0.0,
            pi_loss: 0.0,
            mean_q: 0.0,
            shares: Vec::new(),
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

/// A run in progress: learner, randomness, counters, logs.
pub struct Run {
    /// The learner.
    pub learner: Learner,
    /// The method.
    pub method: Method,
    /// Primitives and objectives (QMP and curriculum).
    pub switch: Option<QmpSwitch>,
    /// Counters, progress and RNG (its `agent` field is refreshed on save).
    pub state: TrainState,
    log: EpisodeLog,
    dir: PathBuf,
    acc: CycleAcc,
}

impl Run {
    /// Starts a new run in `opts.out`, which must not hold a run already.
    pub fn start(opts: &TrainOptions) -> Result<Run, TrainError> {
        Self::start_with(opts, true)
    }

    /// [`Run::start`]; without `acting` the run only receives episodes
    /// (the distributed learner) and loads no primitives.
    pub fn start_with(opts: &TrainOptions, acting: bool) -> Result<Run, TrainError> {
        let switch = if acting {
            load_switch(
                opts.method,
                &opts.config,
                opts.task,
                &opts.primitives_dir,
                &opts.primitives,
            )?
        } else {
            None
        };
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
        let config_text = toml::to_string_pretty(&opts.config).expect("config serialises");
        std::fs::write(dir.join("config.toml"), config_text).map_err(|source| TrainError::Io {
            path: dir.join("config.toml").display().to_string(),
            cause: source,
        })?;
        let spec = opts.task.spec();
        let learner = Learner::new(spec, opts.config.clone(), opts.seed ^ 0x5eed_1ea4)?;
        let state = TrainState {
            version: CHECKPOINT_VERSION,
            task: opts.task,
            method: opts.method.name().to_string(),
            primitives_dir: opts.primitives_dir.display().to_string(),
            primitive_names: opts.primitives.clone(),
            config: opts.config.clone(),
            seed: opts.seed,
            cycle: 0,
            episodes: 0,
            env_steps: 0,
            episodes_logged: 0,
            rng: ChaCha8Rng::seed_from_u64(opts.seed),
            learner_rng: learner.rng.clone(),
            agent: AgentState::capture(&learner.agent)?,
            progress: Vec::new(),
        };
        Ok(Run {
            log: EpisodeLog::open(dir, 0)?,
            learner,
            state,
            dir: dir.clone(),
            method: opts.method,
            switch,
            acc: CycleAcc::new(),
        })
    }

    /// Reopens a run from its last checkpoint.
    pub fn resume(dir: &Path, expect_task: Option<Task>) -> Result<Run, TrainError> {
        Self::resume_with(dir, expect_task, true)
    }

    /// [`Run::resume`]; `acting` as in [`Run::start_with`].
    pub fn resume_with(dir: &Path, expect_task: Option<Task>, acting: bool) -> Result<Run, TrainError> {
        let state = TrainState::load(dir, expect_task)?;
        let method = Method::from_name(&state.method).ok_or_else(|| {
            TrainError::Usage(format!(
                "{}: unknown method `{}` in the checkpoint",
                dir.display(),
                state.method
            ))
        })?;
        let switch = if acting {
            load_switch(
                method,
                &state.config,
                state.task,
                Path::new(&state.primitives_dir),
                &state.primitive_names,
            )?
        } else {
            None
        };
        let mut learner = Learner::new(state.task.spec(), state.config.clone(), 0)?;
        state
            .agent
            .restore(&mut learner.agent, &dir.join(crate::checkpoint::STATE_FILE))?;
        learner.rng = state.learner_rng.clone();
        for ep in read_episodes(dir, state.episodes_logged, state.config.buffer_episodes)? {
            learner
                .replay
                .store(&ep, state.config.energy_clip)
                .map_err(LearnError::from)?;
        }
        let log = EpisodeLog::open(dir, state.episodes_logged)?;
        Ok(Run {
            learner,
            state,
            log,
            dir: dir.to_path_buf(),
            method,
            switch,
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
    /// the caller trains with [`Run::train_once`] at its own pace).
    pub fn receive(
        &mut self,
        ep: &qmp_proto::Episode,
        source_names: &[String],
        train: bool,
        obs: &mut dyn Observer,
    ) -> Result<Received, TrainError> {
        if self.in_warmup() {
            self.store(ep)?;
            let total = (self.learner.config.warmup_steps as u64).div_ceil(ep.len.max(1) as u64);
            obs.episode(Phase::Warmup, self.state.episodes, total);
            return Ok(Received::Warmup);
        }
        if self.acc.episodes == 0 && self.acc.trains == 0 {
            // A cycle's clock starts with its first episode, not at warm-up or start-up.
            self.acc.start = Instant::now();
        }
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
        let success_rate = self.test(n)?;
        let row = ProgressRow {
            cycle: n,
            episodes: self.state.episodes,
            env_steps: self.state.env_steps,
            success_rate,
            q_loss: acc.q_loss / k,
            pi_loss: acc.pi_loss / k,
            mean_q: acc.mean_q / k,
            seconds: acc.start.elapsed().as_secs_f64(),
            shares,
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
        let s = self.learner.train()?;
        self.acc.q_loss += s.q_loss as f64;
        self.acc.pi_loss += s.pi_loss as f64;
        self.acc.mean_q += s.mean_q as f64;
        self.acc.trains += 1;
        Ok(true)
    }

    /// Gradient updates so far (continues across resumes).
    pub fn updates(&self) -> u64 {
        self.learner.agent.critic_opt.t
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

    /// Random-action episodes until `warmup_steps` environment steps (skipped when done).
    pub fn warmup(&mut self, obs: &mut dyn Observer) -> Result<(), TrainError> {
        let mut envs = VecEnv::new(self.state.task, 1).with_grasped_starts(self.learner.config.grasped_starts);
        while self.in_warmup() {
            let (episode, names) = self.collect(&mut envs, true)?;
            self.receive(&episode, &names, true, obs)?;
        }
        Ok(())
    }

    /// One episode with the method's behaviour and the current networks; also
    /// the names of the sources its `sources` refer to.
    fn collect(&mut self, envs: &mut VecEnv, warmup: bool) -> Result<(qmp_proto::Episode, Vec<String>), TrainError> {
        let seed = self.state.rng.next_u64();
        let (policy, target) = (self.learner.agent.policy(), self.learner.agent.target_policy());
        let cfg = &self.learner.config;
        let behaviour = behaviour(self.method, self.switch.as_ref(), cfg, &policy, &target, warmup);
        let mut out = run_episodes(envs, &[seed], &behaviour, &mut self.state.rng)?;
        Ok((out.remove(0).episode, behaviour.source_names()))
    }

    /// One cycle of the protocol, embedded: this process acts, then
    /// [`Run::receive`]s each episode; returns the cycle's progress row.
    pub fn cycle(&mut self, obs: &mut dyn Observer) -> Result<ProgressRow, TrainError> {
        let mut envs = VecEnv::new(self.state.task, 1).with_grasped_starts(self.learner.config.grasped_starts);
        loop {
            let warmup = self.in_warmup();
            let (episode, names) = self.collect(&mut envs, warmup)?;
            if let Received::Cycle(row) = self.receive(&episode, &names, true, obs)? {
                return Ok(row);
            }
        }
    }

    /// Deterministic test success after cycle `n`, on seeds that depend only on the run seed and `n`.
    pub fn test(&self, n: u64) -> Result<f64, TrainError> {
        let cfg = &self.learner.config;
        let mut rng = ChaCha8Rng::seed_from_u64(self.state.seed ^ (n.wrapping_mul(0x9e37_79b9_7f4a_7c15)));
        let seeds: Vec<u64> = (0..cfg.test_episodes).map(|_| rng.next_u64()).collect();
        let mut envs = VecEnv::new(self.state.task, cfg.test_episodes.min(100));
        let policy = self.learner.agent.policy();
        Ok(evaluate(
            &mut envs,
            &seeds,
            &Behaviour::Deterministic(&policy),
            &mut rng,
        )?)
    }

    /// Saves the state and rewrites `progress.csv`.
    pub fn checkpoint(&mut self) -> Result<(), TrainError> {
        self.log.flush()?;
        self.state.episodes_logged = self.state.episodes;
        self.state.learner_rng = self.learner.rng.clone();
        self.state.agent = AgentState::capture(&self.learner.agent)?;
        self.state.save(&self.dir)?;
        write_progress_csv(&self.dir.join("progress.csv"), &self.state.progress)
    }
}

/// The behaviour of `method`; `policy` is the online actor and critic,
/// `target` the target actor with the online critic.
pub fn behaviour<'a>(
    method: Method,
    switch: Option<&'a QmpSwitch>,
    cfg: &'a Config,
    policy: &'a qmp_nets::Policy,
    target: &'a qmp_nets::Policy,
    warmup: bool,
) -> Behaviour<'a> {
    let explore = Exploration {
        random_eps: cfg.random_eps,
        noise_eps: cfg.noise_eps,
    };
    match (method, switch) {
        (Method::Her, _) if warmup => Behaviour::Random,
        (Method::Her, _) | (_, None) => Behaviour::Explore(policy, explore),
        (Method::Qmp, Some(switch)) => Behaviour::Qmp {
            learner: target,
            switch,
            warmup,
        },
        (Method::Curriculum, Some(switch)) => Behaviour::Curriculum {
            learner: policy,
            switch,
            stages: &cfg.qmp.curriculum,
            explore,
        },
    }
}

/// Loads primitives for QMP and the curriculum from `dir`; `None` for HER.
pub fn load_switch(
    method: Method,
    config: &Config,
    task: Task,
    dir: &Path,
    only: &[String],
) -> Result<Option<QmpSwitch>, TrainError> {
    switch_with(method, config, task, only, |specs| {
        Ok(QmpSwitch::load(
            &config.qmp,
            task,
            dir,
            &names(specs),
            config.random_eps,
        )?)
    })
}

fn names(specs: &[qmp_actor::qmp::PrimitiveSpec]) -> Vec<String> {
    specs.iter().map(|s| s.name.clone()).collect()
}

/// The switch of `method` (`None` for HER) whose primitives `runner` computes
/// (a primitive-server's client, for distributed actors).
pub fn remote_switch(
    method: Method,
    config: &Config,
    task: Task,
    only: &[String],
    runner: std::sync::Arc<dyn qmp_actor::qmp::PrimitiveRunner>,
) -> Result<Option<QmpSwitch>, TrainError> {
    switch_with(method, config, task, only, |specs| {
        Ok(QmpSwitch::build(&config.qmp, task, runner, specs, config.random_eps)?)
    })
}

fn switch_with(
    method: Method,
    config: &Config,
    task: Task,
    only: &[String],
    make: impl FnOnce(&[qmp_actor::qmp::PrimitiveSpec]) -> Result<QmpSwitch, TrainError>,
) -> Result<Option<QmpSwitch>, TrainError> {
    if method == Method::Her {
        return Ok(None);
    }
    let mut only = only.to_vec();
    if method == Method::Curriculum {
        if config.qmp.curriculum.is_empty() {
            return Err(TrainError::Usage(format!(
                "--method curriculum needs a schedule: [[qmp.curriculum]] stages in the config of {task}"
            )));
        }
        for s in &config.qmp.curriculum {
            if !only.contains(&s.primitive) {
                only.push(s.primitive.clone());
            }
        }
    }
    let specs = QmpSwitch::specs(&config.qmp, task, &only)?;
    let switch = make(&specs)?;
    for s in &config.qmp.curriculum {
        if method == Method::Curriculum && switch.source_of(&s.primitive, &s.objective).is_none() {
            return Err(TrainError::Usage(format!(
                "curriculum stage uses {}/{}, which [[qmp.primitives]] does not list",
                s.primitive, s.objective
            )));
        }
    }
    Ok(Some(switch))
}

/// Writes the progress table as CSV (shares as extra `share_<name>` columns).
pub fn write_progress_csv(path: &Path, rows: &[ProgressRow]) -> Result<(), TrainError> {
    let mut names: Vec<&str> = Vec::new();
    for r in rows {
        for (k, _) in &r.shares {
            if !names.contains(&k.as_str()) {
                names.push(k);
            }
        }
    }
    let mut out = String::from("cycle,episodes,env_steps,success_rate,q_loss,pi_loss,mean_q,seconds");
    for n in &names {
        out.push_str(&format!(",share_{n}"));
    }
    out.push('\n');
    for r in rows {
        out.push_str(&format!(
            "{},{},{},{:.4},{:.6},{:.6},{:.4},{:.3}",
            r.cycle, r.episodes, r.env_steps, r.success_rate, r.q_loss, r.pi_loss, r.mean_q, r.seconds
        ));
        for n in &names {
            let v = r.shares.iter().find(|(k, _)| k == n).map_or(0.0, |(_, v)| *v);
            out.push_str(&format!(",{v:.4}"));
        }
        out.push('\n');
    }
    qmp_nets::policy::write_atomic(path, out.as_bytes()).map_err(|e| TrainError::Io {
        path: path.display().to_string(),
        cause: std::io::Error::other(e.to_string()),
    })
}

/// Trains `opts.task` from scratch, or continues `opts.out` when `resume`.
pub fn train(opts: &TrainOptions, resume: bool, obs: &mut dyn Observer) -> Result<TrainState, TrainError> {
    let mut run = if resume {
        Run::resume(&opts.out, None)?
    } else {
        Run::start(opts)?
    };
    run.warmup(obs)?;
    while run.state.cycle < opts.cycles {
        run.cycle(obs)?;
    }
    Ok(run.state)
}

/// What the policy files of a `task` run with `config` mean.
pub fn policy_meta(task: Task, config: &Config, has_critic: bool) -> qmp_nets::PolicyMeta {
    let spec = task.spec();
    qmp_nets::PolicyMeta {
        format_version: qmp_nets::FORMAT_VERSION,
        task: task.name().to_string(),
        obs_fields: task
            .observation_fields()
            .iter()
            .map(|(n, w)| (n.to_string(), *w))
            .collect(),
        obs_dim: spec.obs_dim,
        goal_dim: spec.goal_dim,
        action_dim: spec.action_dim,
        hidden: config.hidden.clone(),
        has_critic,
    }
}
