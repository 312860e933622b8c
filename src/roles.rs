//! `qmp learner`, `qmp actor`, `qmp primitive-server`, `qmp tap`: the
//! distributed wiring. Each command gives one role's crate its arguments;
//! the learner's tester is the actor crate's test episodes, as in the
//! embedded run.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Context, Result};
use qmp_proto::session::NetArgs;

use crate::embedded::{ActorTests, summary};
use crate::observer::CliObserver;
use crate::run_dir::{self, Acting, TrainArgs};

/// Where a role finds the others.
#[derive(clap::Args, Debug)]
pub struct NetCli {
    /// Run id: all traffic lives under qmp/<run>/ (runs sharing a network stay apart).
    #[arg(long, default_value = "default")]
    run: String,
    /// Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable; default per role, loopback).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to, e.g. tcp/10.0.0.2:7447 (repeatable; default: the learner
    /// at tcp/127.0.0.1:7447 and the primitive-server at tcp/127.0.0.1:7448).
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Zenoh configuration file (JSON5) for routers, clients or many machines;
    /// --listen and --connect still override its endpoints.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
}

impl NetCli {
    fn args(&self) -> NetArgs {
        let some = |v: &Vec<String>| (!v.is_empty()).then(|| v.clone());
        NetArgs {
            run: self.run.clone(),
            listen: some(&self.listen),
            connect: some(&self.connect),
            zenoh_config: self.zenoh_config.clone(),
        }
    }
}

/// Arguments of `qmp learner`.
#[derive(clap::Args, Debug)]
pub struct LearnerCli {
    #[command(flatten)]
    train: TrainArgs,
    #[command(flatten)]
    net: NetCli,
    /// Let actors run free: store episodes as they come and train as fast as
    /// possible, instead of the paper's 20 updates per received episode.
    #[arg(long)]
    free_run: bool,
    /// Publish weights after this many updates.
    #[arg(long, default_value_t = 20)]
    publish_every: u64,
    /// Instance id in metrics and liveliness.
    #[arg(long, default_value = "learner")]
    id: String,
}

/// Arguments of `qmp actor`.
#[derive(clap::Args, Debug)]
pub struct ActorCli {
    #[command(flatten)]
    net: NetCli,
    /// Actor id, unique in the run (default: actor-<pid>).
    #[arg(long)]
    id: Option<String>,
    /// Simulators stepped in lock-step; the candidate query of a step covers all of them.
    #[arg(long, default_value_t = 4)]
    envs: usize,
    /// Seed of resets and exploration (default: derived from the id).
    #[arg(long)]
    seed: Option<u64>,
    /// Pause while this many episodes wait at the learner.
    #[arg(long, default_value_t = 4)]
    max_backlog: u64,
    /// Milliseconds a candidate query may take before the step goes on without primitives.
    #[arg(long, default_value_t = 200)]
    candidate_timeout_ms: u64,
}

/// Arguments of `qmp primitive-server`.
#[derive(clap::Args, Debug)]
pub struct ServerCli {
    #[command(flatten)]
    net: NetCli,
    /// Directory whose subdirectories are exported policies (DIR/<name>/policy.json).
    #[arg(long, default_value = "primitives")]
    primitives_dir: PathBuf,
    /// Instance id in metrics and liveliness.
    #[arg(long, default_value = "primitives")]
    id: String,
}

/// Arguments of `qmp tap`.
#[derive(clap::Args, Debug)]
pub struct TapCli {
    #[command(flatten)]
    net: NetCli,
    /// Print every metrics message as a JSON line instead of a summary.
    #[arg(long)]
    json: bool,
    /// Stop after this many summaries (or JSON lines); 0 runs until interrupted.
    #[arg(long, default_value_t = 0)]
    count: u64,
    /// Seconds between summaries.
    #[arg(long, default_value_t = 1.0)]
    every: f64,
    /// Ask the actors to run N deterministic test episodes with their current
    /// weights; prints --count results (default 1) as JSON lines and exits.
    #[arg(long, value_name = "N")]
    test: Option<u32>,
}

fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("QMP_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=error"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .try_init();
}

fn never() -> Arc<AtomicBool> {
    Arc::new(AtomicBool::new(false))
}

/// Runs `qmp learner`.
pub fn learner(args: LearnerCli) -> Result<()> {
    init_logging();
    anyhow::ensure!(args.publish_every > 0, "--publish-every must be at least 1");
    let opened = run_dir::open(&args.train, Acting::Actors)?;
    let (run, target) = (opened.run, opened.target);
    let dir = run.dir().to_path_buf();
    eprintln!(
        "learner: {} with {} into {} (cycles {}..={target}), run id `{}`",
        run.state.task,
        run.state.record.method,
        dir.display(),
        run.state.cycle + 1,
        args.net.run
    );
    let largs = qmp_learner::net::LearnerArgs {
        net: args.net.args(),
        free_run: args.free_run,
        publish_every: args.publish_every,
        id: args.id,
    };
    let mut obs = CliObserver::new(&dir);
    let (state, m) = qmp_learner::net::run(run, target, &largs, &mut ActorTests, &mut obs, never())?;
    obs.finish();
    let mut line = summary(&state, &dir);
    line["received"] = m.received.into();
    line["bad_messages"] = serde_json::to_value(&m.bad_messages)?;
    println!("{line}");
    Ok(())
}

/// Runs `qmp actor`; ends with its final metrics as one JSON line.
pub fn actor(args: ActorCli) -> Result<()> {
    init_logging();
    let id = args.id.unwrap_or_else(|| format!("actor-{}", std::process::id()));
    let seed = args.seed.unwrap_or_else(|| {
        // FNV-1a of the id: distinct actors explore differently by default.
        id.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
        })
    });
    let aargs = qmp_actor::net::ActorArgs {
        net: args.net.args(),
        id,
        envs: args.envs,
        seed,
        max_backlog: args.max_backlog,
        candidate_timeout: Duration::from_millis(args.candidate_timeout_ms),
    };
    let m = qmp_actor::net::run(&aargs, never())?;
    println!("{}", serde_json::to_string(&m)?);
    Ok(())
}

/// Runs `qmp primitive-server`.
pub fn primitive_server(args: ServerCli) -> Result<()> {
    init_logging();
    let sargs = qmp_primitive_server::ServerArgs {
        net: args.net.args(),
        primitives_dir: args.primitives_dir,
        id: args.id,
    };
    qmp_primitive_server::serve(&sargs, never()).context("primitive-server")?;
    Ok(())
}

/// Runs `qmp tap`.
pub fn tap(args: TapCli) -> Result<()> {
    anyhow::ensure!(args.every > 0.0, "--every must be positive");
    let targs = qmp_tap::TapArgs {
        net: args.net.args(),
        json: args.json,
        count: args.count,
        every: args.every,
        test: args.test,
    };
    qmp_tap::run(&targs, &mut std::io::stdout(), never())?;
    Ok(())
}
