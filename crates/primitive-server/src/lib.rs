//! The primitive-server: frozen primitive policies proposing candidate actions.
//!
//! What it is: the primitive library ([`PrimitiveLibrary`]: exported
//! policies loaded from a directory, each fitted to a task by an input
//! adapter, answering a batched [`qmp_proto::CandidateRequest`] with one
//! forward pass per primitive), the interface a Q-switch asks through
//! ([`PrimitiveRunner`], answered in process by the library or over the
//! network by an actor's client), and the network role that serves the
//! library over Zenoh ([`serve`]).
//! What it is not: the Q-switch (crate `qmp-actor` scores and picks) or
//! anything that learns.

#![forbid(unsafe_code)]

pub mod library;
pub mod serve;

pub use library::{Primitive, PrimitiveLibrary, PrimitiveRunner};
pub use serve::{ServerArgs, serve};

/// Errors of the primitives.
#[derive(Debug, thiserror::Error)]
pub enum PrimitiveError {
    /// A primitive cannot be used in this task, or is missing.
    #[error("primitive `{name}`: {reason}")]
    Primitive {
        /// Its name.
        name: String,
        /// Why, and what to do.
        reason: String,
    },
    /// Loading the policy failed.
    #[error("primitive `{name}`: {cause}")]
    Load {
        /// Its name.
        name: String,
        /// The cause.
        cause: qmp_nets::NetError,
    },
    /// A request or directory that does not fit.
    #[error("primitives: {0}")]
    Request(String),
    /// The networks failed.
    #[error(transparent)]
    Net(#[from] qmp_nets::NetError),
    /// The network edge failed.
    #[error(transparent)]
    Session(#[from] qmp_proto::session::NetError),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, PrimitiveError>;

impl From<zenoh::Error> for PrimitiveError {
    fn from(e: zenoh::Error) -> Self {
        PrimitiveError::Session(e.into())
    }
}
