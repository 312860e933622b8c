//! `qmp learner`, `qmp actor`, `qmp primitive-server`, `qmp tap`: the
//! distributed wiring. Each command gives one role's crate its arguments;
//! the learner's tester is the actor crate's test episodes, as in the
//! embedded run.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result};
use qmp_proto::session::NetArgs;

use crate::observer::CliObserver;
use crate::run_dir::{self, Acting, TrainArgs};
use crate::wiring::{ActorTests, init_logging, summary};

/// Where a role finds the others. Every flag can be given as the
/// environment variable named after it (`QMP_RUN`, `QMP_CONNECT`, ...; lists
/// comma-separated), which is how the compose deployment configures roles.
#[derive(clap::Args, Debug)]
pub struct NetCli {
    /// Run id: all traffic lives under qmp/<run>/ (runs sharing a network stay apart).
    #[arg(long, env = "QMP_RUN", default_value = "default")]
    run: String,
    /// Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable; default per role, loopback).
    #[arg(long, env = "QMP_LISTEN", value_name = "ENDPOINT", value_delimiter = ',')]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to, e.g. tcp/10.0.0.2:7447 (repeatable; default: the learner
    /// at tcp/127.0.0.1:7447 and the primitive-server at tcp/127.0.0.1:7448).
    #[arg(long, env = "QMP_CONNECT", value_name = "ENDPOINT", value_delimiter = ',')]
    connect: Vec<String>,
    /// `peer`: roles reach each other directly (the default, one machine);
    /// `client`: every role talks through the `qmp router` it connects to.
    #[arg(long, env = "QMP_MODE", value_name = "MODE")]
    mode: Option<String>,
    /// Zenoh configuration file (JSON5) for routers, clients or many machines;
    /// --listen and --connect still override its endpoints.
    #[arg(long, env = "QMP_ZENOH_CONFIG", value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// Write this file once the role is ready for work (removed at start): a health check.
    #[arg(long, env = "QMP_READY_FILE", value_name = "FILE")]
    ready_file: Option<PathBuf>,
}

impl NetCli {
    fn args(&self) -> NetArgs {
        let some = |v: &Vec<String>| (!v.is_empty()).then(|| v.clone());
        NetArgs {
            run: self.run.clone(),
            listen: some(&self.listen),
            connect: some(&self.connect),
            zenoh_config: self.zenoh_config.clone(),
            mode: self.mode.clone(),
            ready_file: self.ready_file.clone(),
        }
    }
}

/// Arguments of `qmp router`.
#[derive(clap::Args, Debug)]
pub struct RouterCli {
    /// Zenoh endpoint to listen on (repeatable; default tcp/0.0.0.0:7447).
    #[arg(long, env = "QMP_LISTEN", value_name = "ENDPOINT", value_delimiter = ',')]
    listen: Vec<String>,
    /// Another router to link with (repeatable): a machine's own router
    /// connects to the run's, so weights cross between the machines once
    /// and fan out to its actors here.
    #[arg(long, env = "QMP_CONNECT", value_name = "ENDPOINT", value_delimiter = ',')]
    connect: Vec<String>,
    /// Zenoh configuration file (JSON5): TLS, access control, ...
    #[arg(long, env = "QMP_ZENOH_CONFIG", value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// Write this file once the router listens (removed at start): a health check.
    #[arg(long, env = "QMP_READY_FILE", value_name = "FILE")]
    ready_file: Option<PathBuf>,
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
    #[arg(long, env = "QMP_FREE_RUN")]
    free_run: bool,
    /// Publish weights after this many updates (and no sooner than
    /// --publish-interval-ms after the last publication).
    #[arg(long, env = "QMP_PUBLISH_EVERY", default_value_t = 20)]
    publish_every: u64,
    /// The shortest time between two publications of the weights, in
    /// milliseconds: each actor receives at most the weights' size (about
    /// 0.6 MB for push with QMP-HER) this many times a second over 1000.
    /// A new actor, the end of warm-up and a new HGG plan publish at once.
    #[arg(long, env = "QMP_PUBLISH_INTERVAL_MS", default_value_t = 500)]
    publish_interval_ms: u64,
    /// Instance id in metrics and liveliness.
    #[arg(long, env = "QMP_LEARNER_ID", default_value = "learner")]
    id: String,
}

/// Arguments of `qmp actor`.
#[derive(clap::Args, Debug)]
pub struct ActorCli {
    #[command(flatten)]
    net: NetCli,
    /// Actor id, unique in the run (default: actor-<host>-<pid>, unique per
    /// container and per process); a second live actor with the same id is refused.
    #[arg(long, env = "QMP_ACTOR_ID")]
    id: Option<String>,
    /// Simulators stepped in lock-step; the candidate query of a step covers all of them.
    #[arg(long, env = "QMP_ENVS", default_value_t = 4)]
    envs: usize,
    /// Seed of resets and exploration (default: derived from the id).
    #[arg(long, env = "QMP_ACTOR_SEED")]
    seed: Option<u64>,
    /// Pause while this many episodes wait at the learner.
    #[arg(long, env = "QMP_MAX_BACKLOG", default_value_t = 4)]
    max_backlog: u64,
    /// Milliseconds a candidate query may take before the step goes on without primitives.
    #[arg(long, env = "QMP_CANDIDATE_TIMEOUT_MS", default_value_t = 200)]
    candidate_timeout_ms: u64,
    /// Site of this machine: the actor asks the primitive-servers started
    /// with the same --site, so candidate queries stay on the machine
    /// (deploy/actors.yaml names one per machine).
    #[arg(long, env = "QMP_SITE", default_value = qmp_proto::DEFAULT_SITE)]
    site: String,
    /// Answer candidate queries in this process from the exported primitives
    /// in DIR (DIR/<name>/policy.json, as `qmp primitive-server` loads them)
    /// instead of asking a primitive-server: no candidate traffic and no
    /// round trip per step. The primitives the learner names must be there.
    #[arg(long, env = "QMP_ACTOR_PRIMITIVES_DIR", value_name = "DIR")]
    primitives_dir: Option<PathBuf>,
}

/// Arguments of `qmp primitive-server`.
#[derive(clap::Args, Debug)]
pub struct ServerCli {
    #[command(flatten)]
    net: NetCli,
    /// Directory whose subdirectories are exported policies (DIR/<name>/policy.json).
    #[arg(long, env = "QMP_PRIMITIVES_DIR", default_value = "primitives")]
    primitives_dir: PathBuf,
    /// Instance id in metrics and liveliness.
    #[arg(long, env = "QMP_SERVER_ID", default_value = "primitives")]
    id: String,
    /// Site of this machine: the server answers the candidate queries of
    /// actors started with the same --site only.
    #[arg(long, env = "QMP_SITE", default_value = qmp_proto::DEFAULT_SITE)]
    site: String,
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
    /// Serve a live page of every run the tap hears of on HOST:PORT
    /// (e.g. 127.0.0.1:8080; 0.0.0.0:8080 for other machines); off by default.
    #[arg(long, env = "QMP_TAP_HTTP", value_name = "HOST:PORT")]
    http: Option<String>,
}

/// A flag that SIGTERM or SIGINT sets: the role finishes what it holds
/// (an actor its finished episodes, the learner its last metrics) and exits.
fn stop_on_signal() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            // A second signal: the user means it.
            std::process::exit(130);
        }
        tracing::info!("signal received: finishing and stopping");
    })
    .context("cannot install the SIGTERM handler")?;
    Ok(stop)
}

/// Runs `qmp router` until SIGTERM.
pub fn router(args: RouterCli) -> Result<()> {
    init_logging();
    let stop = stop_on_signal()?;
    let net = NetArgs {
        listen: (!args.listen.is_empty()).then(|| args.listen.clone()),
        connect: (!args.connect.is_empty()).then(|| args.connect.clone()),
        zenoh_config: args.zenoh_config,
        ready_file: args.ready_file,
        ..Default::default()
    };
    let session = net.router().context("router")?;
    tracing::info!(zid = %session.zid(), "router ready");
    net.ready();
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(session);
    Ok(())
}

/// This machine's name: a container's is its id, so ids made from it are
/// unique per replica.
fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .ok()
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "host".into())
}

/// Runs `qmp learner`.
pub fn learner(args: LearnerCli) -> Result<()> {
    init_logging();
    anyhow::ensure!(args.publish_every > 0, "--publish-every must be at least 1");
    anyhow::ensure!(
        args.train.stop_at.is_none(),
        "--stop-at is for `qmp train`, not the learner"
    );
    let opened = run_dir::open(&args.train, Acting::Actors)?;
    let (run, target, physics) = (opened.run, opened.target, opened.actor.physics);
    let dir = run.dir().to_path_buf();
    eprintln!(
        "learner: {} with {} into {} (cycles {}..={target}), run id `{}`",
        run.state.env,
        run.state.record.method,
        dir.display(),
        run.state.cycle + 1,
        args.net.run
    );
    let largs = qmp_learner::net::LearnerArgs {
        net: args.net.args(),
        free_run: args.free_run,
        publish: qmp_learner::net::Schedule {
            every: args.publish_every,
            interval: std::time::Duration::from_millis(args.publish_interval_ms),
        },
        id: args.id,
    };
    let mut obs = CliObserver::new(&dir);
    let (state, m) = qmp_learner::net::run(
        run,
        target,
        &largs,
        &mut ActorTests(physics),
        &mut obs,
        stop_on_signal()?,
    )?;
    obs.finish();
    let mut line = summary(&state, &dir);
    line["received"] = m.received.into();
    line["bad_messages"] = serde_json::to_value(&m.bad_messages)?;
    line["received_by_actor"] = serde_json::to_value(&m.received_by_actor)?;
    line["lost_episodes"] = serde_json::to_value(&m.lost_episodes)?;
    line["duplicate_episodes"] = serde_json::to_value(&m.duplicate_episodes)?;
    println!("{line}");
    Ok(())
}

/// Runs `qmp actor`; ends with its final metrics as one JSON line.
pub fn actor(args: ActorCli) -> Result<()> {
    init_logging();
    let id = args
        .id
        .unwrap_or_else(|| format!("actor-{}-{}", host_name(), std::process::id()));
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
        site: args.site,
        primitives_dir: args.primitives_dir,
    };
    let m = qmp_actor::net::run(&aargs, stop_on_signal()?)?;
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
        site: args.site,
    };
    qmp_primitive_server::serve(&sargs, stop_on_signal()?).context("primitive-server")?;
    Ok(())
}

/// Runs `qmp tap`.
pub fn tap(args: TapCli) -> Result<()> {
    init_logging();
    anyhow::ensure!(args.every > 0.0, "--every must be positive");
    let targs = qmp_tap::TapArgs {
        net: args.net.args(),
        json: args.json,
        count: args.count,
        every: args.every,
        test: args.test,
        http: args.http,
    };
    qmp_tap::run(&targs, &mut std::io::stdout(), stop_on_signal()?)?;
    Ok(())
}
