//! Checkpoints: everything a run needs to continue as if never stopped.
//!
//! `DIR/checkpoint.bin` holds the training state (networks, targets, Adam
//! moments, normaliser, RNG states, counters, the progress table) and is
//! replaced atomically after every cycle. Episodes are appended to
//! `DIR/episodes.bin` as they are stored; on resume the replay buffer is
//! rebuilt from the last `buffer_episodes` of the first `episodes_logged`
//! frames, so episodes of an interrupted cycle are dropped with it.
//! `DIR/run.json` repeats the state's record for tools that read no
//! checkpoints (plots, tables).

use std::fs::{File, OpenOptions};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use qmp_nets::{Adam, InputNormalizer, Mlp, MlpState};
use qmp_proto::{AgentKind, EnvShape, Episode, GymEnv, ProgressRow, RunRecord};
use qmp_sim::Task;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::agent::Agent;
use crate::config::LearnerConfig;

/// Version of the checkpoint layout. 7 holds any agent's networks and
/// optimisers by name ([`AgentState`]) and reads 6 and 5 (DDPG's four
/// networks in a fixed order) as well; 6 names the run's environment (a qmp
/// task or a Gymnasium env, [`RunEnv`]); 5 holds HGG's goal-generation
/// state, 4 the run's record (what made it) and the actor's configuration
/// apart from the learner's; earlier checkpoints are refused with a message
/// that says so.
pub const CHECKPOINT_VERSION: u32 = 7;
/// Checkpoint file name.
pub const STATE_FILE: &str = "checkpoint.bin";
/// Episode log file name.
pub const EPISODES_FILE: &str = "episodes.bin";

/// An agent's networks and optimisers as plain numbers, by the names the
/// agent gives them ([`Agent::nets`], [`Agent::optimisers`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AgentState {
    /// The agent that wrote them.
    pub kind: AgentKind,
    nets: Vec<(String, MlpState)>,
    optimisers: Vec<(String, Adam)>,
    norm: InputNormalizer,
}

/// Checkpoint formats 5 and 6: DDPG's networks in a fixed order.
#[derive(Deserialize)]
#[cfg_attr(test, derive(Serialize))]
struct DdpgStateV6 {
    actor: MlpState,
    critic: MlpState,
    actor_target: MlpState,
    critic_target: MlpState,
    actor_opt: Adam,
    critic_opt: Adam,
    norm: InputNormalizer,
}

impl From<DdpgStateV6> for AgentState {
    fn from(v: DdpgStateV6) -> AgentState {
        // The names `Ddpg` gives its networks and optimisers.
        AgentState {
            kind: AgentKind::Ddpg,
            nets: vec![
                ("actor".into(), v.actor),
                ("critic".into(), v.critic),
                ("target actor".into(), v.actor_target),
                ("target critic".into(), v.critic_target),
            ],
            optimisers: vec![("actor".into(), v.actor_opt), ("critic".into(), v.critic_opt)],
            norm: v.norm,
        }
    }
}

/// The environment a run trains in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum RunEnv {
    /// One of qmp's Fetch tasks, stepped by qmp's simulator.
    Fetch(Task),
    /// A Gymnasium goal environment stepped from Python (`qmp_fetch.train`).
    Gym(GymEnv),
}

impl RunEnv {
    /// Its widths, episode length and success distance.
    pub fn shape(&self) -> EnvShape {
        match self {
            RunEnv::Fetch(t) => fetch_shape(*t),
            RunEnv::Gym(g) => g.shape,
        }
    }

    /// The qmp task it is, or whose layout and configuration it shares
    /// (`FetchPush-v4`: push); `None` for an environment of its own.
    pub fn task(&self) -> Option<Task> {
        match self {
            RunEnv::Fetch(t) => Some(*t),
            RunEnv::Gym(g) => g.like.as_deref().and_then(|l| l.parse().ok()),
        }
    }

    /// The qmp task for work that needs qmp's simulator, or an error that
    /// says what the run trained in instead (`doing`: what was asked).
    pub fn fetch_task(&self, doing: &str) -> Result<Task, String> {
        match self {
            RunEnv::Fetch(t) => Ok(*t),
            RunEnv::Gym(g) => Err(format!(
                "{doing} needs a run of one of qmp's own tasks; this one trained in the Gymnasium env `{}` from Python: continue it with qmp_fetch.train(..., resume=DIR)",
                g.id
            )),
        }
    }

    /// The name tables and messages use: the task's, or the env's id.
    pub fn name(&self) -> String {
        match self {
            RunEnv::Fetch(t) => t.name().to_string(),
            RunEnv::Gym(g) => g.id.clone(),
        }
    }
}

impl std::fmt::Display for RunEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

/// The shape of one of qmp's Fetch tasks.
pub fn fetch_shape(task: Task) -> EnvShape {
    task.spec().shape()
}

/// Everything but the replay buffer (`A`: how the agent is held; formats
/// before 7 are read with their own).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainState<A = AgentState> {
    /// [`CHECKPOINT_VERSION`] of the writer.
    pub version: u32,
    /// The environment: a qmp task, or a Gymnasium env stepped from Python.
    pub env: RunEnv,
    /// What made the run (method, seed, switch kernel, primitives, commits).
    pub record: RunRecord,
    /// Primitives chosen with `--primitive` (empty: the configuration's).
    pub primitive_choices: Vec<String>,
    /// The learner's resolved hyperparameters (stored as TOML).
    #[serde(with = "config_as_toml")]
    pub config: LearnerConfig,
    /// The actor's resolved configuration, as TOML: sent to the run's
    /// actors with the weights, and read again when an embedded run resumes.
    pub actor_config: String,
    /// Cycles completed.
    pub cycle: u64,
    /// Training episodes so far.
    pub episodes: u64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Episodes written to the episode log when this state was saved.
    pub episodes_logged: u64,
    /// The embedded actor's randomness (episode seeds, exploration), kept
    /// so that a resumed embedded run goes on as if never stopped.
    pub actor_rng: ChaCha8Rng,
    /// Learner randomness (replay sampling).
    pub learner_rng: ChaCha8Rng,
    /// Networks.
    pub agent: A,
    /// One row per completed cycle.
    pub progress: Vec<ProgressRow>,
    /// HGG and G-HGG: goal generation has stopped for good (the stop rule,
    /// `hgg_stop`); episodes explore toward the task's own goals.
    pub hgg_stopped: bool,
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
    pub fn capture(agent: &dyn Agent) -> Result<Self, CheckpointError> {
        Ok(AgentState {
            kind: agent.kind(),
            nets: agent
                .nets()
                .into_iter()
                .map(|(name, net)| Ok((name.to_string(), net.to_state()?)))
                .collect::<Result<_, CheckpointError>>()?,
            optimisers: agent
                .optimisers()
                .into_iter()
                .map(|(name, o)| (name.to_string(), o.clone()))
                .collect(),
            norm: agent.norm().clone(),
        })
    }

    /// Writes the captured state into `agent`, which must be of the same
    /// kind with networks of the same shapes.
    pub fn restore(&self, agent: &mut dyn Agent, path: &Path) -> Result<(), CheckpointError> {
        if self.kind != agent.kind() {
            return Err(bad(
                path,
                format!(
                    "the checkpoint holds a {} agent, the run's configuration a {}: the file is damaged",
                    self.kind,
                    agent.kind()
                ),
            ));
        }
        // Every network is checked before any is replaced.
        let mut nets = Vec::new();
        for (name, net) in agent.nets() {
            let state = lookup(&self.nets, name, path)?;
            let restored = Mlp::from_state(state)?
                .ok_or_else(|| bad(path, format!("{name} has inconsistent shapes: the file is damaged")))?;
            if restored.sizes() != net.sizes() {
                return Err(bad(
                    path,
                    format!(
                        "the {name} is {:?}, the configuration's {:?}",
                        restored.sizes(),
                        net.sizes()
                    ),
                ));
            }
            nets.push(restored);
        }
        let optimisers = agent
            .optimisers()
            .into_iter()
            .map(|(name, _)| lookup(&self.optimisers, name, path).cloned())
            .collect::<Result<Vec<_>, _>>()?;
        for ((_, net), restored) in agent.nets_mut().into_iter().zip(nets) {
            *net = restored;
        }
        for ((_, opt), restored) in agent.optimisers_mut().into_iter().zip(optimisers) {
            *opt = restored;
        }
        *agent.norm_mut() = self.norm.clone();
        Ok(())
    }
}

fn lookup<'a, T>(items: &'a [(String, T)], name: &str, path: &Path) -> Result<&'a T, CheckpointError> {
    items
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, t)| t)
        .ok_or_else(|| bad(path, format!("no {name} in the checkpoint: the file is damaged")))
}

impl<A> TrainState<A> {
    /// The same state with its agent converted.
    fn map_agent<B>(self, f: impl FnOnce(A) -> B) -> TrainState<B> {
        TrainState {
            version: self.version,
            env: self.env,
            record: self.record,
            primitive_choices: self.primitive_choices,
            config: self.config,
            actor_config: self.actor_config,
            cycle: self.cycle,
            episodes: self.episodes,
            env_steps: self.env_steps,
            episodes_logged: self.episodes_logged,
            actor_rng: self.actor_rng,
            learner_rng: self.learner_rng,
            agent: f(self.agent),
            progress: self.progress,
            hgg_stopped: self.hgg_stopped,
        }
    }
}

impl TrainState {
    /// Writes `dir/checkpoint.bin` and `dir/run.json` atomically.
    pub fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        let path = dir.join(STATE_FILE);
        let bytes =
            bincode::serde::encode_to_vec(self, BINCODE).map_err(|e| bad(&path, format!("cannot encode: {e}")))?;
        qmp_nets::policy::write_atomic(&path, &bytes)?;
        self.save_record(dir)
    }

    /// Writes `dir/run.json`: the record, and for a run in a Gymnasium env
    /// that env (`env`: its id, shape, the qmp task it is, package versions).
    pub fn save_record(&self, dir: &Path) -> Result<(), CheckpointError> {
        let mut value = serde_json::to_value(&self.record).expect("records serialise");
        if let (RunEnv::Gym(g), Some(map)) = (&self.env, value.as_object_mut()) {
            map.insert("env".into(), serde_json::to_value(g).expect("envs serialise"));
        }
        let json = serde_json::to_string_pretty(&value).expect("records serialise") + "\n";
        qmp_nets::policy::write_atomic(&dir.join(qmp_proto::record::RECORD_FILE), json.as_bytes())?;
        Ok(())
    }

    /// Reads `dir/checkpoint.bin`, refusing other versions and, when
    /// `expect_task` is given, other tasks.
    pub fn load(dir: &Path, expect_task: Option<Task>) -> Result<Self, CheckpointError> {
        let path = dir.join(STATE_FILE);
        let mut bytes = std::fs::read(&path).map_err(io(&path))?;
        // Format 5 is format 6 with the task where the environment goes: the
        // version's varint is one byte, and `RunEnv::Fetch` is variant 0.
        if bytes.first() == Some(&5) {
            bytes[0] = 6;
            bytes.insert(1, 0);
        }
        // The version is the first field: read it alone so that a layout
        // change is reported as such rather than as garbage.
        let (version, _): (u32, usize) = bincode::serde::decode_from_slice(&bytes, BINCODE)
            .map_err(|e| bad(&path, format!("not a qmp checkpoint ({e})")))?;
        if version == 6 {
            let (state, _): (TrainState<DdpgStateV6>, usize) = bincode::serde::decode_from_slice(&bytes, BINCODE)
                .map_err(|e| bad(&path, format!("damaged checkpoint ({e})")))?;
            let mut state = state.map_agent(AgentState::from);
            state.version = CHECKPOINT_VERSION;
            return check_task(state, expect_task, &path);
        }
        if version != CHECKPOINT_VERSION {
            let why = if version < CHECKPOINT_VERSION {
                "it was written before runs kept HGG's goal-generation state (format 5) and what made them (4)"
            } else {
                "it was written by a newer build"
            };
            return Err(bad(
                &path,
                format!(
                    "checkpoint format version {version}, this build reads {CHECKPOINT_VERSION} ({why}): resume it with the build that wrote it (its commit is in commands.txt), or start a new run"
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
        && state.env != RunEnv::Fetch(task)
    {
        return Err(bad(
            path,
            format!(
                "this run trains {}, not {task}: resume it without naming a task, or pick another directory",
                state.env
            ),
        ));
    }
    Ok(state)
}

/// The configuration inside a checkpoint, as TOML text.
mod config_as_toml {
    use serde::{Deserialize, Deserializer, Serializer};

    use crate::config::LearnerConfig;

    pub fn serialize<S: Serializer>(c: &LearnerConfig, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&toml::to_string(c).map_err(serde::ser::Error::custom)?)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<LearnerConfig, D::Error> {
        let text = String::deserialize(d)?;
        toml::from_str(&text).map_err(serde::de::Error::custom)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A run directory of an earlier format (here 3) is refused with a
    /// message that says why and what to do, not read as garbage.
    #[test]
    fn earlier_formats_are_refused_with_the_reason() {
        let dir = std::env::temp_dir().join(format!("qmp-ckpt-v3-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut bytes = bincode::serde::encode_to_vec(3u32, BINCODE).unwrap();
        bytes.extend([7u8; 64]);
        std::fs::write(dir.join(STATE_FILE), bytes).unwrap();
        let e = TrainState::load(&dir, None).unwrap_err().to_string();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(
            e.contains("version 3") && e.contains("reads 7") && e.contains("start a new run"),
            "{e}"
        );
    }

    /// A format-5 checkpoint (a qmp task where the environment now goes)
    /// reads as the same run; a Gymnasium env round-trips.
    #[test]
    fn format_5_reads_as_a_fetch_run_and_gym_envs_round_trip() {
        let dir = std::env::temp_dir().join(format!("qmp-ckpt-v5-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let start = |env: RunEnv, out: PathBuf| crate::run::StartOptions {
            env,
            config: LearnerConfig {
                hidden: vec![8],
                ..LearnerConfig::default()
            },
            actor_config: String::new(),
            record: RunRecord {
                task: "push".into(),
                method: qmp_proto::Method::Her,
                seed: 3,
                switch: "none".into(),
                primitives_dir: "primitives".into(),
                primitives: Vec::new(),
                commits: vec!["test".into()],
            },
            primitive_choices: Vec::new(),
            out,
        };
        let run = crate::run::Run::start(&start(RunEnv::Fetch(Task::Push), dir.join("fetch"))).unwrap();
        // The same state as format 6 wrote it: DDPG's networks in their order.
        let a = &run.state.agent;
        let here = Path::new("test");
        let net = |n: &str| lookup(&a.nets, n, here).unwrap().clone();
        let opt = |n: &str| lookup(&a.optimisers, n, here).unwrap().clone();
        let mut v6 = run.state.clone().map_agent(|_| DdpgStateV6 {
            actor: net("actor"),
            critic: net("critic"),
            actor_target: net("target actor"),
            critic_target: net("target critic"),
            actor_opt: opt("actor"),
            critic_opt: opt("critic"),
            norm: a.norm.clone(),
        });
        v6.version = 6;
        let mut bytes = bincode::serde::encode_to_vec(&v6, BINCODE).unwrap();
        std::fs::create_dir_all(dir.join("fetch")).unwrap();
        std::fs::write(dir.join("fetch").join(STATE_FILE), &bytes).unwrap();
        let from_6 = TrainState::load(&dir.join("fetch"), Some(Task::Push)).unwrap();
        assert_eq!(format!("{:?}", from_6.agent), format!("{:?}", run.state.agent));
        assert_eq!(&bytes[..2], &[6, 0], "version 6, then RunEnv::Fetch");
        bytes.remove(1);
        bytes[0] = 5;
        std::fs::write(dir.join("fetch").join(STATE_FILE), bytes).unwrap();
        let old = TrainState::load(&dir.join("fetch"), Some(Task::Push)).unwrap();
        assert_eq!(
            (old.env, old.version, old.record.seed),
            (RunEnv::Fetch(Task::Push), CHECKPOINT_VERSION, 3)
        );
        assert_eq!(format!("{:?}", old.agent), format!("{:?}", run.state.agent));
        let gym = RunEnv::Gym(GymEnv {
            id: "FetchPush-v4".into(),
            shape: fetch_shape(Task::Push),
            like: Some("push".into()),
            packages: vec![("mujoco".into(), "3.3.7".into())],
        });
        let run = crate::run::Run::start(&start(gym.clone(), dir.join("gym"))).unwrap();
        run.state.save(&dir.join("gym")).unwrap();
        let back = TrainState::load(&dir.join("gym"), None).unwrap();
        assert_eq!(back.env, gym);
        let json = std::fs::read_to_string(dir.join("gym").join(qmp_proto::record::RECORD_FILE)).unwrap();
        let record: RunRecord = serde_json::from_str(&json).unwrap();
        assert_eq!(record, back.record, "run.json still reads as a record");
        assert!(
            json.contains("\"mujoco\"") && json.contains("\"like\": \"push\""),
            "{json}"
        );
        assert_eq!(back.env.task(), Some(Task::Push));
        let e = TrainState::load(&dir.join("gym"), Some(Task::Push))
            .unwrap_err()
            .to_string();
        assert!(e.contains("FetchPush-v4"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
