//! What the network callbacks hand the actor's loop: the latest weights,
//! the learner's status, a stop, test requests.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use qmp_proto::session::{Member, decode_counted};
use qmp_proto::{Control, LearnerStatus, Weights};
use zenoh::Wait;
use zenoh::pubsub::Subscriber;

use crate::Result;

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
}

/// The subscriptions that fill a [`Mailbox`]; dropping them unsubscribes.
pub struct Subscriptions {
    _weights: Subscriber<()>,
    _control: Subscriber<()>,
}

impl Mailbox {
    /// Subscribes to the run's weights and control topics.
    pub fn subscribe(self: &Arc<Self>, member: &Member) -> Result<Subscriptions> {
        let m = self.clone();
        let weights = member.subscribe(member.keys.weights(), "weights", move |w: Weights| m.put_weights(w))?;
        let m = self.clone();
        let control = member.subscribe(member.keys.control(), "control", move |c: Control| m.control(c))?;
        Ok(Subscriptions {
            _weights: weights,
            _control: control,
        })
    }

    fn control(&self, c: Control) {
        match c {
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
