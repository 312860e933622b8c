//! The primitive-server: frozen primitives answering batched candidate queries.
//!
//! Actors send one [`CandidateRequest`] per step with every (primitive,
//! objective) pair of every environment; the answer is one forward pass per
//! primitive ([`PrimitiveLibrary::answer`], the same code the embedded
//! run calls in process).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use qmp_proto::session::{BadMessages, LEARNER_ENDPOINT, NetArgs, SERVER_ENDPOINT, decode_counted, put_metrics};
use qmp_proto::{CandidateReply, CandidateRequest, ServerMetrics};
use zenoh::Wait;

use crate::{PrimitiveError, PrimitiveLibrary, Result};

/// Work done, shared with the query callback.
#[derive(Default)]
struct Load {
    requests: AtomicU64,
    rows: AtomicU64,
    busy_ns: AtomicU64,
}

/// Answers one candidate query and counts the work in `load`.
fn answer(query: &zenoh::query::Query, lib: &PrimitiveLibrary, bad: &BadMessages, load: &Load) {
    let started = Instant::now();
    let bytes = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
    let reply = match decode_counted::<CandidateRequest>(&bytes, "candidates", bad) {
        Some(req) => {
            let rows: u64 = req.queries.iter().map(|q| q.goals.len() as u64 / 3).sum();
            load.rows.fetch_add(rows, Ordering::Relaxed);
            CandidateReply {
                actions: lib.answer(&req).map_err(|e| e.to_string()),
            }
        }
        None => CandidateReply {
            actions: Err("the request did not decode (see the server's bad_messages)".into()),
        },
    };
    // Express: the asking actor's step waits for this reply.
    if let Err(e) = query
        .reply(query.key_expr().clone(), qmp_proto::encode(&reply))
        .express(true)
        .wait()
    {
        tracing::warn!("reply not sent: {e}");
    }
    load.requests.fetch_add(1, Ordering::Relaxed);
    load.busy_ns
        .fetch_add(started.elapsed().as_nanos() as u64, Ordering::Relaxed);
}

/// What the server serves.
#[derive(Clone, Debug)]
pub struct ServerArgs {
    /// Network.
    pub net: NetArgs,
    /// Directory whose subdirectories are exported policies.
    pub primitives_dir: PathBuf,
    /// Instance id (metrics and liveliness).
    pub id: String,
    /// The site whose candidate queries this server answers (its machine's
    /// actors name the same one; [`qmp_proto::check_site`]).
    pub site: String,
}

/// Serves until `stop` is set.
pub fn serve(args: &ServerArgs, stop: Arc<AtomicBool>) -> Result<()> {
    qmp_proto::check_site(&args.site).map_err(PrimitiveError::Request)?;
    let library = PrimitiveLibrary::load_all(&args.primitives_dir)?;
    if library.names().is_empty() {
        return Err(PrimitiveError::Request(format!(
            "no primitives under {}: export some with `qmp export-primitive RUN --out {}/NAME`",
            args.primitives_dir.display(),
            args.primitives_dir.display()
        )));
    }
    let member = args
        .net
        .join("primitive-server", &args.id, &[SERVER_ENDPOINT], &[LEARNER_ENDPOINT])?;
    let (keys, session, bad) = (&member.keys, &member.session, &member.bad);
    let load = Arc::new(Load::default());
    let library = Arc::new(library);
    let (lib, b, ld) = (library.clone(), bad.clone(), load.clone());
    // Answered on Zenoh's receiving thread: no hand-over to another thread
    // between the query arriving and the reply leaving (that hop alone costs
    // tens of microseconds of wake-up on a busy machine).
    // Only this site's queries: a machine's actors and server share a site,
    // so candidate queries stay on the machine (Zenoh's BestMatching would
    // send each to the nearest complete server of each routing region, i.e.
    // to both machines' servers). Complete: two servers of one site never
    // both answer a query.
    let _queryable = session
        .declare_queryable(keys.candidates(&args.site))
        .complete(true)
        .callback(move |query| answer(&query, &lib, &b, &ld))
        .wait()?;
    tracing::info!(primitives = ?library.names(), site = args.site, "primitive-server ready");
    args.net.ready();
    let metrics_key = keys.metrics("primitive-server", &args.id);
    let mut last = (0u64, 0u64, 0u64, Instant::now());
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(100));
        let dt = last.3.elapsed();
        if dt >= Duration::from_secs(1) {
            let now = (
                load.requests.load(Ordering::Relaxed),
                load.rows.load(Ordering::Relaxed),
                load.busy_ns.load(Ordering::Relaxed),
            );
            let secs = dt.as_secs_f64();
            let m = ServerMetrics {
                primitives: library.names(),
                requests: now.0,
                requests_per_s: (now.0 - last.0) as f64 / secs,
                rows_per_s: (now.1 - last.1) as f64 / secs,
                busy: (now.2 - last.2) as f64 * 1e-9 / secs,
                bad_messages: bad.snapshot(),
            };
            put_metrics(session, &metrics_key, "primitive-server", &args.id, &m);
            last = (now.0, now.1, now.2, Instant::now());
        }
    }
    Ok(())
}
