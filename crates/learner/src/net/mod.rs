//! The distributed learner: episodes in, weights, status and metrics out.
//!
//! The algorithm is [`Run::receive`], the same call the embedded run makes;
//! this module only feeds it from the network and publishes what it
//! produces. By default every received episode is followed by the paper's
//! `batches_per_episode` updates, and actors pause while more than
//! `max_backlog` episodes wait (they read `backlog` from the status). With
//! `free_run`, actors never wait: episodes are stored as they come and the
//! learner trains as fast as it can in between.
//! Where a message crosses the network: the subscriptions in [`inbox`], the
//! publications in [`outbox`], and the metrics put here.

pub mod inbox;
pub mod outbox;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use qmp_proto::session::{LEARNER_ENDPOINT, Member, NetArgs, put_metrics};
use qmp_proto::{Control, EpisodeMsg, LearnerMetrics, LearnerStatus};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use self::inbox::Inbox;
pub use self::outbox::Schedule;
use self::outbox::{ProgressOut, WeightsOut, put_control};
use crate::checkpoint::TrainState;
use crate::run::{Observer, Received, Run, Tester, TrainError};

/// How the learner runs.
#[derive(Clone, Debug)]
pub struct LearnerArgs {
    /// Network.
    pub net: NetArgs,
    /// Let actors run free instead of keeping 20 updates per episode.
    pub free_run: bool,
    /// When weights are published.
    pub publish: Schedule,
    /// Instance id (metrics and liveliness).
    pub id: String,
}

/// Episodes, steps, policy lag and updates since the last metrics.
struct Window {
    at: Instant,
    steps: u64,
    lag: u64,
    episodes: u64,
    updates: u64,
    publications: u64,
}

impl Window {
    fn new(updates: u64, publications: u64) -> Window {
        Window {
            at: Instant::now(),
            steps: 0,
            lag: 0,
            episodes: 0,
            updates,
            publications,
        }
    }

    fn episode(&mut self, m: &EpisodeMsg, version: u64) {
        self.episodes += 1;
        self.steps += m.episode.len as u64;
        self.lag += version.saturating_sub(m.policy_version);
    }

    /// The window's rates once it is a second long, added to `totals`; restarts it.
    fn close_if_due(&mut self, run: &Run, weights: &WeightsOut, totals: LearnerMetrics) -> Option<LearnerMetrics> {
        let secs = self.at.elapsed().as_secs_f64();
        if secs < 1.0 {
            return None;
        }
        let per_episode = self.lag as f64 / self.episodes.max(1) as f64;
        let (updates, publications) = (run.updates() - self.updates, weights.published - self.publications);
        let per_publication = updates as f64 / publications.max(1) as f64;
        let m = LearnerMetrics {
            env_steps_per_s: self.steps as f64 / secs,
            updates_per_s: updates as f64 / secs,
            policy_lag: if per_publication > 0.0 {
                per_episode / per_publication
            } else {
                0.0
            },
            policy_lag_updates: per_episode,
            shares: run.cycle_shares().into_iter().collect(),
            weights_per_s: publications as f64 / secs,
            weights_bytes: weights.bytes as u64,
            ..totals
        };
        *self = Window::new(run.updates(), weights.published);
        Some(m)
    }
}

/// The learner's end of the network.
struct Edge<'a> {
    args: &'a LearnerArgs,
    member: Member,
    inbox: Arc<Inbox>,
    /// Episodes taken off the queue so far.
    processed: u64,
    /// Test success of the last cycle.
    last_success: f64,
    status_at: Instant,
}

impl Edge<'_> {
    /// The totals every metrics message carries; rates are filled in per window.
    fn totals(&self, run: &Run, version: u64) -> LearnerMetrics {
        let [received_by_actor, lost_episodes, duplicate_episodes] = self.inbox.delivery();
        LearnerMetrics {
            cycle: run.state.cycle,
            success_rate: self.last_success,
            episodes: run.state.episodes,
            env_steps: run.state.env_steps,
            received: self.inbox.arrived(),
            backlog: self.inbox.arrived().saturating_sub(self.processed),
            version,
            actors_alive: self.inbox.actors_alive(),
            bad_messages: self.member.bad.snapshot(),
            warmup: run.in_warmup(),
            received_by_actor,
            lost_episodes,
            duplicate_episodes,
            ..Default::default()
        }
    }

    /// The status actors pace themselves by, every 50 ms.
    fn status_if_due(&mut self, run: &Run, version: u64, from: &(String, u64)) {
        if self.status_at.elapsed() < Duration::from_millis(50) {
            return;
        }
        let status = LearnerStatus {
            version,
            cycle: run.state.cycle,
            received: self.inbox.arrived(),
            backlog: self.inbox.arrived().saturating_sub(self.processed),
            free_run: self.args.free_run,
        };
        put_control(
            &self.member.session,
            &self.member.keys,
            from,
            &Control::Status(status),
            CongestionControl::Drop,
        );
        self.status_at = Instant::now();
    }

    /// Ends the loop: a complete run tells its actors to stop; the final
    /// metrics go out either way, so a tap (or a test) sees the totals.
    fn finish(&self, run: &Run, weights: &WeightsOut, complete: bool) -> LearnerMetrics {
        if complete {
            let reason = format!("run complete: {} cycles", run.state.cycle);
            let stop = Control::Stop { reason };
            put_control(
                &self.member.session,
                &self.member.keys,
                &weights.from,
                &stop,
                CongestionControl::Block,
            );
            // Episodes already on the wire still count as received.
            std::thread::sleep(Duration::from_millis(1000));
        }
        let m = self.totals(run, weights.version);
        self.put_metrics(&m);
        m
    }

    fn put_metrics(&self, m: &LearnerMetrics) {
        let key = self.member.keys.metrics("learner", &self.args.id);
        put_metrics(&self.member.session, &key, "learner", &self.args.id, m);
    }
}

/// Relays a tap's requests for test episodes to the actors, as this
/// learner's control (actors take control only from their learner).
fn relay_test_requests(member: &Member, from: &(String, u64)) -> Result<zenoh::pubsub::Subscriber<()>, TrainError> {
    let (session, keys, from) = (member.session.clone(), member.keys.clone(), from.clone());
    let relay = member.subscribe(member.keys.test_requests(), "test-requests", move |c: Control| {
        if let Control::Test { .. } = c {
            put_control(&session, &keys, &from, &c, CongestionControl::Drop);
        }
    })?;
    Ok(relay)
}

/// Logs another learner that joins the run while this one lives (its
/// actors go on following this one, and refuse the other's weights).
fn warn_of_other_learners(member: &Member, id: &str) -> Result<zenoh::pubsub::Subscriber<()>, TrainError> {
    let (me, run) = (member.keys.alive("learner", id), member.keys.run().to_string());
    let watch = member
        .session
        .liveliness()
        .declare_subscriber(member.keys.all_alive("learner"))
        .callback(move |s| {
            if s.kind() == zenoh::sample::SampleKind::Put && s.key_expr().as_str() != me {
                tracing::warn!(
                    other = s.key_expr().as_str(),
                    "another learner joined run `{run}`: its weights and control are refused by this run's actors"
                );
            }
        })
        .wait()
        .map_err(qmp_proto::session::NetError::from)?;
    Ok(watch)
}

/// Trains `run` until `cycles` cycles are complete or `stop` is set, testing
/// each cycle with `tester`; returns the final state and metrics.
pub fn run(
    mut run: Run,
    cycles: u64,
    args: &LearnerArgs,
    tester: &mut dyn Tester,
    obs: &mut dyn Observer,
    stop: Arc<AtomicBool>,
) -> Result<(TrainState, LearnerMetrics), TrainError> {
    // One learner per run: actors follow the one whose weights they adopted.
    let member = args.net.join_sole("learner", &args.id, &[LEARNER_ENDPOINT], &[])?;
    let inbox = Arc::new(Inbox::default());
    let (_subscriptions, rx) = inbox.subscribe(&member, run_shape(&run.state.env))?;
    let mut weights = WeightsOut::open(&member.session, &member.keys, &run, &args.id)?;
    let progress = ProgressOut::open(&member.session, &member.keys, &run)?;
    let _relay = relay_test_requests(&member, &weights.from)?;
    let _others = warn_of_other_learners(&member, &args.id)?;
    args.net.ready();
    let mut edge = Edge {
        args,
        last_success: run.state.progress.last().map_or(0.0, |r| r.success_rate),
        member,
        inbox,
        processed: 0,
        status_at: Instant::now(),
    };
    let mut window = Window::new(run.updates(), weights.published);
    tracing::info!(run = edge.member.keys.run(), cycle = run.state.cycle, "learner ready");
    while run.state.cycle < cycles && !stop.load(Ordering::Relaxed) {
        let msg = if args.free_run && !run.in_warmup() {
            rx.try_recv().ok()
        } else {
            rx.recv_timeout(Duration::from_millis(20)).ok()
        };
        match msg {
            Some(m) => {
                edge.processed += 1;
                window.episode(&m, weights.version);
                let received = run.receive(&m.episode, &m.source_names, !args.free_run, tester, obs)?;
                if let Received::Cycle(row) = received {
                    edge.last_success = row.success_rate;
                    progress.push(&row);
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
        // HGG: the cycle's plan goes to the actors with the weights.
        run.goal_plan()?;
        weights.publish_if_due(&run, args.publish, || edge.inbox.take_new_actor())?;
        edge.status_if_due(&run, weights.version, &weights.from);
        let totals = edge.totals(&run, weights.version);
        if let Some(m) = window.close_if_due(&run, &weights, totals) {
            edge.put_metrics(&m);
        }
    }
    let m = edge.finish(&run, &weights, run.state.cycle >= cycles);
    Ok((run.state, m))
}

/// What the run's episodes must look like ([`qmp_proto::RunShape`]): `env`'s widths and length.
pub fn run_shape(env: &crate::checkpoint::RunEnv) -> qmp_proto::RunShape {
    let shape = env.shape();
    qmp_proto::RunShape {
        task: env.name(),
        obs_dim: shape.obs_dim,
        goal_dim: shape.goal_dim,
        action_dim: shape.action_dim,
        max_len: shape.episode_len,
    }
}
