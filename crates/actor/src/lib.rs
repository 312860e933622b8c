//! The actor: what the agent does in the environments.
//!
//! What it is: the training methods ([`Method`]) and the actor's
//! configuration ([`ActorConfig`]); behaviour policies ([`behaviour`]:
//! uniform random warm-up, HER's noisy actor, QMP's Q-switch over
//! primitives ([`qmp`]), the curriculum baseline) and what a method builds
//! of them ([`agent`]); lock-step episode collection over a batch of
//! environments ([`collect`]) that returns [`qmp_proto::Episode`]s, run
//! against the environment seam ([`envs`]: qmp's simulator or any batch
//! of goal environments);
//! the walk through an HGG goal plan that both wirings share ([`plan`]);
//! deterministic evaluation ([`collect::evaluate`], [`agent::test_success`]);
//! and the distributed actor role, the edge where its messages cross the
//! network ([`net`]).
//! What it is not: learning (crate `qmp-learner`, which this crate never
//! imports) or the primitives themselves (crate `qmp-primitive-server`).

#![forbid(unsafe_code)]

pub mod agent;
pub mod behaviour;
pub mod collect;
pub mod config;
pub mod envs;
pub mod net;
pub mod plan;
pub mod qmp;

pub use behaviour::{Behaviour, Exploration};
pub use collect::{EpisodeResult, evaluate, run_episodes, run_episodes_toward};
pub use config::ActorConfig;
pub use envs::{Frame, GoalEnvs};
pub use plan::PlanCursor;
pub use qmp::{QmpConfig, QmpError, QmpSwitch};
pub use qmp_proto::Method;

/// Errors while acting.
#[derive(Debug, thiserror::Error)]
pub enum ActError {
    /// The networks failed.
    #[error(transparent)]
    Net(#[from] qmp_nets::NetError),
    /// The environment refused an action.
    #[error(transparent)]
    Sim(#[from] qmp_sim::SimError),
    /// The simulator's physics is out of range.
    #[error(transparent)]
    Physics(#[from] qmp_sim::physics::PhysicsError),
    /// QMP set-up.
    #[error(transparent)]
    Qmp(#[from] qmp::QmpError),
    /// The primitives failed.
    #[error(transparent)]
    Primitives(#[from] qmp_primitive_server::PrimitiveError),
    /// The network edge failed.
    #[error(transparent)]
    Session(#[from] qmp_proto::session::NetError),
    /// A run that does not fit, or a bad argument.
    #[error("{0}")]
    Usage(String),
    /// An environment outside qmp's simulator failed or showed something
    /// that does not fit its shape.
    #[error("environment: {0}")]
    Env(String),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, ActError>;
