//! The data that crosses role boundaries: finished episodes, candidate
//! queries and replies, weights with a version, control and metrics; the
//! key expressions they travel on ([`keys`]); the envelope that frames
//! every binary message ([`wire`]); the training methods and agents, named
//! once ([`method`]); whether a message fits its run ([`fit`]); the environment
//! of a run stepped from Python ([`env`]); a run's provenance ([`record`])
//! and progress rows ([`progress`]); and, with the `zenoh` feature, the
//! Zenoh session every role opens and the edge where bytes become messages
//! ([`session`]).
//!
//! What it is: plain serde types with no dependency on any other qmp crate,
//! so every process (and any outside client) can share them.
//! What it is not: a role. The roles' loops live in their own crates.

#![forbid(unsafe_code)]

pub mod env;
pub mod episode;
pub mod fit;
pub mod invalid;
pub mod keys;
pub mod messages;
pub mod method;
pub mod progress;
pub mod record;
#[cfg(feature = "zenoh")]
pub mod session;
pub mod wire;

pub use env::{EnvShape, GymEnv};
pub use episode::{Episode, SourceId};
pub use fit::{RunShape, Unfit};
pub use invalid::InvalidKey;
pub use keys::{DEFAULT_SITE, Keys, check_site};
pub use messages::*;
pub use method::{AgentKind, Method, UnknownAgent, UnknownMethod};
pub use progress::{ProgressReply, ProgressRow};
pub use record::{PrimitiveRecord, RunRecord};
pub use wire::{DecodeError, Message, PROTOCOL_VERSION, decode, encode};
