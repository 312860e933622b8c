//! The distributed actor: local simulators, remote primitives, published episodes.
//!
//! It collects episodes exactly as the embedded run does ([`run_episodes`]
//! with the method's [`behaviour`]); the differences are where things come
//! from: weights arrive from the learner ([`mailbox`]), primitive candidates
//! from the primitive-server ([`primitives::RemotePrimitives`], one query per
//! step for all environments), and finished episodes leave over the network.
//! Where a message crosses the network: the subscriptions in [`mailbox`],
//! the query in [`primitives`], and the episode and metrics puts here.

pub mod acting;
pub mod mailbox;
pub mod pace;
pub mod primitives;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use qmp_proto::session::{
    EPHEMERAL_ENDPOINT, LEARNER_ENDPOINT, Member, NetArgs, NetError, SERVER_ENDPOINT, percentiles, put_metrics,
};
use qmp_proto::{ActorMetrics, EpisodeMsg};
use qmp_sim::VecEnv;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use zenoh::Wait;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};

use self::acting::Acting;
use self::mailbox::{Mailbox, Subscriptions};
use self::pace::{Pace, Window};
use self::primitives::RemotePrimitives;
use crate::agent::behaviour;
use crate::collect::run_episodes_toward;
use crate::plan::PlanCursor;
use crate::{ActError, Result};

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
    /// The site whose primitive-servers this actor asks (its machine's;
    /// [`qmp_proto::check_site`]).
    pub site: String,
    /// Exported primitives to answer candidate queries with in this
    /// process, instead of asking a primitive-server.
    pub primitives_dir: Option<std::path::PathBuf>,
}

/// The actor's end of the network.
struct Edge<'a> {
    args: &'a ActorArgs,
    /// This process's number among actors with its id.
    incarnation: u64,
    member: Member,
    mail: Arc<Mailbox>,
    episodes: Publisher<'static>,
    runner: Arc<RemotePrimitives>,
}

impl<'a> Edge<'a> {
    fn open(args: &'a ActorArgs) -> Result<(Edge<'a>, Subscriptions)> {
        let member = args.net.join(
            "actor",
            &args.id,
            &[EPHEMERAL_ENDPOINT],
            &[LEARNER_ENDPOINT, SERVER_ENDPOINT],
        )?;
        let (mail, subscriptions) = Mailbox::subscribe(&member)?;
        let episodes = member
            .session
            .declare_publisher(member.keys.episodes())
            // Episodes must not be lost: when the network is congested the actor waits.
            .congestion_control(CongestionControl::Block)
            .priority(Priority::Data)
            .wait()
            .map_err(NetError::from)?;
        let mut runner = RemotePrimitives::new(
            member.session.clone(),
            member.keys.candidates(&args.site),
            args.candidate_timeout,
            member.bad.clone(),
        );
        if let Some(dir) = &args.primitives_dir {
            let library = qmp_primitive_server::PrimitiveLibrary::load_all(dir)
                .map_err(|e| ActError::Usage(format!("--primitives-dir: {e}")))?;
            if library.names().is_empty() {
                return Err(ActError::Usage(format!(
                    "--primitives-dir {}: no exported primitives there (DIR/<name>/policy.json)",
                    dir.display()
                )));
            }
            tracing::info!(primitives = ?library.names(), "candidates answered in this process");
            runner = runner.answered_here(library);
        }
        let runner = Arc::new(runner);
        let edge = Edge {
            args,
            incarnation: rand::rng().next_u64(),
            member,
            mail,
            episodes,
            runner,
        };
        Ok((edge, subscriptions))
    }

    /// Runs and publishes the test episodes the tap asked for.
    fn run_tests(&self, a: &Acting) -> Result<()> {
        let tests = self.mail.take_tests();
        if tests.is_empty() {
            return Ok(());
        }
        // Pushed QMP-HER weights carry only what the actor acts with: the
        // online actor, which tests run, comes from the learner's queryable.
        let asked;
        let online = match &a.online {
            Some(p) => (p, a.version),
            None => match self.mail.online_actor(&self.member, a.task) {
                Ok(got) => {
                    asked = got;
                    (&asked.0, asked.1)
                }
                Err(e) => {
                    tracing::warn!(tests = tests.len(), "test episodes not run: {e}");
                    return Ok(());
                }
            },
        };
        for (request, episodes, seed) in tests {
            let r = a.test(
                online,
                &self.args.id,
                self.args.envs,
                request,
                episodes.min(10_000),
                seed,
            )?;
            tracing::info!(
                request,
                success = r.success_rate,
                episodes = r.episodes,
                "test episodes done"
            );
            let key = self.member.keys.test_result(&self.args.id);
            put_metrics(&self.member.session, &key, "actor", &self.args.id, &r);
        }
        Ok(())
    }

    fn publish_metrics(&self, m: &mut ActorMetrics, pace: &Pace) {
        m.steps_without_primitives = self.runner.misses.load(Ordering::Relaxed);
        m.candidate_misses = self.runner.failed_queries.load(Ordering::Relaxed);
        m.waited_s = pace.waited.as_secs_f64();
        m.bad_messages = self.member.bad.snapshot();
        let key = self.member.keys.metrics("actor", &self.args.id);
        put_metrics(&self.member.session, &key, "actor", &self.args.id, m);
    }
}

/// What the loop keeps between steps.
struct State {
    rng: ChaCha8Rng,
    acting: Option<Acting>,
    envs: Option<VecEnv>,
    metrics: ActorMetrics,
    pace: Pace,
    window: Window,
    asked_at: Option<Instant>,
    /// HGG: where this actor is in the learner's plan.
    planned: PlanCursor,
}

/// Acts until the learner says stop (or `stop` is set); returns the final metrics.
pub fn run(args: &ActorArgs, stop: Arc<AtomicBool>) -> Result<ActorMetrics> {
    if args.envs == 0 {
        return Err(ActError::Usage("--envs must be at least 1".into()));
    }
    qmp_proto::check_site(&args.site).map_err(ActError::Usage)?;
    let joined = Instant::now();
    let (edge, _declarations) = Edge::open(args)?;
    let mut s = State {
        rng: ChaCha8Rng::seed_from_u64(args.seed),
        acting: None,
        envs: None,
        metrics: ActorMetrics {
            envs: args.envs,
            ..Default::default()
        },
        pace: Pace::default(),
        window: Window::new(),
        asked_at: None,
        planned: PlanCursor::default(),
    };
    tracing::info!(actor = args.id, site = args.site, "actor ready, waiting for weights");
    loop {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if let Some(reason) = edge.mail.stop_reason() {
            tracing::info!("learner: {reason}");
            break;
        }
        if let Some(w) = edge.mail.take_weights() {
            receive_weights(&edge, &mut s, w, joined)?;
        }
        let Some(a) = &s.acting else {
            edge.mail.ask_weights(&edge.member, &mut s.asked_at);
            std::thread::sleep(Duration::from_millis(5));
            continue;
        };
        edge.run_tests(a)?;
        let status = edge.mail.status();
        if s.pace.must_wait(status.as_ref(), args.max_backlog) {
            std::thread::sleep(Duration::from_millis(2));
            s.pace.waited += Duration::from_millis(2);
        } else if !act(&edge, &mut s)? {
            break;
        }
        if let Some((dt, steps)) = s.window.close_if_due() {
            let mut lat = std::mem::take(&mut *edge.runner.latencies.lock().expect("not poisoned"));
            (s.metrics.candidate_p50_ms, s.metrics.candidate_p99_ms) = percentiles(&mut lat);
            tracing::debug!(
                p50_ms = s.metrics.candidate_p50_ms,
                p99_ms = s.metrics.candidate_p99_ms,
                queries = lat.len(),
                "candidate latency"
            );
            s.metrics.env_steps_per_s = steps as f64 / dt.as_secs_f64();
            s.metrics.version = s.acting.as_ref().map_or(0, |a| a.version);
            edge.publish_metrics(&mut s.metrics, &s.pace);
        }
    }
    edge.publish_metrics(&mut s.metrics, &s.pace);
    Ok(s.metrics)
}

/// Adopts newer weights, rebuilding the environments when the task changes.
fn receive_weights(edge: &Edge, s: &mut State, w: qmp_proto::Weights, joined: Instant) -> Result<()> {
    if !Acting::is_newer(s.acting.as_ref(), &w) {
        return Ok(());
    }
    // Only the followed learner's weights, or those of a learner that
    // replaced it (its token is gone, or it is the same id restarted).
    if let Some(a) = &s.acting
        && a.learner_id != w.learner_id
        && edge.mail.learner_alive(&a.learner_id)
    {
        edge.member.bad.refuse(
            "weights",
            "foreign_learner",
            format_args!(
                "weights from learner `{}` refused: this actor follows learner `{}`, which is alive",
                w.learner_id, a.learner_id
            ),
        );
        return Ok(());
    }
    let fresh = s.acting.as_ref().is_none_or(|a| a.learner != w.learner);
    let first = s.acting.is_none();
    if let Err(e) = Acting::adopt(w, &mut s.acting, &edge.runner) {
        // Whatever the weights' fault, the actor goes on with what it had.
        edge.member.bad.refuse("weights", "unfit", &e);
        return Ok(());
    }
    if first {
        s.metrics.first_weights_s = joined.elapsed().as_secs_f64();
        edge.args.net.ready();
    }
    let a = s.acting.take().expect("adopted");
    edge.mail.adopt(&a.learner_id, a.learner);
    if fresh {
        tracing::info!(version = a.version, task = %a.task, method = a.method.name(), "acting with the learner's weights");
    }
    if s.envs
        .as_ref()
        .is_none_or(|e| e.spec().map(|sp| sp.task) != Some(a.task) || e.physics() != a.config.physics)
    {
        let envs = VecEnv::new(a.task, edge.args.envs).with_physics(a.config.physics)?;
        s.envs = Some(envs.with_grasped_starts(a.config.grasped_starts));
    }
    s.acting = Some(a);
    Ok(())
}

/// The batch's seeds and, under an HGG plan, its exploration goals: the
/// plan's entries in turn, from an offset of this actor's own so that
/// actors spread over the plan.
fn next_seeds(edge: &Edge, s: &mut State) -> (Vec<u64>, Vec<[f32; 3]>) {
    let n = edge.args.envs;
    let plan = s.acting.as_ref().and_then(|a| a.plan.as_ref());
    let offset = || {
        edge.args
            .id
            .bytes()
            .fold(0usize, |h, b| h.wrapping_mul(31).wrapping_add(b as usize))
    };
    let Some((seeds, goals)) = plan.and_then(|p| s.planned.take(p, n, offset())) else {
        return ((0..n).map(|_| s.rng.next_u64()).collect(), Vec::new());
    };
    s.metrics.planned_episodes += n as u64;
    (seeds, goals)
}

/// One batch of episodes, published; `false` when a stop came meanwhile.
fn act(edge: &Edge, s: &mut State) -> Result<bool> {
    let (seeds, goals) = next_seeds(edge, s);
    let a = s.acting.as_ref().expect("called with weights");
    // `acts` holds the networks the method acts with (online or target).
    let b = behaviour(a.method, a.switch.as_ref(), &a.config, &a.acts, &a.acts, a.warmup);
    let names = b.source_names();
    let env = s.envs.as_mut().expect("built with the weights");
    let results = run_episodes_toward(env, &seeds, &goals, &b, &mut s.rng)?;
    // A finished run takes no more episodes; a signal still hands over the
    // finished ones (the loop then stops).
    if edge.mail.stop_reason().is_some() {
        return Ok(false);
    }
    for r in results {
        let steps = r.episode.len as u64;
        let msg = EpisodeMsg {
            task: a.task.name().to_string(),
            actor: edge.args.id.clone(),
            incarnation: edge.incarnation,
            seq: s.metrics.published,
            policy_version: a.version,
            source_names: names.clone(),
            episode: r.episode,
        };
        edge.episodes
            .put(qmp_proto::encode(&msg))
            .wait()
            .map_err(NetError::from)?;
        s.metrics.published += 1;
        s.pace.published();
        s.metrics.env_steps += steps;
        s.window.steps += steps;
    }
    Ok(true)
}
