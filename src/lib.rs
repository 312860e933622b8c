//! `qmp`: training, evaluation and the roles of QMP-HER as a library, with
//! the `qmp` command line (src/main.rs) on top.
//!
//! What it is: a run's configuration ([`config`]), opening run directories
//! with their records ([`run_dir`]), the two wirings of the roles, in one
//! process ([`embedded`]) or over the network ([`roles`]), what a run shows
//! and writes as it goes ([`observer`]), loading and evaluating policies
//! ([`policy`]), drawing episodes ([`render`]), reading a run's episodes
//! ([`episodes`]), and what both wirings share ([`wiring`]). The
//! simulation, acting, learning and the primitives live in the crates it
//! calls.
//!
//! The entry points a Rust program calls: [`train`] (a run, embedded, as
//! `qmp train` does it), [`load_policy`] (a run's or an exported policy)
//! and [`evaluate`] (its success, as `qmp eval` measures it).
//! `examples/train_push.rs` uses all three:
//! `cargo run --release --example train_push`.
//!
//! What it is not: a second implementation of any of the crates it calls,
//! nor the benchmarks and the fuzzer (crates/bench, the `qmp-bench`
//! binary behind `qmp bench`).

#![forbid(unsafe_code)]

pub mod config;
pub mod embedded;
pub mod episodes;
pub mod observer;
pub mod policy;
pub mod render;
pub mod roles;
pub mod run_dir;
pub mod wiring;

pub use embedded::train;
pub use policy::{Evaluation, LoadedPolicy, evaluate, load_policy};
pub use qmp_learner::{Observer, Quiet};
pub use qmp_proto::Method;
pub use qmp_sim::{Physics, Task};
pub use run_dir::TrainArgs;
