//! The primitive-server: frozen primitives answering batched candidate queries.
//!
//! Actors send one [`CandidateRequest`] per step with every (primitive,
//! objective) pair of every environment; the answer is one forward pass per
//! primitive ([`PrimitiveLibrary::answer`], the same code the embedded
//! trainer runs in process).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use qmp_actor::qmp::PrimitiveLibrary;
use qmp_proto::{CandidateReply, CandidateRequest, ServerMetrics};
use zenoh::Wait;

use crate::net::{BadMessages, LEARNER_ENDPOINT, NetArgs, SERVER_ENDPOINT, decode_counted, put_metrics};
use crate::{NodeError, Result};

/// What the server serves.
#[derive(Clone, Debug)]
pub struct ServerArgs {
    /// Network.
    pub net: NetArgs,
    /// Directory whose subdirectories are exported policies.
    pub primitives_dir: PathBuf,
    /// Instance id (metrics and liveliness).
    pub id: String,
}

/// Serves until `stop` is set.
pub fn serve(args: &ServerArgs, stop: Arc<AtomicBool>) -> Result<()> {
    let library = PrimitiveLibrary::load_all(&args.primitives_dir).map_err(|e| NodeError::Usage(e.to_string()))?;
    if library.names().is_empty() {
        return Err(NodeError::Usage(format!(
            "no primitives under {}: export some with `qmp export-primitive RUN --out {}/NAME`",
            args.primitives_dir.display(),
            args.primitives_dir.display()
        )));
    }
    let keys = args.net.keys()?;
    let session = args.net.open(&[SERVER_ENDPOINT], &[LEARNER_ENDPOINT])?;
    let _token = session
        .liveliness()
        .declare_token(keys.alive("primitive-server", &args.id))
        .wait()?;
    let queryable = session.declare_queryable(keys.candidates()).wait()?;
    tracing::info!(primitives = ?library.names(), "primitive-server ready");
    let bad = BadMessages::default();
    let metrics_key = keys.metrics("primitive-server", &args.id);
    let (mut requests, mut window_requests, mut window_rows) = (0u64, 0u64, 0u64);
    let mut busy = Duration::ZERO;
    let mut window = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if let Ok(Some(query)) = queryable.recv_timeout(Duration::from_millis(100)) {
            let started = Instant::now();
            let bytes = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
            let reply = match decode_counted::<CandidateRequest>(&bytes, "candidates", &bad) {
                Some(req) => {
                    window_rows += req.queries.iter().map(|q| q.goals.len() as u64 / 3).sum::<u64>();
                    CandidateReply {
                        actions: library.answer(&req).map_err(|e| e.to_string()),
                    }
                }
                None => CandidateReply {
                    actions: Err("the request did not decode (see the server's bad_messages)".into()),
                },
            };
            if let Err(e) = query.reply(keys.candidates(), qmp_proto::encode(&reply)).wait() {
                tracing::warn!("reply not sent: {e}");
            }
            requests += 1;
            window_requests += 1;
            busy += started.elapsed();
        }
        let dt = window.elapsed();
        if dt >= Duration::from_secs(1) {
            let m = ServerMetrics {
                primitives: library.names(),
                requests,
                requests_per_s: window_requests as f64 / dt.as_secs_f64(),
                rows_per_s: window_rows as f64 / dt.as_secs_f64(),
                busy: busy.as_secs_f64() / dt.as_secs_f64(),
                bad_messages: bad.snapshot(),
            };
            put_metrics(&session, &metrics_key, "primitive-server", &args.id, &m);
            (window_requests, window_rows, busy, window) = (0, 0, Duration::ZERO, Instant::now());
        }
    }
    Ok(())
}
