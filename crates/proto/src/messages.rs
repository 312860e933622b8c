//! The messages of the distributed roles (SPEC section 5).
//!
//! Binary messages go through [`crate::wire`]; metrics are plain JSON so any
//! Zenoh client can read them (their fields are documented in docs/distributed.md).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::{Episode, Method};

/// A finished episode from an actor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMsg {
    /// The run's task, as the actor's weights named it.
    pub task: String,
    /// The actor's id.
    pub actor: String,
    /// Random number of the actor's process: a restarted actor with the
    /// same id numbers its episodes from 0 again.
    pub incarnation: u64,
    /// Sequence number of this episode among the actor's (from 0).
    pub seq: u64,
    /// Version of the weights that chose its actions.
    pub policy_version: u64,
    /// Names of the `episode.sources` ids.
    pub source_names: Vec<String>,
    /// The episode.
    pub episode: Episode,
}

/// What an actor needs to know to act for a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// Task name (`push`, ...).
    pub task: String,
    /// The training method.
    pub method: Method,
    /// The learner's configuration as TOML (exploration, primitives, objectives).
    pub config_toml: String,
    /// `--primitive` choices (empty: the configuration's list).
    pub primitives: Vec<String>,
}

/// The learner's networks, published every few updates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Weights {
    /// The learner's id (its liveliness token `alive/learner/<id>`).
    pub learner_id: String,
    /// Random id of the learner process; a new one (a restarted learner)
    /// replaces weights whatever their version.
    pub learner: u64,
    /// Gradient updates behind these weights (continues across `--resume`).
    pub version: u64,
    /// Whether the learner is still in its random warm-up.
    pub warmup: bool,
    /// The run.
    pub run: RunInfo,
    /// What the run's behaviour policy acts with, one safetensors file (as
    /// `policy.safetensors`, networks in f16): the online actor for HER,
    /// HGG, G-HGG and the curriculum; the target actor with the online
    /// critic for QMP-HER ([`Method::acts_with_target`]).
    pub acting: Vec<u8>,
    /// The online actor (safetensors, f16), which test episodes run, where
    /// `acting` holds the target one; `None` in pushed weights, which carry
    /// only what actors act with, and set in the queryable's replies.
    pub online_actor: Option<Vec<u8>>,
    /// HGG and G-HGG: the plan of the learner's cycle in progress, which
    /// the actors' episodes follow; `None` for other methods, in warm-up and
    /// once goal generation has stopped.
    pub plan: Option<GoalPlan>,
}

/// One cycle's episodes as HGG plans them: episode `i` resets with
/// `seeds[i]` and explores toward `goals[i]` (the learner's intermediate
/// goal); each actor walks the list from its own offset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GoalPlan {
    /// The learner's cycle the plan is for (from 1).
    pub cycle: u64,
    /// Episode seeds.
    pub seeds: Vec<u64>,
    /// Exploration goals, one per seed.
    pub goals: Vec<[f32; 3]>,
}

/// One primitive asked about a batch: `obs` has one task observation per
/// environment, `goals` has `per_obs` goals (3 numbers each) per observation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PrimitiveQuery {
    /// Primitive name (directory under `primitives/`).
    pub primitive: String,
    /// Task observations, row-major.
    pub obs: Vec<f32>,
    /// Objective goals, `per_obs` rows of 3 per observation.
    pub goals: Vec<f32>,
    /// Goals per observation.
    pub per_obs: u32,
}

/// A batched candidate query: every primitive of one actor step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CandidateRequest {
    /// Task whose observation layout `obs` follows.
    pub task: String,
    /// Observation width.
    pub obs_dim: u32,
    /// One query per primitive.
    pub queries: Vec<PrimitiveQuery>,
}

/// The primitive-server's answer: per query, `obs rows x per_obs` actions of
/// 4 numbers, or why the request cannot be served.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CandidateReply {
    /// Actions per query, or the reason (names the input and the fix).
    pub actions: Result<Vec<Vec<f32>>, String>,
}

/// Where the learner stands; actors pace themselves by it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnerStatus {
    /// Latest published weights version.
    pub version: u64,
    /// Completed cycles.
    pub cycle: u64,
    /// Episodes received (this learner process).
    pub received: u64,
    /// Episodes waiting to be trained on.
    pub backlog: u64,
    /// Actors should not wait for the learner.
    pub free_run: bool,
}

/// A [`Control`] as the learner puts it on `qmp/<run>/control`: who sends
/// it (actors obey only the learner whose weights they adopted).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControlMsg {
    /// The learner's id, as in [`Weights::learner_id`].
    pub learner_id: String,
    /// Its process, as in [`Weights::learner`].
    pub learner: u64,
    /// What it says.
    pub control: Control,
}

/// Learner to actors (inside a [`ControlMsg`]); a tap's request for test
/// episodes goes to the learner as a bare `Control::Test`, which it relays.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Control {
    /// Pace and progress.
    Status(LearnerStatus),
    /// The run is over: actors exit.
    Stop {
        /// Why.
        reason: String,
    },
    /// The learner (relaying a tap's request) asks the actors to measure their current policy: each runs
    /// `episodes` deterministic episodes on seeds drawn from `seed` and puts
    /// a [`TestResult`] (JSON) at `qmp/<run>/tests/<actor>`.
    Test {
        /// Echoed in the results.
        request: u64,
        /// Episodes per actor.
        episodes: u32,
        /// Seed of the episode seeds (the same for every actor).
        seed: u64,
    },
}

/// An actor's answer to [`Control::Test`] (JSON at `qmp/<run>/tests/<actor>`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TestResult {
    /// The request it answers.
    pub request: u64,
    /// The actor.
    pub actor: String,
    /// Weights version tested.
    pub version: u64,
    /// Episodes run.
    pub episodes: u32,
    /// Fraction that succeeded.
    pub success_rate: f64,
}

/// Learner metrics (JSON at `qmp/<run>/metrics/learner/<id>`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnerMetrics {
    /// Completed cycles.
    pub cycle: u64,
    /// Test success after the last cycle.
    pub success_rate: f64,
    /// Episodes stored over the run.
    pub episodes: u64,
    /// Environment steps stored over the run.
    pub env_steps: u64,
    /// Episodes received by this process.
    pub received: u64,
    /// Episodes waiting to be trained on.
    pub backlog: u64,
    /// Received environment steps per second (last interval).
    pub env_steps_per_s: f64,
    /// Gradient updates per second (last interval).
    pub updates_per_s: f64,
    /// Latest weights version.
    pub version: u64,
    /// Weights publications per second (last interval); each actor receives every one.
    pub weights_per_s: f64,
    /// Size of the last weights publication, bytes.
    pub weights_bytes: u64,
    /// Mean publications between the weights that acted and the current ones (last interval).
    pub policy_lag: f64,
    /// The same lag in gradient updates.
    pub policy_lag_updates: f64,
    /// Actors with a live token.
    pub actors_alive: usize,
    /// Share of executed actions per source over the current cycle.
    pub shares: BTreeMap<String, f64>,
    /// Messages that did not decode, by topic and reason.
    pub bad_messages: BTreeMap<String, u64>,
    /// Still in warm-up.
    pub warmup: bool,
    /// Episodes received, by actor.
    pub received_by_actor: BTreeMap<String, u64>,
    /// Episodes an actor published that never arrived (gaps in its
    /// sequence numbers), by actor.
    pub lost_episodes: BTreeMap<String, u64>,
    /// Episodes that arrived again (a sequence number already seen), by
    /// actor; they are not stored twice.
    pub duplicate_episodes: BTreeMap<String, u64>,
}

/// Actor metrics (JSON at `qmp/<run>/metrics/actor/<id>`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ActorMetrics {
    /// Environments stepped in lock-step.
    pub envs: usize,
    /// Episodes published.
    pub published: u64,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Environment steps per second (last interval).
    pub env_steps_per_s: f64,
    /// Weights version in use.
    pub version: u64,
    /// Candidate query latency, median, milliseconds (last interval).
    pub candidate_p50_ms: f64,
    /// Candidate query latency, 99th percentile, milliseconds (last interval).
    pub candidate_p99_ms: f64,
    /// Steps acted without primitives because the server did not answer.
    pub steps_without_primitives: u64,
    /// Candidate queries the server did not answer within the timeout
    /// (`--candidate-timeout-ms`, 200 by default), or answered with an error.
    #[serde(default)]
    pub candidate_misses: u64,
    /// Seconds spent waiting for the learner (rate limiter).
    pub waited_s: f64,
    /// Seconds from joining the network to acting with the learner's weights.
    pub first_weights_s: f64,
    /// Episodes that followed the learner's goal plan (HGG, G-HGG).
    #[serde(default)]
    pub planned_episodes: u64,
    /// Messages that did not decode, by topic and reason.
    pub bad_messages: BTreeMap<String, u64>,
}

/// Primitive-server metrics (JSON at `qmp/<run>/metrics/primitive-server/<id>`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ServerMetrics {
    /// Primitives loaded.
    pub primitives: Vec<String>,
    /// Requests answered.
    pub requests: u64,
    /// Requests per second (last interval).
    pub requests_per_s: f64,
    /// Candidate rows computed per second (last interval).
    pub rows_per_s: f64,
    /// Fraction of the last interval spent computing.
    pub busy: f64,
    /// Messages that did not decode, by topic and reason.
    pub bad_messages: BTreeMap<String, u64>,
}
