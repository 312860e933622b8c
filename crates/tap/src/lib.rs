//! The tap: live metrics of a run, from its JSON metric topics.
//!
//! Any Zenoh client can do the same: subscribe to `qmp/<run>/metrics/**`;
//! the fields are the metric types of [`qmp_proto::messages`] plus `role`,
//! `id` and `time` (Unix seconds).
//!
//! What it is: a subscriber that summarises (or prints) the metrics topics,
//! serves a live web page of every run it hears of when asked
//! (`--http`: [`http`], fed by [`board`]), and asks actors for test
//! episodes on request.
//! What it is not: a role the run needs; it never publishes anything a
//! training role reads, except a test request when asked to. For the page
//! it queries the learner's progress table once per cycle.

#![forbid(unsafe_code)]

pub mod board;
pub mod http;

use std::collections::BTreeMap;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::Value;
use zenoh::Wait;

use qmp_proto::session::{EPHEMERAL_ENDPOINT, LEARNER_ENDPOINT, NetArgs, NetError, Result, SERVER_ENDPOINT};

/// What the tap shows.
#[derive(Clone, Debug)]
pub struct TapArgs {
    /// Network.
    pub net: NetArgs,
    /// Print each metrics message as one JSON line instead of a summary.
    pub json: bool,
    /// Stop after this many summaries (or JSON lines); 0: until interrupted.
    pub count: u64,
    /// Seconds between summaries.
    pub every: f64,
    /// Instead of watching: ask the actors to run this many deterministic
    /// test episodes each, print their results (JSON lines) and return.
    pub test: Option<u32>,
    /// Serve the live page on this address (`HOST:PORT`).
    pub http: Option<String>,
}

/// Shows metrics until `count` is reached or `stop` is set.
pub fn run(args: &TapArgs, out: &mut dyn Write, stop: Arc<AtomicBool>) -> Result<()> {
    let keys = args.net.keys()?;
    let session = args
        .net
        .open(&[EPHEMERAL_ENDPOINT], &[LEARNER_ENDPOINT, SERVER_ENDPOINT])?;
    let latest: Arc<Mutex<BTreeMap<String, Value>>> = Arc::default();
    let lines: Arc<Mutex<Vec<String>>> = Arc::default();
    let refused = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let (l, j, r) = (latest.clone(), lines.clone(), refused.clone());
    let _sub = session
        .declare_subscriber(keys.all_metrics())
        .callback(move |s| {
            let bytes = s.payload().to_bytes();
            match serde_json::from_slice::<Value>(&bytes) {
                Ok(v) if v.is_object() => {
                    j.lock().expect("not poisoned").push(v.to_string());
                    l.lock()
                        .expect("not poisoned")
                        .insert(s.key_expr().as_str().to_string(), v);
                }
                _ => {
                    r.fetch_add(1, Ordering::Relaxed);
                }
            }
        })
        .wait()?;
    if let Some(episodes) = args.test {
        args.net.ready();
        return ask_for_tests(&session, &keys, episodes, args.count.max(1), out);
    }
    let page = match &args.http {
        Some(addr) => Some(Page::open(&session, addr, stop.clone())?),
        None => None,
    };
    args.net.ready();
    let mut shown = 0u64;
    let mut next = Instant::now() + Duration::from_secs_f64(args.every);
    while !stop.load(Ordering::Relaxed) && (args.count == 0 || shown < args.count) {
        std::thread::sleep(Duration::from_millis(20));
        if let Some(page) = &page {
            page.ask_for_progress(&session);
        }
        if args.json {
            for line in std::mem::take(&mut *lines.lock().expect("not poisoned")) {
                if writeln!(out, "{line}").and_then(|()| out.flush()).is_err() {
                    return Ok(()); // whoever read the output has gone (a closed pipe)
                }
                shown += 1;
            }
            continue;
        }
        if Instant::now() < next {
            continue;
        }
        next += Duration::from_secs_f64(args.every);
        let snapshot = latest.lock().expect("not poisoned").clone();
        if writeln!(
            out,
            "{}",
            summary(keys.run(), &snapshot, refused.load(Ordering::Relaxed))
        )
        .is_err()
        {
            return Ok(());
        }
        shown += 1;
    }
    Ok(())
}

/// The page's side of the tap: every run's metrics and liveliness feed a
/// [`board::Board`], and the learners' progress tables are asked for as
/// their cycles advance.
struct Page {
    board: Arc<Mutex<board::Board>>,
    /// When each run's progress was last asked for.
    asked: Mutex<BTreeMap<String, Instant>>,
    _metrics: zenoh::pubsub::Subscriber<()>,
    _alive: zenoh::pubsub::Subscriber<()>,
    _server: std::thread::JoinHandle<()>,
}

impl Page {
    fn open(session: &zenoh::Session, addr: &str, stop: Arc<AtomicBool>) -> Result<Page> {
        let board: Arc<Mutex<board::Board>> = Arc::default();
        let b = board.clone();
        let metrics = session
            .declare_subscriber(qmp_proto::keys::EVERY_RUN_METRICS)
            .callback(move |s| {
                let payload = s.payload().to_bytes();
                lock(&b).metrics(s.key_expr().as_str(), &payload, Instant::now());
            })
            .wait()?;
        let b = board.clone();
        let alive = session
            .liveliness()
            .declare_subscriber(qmp_proto::keys::EVERY_RUN_ALIVE)
            .history(true)
            .callback(move |s| {
                let up = s.kind() == zenoh::sample::SampleKind::Put;
                lock(&b).alive(s.key_expr().as_str(), up, Instant::now());
            })
            .wait()?;
        let (bound, server) =
            http::serve(addr, board.clone(), stop).map_err(|e| NetError::Usage(format!("--http {addr}: {e}")))?;
        tracing::info!(address = %bound, "tap page: http://{bound}/");
        Ok(Page {
            board,
            asked: Mutex::default(),
            _metrics: metrics,
            _alive: alive,
            _server: server,
        })
    }

    /// Asks each run's learner for the cycles the page lacks (all of them
    /// for a run new to the page; after that, whenever the learner reports
    /// a cycle past the page's last), at most every 2 s per run.
    fn ask_for_progress(&self, session: &zenoh::Session) {
        let due: Vec<(String, u64)> = {
            let board = lock(&self.board);
            let asked = self.asked.lock().expect("not poisoned");
            board
                .runs()
                .filter(|(run, r)| {
                    let behind = r.what().0.is_empty() || r.learner_cycle() > r.last_cycle();
                    behind && asked.get(*run).is_none_or(|t| t.elapsed() > Duration::from_secs(2))
                })
                .map(|(run, r)| (run.to_string(), r.last_cycle()))
                .collect()
        };
        for (run, have) in due {
            let Ok(keys) = qmp_proto::Keys::new(&run) else { continue };
            self.asked
                .lock()
                .expect("not poisoned")
                .insert(run.clone(), Instant::now());
            let b = self.board.clone();
            let asked = session
                .get(format!("{}?since={have}", keys.progress()))
                .timeout(Duration::from_secs(2))
                .callback(move |reply| {
                    let Ok(sample) = reply.result() else { return };
                    if let Ok(progress) =
                        serde_json::from_slice::<qmp_proto::ProgressReply>(&sample.payload().to_bytes())
                    {
                        lock(&b).progress(&run, &progress, Instant::now());
                    }
                })
                .wait();
            if let Err(e) = asked {
                tracing::debug!(error = %e, "tap page: progress query failed");
            }
        }
    }
}

fn lock(board: &Mutex<board::Board>) -> std::sync::MutexGuard<'_, board::Board> {
    board.lock().unwrap_or_else(|e| e.into_inner())
}

fn num(v: &Value, k: &str) -> f64 {
    v.get(k).and_then(Value::as_f64).unwrap_or(0.0)
}

/// A few lines for humans: the learner, the actors in total, the server,
/// and how many metrics messages were not JSON objects (`refused`).
pub fn summary(run: &str, metrics: &BTreeMap<String, Value>, refused: u64) -> String {
    let role = |r: &'static str| {
        metrics
            .values()
            .filter(move |v| v.get("role").and_then(Value::as_str) == Some(r))
    };
    let mut s = format!("run {run}\n");
    match role("learner").next() {
        Some(l) => {
            let shares: Vec<String> = l
                .get("shares")
                .and_then(Value::as_object)
                .map(|m| {
                    m.iter()
                        .filter(|(_, v)| v.as_f64().unwrap_or(0.0) >= 0.005)
                        .map(|(k, v)| format!("{k} {:.0}%", v.as_f64().unwrap_or(0.0) * 100.0))
                        .collect()
                })
                .unwrap_or_default();
            s += &format!(
                "  learner  cycle {:>4}  success {:.2}  env steps/s {:>7.0}  updates/s {:>6.0}  lag {:>5.1} versions  actors {}  backlog {}{}\n",
                num(l, "cycle"),
                num(l, "success_rate"),
                num(l, "env_steps_per_s"),
                num(l, "updates_per_s"),
                num(l, "policy_lag"),
                num(l, "actors_alive"),
                num(l, "backlog"),
                if l.get("warmup").and_then(Value::as_bool) == Some(true) {
                    "  (warm-up)"
                } else {
                    ""
                },
            );
            if !shares.is_empty() {
                s += &format!("  shares   {}\n", shares.join(", "));
            }
        }
        None => s += "  learner  (no metrics yet)\n",
    }
    let actors: Vec<&Value> = role("actor").collect();
    let total: f64 = actors.iter().map(|a| num(a, "env_steps_per_s")).sum();
    let p99 = actors.iter().map(|a| num(a, "candidate_p99_ms")).fold(0.0, f64::max);
    s += &format!(
        "  actors   {}  env steps/s {:>7.0}  published {}  candidate p99 {:.2} ms\n",
        actors.len(),
        total,
        actors.iter().map(|a| num(a, "published")).sum::<f64>(),
        p99
    );
    if refused > 0 {
        s += &format!("  refused  {refused} metrics messages that are not JSON objects\n");
    }
    for v in role("primitive-server") {
        s += &format!(
            "  server   {}  requests/s {:>6.0}  busy {:>3.0}%\n",
            v.get("id").and_then(Value::as_str).unwrap_or("?"),
            num(v, "requests_per_s"),
            num(v, "busy") * 100.0
        );
    }
    s
}

/// Asks the run's learner to relay a [`qmp_proto::Control::Test`] to its
/// actors (again every second until answered)
/// and prints `want` results as JSON lines; gives up after a minute.
fn ask_for_tests(
    session: &zenoh::Session,
    keys: &qmp_proto::Keys,
    episodes: u32,
    want: u64,
    out: &mut dyn Write,
) -> Result<()> {
    use rand::RngCore;
    let request = rand::rng().next_u64();
    let results: Arc<Mutex<Vec<Value>>> = Arc::default();
    let r = results.clone();
    let _sub = session
        .declare_subscriber(keys.all_test_results())
        .callback(move |s| {
            if let Ok(v) = serde_json::from_slice::<Value>(&s.payload().to_bytes())
                && v["request"].as_u64() == Some(request)
            {
                r.lock().expect("not poisoned").push(v);
            }
        })
        .wait()?;
    let ask = qmp_proto::encode(&qmp_proto::Control::Test {
        request,
        episodes,
        seed: request,
    });
    let start = Instant::now();
    let mut asked: Option<Instant> = None;
    let mut printed = 0u64;
    while printed < want {
        if start.elapsed() > Duration::from_secs(60) {
            return Err(NetError::Usage(format!(
                "{printed} of {want} test results within a minute: are actors running for run `{}`?",
                keys.run()
            )));
        }
        let answered = !results.lock().expect("not poisoned").is_empty();
        if !answered && asked.is_none_or(|t| t.elapsed() > Duration::from_secs(1)) {
            session.put(keys.test_requests(), ask.clone()).wait()?;
            asked = Some(Instant::now());
        }
        for v in std::mem::take(&mut *results.lock().expect("not poisoned")) {
            let _ = writeln!(out, "{v}");
            printed += 1;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}
