//! What the network callbacks hand the actor's loop: the latest weights,
//! the learner's status, a stop, test requests, and which learners are
//! alive.
//!
//! Control is taken only from the learner whose weights the actor adopted
//! (its id and process, [`Mailbox::adopt`]); anyone else's is refused and
//! counted (`control/foreign_learner`). Before the first weights there is
//! no learner to obey, and control is ignored.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use qmp_nets::Policy;
use qmp_proto::session::BadMessages;
use qmp_proto::session::{Member, NetError, decode_counted};
use qmp_proto::{Control, ControlMsg, LearnerStatus, Weights};
use zenoh::Wait;
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;

use super::acting::parse_nets;
use crate::{ActError, Result};

/// A test request: (request id, episodes, seed).
pub type TestRequest = (u64, u32, u64);

/// Filled by the subscribers, emptied by the loop.
#[derive(Default)]
pub struct Mailbox {
    weights: Mutex<Option<Weights>>,
    /// The latest status, when it came, and how many statuses came so far.
    status: Mutex<Option<(LearnerStatus, Instant, u64)>>,
    stop: Mutex<Option<String>>,
    tests: Mutex<Vec<TestRequest>>,
    /// The learner obeyed: (id, process).
    adopted: Mutex<Option<(String, u64)>>,
    /// Ids of the run's live learners (liveliness).
    learners: Mutex<BTreeSet<String>>,
    bad: BadMessages,
}

/// The subscriptions that fill a [`Mailbox`]; dropping them unsubscribes.
pub struct Subscriptions {
    _weights: Subscriber<()>,
    _control: Subscriber<()>,
    _learners: Subscriber<()>,
}

impl Mailbox {
    /// Subscribes to the run's weights and control topics.
    pub fn subscribe(member: &Member) -> Result<(Arc<Mailbox>, Subscriptions)> {
        let mail = Arc::new(Mailbox {
            bad: member.bad.clone(),
            ..Default::default()
        });
        let m = mail.clone();
        let weights = member.subscribe(member.keys.weights(), "weights", move |w: Weights| m.put_weights(w))?;
        let m = mail.clone();
        let control = member.subscribe(member.keys.control(), "control", move |c: ControlMsg| m.control(c))?;
        let m = mail.clone();
        let learners = member
            .session
            .liveliness()
            .declare_subscriber(member.keys.all_alive("learner"))
            .history(true)
            .callback(move |s| {
                let id = s.key_expr().as_str().rsplit('/').next().unwrap_or("").to_string();
                let mut live = m.learners.lock().expect("not poisoned");
                if s.kind() == SampleKind::Put {
                    live.insert(id);
                } else {
                    live.remove(&id);
                }
            })
            .wait()
            .map_err(qmp_proto::session::NetError::from)?;
        let subscriptions = Subscriptions {
            _weights: weights,
            _control: control,
            _learners: learners,
        };
        Ok((mail, subscriptions))
    }

    /// From now on, control is taken from learner `id`'s process `learner` only.
    pub fn adopt(&self, id: &str, learner: u64) {
        *self.adopted.lock().expect("not poisoned") = Some((id.to_string(), learner));
    }

    /// Whether learner `id` has a live token in the run.
    pub fn learner_alive(&self, id: &str) -> bool {
        self.learners.lock().expect("not poisoned").contains(id)
    }

    fn control(&self, msg: ControlMsg) {
        let from = (msg.learner_id, msg.learner);
        let adopted = self.adopted.lock().expect("not poisoned").clone();
        if adopted.as_ref() != Some(&from) {
            // Another learner's, counted; the followed learner's new process
            // (a restart) is heard once the actor has its weights.
            if adopted.is_some_and(|(id, _)| id != from.0) {
                self.bad.refuse(
                    "control",
                    "foreign_learner",
                    format_args!(
                        "control from learner `{}`, which is not the one this actor follows",
                        from.0
                    ),
                );
            }
            return;
        }
        match msg.control {
            Control::Status(st) => {
                let mut slot = self.status.lock().expect("not poisoned");
                let n = slot.as_ref().map_or(0, |s| s.2) + 1;
                *slot = Some((st, Instant::now(), n));
            }
            Control::Stop { reason } => *self.stop.lock().expect("not poisoned") = Some(reason),
            Control::Test {
                request,
                episodes,
                seed,
            } => self.tests.lock().expect("not poisoned").push((request, episodes, seed)),
        }
    }

    /// Keeps `w` as the latest weights.
    pub fn put_weights(&self, w: Weights) {
        *self.weights.lock().expect("not poisoned") = Some(w);
    }

    /// The latest weights, if any came since the last call.
    pub fn take_weights(&self) -> Option<Weights> {
        self.weights.lock().expect("not poisoned").take()
    }

    /// Why the learner said stop, if it did.
    pub fn stop_reason(&self) -> Option<String> {
        self.stop.lock().expect("not poisoned").clone()
    }

    /// The latest status, when it came, and how many came so far.
    pub fn status(&self) -> Option<(LearnerStatus, Instant, u64)> {
        self.status.lock().expect("not poisoned").clone()
    }

    /// Test requests not yet run.
    pub fn take_tests(&self) -> Vec<TestRequest> {
        std::mem::take(&mut *self.tests.lock().expect("not poisoned"))
    }

    /// The learner's current online actor and its version, asked of its
    /// weights queryable (up to 2 s).
    pub fn online_actor(&self, member: &Member, task: qmp_sim::Task) -> Result<(Policy, u64)> {
        let replies = member
            .session
            .get(member.keys.weights())
            .timeout(Duration::from_secs(2))
            .wait()
            .map_err(NetError::from)?;
        while let Ok(r) = replies.recv() {
            if let Ok(s) = r.result()
                && let Some(w) = decode_counted::<Weights>(&s.payload().to_bytes(), "weights", &member.bad)
                && let (_, Some(online)) = parse_nets(&w, task)?
            {
                return Ok((online, w.version));
            }
        }
        Err(ActError::Usage(
            "the learner did not send its online actor for the test episodes within 2 s".into(),
        ))
    }

    /// Asks the learner for its current weights (a restarted actor does not
    /// wait for the next push), at most every 500 ms.
    pub fn ask_weights(&self, member: &Member, asked_at: &mut Option<Instant>) {
        if asked_at.is_some_and(|t| t.elapsed() <= Duration::from_millis(500)) {
            return;
        }
        *asked_at = Some(Instant::now());
        let get = member.session.get(member.keys.weights());
        if let Ok(replies) = get.timeout(Duration::from_millis(500)).wait() {
            while let Ok(r) = replies.recv() {
                if let Ok(s) = r.result()
                    && let Some(w) = decode_counted::<Weights>(&s.payload().to_bytes(), "weights", &member.bad)
                {
                    self.put_weights(w);
                }
            }
        }
    }
}
