//! The networks of DDPG + HER and what travels with them.
//!
//! What it is: the actor and critic MLPs of the paper (3 x 256, ReLU, Xavier
//! init, tanh actor) on candle tensors with an explicit backward pass
//! ([`Mlp`]), Adam and Polyak averaging on their parameters ([`Adam`]), the
//! running input normaliser ([`Normalizer`], [`InputNormalizer`]) and the
//! policy file format ([`policy`]): safetensors weights plus a JSON metadata
//! file, readable from Python's `safetensors` too.
//! What it is not: the DDPG update or replay (crate `qmp-learner`), nor any
//! transport.

pub mod adam;
pub mod mlp;
pub mod normalizer;
pub mod policy;
mod tensor;

pub use adam::Adam;
pub use mlp::{Activation, Grads, Mlp, MlpState, Trace};
pub use normalizer::{InputNormalizer, Normalizer};
pub use policy::{FORMAT_VERSION, Policy, PolicyMeta, SavedPolicy};

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// A tensor operation failed.
    #[error("tensor operation failed: {0}")]
    Candle(#[from] candle_core::Error),
    /// Reading or writing a file failed.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        cause: std::io::Error,
    },
    /// A saved file does not have the expected content.
    #[error("{path}: {reason}")]
    BadFile {
        /// The file.
        path: String,
        /// What is wrong and what to do.
        reason: String,
    },
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, NetError>;
