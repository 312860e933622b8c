//! Checkpoints: everything a run needs to continue as if never stopped.
//!
//! `DIR/checkpoint.bin` holds the training state (networks, targets, Adam
//! moments, normaliser, RNG states, counters, the progress table) and is
//! replaced atomically after every cycle. Episodes are appended to
//! `DIR/episodes.bin` as they are stored; on resume the replay buffer is
//! rebuilt from the last `buffer_episodes` of the first `episodes_logged`
//! frames, so episodes of an interrupted cycle are dropped with it.

use std::fs::{File, OpenOptions};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use qmp_nets::{Adam, InputNormalizer, Mlp, MlpState};
use qmp_proto::Episode;
use qmp_sim::Task;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::ddpg::Ddpg;

/// Version of the checkpoint layout. 3 keeps the configuration as TOML, so
/// that new hyperparameters (with defaults) no longer change the layout;
/// version 2 checkpoints are still read.
pub const CHECKPOINT_VERSION: u32 = 3;
/// Checkpoint file name.
pub const STATE_FILE: &str = "checkpoint.bin";
/// Episode log file name.
pub const EPISODES_FILE: &str = "episodes.bin";

/// One row of `progress.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProgressRow {
    /// Cycle number, from 1.
    pub cycle: u64,
    /// Training episodes so far (warm-up included).
    pub episodes: u64,
    /// Environment steps so far (warm-up included, test episodes excluded).
    pub env_steps: u64,
    /// Deterministic test success rate after the cycle.
    pub success_rate: f64,
    /// Mean critic loss over the cycle's updates.
    pub q_loss: f64,
    /// Mean actor loss.
    pub pi_loss: f64,
    /// Mean Q of the actor's actions.
    pub mean_q: f64,
    /// Wall seconds of the cycle (collection, updates, tests).
    pub seconds: f64,
    /// Share of executed actions per source (QMP diagnostics), by name.
    pub shares: Vec<(String, f64)>,
}

/// The networks and optimisers of a [`Ddpg`] as plain numbers.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AgentState {
    actor: MlpState,
    critic: MlpState,
    actor_target: MlpState,
    critic_target: MlpState,
    actor_opt: Adam,
    critic_opt: Adam,
    norm: InputNormalizer,
}

/// Everything but the replay buffer.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainState {
    /// [`CHECKPOINT_VERSION`] of the writer.
    pub version: u32,
    /// The task.
    pub task: Task,
    /// Training method (`her`, `qmp`, `curriculum`).
    pub method: String,
    /// Directory the primitives were loaded from (QMP and curriculum).
    pub primitives_dir: String,
    /// Primitives chosen with `--primitive` (empty: the configuration's).
    pub primitive_names: Vec<String>,
    /// Resolved hyperparameters (stored as TOML).
    #[serde(with = "config_as_toml")]
    pub config: Config,
    /// Run seed.
    pub seed: u64,
    /// Cycles completed.
    pub cycle: u64,
    /// Training episodes so far.
    pub episodes: u64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Episodes written to the episode log when this state was saved.
    pub episodes_logged: u64,
    /// Trainer randomness (episode seeds, exploration).
    pub rng: ChaCha8Rng,
    /// Learner randomness (replay sampling).
    pub learner_rng: ChaCha8Rng,
    /// Networks.
    pub agent: AgentState,
    /// One row per completed cycle.
    pub progress: Vec<ProgressRow>,
}

/// Checkpoint problems a user can meet.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// File system trouble.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        cause: std::io::Error,
    },
    /// Not a checkpoint of this build, or damaged.
    #[error("{path}: {reason}")]
    Bad {
        /// The file.
        path: String,
        /// What is wrong and what to do.
        reason: String,
    },
    /// The networks failed.
    #[error(transparent)]
    Net(#[from] qmp_nets::NetError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.display().to_string(),
        cause: source,
    }
}

fn bad(path: &Path, reason: impl Into<String>) -> CheckpointError {
    CheckpointError::Bad {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

const BINCODE: bincode::config::Configuration = bincode::config::standard();

impl AgentState {
    /// Captures an agent.
    pub fn capture(agent: &Ddpg) -> Result<Self, CheckpointError> {
        Ok(AgentState {
            actor: agent.actor.to_state()?,
            critic: agent.critic.to_state()?,
            actor_target: agent.actor_target.to_state()?,
            critic_target: agent.critic_target.to_state()?,
            actor_opt: agent.actor_opt.clone(),
            critic_opt: agent.critic_opt.clone(),
            norm: agent.norm.clone(),
        })
    }

    /// Writes the captured state into `agent` (whose shapes must match).
    pub fn restore(&self, agent: &mut Ddpg, path: &Path) -> Result<(), CheckpointError> {
        let net = |s: &MlpState, what: &str| -> Result<Mlp, CheckpointError> {
            Mlp::from_state(s)?.ok_or_else(|| bad(path, format!("{what} has inconsistent shapes: the file is damaged")))
        };
        let (actor, critic) = (net(&self.actor, "actor")?, net(&self.critic, "critic")?);
        if actor.sizes() != agent.actor.sizes() || critic.sizes() != agent.critic.sizes() {
            return Err(bad(
                path,
                format!(
                    "networks {:?} / {:?} do not match the configuration's {:?} / {:?}",
                    actor.sizes(),
                    critic.sizes(),
                    agent.actor.sizes(),
                    agent.critic.sizes()
                ),
            ));
        }
        agent.actor = actor;
        agent.critic = critic;
        agent.actor_target = net(&self.actor_target, "target actor")?;
        agent.critic_target = net(&self.critic_target, "target critic")?;
        agent.actor_opt = self.actor_opt.clone();
        agent.critic_opt = self.critic_opt.clone();
        agent.norm = self.norm.clone();
        Ok(())
    }
}

impl TrainState {
    /// Writes `dir/checkpoint.bin` atomically.
    pub fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        let path = dir.join(STATE_FILE);
        let bytes =
            bincode::serde::encode_to_vec(self, BINCODE).map_err(|e| bad(&path, format!("cannot encode: {e}")))?;
        qmp_nets::policy::write_atomic(&path, &bytes)?;
        Ok(())
    }

    /// Reads `dir/checkpoint.bin`, refusing other versions and, when
    /// `expect_task` is given, other tasks.
    pub fn load(dir: &Path, expect_task: Option<Task>) -> Result<Self, CheckpointError> {
        let path = dir.join(STATE_FILE);
        let bytes = std::fs::read(&path).map_err(io(&path))?;
        // The version is the first field: read it alone so that a layout
        // change is reported as such rather than as garbage.
        let (version, _): (u32, usize) = bincode::serde::decode_from_slice(&bytes, BINCODE)
            .map_err(|e| bad(&path, format!("not a qmp checkpoint ({e})")))?;
        if version == 2 {
            let (old, _): (v2::TrainState, usize) = bincode::serde::decode_from_slice(&bytes, BINCODE)
                .map_err(|e| bad(&path, format!("damaged checkpoint ({e})")))?;
            return check_task(old.into(), expect_task, &path);
        }
        if version != CHECKPOINT_VERSION {
            return Err(bad(
                &path,
                format!(
                    "checkpoint format version {version}, this build reads {CHECKPOINT_VERSION}: resume it with the build that wrote it, or start a new run"
                ),
            ));
        }
        let (state, _): (TrainState, usize) = bincode::serde::decode_from_slice(&bytes, BINCODE)
            .map_err(|e| bad(&path, format!("damaged checkpoint ({e})")))?;
        check_task(state, expect_task, &path)
    }
}

fn check_task(state: TrainState, expect_task: Option<Task>, path: &Path) -> Result<TrainState, CheckpointError> {
    if let Some(task) = expect_task
        && task != state.task
    {
        return Err(bad(
            path,
            format!(
                "this run trains {}, not {task}: resume it without naming a task, or pick another directory",
                state.task
            ),
        ));
    }
    Ok(state)
}

/// The configuration inside a checkpoint, as TOML text.
mod config_as_toml {
    use serde::{Deserialize, Deserializer, Serializer};

    use crate::config::Config;

    pub fn serialize<S: Serializer>(c: &Config, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&toml::to_string(c).map_err(serde::ser::Error::custom)?)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Config, D::Error> {
        let text = String::deserialize(d)?;
        toml::from_str(&text).map_err(serde::de::Error::custom)
    }
}

/// Version 2 checkpoints: the configuration inline, before `grasped_starts`.
mod v2 {
    use rand_chacha::ChaCha8Rng;
    use serde::Deserialize;

    use super::{AgentState, ProgressRow, Task};
    use crate::config::{Config, Prioritization};

    #[derive(Deserialize)]
    pub struct ConfigV2 {
        hidden: Vec<usize>,
        actor_lr: f32,
        critic_lr: f32,
        gamma: f32,
        polyak: f32,
        action_l2: f32,
        clip_target: bool,
        batch_size: usize,
        buffer_episodes: usize,
        relabel_prob: f32,
        prioritization: Prioritization,
        energy_clip: f32,
        episodes_per_cycle: usize,
        batches_per_episode: usize,
        warmup_steps: usize,
        test_episodes: usize,
        random_eps: f32,
        noise_eps: f32,
        threads: usize,
        qmp: qmp_actor::QmpConfig,
    }

    #[derive(Deserialize)]
    pub struct TrainState {
        version: u32,
        task: Task,
        method: String,
        primitives_dir: String,
        primitive_names: Vec<String>,
        config: ConfigV2,
        seed: u64,
        cycle: u64,
        episodes: u64,
        env_steps: u64,
        episodes_logged: u64,
        rng: ChaCha8Rng,
        learner_rng: ChaCha8Rng,
        agent: AgentState,
        progress: Vec<ProgressRow>,
    }

    impl From<TrainState> for super::TrainState {
        fn from(o: TrainState) -> Self {
            let c = o.config;
            let config = Config {
                hidden: c.hidden,
                actor_lr: c.actor_lr,
                critic_lr: c.critic_lr,
                gamma: c.gamma,
                polyak: c.polyak,
                action_l2: c.action_l2,
                clip_target: c.clip_target,
                batch_size: c.batch_size,
                buffer_episodes: c.buffer_episodes,
                relabel_prob: c.relabel_prob,
                prioritization: c.prioritization,
                energy_clip: c.energy_clip,
                episodes_per_cycle: c.episodes_per_cycle,
                batches_per_episode: c.batches_per_episode,
                warmup_steps: c.warmup_steps,
                test_episodes: c.test_episodes,
                random_eps: c.random_eps,
                noise_eps: c.noise_eps,
                threads: c.threads,
                grasped_starts: 0.0,
                qmp: c.qmp,
            };
            let _ = o.version;
            super::TrainState {
                version: super::CHECKPOINT_VERSION,
                task: o.task,
                method: o.method,
                primitives_dir: o.primitives_dir,
                primitive_names: o.primitive_names,
                config,
                seed: o.seed,
                cycle: o.cycle,
                episodes: o.episodes,
                env_steps: o.env_steps,
                episodes_logged: o.episodes_logged,
                rng: o.rng,
                learner_rng: o.learner_rng,
                agent: o.agent,
                progress: o.progress,
            }
        }
    }
}

/// Appends episodes to `DIR/episodes.bin`.
pub struct EpisodeLog {
    path: PathBuf,
    out: BufWriter<File>,
}

impl EpisodeLog {
    /// Opens the log, truncated to `keep` frames (those a checkpoint knows of).
    pub fn open(dir: &Path, keep: u64) -> Result<Self, CheckpointError> {
        let path = dir.join(EPISODES_FILE);
        let bytes_to_keep = if path.exists() { frame_offset(&path, keep)? } else { 0 };
        let file = OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(io(&path))?;
        file.set_len(bytes_to_keep).map_err(io(&path))?;
        let mut out = BufWriter::new(file);
        std::io::Seek::seek(&mut out, std::io::SeekFrom::End(0)).map_err(io(&path))?;
        Ok(EpisodeLog { path, out })
    }

    /// Appends one episode.
    pub fn append(&mut self, ep: &Episode) -> Result<(), CheckpointError> {
        let bytes = bincode::serde::encode_to_vec(ep, BINCODE).map_err(|e| bad(&self.path, e.to_string()))?;
        self.out
            .write_all(&(bytes.len() as u32).to_le_bytes())
            .map_err(io(&self.path))?;
        self.out.write_all(&bytes).map_err(io(&self.path))
    }

    /// Flushes to the file system (before a checkpoint counts the frames).
    pub fn flush(&mut self) -> Result<(), CheckpointError> {
        self.out.flush().map_err(io(&self.path))?;
        self.out.get_ref().sync_data().map_err(io(&self.path))
    }
}

/// Byte offset after the first `frames` frames of the log (its length if shorter).
fn frame_offset(path: &Path, frames: u64) -> Result<u64, CheckpointError> {
    let mut r = BufReader::new(File::open(path).map_err(io(path))?);
    let mut offset = 0u64;
    let mut len = [0u8; 4];
    for _ in 0..frames {
        if r.read_exact(&mut len).is_err() {
            break;
        }
        let n = u32::from_le_bytes(len) as u64;
        if std::io::copy(&mut r.by_ref().take(n), &mut std::io::sink()).map_err(io(path))? < n {
            break;
        }
        offset += 4 + n;
    }
    Ok(offset)
}

/// Reads the first `frames` episodes of the log and keeps the last `keep`.
pub fn read_episodes(dir: &Path, frames: u64, keep: usize) -> Result<Vec<Episode>, CheckpointError> {
    let mut out = std::collections::VecDeque::with_capacity(keep);
    for_each_episode(dir, frames, |ep| {
        if out.len() == keep {
            out.pop_front();
        }
        out.push_back(ep);
    })?;
    Ok(out.into())
}

/// Calls `f` on each of the first `frames` episodes of the log, in order,
/// holding one at a time.
pub fn for_each_episode(dir: &Path, frames: u64, mut f: impl FnMut(Episode)) -> Result<(), CheckpointError> {
    let path = dir.join(EPISODES_FILE);
    let mut r = BufReader::new(File::open(&path).map_err(io(&path))?);
    let mut len = [0u8; 4];
    let mut buf = Vec::new();
    for i in 0..frames {
        if r.read_exact(&mut len).is_err() {
            return Err(bad(
                &path,
                format!("holds {i} episodes, the checkpoint expects {frames}: the log was truncated"),
            ));
        }
        buf.resize(u32::from_le_bytes(len) as usize, 0);
        r.read_exact(&mut buf).map_err(io(&path))?;
        let (ep, _): (Episode, usize) = bincode::serde::decode_from_slice(&buf, BINCODE)
            .map_err(|e| bad(&path, format!("damaged episode {i}: {e}")))?;
        f(ep);
    }
    Ok(())
}
