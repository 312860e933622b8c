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
}

impl Run {
    /// Starts a new run in `opts.out`, which must not hold a run already.
    pub fn start(opts: &TrainOptions) -> Result<Run, TrainError> {
        let switch = load_switch(
            opts.method,
            &opts.config,
            opts.task,
            &opts.primitives_dir,
            &opts.primitives,
        )?;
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
        })
    }

    /// Reopens a run from its last checkpoint.
    pub fn resume(dir: &Path, expect_task: Option<Task>) -> Result<Run, TrainError> {
        let state = TrainState::load(dir, expect_task)?;
        let method = Method::from_name(&state.method).ok_or_else(|| {
            TrainError::Usage(format!(
                "{}: unknown method `{}` in the checkpoint",
                dir.display(),
                state.method
            ))
        })?;
        let switch = load_switch(
            method,
            &state.config,
            state.task,
            Path::new(&state.primitives_dir),
            &state.primitive_names,
        )?;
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

    /// Random-action episodes until `warmup_steps` environment steps (skipped when done).
    pub fn warmup(&mut self, obs: &mut dyn Observer) -> Result<(), TrainError> {
        let cfg = &self.learner.config;
        let len = self.state.task.spec().episode_len as u64;
        let total = (cfg.warmup_steps as u64).div_ceil(len);
        if self.state.env_steps >= cfg.warmup_steps as u64 {
            return Ok(());
        }
        let mut envs = VecEnv::new(self.state.task, 1);
        let mut done = 0;
        while self.state.env_steps < self.learner.config.warmup_steps as u64 {
            let (episode, _) = self.collect(&mut envs, true)?;
            self.store(&episode)?;
            done += 1;
            obs.episode(Phase::Warmup, done, total);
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

    /// One cycle of the protocol; returns its progress row (already checkpointed).
    pub fn cycle(&mut self, obs: &mut dyn Observer) -> Result<ProgressRow, TrainError> {
        let start = Instant::now();
        let n = self.state.cycle + 1;
        let cfg = self.learner.config.clone();
        let mut envs = VecEnv::new(self.state.task, 1);
        let (mut q_loss, mut pi_loss, mut mean_q) = (0.0f64, 0.0f64, 0.0f64);
        let mut names = Vec::new();
        let mut counts: Vec<u64> = Vec::new();
        for e in 0..cfg.episodes_per_cycle {
            let (episode, source_names) = self.collect(&mut envs, false)?;
            if names.is_empty() {
                counts = vec![0; source_names.len()];
                names = source_names;
            }
            for &s in &episode.sources {
                counts[s as usize] += 1;
            }
            self.store(&episode)?;
            let s = self.learner.train()?;
            q_loss += s.q_loss as f64;
            pi_loss += s.pi_loss as f64;
            mean_q += s.mean_q as f64;
            obs.episode(Phase::Cycle(n), e as u64 + 1, cfg.episodes_per_cycle as u64);
        }
        let k = cfg.episodes_per_cycle as f64;
        let success_rate = self.test(n)?;
        let row = ProgressRow {
            cycle: n,
            episodes: self.state.episodes,
            env_steps: self.state.env_steps,
            success_rate,
            q_loss: q_loss / k,
            pi_loss: pi_loss / k,
            mean_q: mean_q / k,
            seconds: start.elapsed().as_secs_f64(),
            shares: shares(&names, &counts),
        };
        self.state.cycle = n;
        self.state.progress.push(row.clone());
        self.checkpoint()?;
        obs.cycle(&row, &self.state);
        Ok(row)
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
fn behaviour<'a>(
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

/// Loads primitives for QMP and the curriculum; `None` for HER.
fn load_switch(
    method: Method,
    config: &Config,
    task: Task,
    dir: &Path,
    only: &[String],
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
    let switch = QmpSwitch::load(&config.qmp, task, dir, &only, config.random_eps)?;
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

/// Share of each source among `counts`.
fn shares(names: &[String], counts: &[u64]) -> Vec<(String, f64)> {
    let total: u64 = counts.iter().sum();
    names
        .iter()
        .zip(counts)
        .map(|(n, &c)| (n.clone(), c as f64 / total.max(1) as f64))
        .collect()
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
