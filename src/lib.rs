//! `qmp`: training, evaluation and the roles of QMP-HER as a library, with
//! the `qmp` command line (src/main.rs) on top.
//!
//! What it is: a run's configuration ([`config`]), opening run directories
//! with their records ([`run_dir`]), the two wirings of the roles, in one
//! process ([`embedded`]) or over the network ([`roles`]), what a run shows
//! and writes as it goes ([`observer`]), loading and evaluating policies
//! ([`policy`]), drawing episodes ([`render`]), reading a run's episodes
//! ([`episodes`]), and the benchmark and fuzz harnesses behind `qmp bench`
//! and `qmp fuzz`. The simulation, acting, learning and the primitives live
//! in the crates it calls.
//! What it is not: a second implementation of any of them.

pub mod bench;
pub mod bench_distributed;
pub mod bench_qmp;
pub mod config;
pub mod embedded;
pub mod episodes;
pub mod fuzz;
pub mod observer;
pub mod policy;
pub mod render;
pub mod roles;
pub mod run_dir;
