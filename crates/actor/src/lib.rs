//! Acting: what the agent does in the environments.
//!
//! What it is: behaviour policies ([`behaviour`]: uniform random warm-up,
//! HER's noisy actor, QMP's Q-switch over primitives ([`qmp`]), the
//! curriculum baseline), lock-step episode collection over a batch of
//! environments ([`collect`]) that returns [`qmp_proto::Episode`]s, and
//! deterministic evaluation ([`collect::evaluate`]).
//! What it is not: learning (crate `qmp-learner`) or a transport.

pub mod behaviour;
pub mod collect;
pub mod qmp;

pub use behaviour::{Behaviour, Exploration};
pub use collect::{EpisodeResult, evaluate, run_episodes};
pub use qmp::{QmpConfig, QmpError, QmpSwitch};

/// Errors while acting.
#[derive(Debug, thiserror::Error)]
pub enum ActError {
    /// The networks failed.
    #[error(transparent)]
    Net(#[from] qmp_nets::NetError),
    /// The environment refused an action.
    #[error(transparent)]
    Sim(#[from] qmp_sim::SimError),
    /// QMP set-up.
    #[error(transparent)]
    Qmp(#[from] qmp::QmpError),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, ActError>;
