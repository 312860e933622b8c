//! The networks of DDPG + HER and what travels with them.
//!
//! What it is: the actor and critic MLPs of the paper (3 x 256, ReLU, Xavier
//! init, tanh actor) on candle tensors with an explicit backward pass
//! ([`Mlp`]), Adam and Polyak averaging on their parameters ([`Adam`]), the
//! running input normaliser ([`Normalizer`], [`InputNormalizer`]) and the
//! policy file format ([`policy`]): safetensors weights plus a JSON metadata
//! file, readable from Python's `safetensors` too. On CPUs with AMX, a
//! program may opt in ([`amx::select`], [`SwitchKernel`]) to running the
//! behaviour policy's forward passes (primitive candidates, their critic
//! scores) in int8 and bf16 on the tile units ([`Policy::act_fast`]); by
//! default they run in f32, and training and test episodes always do.
//! What it is not: the DDPG update or replay (crate `qmp-learner`), nor any
//! transport.

pub mod adam;
#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
pub mod amx;
mod kernel;
/// Low-precision inference on AMX: absent on this platform (x86-64 Linux only).
#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
pub mod amx {
    use crate::SwitchKernel;
    pub use crate::kernel::{kernel_name, select};

    /// Never here.
    pub fn available() -> bool {
        false
    }
    /// Why this platform cannot run `kernel`: every AMX kernel needs x86-64 Linux.
    pub(crate) fn missing(kernel: SwitchKernel) -> Option<&'static str> {
        (kernel != SwitchKernel::F32).then_some("this build is not for x86-64 Linux")
    }
    /// Always `None`: callers keep their f32 path.
    pub fn forward(_: &crate::Mlp, _: &[f32], _: usize) -> crate::Result<Option<Vec<f32>>> {
        Ok(None)
    }
    /// Always `None`, as [`forward`].
    pub(crate) fn forward_on(_: SwitchKernel, _: &crate::Mlp, _: &[f32], _: usize) -> crate::Result<Option<Vec<f32>>> {
        Ok(None)
    }
    /// Always `None`: no AMX kernel can be selected here.
    pub fn kernel() -> Option<SwitchKernel> {
        None
    }
}
pub mod mlp;
pub mod normalizer;
pub mod policy;
mod tensor;

pub use adam::Adam;
pub use kernel::SwitchKernel;
pub use mlp::{Activation, Grads, Mlp, MlpState, Trace};
pub use normalizer::{InputNormalizer, Normalizer};
pub use policy::{FORMAT_VERSION, FieldMismatch, ObsAdapter, Policy, PolicyMeta, Precision, SavedPolicy};

use std::path::Path;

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
    /// A switch kernel this machine cannot run.
    #[error("{kernel} needs a CPU with {feature} (Intel Sapphire Rapids or later) and Linux; {why}: use f32")]
    KernelUnavailable {
        /// The kernel asked for.
        kernel: SwitchKernel,
        /// The CPU feature it needs.
        feature: &'static str,
        /// What this machine lacks.
        why: &'static str,
    },
    /// A switch kernel other than the one this process already runs on.
    #[error(
        "the switch kernel is already {current} (selected earlier, or f32 from the first fast pass): \
         select {asked} once, before the first fast pass"
    )]
    KernelChosen {
        /// The kernel in use.
        current: SwitchKernel,
        /// The kernel asked for.
        asked: SwitchKernel,
    },
}

impl NetError {
    /// For `map_err`: an I/O error on `path`
    /// (`std::fs::read(p).map_err(NetError::io(p))`).
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> NetError + '_ {
        move |cause| NetError::Io {
            path: path.display().to_string(),
            cause,
        }
    }

    /// A file at `path` that does not hold what it should; `reason` says
    /// what is wrong and what to do.
    pub fn bad_file(path: &Path, reason: impl Into<String>) -> NetError {
        NetError::BadFile {
            path: path.display().to_string(),
            reason: reason.into(),
        }
    }
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, NetError>;
