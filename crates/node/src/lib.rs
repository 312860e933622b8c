//! The distributed roles over Zenoh: learner, actor, primitive-server and tap.
//!
//! What it is: the wiring. Each role takes the algorithm pieces the embedded
//! trainer uses ([`qmp_learner::Run`] for the learner, [`qmp_actor`]'s
//! behaviours and episode collection for actors,
//! [`qmp_actor::qmp::PrimitiveLibrary`] for the primitive-server) and moves
//! their inputs and outputs over the network as [`qmp_proto`] messages.
//! Where a message crosses the network: [`net`] (sessions, publishing,
//! decoding with counters), and the subscriber and queryable callbacks in
//! each role's module.
//! What it is not: a second implementation of anything the embedded trainer
//! does; no algorithm code lives here.

pub mod actor;
pub mod learner;
pub mod net;
pub mod primitive_server;
pub mod tap;

pub use net::NetArgs;

/// Errors of a role.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// Zenoh refused something (session, declaration, put).
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// Training failed.
    #[error(transparent)]
    Train(Box<qmp_learner::TrainError>),
    /// Acting failed.
    #[error(transparent)]
    Act(#[from] qmp_actor::ActError),
    /// A bad argument or a run that does not fit.
    #[error("{0}")]
    Usage(String),
}

impl From<qmp_learner::TrainError> for NodeError {
    fn from(e: qmp_learner::TrainError) -> Self {
        NodeError::Train(Box::new(e))
    }
}

impl From<zenoh::Error> for NodeError {
    fn from(e: zenoh::Error) -> Self {
        NodeError::Zenoh(e.to_string())
    }
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, NodeError>;
