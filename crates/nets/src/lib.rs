//! The networks of DDPG + HER and what travels with them.
//!
//! What it is: the actor and critic MLPs of the paper (3 x 256, ReLU, Xavier
//! init, tanh actor) on candle tensors with an explicit backward pass
//! ([`Mlp`]), Adam and Polyak averaging on their parameters ([`Adam`]), the
//! running input normaliser ([`Normalizer`], [`InputNormalizer`]) and the
//! policy file format ([`policy`]): safetensors weights plus a JSON metadata
//! file, readable from Python's `safetensors` too. On CPUs with AMX, the
//! behaviour policy's forward passes (primitive candidates, their critic
//! scores) run in int8 and bf16 on the tile units ([`amx`],
//! [`Policy::act_fast`]); training and test episodes always run in f32.
//! What it is not: the DDPG update or replay (crate `qmp-learner`), nor any
//! transport.

pub mod adam;
#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
pub mod amx;
/// Low-precision inference on AMX: absent on this platform (x86-64 Linux only).
#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
pub mod amx {
    /// Never here.
    pub fn available() -> bool {
        false
    }
    /// Always `None`: callers keep their f32 path.
    pub fn forward(_: &crate::Mlp, _: &[f32], _: usize) -> crate::Result<Option<Vec<f32>>> {
        Ok(None)
    }
    /// No AMX kernels here.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum Kernel {}
    impl Kernel {
        /// Never called: there are no values.
        pub fn name(self) -> &'static str {
            match self {}
        }
    }
    /// Always `None`.
    pub fn kernel() -> Option<Kernel> {
        None
    }
    /// Always `f32`.
    pub fn kernel_name() -> &'static str {
        "f32"
    }
}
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
