//! The primitive-server's client: candidate queries over Zenoh, with a
//! timeout and a pause after a miss; or, when the actor loads the
//! primitives itself (`qmp actor --primitives-dir`), the same answers
//! computed in this process, with no query at all.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use qmp_primitive_server::{PrimitiveLibrary, PrimitiveRunner};
use qmp_proto::session::{BadMessages, decode_counted};
use qmp_proto::{CandidateReply, CandidateRequest};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::ConsolidationMode;
use zenoh::{Session, Wait};

/// Primitive candidates from a primitive-server, with a timeout; after a
/// miss the actor acts without primitives for a second before asking again.
pub struct RemotePrimitives {
    session: Session,
    key: String,
    timeout: Duration,
    bad: BadMessages,
    down_until: Mutex<Option<Instant>>,
    /// Primitives loaded in this process: answers without asking.
    local: Option<PrimitiveLibrary>,
    /// Query latencies (seconds) since the last metrics.
    pub latencies: Mutex<Vec<f64>>,
    /// Steps acted without primitives.
    pub misses: AtomicU64,
    /// Queries that got no answer in time (or an error).
    pub failed_queries: AtomicU64,
}

impl RemotePrimitives {
    /// A client asking on `key` of `session`, waiting at most `timeout`.
    pub fn new(session: Session, key: String, timeout: Duration, bad: BadMessages) -> RemotePrimitives {
        RemotePrimitives {
            session,
            key,
            timeout,
            bad,
            down_until: Mutex::new(None),
            local: None,
            latencies: Mutex::new(Vec::new()),
            misses: AtomicU64::new(0),
            failed_queries: AtomicU64::new(0),
        }
    }

    /// Answers every query from `library`, in this process: candidate
    /// queries never leave the actor (the primitives are frozen, so they
    /// are the answers a server would give).
    pub fn answered_here(mut self, library: PrimitiveLibrary) -> RemotePrimitives {
        self.local = Some(library);
        self
    }

    fn ask(&self, req: &CandidateRequest) -> Option<std::result::Result<Vec<Vec<f32>>, String>> {
        if let Some(lib) = &self.local {
            return Some(lib.answer(req).map_err(|e| e.to_string()));
        }
        let replies = self
            .session
            .get(&self.key)
            .payload(qmp_proto::encode(req))
            .timeout(self.timeout)
            .congestion_control(CongestionControl::Block)
            .priority(Priority::InteractiveHigh)
            // Sent at once, not held back to batch with other traffic: a step waits for it.
            .express(true)
            // The first reply is the one used: not held back until every
            // server has answered.
            .consolidation(ConsolidationMode::None)
            .wait()
            .ok()?;
        let reply = replies.recv().ok()?;
        let sample = reply.result().ok()?;
        let msg = decode_counted::<CandidateReply>(&sample.payload().to_bytes(), "candidates", &self.bad)?;
        Some(msg.actions)
    }

    /// Whether the server accepts `req` (`None`: no answer).
    pub fn probe(&self, req: &CandidateRequest) -> Option<std::result::Result<(), String>> {
        self.ask(req).map(|r| r.map(|_| ()))
    }
}

impl PrimitiveRunner for RemotePrimitives {
    fn run(&self, req: &CandidateRequest) -> qmp_primitive_server::Result<Option<Vec<Vec<f32>>>> {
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
                        _ => format!("no answer on {} within {:?}", self.key, self.timeout),
                    };
                    tracing::warn!(
                        "primitive-server: {why}; acting with the actor and random candidates until it is back"
                    );
                }
                *down = Some(Instant::now() + Duration::from_secs(1));
                self.misses.fetch_add(1, Ordering::Relaxed);
                self.failed_queries.fetch_add(1, Ordering::Relaxed);
                Ok(None)
            }
        }
    }
}
