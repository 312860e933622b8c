//! What leaves the learner: weights (pushed, and kept for actors that ask),
//! control (status, stop) and metrics.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use qmp_nets::{Precision, SavedPolicy};
use qmp_proto::{Control, ControlMsg, Keys, ProgressReply, ProgressRow, RunInfo, Weights};
use rand::RngCore;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::Queryable;
use zenoh::{Session, Wait};

use crate::run::{Run, TrainError, policy_meta};

/// When the learner publishes its weights: after `every` updates, and no
/// sooner than `interval` after the previous publication (whichever comes
/// later), which bounds each actor's weights traffic at the message's size
/// divided by `interval`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    /// Updates between publications.
    pub every: u64,
    /// The shortest time between publications.
    pub interval: Duration,
}

/// Publishes the learner's weights.
///
/// They are about 0.6 MB (push's networks in f16, QMP-HER's acting
/// networks), several times an actor's episodes: block rather than drop under congestion, so an
/// actor never misses a version for good, and ride above episodes and
/// status so a burst of episodes does not hold them back. The latest are
/// kept for actors that ask (a new actor queries once at start instead of
/// waiting for the next push).
pub struct WeightsOut {
    publisher: Publisher<'static>,
    _queryable: Queryable<()>,
    /// The last weights, whole (with the online actor), encoded only when
    /// an actor asks.
    latest: Arc<Mutex<Option<Weights>>>,
    /// This learner's id (its liveliness token) and process.
    pub from: (String, u64),
    info: RunInfo,
    /// Updates, warm-up flag and time of the last publication.
    last: (u64, bool, Instant),
    /// The cycle of the HGG plan it carried.
    plan: Option<u64>,
    /// Version of the last publication.
    pub version: u64,
    /// Publications so far.
    pub published: u64,
    /// Size of the last publication, bytes.
    pub bytes: usize,
}

impl WeightsOut {
    /// Declares the publisher and the queryable, and publishes `run`'s
    /// weights as learner `id`.
    pub fn open(session: &Session, keys: &Keys, run: &Run, id: &str) -> Result<WeightsOut, TrainError> {
        let latest: Arc<Mutex<Option<Weights>>> = Arc::default();
        let publisher = session
            .declare_publisher(keys.weights())
            .congestion_control(CongestionControl::Block)
            .priority(Priority::DataHigh)
            .wait()?;
        let (l, wkey) = (latest.clone(), keys.weights());
        let queryable = session
            .declare_queryable(keys.weights())
            .callback(move |query| {
                let bytes = l.lock().expect("not poisoned").as_ref().map(qmp_proto::encode);
                if let Some(bytes) = bytes {
                    let _ = query.reply(wkey.clone(), bytes).wait();
                }
            })
            .wait()?;
        let state = &run.state;
        let info = RunInfo {
            task: state.env.name(),
            method: state.record.method,
            config_toml: state.actor_config.clone(),
            primitives: state.primitive_choices.clone(),
        };
        let mut out = WeightsOut {
            publisher,
            _queryable: queryable,
            latest,
            from: (id.to_string(), rand::rng().next_u64()),
            info,
            last: (0, false, Instant::now()),
            plan: None,
            version: 0,
            published: 0,
            bytes: 0,
        };
        out.publish(run)?;
        Ok(out)
    }

    /// Publishes when `schedule` says the weights are due, warm-up ended,
    /// HGG's plan moved to another cycle, an actor appeared (`new_actor`) or
    /// two seconds went by.
    pub fn publish_if_due(
        &mut self,
        run: &Run,
        schedule: Schedule,
        new_actor: impl FnOnce() -> bool,
    ) -> Result<(), TrainError> {
        let plan = run.current_plan().map(|p| p.cycle);
        let due = (run.updates() >= self.last.0 + schedule.every && self.last.2.elapsed() >= schedule.interval)
            || run.in_warmup() != self.last.1
            || plan != self.plan
            || new_actor()
            || self.last.2.elapsed() > Duration::from_secs(2);
        if due {
            self.publish(run)?;
        }
        Ok(())
    }

    fn publish(&mut self, run: &Run) -> Result<(), TrainError> {
        let agent = &run.learner.agent;
        let (env, cfg) = (&run.state.env, &run.learner.config);
        let file = |policy: qmp_nets::Policy| {
            SavedPolicy {
                meta: policy_meta(env, cfg, policy.critic.is_some()),
                policy,
            }
            .to_bytes_as(Precision::F16)
            .map_err(|e| TrainError::Usage(e.to_string()))
        };
        let mut online = agent.policy();
        online.critic = None;
        let (acting, online_actor) = if self.info.method.acts_with_target() {
            (file(agent.target_policy())?, Some(file(online)?))
        } else {
            (file(online)?, None)
        };
        let mut w = Weights {
            learner_id: self.from.0.clone(),
            learner: self.from.1,
            version: run.updates(),
            warmup: run.in_warmup(),
            run: self.info.clone(),
            acting,
            online_actor,
            plan: run.current_plan().cloned(),
        };
        // The push carries only what actors act with; actors that ask get
        // everything (their tests run the online actor).
        let online_actor = w.online_actor.take();
        let bytes = qmp_proto::encode(&w);
        w.online_actor = online_actor;
        self.bytes = bytes.len();
        let version = w.version;
        *self.latest.lock().expect("not poisoned") = Some(w);
        self.publisher.put(bytes).wait()?;
        self.version = version;
        self.published += 1;
        self.last = (run.updates(), run.in_warmup(), Instant::now());
        self.plan = run.current_plan().map(|p| p.cycle);
        Ok(())
    }
}

/// Puts a control message (status, stop, test) from learner `from` (id,
/// process) above all other traffic.
pub fn put_control(session: &Session, keys: &Keys, from: &(String, u64), c: &Control, cc: CongestionControl) {
    let msg = ControlMsg {
        learner_id: from.0.clone(),
        learner: from.1,
        control: c.clone(),
    };
    let r = session
        .put(keys.control(), qmp_proto::encode(&msg))
        .congestion_control(cc)
        .priority(Priority::InteractiveHigh)
        .wait();
    if let Err(e) = r {
        tracing::debug!("control not sent: {e}");
    }
}

/// Answers progress queries (`qmp/<run>/progress`, the tap's page): the
/// run's task and method and its completed cycles, after `?since=N` when
/// asked. The table is small (one row per cycle) and only read on query.
pub struct ProgressOut {
    _queryable: Queryable<()>,
    reply: Arc<Mutex<ProgressReply>>,
}

impl ProgressOut {
    /// Declares the queryable, holding `run`'s progress so far.
    pub fn open(session: &Session, keys: &Keys, run: &Run) -> Result<ProgressOut, TrainError> {
        let reply = Arc::new(Mutex::new(ProgressReply {
            task: run.state.env.name(),
            method: run.state.record.method,
            rows: run.state.progress.clone(),
        }));
        let (r, key) = (reply.clone(), keys.progress());
        let queryable = session
            .declare_queryable(keys.progress())
            .callback(move |query| {
                let since: u64 = query
                    .parameters()
                    .get("since")
                    .and_then(|s| s.parse().ok())
                    .unwrap_or(0);
                let json = {
                    let all = r.lock().expect("not poisoned");
                    let rows = all.rows.iter().filter(|row| row.cycle > since).cloned().collect();
                    serde_json::to_vec(&ProgressReply {
                        task: all.task.clone(),
                        method: all.method,
                        rows,
                    })
                };
                if let Ok(json) = json {
                    let _ = query.reply(key.clone(), json).wait();
                }
            })
            .wait()?;
        Ok(ProgressOut {
            _queryable: queryable,
            reply,
        })
    }

    /// Adds a completed cycle.
    pub fn push(&self, row: &ProgressRow) {
        self.reply.lock().expect("not poisoned").rows.push(row.clone());
    }
}
