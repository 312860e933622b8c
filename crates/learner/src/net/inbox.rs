//! What arrives at the learner: episodes (decoded and checked against the
//! run on Zenoh's thread, then queued for the training loop) and the
//! actors' liveliness.
//!
//! The queue holds at most [`EPISODE_QUEUE`] episodes. When it is full the
//! network callback waits for room: the actors' puts (congestion control
//! `Block`) then wait too, so a fast actor slows down instead of the
//! learner's memory growing, and no episode is dropped.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};

use qmp_proto::session::Member;
use qmp_proto::{EpisodeMsg, RunShape};
use zenoh::Wait;
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;

use crate::run::TrainError;

/// Episodes queued between the network and the training loop, at most.
pub const EPISODE_QUEUE: usize = 1024;

/// Shared between the network callbacks and the loop.
#[derive(Default)]
pub struct Inbox {
    arrived: AtomicU64,
    actors: Mutex<BTreeSet<String>>,
    new_actor: AtomicBool,
    delivery: Mutex<Delivery>,
}

/// Per-actor sequence numbers: what every actor published is received, or
/// counted as lost (a gap) or duplicated (a number seen again). Counting
/// starts at the first episode this learner process receives from an actor
/// process: what an actor published before (to an earlier learner, or to
/// none) is not this learner's to count.
#[derive(Default)]
pub struct Delivery {
    /// The next sequence number expected from each actor process (id, incarnation).
    next: BTreeMap<(String, u64), u64>,
    /// Episodes never received, by actor.
    pub lost: BTreeMap<String, u64>,
    /// Episodes received twice, by actor.
    pub duplicate: BTreeMap<String, u64>,
    /// Episodes received (once), by actor.
    pub received: BTreeMap<String, u64>,
}

impl Delivery {
    /// Counts episode `seq` of `actor`'s process `incarnation`; `false` for
    /// a duplicate, which is not stored.
    pub fn check(&mut self, actor: &str, incarnation: u64, seq: u64) -> bool {
        let next = self.next.entry((actor.to_string(), incarnation)).or_insert(seq);
        if seq < *next {
            *self.duplicate.entry(actor.to_string()).or_default() += 1;
            tracing::warn!(actor, seq, "duplicate episode dropped");
            return false;
        }
        if seq > *next {
            *self.lost.entry(actor.to_string()).or_default() += seq - *next;
            tracing::warn!(actor, lost = seq - *next, "episodes lost on the way");
        }
        *next = seq + 1;
        *self.received.entry(actor.to_string()).or_default() += 1;
        true
    }
}

/// The subscriptions that fill an [`Inbox`]; dropping them unsubscribes.
pub struct Subscriptions {
    _episodes: Subscriber<()>,
    _alive: Subscriber<()>,
}

impl Inbox {
    /// Subscribes to the run's episodes and actors' liveliness; episodes
    /// that fit `shape` come out of the returned receiver, the others are
    /// counted in the member's `bad_messages` (`episodes/<reason>`).
    pub fn subscribe(
        self: &Arc<Self>,
        member: &Member,
        shape: RunShape,
    ) -> Result<(Subscriptions, mpsc::Receiver<EpisodeMsg>), TrainError> {
        let (tx, rx) = mpsc::sync_channel::<EpisodeMsg>(EPISODE_QUEUE);
        let (i, bad) = (self.clone(), member.bad.clone());
        let episodes = member.subscribe(member.keys.episodes(), "episodes", move |m: EpisodeMsg| {
            if let Err(e) = shape.episode(&m) {
                bad.refuse("episodes", e.reason(), format_args!("from actor `{}`: {e}", m.actor));
                return;
            }
            if i.delivery
                .lock()
                .expect("not poisoned")
                .check(&m.actor, m.incarnation, m.seq)
            {
                i.arrived.fetch_add(1, Ordering::SeqCst);
                let _ = tx.send(m);
            }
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

    /// Received, lost and duplicated episodes so far, by actor.
    pub fn delivery(&self) -> [BTreeMap<String, u64>; 3] {
        let d = self.delivery.lock().expect("not poisoned");
        [d.received.clone(), d.lost.clone(), d.duplicate.clone()]
    }

    /// Whether an actor appeared since the last call.
    pub fn take_new_actor(&self) -> bool {
        self.new_actor.swap(false, Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_count_as_lost_and_repeats_as_duplicates_per_actor() {
        let mut d = Delivery::default();
        assert!(d.check("a", 7, 0) && d.check("a", 7, 1) && d.check("b", 7, 0));
        assert!(d.check("a", 7, 4), "a gap is counted, the episode kept");
        assert!(!d.check("a", 7, 2), "behind the expected number: a duplicate");
        assert!(!d.check("b", 7, 0));
        assert_eq!(d.lost, BTreeMap::from([("a".to_string(), 2)]));
        assert_eq!(
            d.duplicate,
            BTreeMap::from([("a".to_string(), 1), ("b".to_string(), 1)])
        );
        assert!(d.check("b", 8, 0), "a restarted actor with the id starts again");
        assert_eq!(d.received["b"], 2);
        assert!(
            d.check("c", 1, 5) && d.check("c", 1, 6),
            "counting starts at the first seen"
        );
        assert!(!d.lost.contains_key("c"));
    }
}
