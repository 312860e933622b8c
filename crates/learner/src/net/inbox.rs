//! What arrives at the learner: episodes (decoded on Zenoh's thread and
//! queued for the training loop) and the actors' liveliness.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};

use qmp_proto::session::Member;
use qmp_proto::EpisodeMsg;
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;
use zenoh::Wait;

use crate::run::TrainError;

/// Shared between the network callbacks and the loop.
#[derive(Default)]
pub struct Inbox {
    arrived: AtomicU64,
    actors: Mutex<BTreeSet<String>>,
    new_actor: AtomicBool,
}

/// The subscriptions that fill an [`Inbox`]; dropping them unsubscribes.
pub struct Subscriptions {
    _episodes: Subscriber<()>,
    _alive: Subscriber<()>,
}

impl Inbox {
    /// Subscribes to the run's episodes and actors' liveliness; episodes
    /// come out of the returned receiver.
    pub fn subscribe(
        self: &Arc<Self>,
        member: &Member,
    ) -> Result<(Subscriptions, mpsc::Receiver<EpisodeMsg>), TrainError> {
        let (tx, rx) = mpsc::channel::<EpisodeMsg>();
        let i = self.clone();
        let episodes = member.subscribe(member.keys.episodes(), "episodes", move |m: EpisodeMsg| {
            i.arrived.fetch_add(1, Ordering::SeqCst);
            let _ = tx.send(m);
        })?;
        let i = self.clone();
        let alive = member
            .session
            .liveliness()
            .declare_subscriber(member.keys.all_alive("actor"))
            .history(true)
            .callback(move |sample| i.liveliness(sample.key_expr().as_str(), sample.kind()))
            .wait()?;
        let subs = Subscriptions {
            _episodes: episodes,
            _alive: alive,
        };
        Ok((subs, rx))
    }

    fn liveliness(&self, key: &str, kind: SampleKind) {
        let mut actors = self.actors.lock().expect("not poisoned");
        if kind == SampleKind::Put {
            actors.insert(key.to_string());
            self.new_actor.store(true, Ordering::SeqCst);
        } else {
            actors.remove(key);
        }
    }

    /// Episodes received so far.
    pub fn arrived(&self) -> u64 {
        self.arrived.load(Ordering::SeqCst)
    }

    /// Actors alive now.
    pub fn actors_alive(&self) -> usize {
        self.actors.lock().expect("not poisoned").len()
    }

    /// Whether an actor appeared since the last call.
    pub fn take_new_actor(&self) -> bool {
        self.new_actor.swap(false, Ordering::SeqCst)
    }
}
