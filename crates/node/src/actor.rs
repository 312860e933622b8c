//! The actor role: local simulators, remote primitives, published episodes.
//!
//! It collects episodes exactly as the embedded trainer does
//! ([`run_episodes`] with the method's [`qmp_learner::trainer::behaviour`]);
//! the differences are where things come from: weights arrive from the
//! learner, primitive candidates from the primitive-server
//! ([`RemotePrimitives`], one query per step for all environments), and
//! finished episodes leave over the network.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use qmp_actor::qmp::PrimitiveRunner;
use qmp_actor::{Behaviour, QmpSwitch, evaluate, run_episodes};
use qmp_learner::Config;
use qmp_learner::trainer::{Method, behaviour, remote_switch};
use qmp_nets::{Policy, SavedPolicy};
use qmp_proto::{
    ActorMetrics, CandidateReply, CandidateRequest, Control, EpisodeMsg, LearnerStatus, RunInfo, TestResult, Weights,
};
use qmp_sim::{Task, VecEnv};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::{Session, Wait};

use crate::net::{
    BadMessages, EPHEMERAL_ENDPOINT, LEARNER_ENDPOINT, NetArgs, SERVER_ENDPOINT, decode_counted, percentiles,
    put_metrics,
};
use crate::{NodeError, Result};

/// How the actor runs.
#[derive(Clone, Debug)]
pub struct ActorArgs {
    /// Network.
    pub net: NetArgs,
    /// Instance id (unique per run).
    pub id: String,
    /// Environments stepped in lock-step.
    pub envs: usize,
    /// Seed of environment resets and exploration.
    pub seed: u64,
    /// Pause while the learner has at least this many episodes waiting.
    pub max_backlog: u64,
    /// How long a candidate query may take before the step goes on without primitives.
    pub candidate_timeout: Duration,
}

/// Primitive candidates from a primitive-server, with a timeout; after a
/// miss the actor acts without primitives for a second before asking again.
pub struct RemotePrimitives {
    session: Session,
    key: String,
    timeout: Duration,
    bad: BadMessages,
    down_until: Mutex<Option<Instant>>,
    /// Query latencies (seconds) since the last metrics.
    pub latencies: Mutex<Vec<f64>>,
    /// Steps acted without primitives.
    pub misses: AtomicU64,
}

impl RemotePrimitives {
    fn ask(&self, req: &CandidateRequest) -> Option<std::result::Result<Vec<Vec<f32>>, String>> {
        let replies = self
            .session
            .get(&self.key)
            .payload(qmp_proto::encode(req))
            .timeout(self.timeout)
            .congestion_control(CongestionControl::Block)
            .priority(Priority::InteractiveHigh)
            // Sent at once, not held back to batch with other traffic: a step waits for it.
            .express(true)
            .wait()
            .ok()?;
        let reply = replies.recv().ok()?;
        let sample = reply.result().ok()?;
        let msg = decode_counted::<CandidateReply>(&sample.payload().to_bytes(), "candidates", &self.bad)?;
        Some(msg.actions)
    }

    /// Whether the server accepts `req` (`None`: no answer).
    fn probe(&self, req: &CandidateRequest) -> Option<std::result::Result<(), String>> {
        self.ask(req).map(|r| r.map(|_| ()))
    }
}

impl PrimitiveRunner for RemotePrimitives {
    fn run(&self, req: &CandidateRequest) -> qmp_actor::Result<Option<Vec<Vec<f32>>>> {
        let mut down = self.down_until.lock().expect("not poisoned");
        if down.is_some_and(|t| Instant::now() < t) {
            self.misses.fetch_add(1, Ordering::Relaxed);
            return Ok(None);
        }
        let start = Instant::now();
        match self.ask(req) {
            Some(Ok(actions)) => {
                self.latencies
                    .lock()
                    .expect("not poisoned")
                    .push(start.elapsed().as_secs_f64());
                if down.take().is_some() {
                    tracing::info!("primitive-server answers again: primitives are back among the candidates");
                }
                Ok(Some(actions))
            }
            failure => {
                if down.is_none() {
                    let why = match failure {
                        Some(Err(e)) => e,
                        _ => format!("no answer within {:?}", self.timeout),
                    };
                    tracing::warn!(
                        "primitive-server: {why}; acting with the actor and random candidates until it is back"
                    );
                }
                *down = Some(Instant::now() + Duration::from_secs(1));
                self.misses.fetch_add(1, Ordering::Relaxed);
                Ok(None)
            }
        }
    }
}

/// What the network callbacks hand the loop.
#[derive(Default)]
struct Mailbox {
    weights: Mutex<Option<Weights>>,
    /// The latest status, when it came, and how many statuses came so far.
    status: Mutex<Option<(LearnerStatus, Instant, u64)>>,
    stop: Mutex<Option<String>>,
    /// Test requests not yet run: (request, episodes, seed).
    tests: Mutex<Vec<(u64, u32, u64)>>,
}

/// The policies and switch built from one set of weights.
struct Acting {
    learner: u64,
    version: u64,
    warmup: bool,
    info: RunInfo,
    task: Task,
    method: Method,
    config: Config,
    policy: Policy,
    target: Policy,
    switch: Option<QmpSwitch>,
}

fn usage(e: impl std::fmt::Display) -> NodeError {
    NodeError::Usage(e.to_string())
}

/// Builds or refreshes what the actor acts with from `w`.
fn adopt(w: Weights, old: Option<Acting>, runner: &Arc<RemotePrimitives>) -> Result<Acting> {
    let online = SavedPolicy::from_bytes(&w.policy, "weights.policy")
        .map_err(usage)?
        .policy;
    let target_actor = SavedPolicy::from_bytes(&w.target_actor, "weights.target_actor")
        .map_err(usage)?
        .policy;
    let target = Policy {
        actor: target_actor.actor,
        critic: online.critic.clone(),
        norm: online.norm.clone(),
    };
    if let Some(old) = old.filter(|o| o.info == w.run) {
        return Ok(Acting {
            learner: w.learner,
            version: w.version,
            warmup: w.warmup,
            policy: online,
            target,
            ..old
        });
    }
    let task: Task = w.run.task.parse().map_err(usage)?;
    let method = Method::from_name(&w.run.method).ok_or_else(|| usage(format!("unknown method `{}`", w.run.method)))?;
    let config: Config = toml::from_str(&w.run.config_toml).map_err(usage)?;
    let switch = remote_switch(method, &config, task, &w.run.primitives, runner.clone())?;
    if let Some(sw) = &switch {
        // Refuse primitives the task cannot feed now, not at every step.
        let od = task.spec().obs_dim;
        match runner.probe(&sw.request(&vec![0.0; od], &[0.0; 3], od)) {
            Some(Err(e)) => {
                return Err(usage(format!(
                    "the primitive-server refuses this run's primitives: {e}"
                )));
            }
            Some(Ok(())) => tracing::info!("primitive-server answers"),
            None => tracing::warn!("primitive-server not answering yet: acting without primitives until it does"),
        }
    }
    Ok(Acting {
        learner: w.learner,
        version: w.version,
        warmup: w.warmup,
        info: w.run,
        task,
        method,
        config,
        policy: online,
        target,
        switch,
    })
}

/// Deterministic episodes of the current online actor, as the learner's own
/// tests run them ([`evaluate`]).
fn test(a: &Acting, args: &ActorArgs, request: u64, episodes: u32, seed: u64) -> Result<TestResult> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let seeds: Vec<u64> = (0..episodes).map(|_| rng.next_u64()).collect();
    let mut envs = VecEnv::new(a.task, args.envs.min(seeds.len()).max(1));
    let success_rate = evaluate(&mut envs, &seeds, &Behaviour::Deterministic(&a.policy), &mut rng)?;
    Ok(TestResult {
        request,
        actor: args.id.clone(),
        version: a.version,
        episodes,
        success_rate,
    })
}

/// Acts until the learner says stop (or `stop` is set); returns the final metrics.
pub fn run(args: &ActorArgs, stop: Arc<AtomicBool>) -> Result<ActorMetrics> {
    if args.envs == 0 {
        return Err(usage("--envs must be at least 1"));
    }
    let keys = args.net.keys()?;
    let joined = Instant::now();
    let session = args
        .net
        .open(&[EPHEMERAL_ENDPOINT], &[LEARNER_ENDPOINT, SERVER_ENDPOINT])?;
    let _token = session
        .liveliness()
        .declare_token(keys.alive("actor", &args.id))
        .wait()?;
    let bad = BadMessages::default();
    let mail = Arc::new(Mailbox::default());
    let (m, b) = (mail.clone(), bad.clone());
    let _weights = session
        .declare_subscriber(keys.weights())
        .callback(move |s| {
            if let Some(w) = decode_counted::<Weights>(&s.payload().to_bytes(), "weights", &b) {
                *m.weights.lock().expect("not poisoned") = Some(w);
            }
        })
        .wait()?;
    let (m, b) = (mail.clone(), bad.clone());
    let _control = session
        .declare_subscriber(keys.control())
        .callback(
            move |s| match decode_counted::<Control>(&s.payload().to_bytes(), "control", &b) {
                Some(Control::Status(st)) => {
                    let mut slot = m.status.lock().expect("not poisoned");
                    let n = slot.as_ref().map_or(0, |s| s.2) + 1;
                    *slot = Some((st, Instant::now(), n));
                }
                Some(Control::Stop { reason }) => *m.stop.lock().expect("not poisoned") = Some(reason),
                Some(Control::Test {
                    request,
                    episodes,
                    seed,
                }) => m.tests.lock().expect("not poisoned").push((request, episodes, seed)),
                None => {}
            },
        )
        .wait()?;
    let episodes_pub = session
        .declare_publisher(keys.episodes())
        // Episodes must not be lost: when the network is congested the actor waits.
        .congestion_control(CongestionControl::Block)
        .priority(Priority::Data)
        .wait()?;
    let runner = Arc::new(RemotePrimitives {
        session: session.clone(),
        key: keys.candidates(),
        timeout: args.candidate_timeout,
        bad: bad.clone(),
        down_until: Mutex::new(None),
        latencies: Mutex::new(Vec::new()),
        misses: AtomicU64::new(0),
    });

    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let mut acting: Option<Acting> = None;
    let mut envs: Option<VecEnv> = None;
    let mut metrics = ActorMetrics {
        envs: args.envs,
        ..Default::default()
    };
    let mut waited = Duration::ZERO;
    let (mut window_at, mut window_steps) = (Instant::now(), 0u64);
    let mut asked_at: Option<Instant> = None;
    let (mut status_seen, mut since_status) = (0u64, 0u64);
    let metrics_key = keys.metrics("actor", &args.id);
    tracing::info!(actor = args.id, "actor ready, waiting for weights");
    loop {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if let Some(reason) = mail.stop.lock().expect("not poisoned").clone() {
            tracing::info!("learner: {reason}");
            break;
        }
        if let Some(w) = mail.weights.lock().expect("not poisoned").take() {
            let newer = acting
                .as_ref()
                .is_none_or(|a| a.learner != w.learner || w.version > a.version || w.warmup != a.warmup);
            if newer {
                let fresh = acting.as_ref().is_none_or(|a| a.learner != w.learner);
                if acting.is_none() {
                    metrics.first_weights_s = joined.elapsed().as_secs_f64();
                }
                let a = adopt(w, acting.take(), &runner)?;
                if fresh {
                    tracing::info!(version = a.version, task = %a.task, method = a.method.name(), "acting with the learner's weights");
                }
                if envs.as_ref().is_none_or(|e| e.spec().map(|s| s.task) != Some(a.task)) {
                    envs = Some(VecEnv::new(a.task, args.envs).with_grasped_starts(a.config.grasped_starts));
                }
                acting = Some(a);
            }
        }
        let Some(a) = &acting else {
            // A restarted actor asks for the current weights instead of waiting for the next push.
            if asked_at.is_none_or(|t| t.elapsed() > Duration::from_millis(500)) {
                asked_at = Some(Instant::now());
                if let Ok(replies) = session.get(keys.weights()).timeout(Duration::from_millis(500)).wait() {
                    while let Ok(r) = replies.recv() {
                        if let Ok(s) = r.result()
                            && let Some(w) = decode_counted::<Weights>(&s.payload().to_bytes(), "weights", &bad)
                        {
                            *mail.weights.lock().expect("not poisoned") = Some(w);
                        }
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(5));
            continue;
        };
        for (request, episodes, seed) in std::mem::take(&mut *mail.tests.lock().expect("not poisoned")) {
            let r = test(a, args, request, episodes.min(10_000), seed)?;
            tracing::info!(
                request,
                success = r.success_rate,
                episodes = r.episodes,
                "test episodes done"
            );
            put_metrics(&session, &keys.test_result(&args.id), "actor", &args.id, &r);
        }
        // Rate limiter: wait while the learner is behind, or gone. Between
        // two statuses, count this actor's own episodes as waiting too.
        let status = mail.status.lock().expect("not poisoned").clone();
        if let Some((_, _, n)) = &status
            && *n != status_seen
        {
            (status_seen, since_status) = (*n, 0);
        }
        let pause = match &status {
            None => true,
            Some((s, at, _)) => {
                at.elapsed() > Duration::from_secs(1) || (!s.free_run && s.backlog + since_status >= args.max_backlog)
            }
        };
        if pause {
            std::thread::sleep(Duration::from_millis(2));
            waited += Duration::from_millis(2);
        } else {
            let seeds: Vec<u64> = (0..args.envs).map(|_| rng.next_u64()).collect();
            let b = behaviour(a.method, a.switch.as_ref(), &a.config, &a.policy, &a.target, a.warmup);
            let names = b.source_names();
            let env = envs.as_mut().expect("built with the weights");
            let results = run_episodes(env, &seeds, &b, &mut rng)?;
            if stop.load(Ordering::Relaxed) || mail.stop.lock().expect("not poisoned").is_some() {
                break;
            }
            for r in results {
                let steps = r.episode.len as u64;
                let msg = EpisodeMsg {
                    actor: args.id.clone(),
                    seq: metrics.published,
                    policy_version: a.version,
                    source_names: names.clone(),
                    episode: r.episode,
                };
                episodes_pub.put(qmp_proto::encode(&msg)).wait()?;
                metrics.published += 1;
                since_status += 1;
                metrics.env_steps += steps;
                window_steps += steps;
            }
        }
        let dt = window_at.elapsed();
        if dt >= Duration::from_secs(1) {
            let mut lat = std::mem::take(&mut *runner.latencies.lock().expect("not poisoned"));
            (metrics.candidate_p50_ms, metrics.candidate_p99_ms) = percentiles(&mut lat);
            metrics.env_steps_per_s = window_steps as f64 / dt.as_secs_f64();
            metrics.version = a.version;
            metrics.steps_without_primitives = runner.misses.load(Ordering::Relaxed);
            metrics.waited_s = waited.as_secs_f64();
            metrics.bad_messages = bad.snapshot();
            put_metrics(&session, &metrics_key, "actor", &args.id, &metrics);
            (window_at, window_steps) = (Instant::now(), 0);
        }
    }
    metrics.steps_without_primitives = runner.misses.load(Ordering::Relaxed);
    metrics.waited_s = waited.as_secs_f64();
    metrics.bad_messages = bad.snapshot();
    put_metrics(&session, &metrics_key, "actor", &args.id, &metrics);
    Ok(metrics)
}
