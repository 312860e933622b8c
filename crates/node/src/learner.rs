//! The learner role: episodes in, weights, status and metrics out.
//!
//! The algorithm is [`Run::receive`], the same call the embedded trainer
//! makes; this module only feeds it from the network and publishes what it
//! produces. By default every received episode is followed by the paper's
//! `batches_per_episode` updates, and actors pause while more than
//! `max_backlog` episodes wait (they read `backlog` from the status). With
//! `free_run`, actors never wait: episodes are stored as they come and the
//! learner trains as fast as it can in between.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use qmp_learner::checkpoint::TrainState;
use qmp_learner::trainer::{Observer, policy_meta};
use qmp_learner::{Received, Run};
use qmp_nets::SavedPolicy;
use qmp_proto::{Control, EpisodeMsg, LearnerMetrics, LearnerStatus, RunInfo, Weights};
use rand::RngCore;
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;

use crate::net::{BadMessages, LEARNER_ENDPOINT, NetArgs, decode_counted, put_metrics};
use crate::{NodeError, Result};

/// How the learner runs.
#[derive(Clone, Debug)]
pub struct LearnerArgs {
    /// Network.
    pub net: NetArgs,
    /// Let actors run free instead of keeping 20 updates per episode.
    pub free_run: bool,
    /// Publish weights after this many updates.
    pub publish_every: u64,
    /// Instance id (metrics and liveliness).
    pub id: String,
}

/// Shared between the network callbacks and the loop.
#[derive(Default)]
struct Inbox {
    arrived: AtomicU64,
    actors: Mutex<BTreeSet<String>>,
    new_actor: AtomicBool,
}

/// Trains `run` (opened without acting: [`Run::start_with`]) until `cycles`
/// cycles are complete or `stop` is set; returns the final state and metrics.
pub fn run(
    mut run: Run,
    cycles: u64,
    args: &LearnerArgs,
    obs: &mut dyn Observer,
    stop: Arc<AtomicBool>,
) -> Result<(TrainState, LearnerMetrics)> {
    let keys = args.net.keys()?;
    let session = args.net.open(&[LEARNER_ENDPOINT], &[])?;
    let _token = session
        .liveliness()
        .declare_token(keys.alive("learner", &args.id))
        .wait()?;
    let bad = BadMessages::default();
    let inbox = Arc::new(Inbox::default());

    // Episodes: decoded on Zenoh's thread, queued for the training loop.
    let (tx, rx) = mpsc::channel::<EpisodeMsg>();
    let (b, i) = (bad.clone(), inbox.clone());
    let _episodes = session
        .declare_subscriber(keys.episodes())
        .callback(move |sample| {
            if let Some(m) = decode_counted::<EpisodeMsg>(&sample.payload().to_bytes(), "episodes", &b) {
                i.arrived.fetch_add(1, Ordering::SeqCst);
                let _ = tx.send(m);
            }
        })
        .wait()?;
    let i = inbox.clone();
    let _alive = session
        .liveliness()
        .declare_subscriber(keys.all_alive("actor"))
        .history(true)
        .callback(move |sample| {
            let key = sample.key_expr().as_str().to_string();
            let mut actors = i.actors.lock().expect("not poisoned");
            if sample.kind() == SampleKind::Put {
                actors.insert(key);
                i.new_actor.store(true, Ordering::SeqCst);
            } else {
                actors.remove(&key);
            }
        })
        .wait()?;

    // Weights: pushed to every actor, and kept for actors that ask (a new
    // actor queries once at start instead of waiting for the next push).
    // They are several MB: block rather than drop under congestion, so an
    // actor never misses a version for good, and ride above episodes and
    // status so a burst of episodes does not hold them back.
    let latest: Arc<Mutex<Vec<u8>>> = Arc::default();
    let weights_pub = session
        .declare_publisher(keys.weights())
        .congestion_control(CongestionControl::Block)
        .priority(Priority::DataHigh)
        .wait()?;
    let (l, wkey) = (latest.clone(), keys.weights());
    let _weights_q = session
        .declare_queryable(keys.weights())
        .callback(move |query| {
            let bytes = l.lock().expect("not poisoned").clone();
            if !bytes.is_empty() {
                let _ = query.reply(wkey.clone(), bytes).wait();
            }
        })
        .wait()?;

    let info = RunInfo {
        task: run.state.task.name().to_string(),
        method: run.method.name().to_string(),
        config_toml: toml::to_string(&run.learner.config).expect("config serialises"),
        primitives: run.state.primitive_names.clone(),
    };
    let incarnation = rand::rng().next_u64();
    let publish = |run: &Run| -> Result<u64> {
        let agent = &run.learner.agent;
        let (task, cfg) = (run.state.task, &run.learner.config);
        let online = SavedPolicy {
            meta: policy_meta(task, cfg, true),
            policy: agent.policy(),
        };
        let mut target = agent.target_policy();
        target.critic = None;
        let target = SavedPolicy {
            meta: policy_meta(task, cfg, false),
            policy: target,
        };
        let w = Weights {
            learner: incarnation,
            version: run.updates(),
            warmup: run.in_warmup(),
            run: info.clone(),
            policy: online.to_bytes().map_err(|e| NodeError::Usage(e.to_string()))?,
            target_actor: target.to_bytes().map_err(|e| NodeError::Usage(e.to_string()))?,
        };
        let bytes = qmp_proto::encode(&w);
        *latest.lock().expect("not poisoned") = bytes.clone();
        weights_pub.put(bytes).wait()?;
        Ok(w.version)
    };
    let put_control = |c: &Control, cc: CongestionControl| {
        let r = session
            .put(keys.control(), qmp_proto::encode(c))
            .congestion_control(cc)
            .priority(Priority::InteractiveHigh)
            .wait();
        if let Err(e) = r {
            tracing::debug!("control not sent: {e}");
        }
    };

    let mut version = publish(&run)?;
    let mut published_at = (run.updates(), run.in_warmup(), Instant::now());
    let mut processed = 0u64;
    let (mut status_at, mut metrics_at) = (Instant::now(), Instant::now());
    let (mut window_steps, mut window_lag, mut window_eps, mut window_updates) = (0u64, 0u64, 0u64, run.updates());
    let mut last_success = run.state.progress.last().map_or(0.0, |r| r.success_rate);
    // The totals every metrics message carries; rates are filled in per interval.
    let totals = |run: &Run, last_success: f64, processed: u64, version: u64| LearnerMetrics {
        cycle: run.state.cycle,
        success_rate: last_success,
        episodes: run.state.episodes,
        env_steps: run.state.env_steps,
        received: inbox.arrived.load(Ordering::SeqCst),
        backlog: inbox.arrived.load(Ordering::SeqCst).saturating_sub(processed),
        version,
        actors_alive: inbox.actors.lock().expect("not poisoned").len(),
        bad_messages: bad.snapshot(),
        warmup: run.in_warmup(),
        ..Default::default()
    };
    tracing::info!(run = keys.run(), cycle = run.state.cycle, "learner ready");
    while run.state.cycle < cycles && !stop.load(Ordering::Relaxed) {
        let msg = if args.free_run && !run.in_warmup() {
            rx.try_recv().ok()
        } else {
            rx.recv_timeout(Duration::from_millis(20)).ok()
        };
        match msg {
            Some(m) => {
                processed += 1;
                window_eps += 1;
                window_steps += m.episode.len as u64;
                window_lag += version.saturating_sub(m.policy_version);
                if let Received::Cycle(row) = run.receive(&m.episode, &m.source_names, !args.free_run, obs)? {
                    last_success = row.success_rate;
                    tracing::info!(cycle = row.cycle, success = row.success_rate, "cycle done");
                }
            }
            None if args.free_run => {
                let trained = run.learner.config.batches_per_episode > 0 && run.train_once()?;
                if !trained {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
            None => {}
        }
        let warmup = run.in_warmup();
        let due = run.updates() >= published_at.0 + args.publish_every
            || warmup != published_at.1
            || inbox.new_actor.swap(false, Ordering::SeqCst)
            || published_at.2.elapsed() > Duration::from_secs(2);
        if due {
            version = publish(&run)?;
            published_at = (run.updates(), warmup, Instant::now());
        }
        if status_at.elapsed() >= Duration::from_millis(50) {
            let status = LearnerStatus {
                version,
                cycle: run.state.cycle,
                received: inbox.arrived.load(Ordering::SeqCst),
                backlog: inbox.arrived.load(Ordering::SeqCst).saturating_sub(processed),
                free_run: args.free_run,
            };
            put_control(&Control::Status(status), CongestionControl::Drop);
            status_at = Instant::now();
        }
        let dt = metrics_at.elapsed();
        if dt >= Duration::from_secs(1) {
            let secs = dt.as_secs_f64();
            let m = LearnerMetrics {
                env_steps_per_s: window_steps as f64 / secs,
                updates_per_s: (run.updates() - window_updates) as f64 / secs,
                policy_lag: window_lag as f64 / window_eps.max(1) as f64 / args.publish_every as f64,
                policy_lag_updates: window_lag as f64 / window_eps.max(1) as f64,
                shares: run.cycle_shares().into_iter().collect(),
                ..totals(&run, last_success, processed, version)
            };
            put_metrics(&session, &keys.metrics("learner", &args.id), "learner", &args.id, &m);
            (window_steps, window_lag, window_eps, window_updates) = (0, 0, 0, run.updates());
            metrics_at = Instant::now();
        }
    }
    if run.state.cycle >= cycles {
        let reason = format!("run complete: {} cycles", run.state.cycle);
        put_control(&Control::Stop { reason }, CongestionControl::Block);
        // Episodes already on the wire still count as received.
        std::thread::sleep(Duration::from_millis(1000));
    }
    // Final metrics, so a tap (or a test) sees the totals.
    let m = totals(&run, last_success, processed, version);
    put_metrics(&session, &keys.metrics("learner", &args.id), "learner", &args.id, &m);
    Ok((run.state, m))
}
