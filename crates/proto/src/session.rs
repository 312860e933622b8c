//! The Zenoh session every role opens, and the edge where bytes become messages.
//!
//! Defaults (no `--connect`, `--listen` or `--zenoh-config`): peer mode,
//! multicast scouting off, loopback only. The learner listens on
//! `tcp/127.0.0.1:7447`, the primitive-server on `tcp/127.0.0.1:7448` and
//! connects to the learner; actors and taps connect to both and listen on a
//! free loopback port, so that gossip through the learner lets every peer
//! reach every other directly (peers do not forward for each other: the tap
//! sees an actor's metrics over its own link to it). Connections are
//! retried every second at most, so roles can start in any order and find a
//! restarted peer again. Many machines: give `--listen tcp/0.0.0.0:PORT` and
//! `--connect tcp/HOST:PORT`, or a Zenoh config file with a router.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::{Session, Wait};

use crate::{DecodeError, Keys, Message};

/// A session that could not be opened or used.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// Zenoh refused something (session, declaration, put).
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// A bad argument (endpoint, run id, configuration file).
    #[error("{0}")]
    Usage(String),
}

impl From<zenoh::Error> for NetError {
    fn from(e: zenoh::Error) -> Self {
        NetError::Zenoh(e.to_string())
    }
}

/// Result alias of the session edge.
pub type Result<T> = std::result::Result<T, NetError>;

/// Default endpoint the learner listens on.
pub const LEARNER_ENDPOINT: &str = "tcp/127.0.0.1:7447";
/// Default listen endpoint of actors and taps: any free loopback port.
pub const EPHEMERAL_ENDPOINT: &str = "tcp/127.0.0.1:0";
/// Default endpoint the primitive-server listens on.
pub const SERVER_ENDPOINT: &str = "tcp/127.0.0.1:7448";

/// How a role reaches the others.
#[derive(Clone, Debug, Default)]
pub struct NetArgs {
    /// Run id: every key lives under `qmp/<run>/`.
    pub run: String,
    /// Endpoints to listen on (`None`: the role's default).
    pub listen: Option<Vec<String>>,
    /// Endpoints to connect to (`None`: the role's default).
    pub connect: Option<Vec<String>>,
    /// A Zenoh configuration file (JSON5) used instead of the defaults;
    /// `--listen` / `--connect` still override its endpoints.
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh mode: `peer` (the default: roles reach each other directly) or
    /// `client` (every role talks through the router it connects to).
    pub mode: Option<String>,
    /// A file written once the role is ready for work and removed at start
    /// (a container's health check).
    pub ready_file: Option<PathBuf>,
}

/// Default endpoint a router listens on: every address, Zenoh's port.
pub const ROUTER_ENDPOINT: &str = "tcp/0.0.0.0:7447";

impl NetArgs {
    /// The run's key expressions.
    pub fn keys(&self) -> Result<Keys> {
        Keys::new(&self.run).map_err(NetError::Usage)
    }

    /// Opens a session with the role's default endpoints unless given.
    pub fn open(&self, listen: &[&str], connect: &[&str]) -> Result<Session> {
        let mode = self.mode.as_deref().unwrap_or("peer");
        if !["peer", "client"].contains(&mode) {
            return Err(NetError::Usage(format!(
                "--mode {mode}: a role is a `peer` or a `client` of a router (`qmp router` is the router)"
            )));
        }
        // A client reaches everything through its router and listens on nothing.
        let listen: &[&str] = if mode == "client" { &[] } else { listen };
        self.open_as(mode, listen, connect)
    }

    /// A Zenoh router (Zenoh's own routing, no relay of ours): listens on
    /// `--listen` (default every address, port 7447) and routes between
    /// every session that connects to it.
    pub fn router(&self) -> Result<Session> {
        self.open_as("router", &[ROUTER_ENDPOINT], &[])
    }

    fn open_as(&self, mode: &str, listen: &[&str], connect: &[&str]) -> Result<Session> {
        self.not_ready();
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| NetError::Usage(format!("zenoh config {}: {e}", path.display())))?,
            None => {
                let mut c = zenoh::Config::default();
                set(&mut c, "mode", &format!("\"{mode}\""))?;
                set(&mut c, "scouting/multicast/enabled", "false")?;
                set(
                    &mut c,
                    "connect/retry",
                    "{period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2}",
                )?;
                c
            }
        };
        // Flags win over the file: the router is always a router, and a
        // role given `--mode` has that mode (else the file's, else peer).
        if mode == "router" || self.mode.is_some() {
            set(&mut config, "mode", &format!("\"{mode}\""))?;
        }
        let own = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let listen = self.listen.clone().or(self.zenoh_config.is_none().then(|| own(listen)));
        let connect = self
            .connect
            .clone()
            .or(self.zenoh_config.is_none().then(|| own(connect)));
        if let Some(l) = listen {
            set(&mut config, "listen/endpoints", &json_list(&l))?;
        }
        if let Some(c) = connect {
            set(&mut config, "connect/endpoints", &json_list(&c))?;
        }
        zenoh::open(config).wait().map_err(|e| {
            NetError::Zenoh(format!(
                "{e} (is another process listening on the same endpoint? pick another with --listen; a client needs its router up: --connect tcp/HOST:7447)"
            ))
        })
    }

    /// Marks the role ready for work (writes `ready_file`, if any).
    pub fn ready(&self) {
        if let Some(path) = &self.ready_file
            && let Err(e) = std::fs::write(path, b"ready\n")
        {
            tracing::warn!("cannot write the ready file {}: {e}", path.display());
        }
    }

    fn not_ready(&self) {
        if let Some(path) = &self.ready_file {
            let _ = std::fs::remove_file(path);
        }
    }
}

/// How long a joining role asks whether its id is taken.
const JOIN_TIMEOUT: std::time::Duration = std::time::Duration::from_millis(500);

/// A role's membership in a run: its session, the run's keys, and the
/// liveliness token `qmp/<run>/alive/<role>/<id>` others see it by (gone
/// when this is dropped).
pub struct Member {
    /// The run's key expressions.
    pub keys: Keys,
    /// The open session.
    pub session: Session,
    /// Bad messages this role refused, by topic and reason.
    pub bad: BadMessages,
    _token: LivelinessToken,
}

impl NetArgs {
    /// Opens a session with the role's default endpoints (unless given) and
    /// declares the role alive as `role`/`id`, refusing an id that a live
    /// member of the run already has.
    pub fn join(&self, role: &str, id: &str, listen: &[&str], connect: &[&str]) -> Result<Member> {
        self.join_checked(role, id, listen, connect, false)
    }

    /// As [`NetArgs::join`], refusing to join while any other member of
    /// `role` is alive in the run (a run has one learner).
    pub fn join_sole(&self, role: &str, id: &str, listen: &[&str], connect: &[&str]) -> Result<Member> {
        self.join_checked(role, id, listen, connect, true)
    }

    fn join_checked(&self, role: &str, id: &str, listen: &[&str], connect: &[&str], sole: bool) -> Result<Member> {
        let keys = self.keys()?;
        let session = self.open(listen, connect)?;
        let probe = if sole {
            keys.all_alive(role)
        } else {
            keys.alive(role, id)
        };
        let alive = session.liveliness().get(probe).timeout(JOIN_TIMEOUT).wait()?;
        if let Ok(reply) = alive.recv() {
            let other = reply.result().map_or(String::new(), |s| {
                s.key_expr().as_str().rsplit('/').next().unwrap_or("").to_string()
            });
            if other == id || !sole {
                return Err(NetError::Usage(format!(
                    "another {role} with id `{id}` is alive in run `{}`: give each {role} its own id (or leave it unset); \
                     one that just died is forgotten within 10 s",
                    self.run
                )));
            }
            return Err(NetError::Usage(format!(
                "{role} `{other}` is alive in run `{}`: a run has one {role}; stop that one first, or give this one \
                 another --run (one that just died is forgotten within 10 s)",
                self.run
            )));
        }
        let token = session.liveliness().declare_token(keys.alive(role, id)).wait()?;
        Ok(Member {
            keys,
            session,
            bad: BadMessages::default(),
            _token: token,
        })
    }
}

impl Member {
    /// Subscribes to `key`, handing each message that decodes as `M` to `f`
    /// (on Zenoh's thread) and counting the others under `topic`.
    pub fn subscribe<M: Message + 'static>(
        &self,
        key: String,
        topic: &'static str,
        f: impl Fn(M) + Send + Sync + 'static,
    ) -> Result<Subscriber<()>> {
        let bad = self.bad.clone();
        let sub = self
            .session
            .declare_subscriber(key)
            .callback(move |sample| {
                if let Some(m) = decode_counted::<M>(&sample.payload().to_bytes(), topic, &bad) {
                    f(m);
                }
            })
            .wait()?;
        Ok(sub)
    }
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).expect("strings serialise")
}

fn set(c: &mut zenoh::Config, key: &str, value: &str) -> Result<()> {
    c.insert_json5(key, value)
        .map_err(|e| NetError::Usage(format!("zenoh config `{key}` = {value}: {e}")))
}

/// Counts of refused messages by `topic/reason`, shared by a role's callbacks.
#[derive(Clone, Default)]
pub struct BadMessages(Arc<Mutex<BTreeMap<String, u64>>>);

impl BadMessages {
    /// Counts one message that did not decode.
    pub fn count(&self, topic: &str, err: &DecodeError) {
        self.refuse(topic, err.reason(), err);
    }

    /// Counts one refused message under `topic/reason`; the first of each
    /// kind is logged with `detail` (later ones only counted, so a flood
    /// does not flood the log).
    pub fn refuse(&self, topic: &str, reason: &str, detail: impl std::fmt::Display) {
        let key = format!("{topic}/{reason}");
        let mut counts = self.0.lock().expect("not poisoned");
        let n = counts.entry(key).or_default();
        *n += 1;
        if *n == 1 {
            tracing::warn!(
                topic,
                reason,
                "refused a message: {detail} (further ones are counted in bad_messages)"
            );
        }
    }

    /// The counts so far.
    pub fn snapshot(&self) -> BTreeMap<String, u64> {
        self.0.lock().expect("not poisoned").clone()
    }
}

/// Decodes `bytes` as `M`, counting a failure under `topic`.
pub fn decode_counted<M: Message>(bytes: &[u8], topic: &str, bad: &BadMessages) -> Option<M> {
    match crate::decode::<M>(bytes) {
        Ok(m) => Some(m),
        Err(e) => {
            bad.count(topic, &e);
            None
        }
    }
}

/// Puts JSON metrics (dropped under congestion: the next second brings fresh ones).
pub fn put_metrics<T: serde::Serialize>(session: &Session, key: &str, role: &str, id: &str, m: &T) {
    let mut v = serde_json::to_value(m).expect("metrics serialise");
    if let Some(o) = v.as_object_mut() {
        o.insert("role".into(), role.into());
        o.insert("id".into(), id.into());
        o.insert(
            "time".into(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64())
                .into(),
        );
    }
    let r = session
        .put(key, serde_json::to_vec(&v).expect("JSON"))
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .priority(zenoh::qos::Priority::DataLow)
        .wait();
    if let Err(e) = r {
        tracing::debug!("metrics not sent: {e}");
    }
}

/// Latency percentiles (milliseconds) of `samples` (seconds); zeros when empty.
pub fn percentiles(samples: &mut [f64]) -> (f64, f64) {
    if samples.is_empty() {
        return (0.0, 0.0);
    }
    samples.sort_by(|a, b| a.total_cmp(b));
    let at = |p: f64| samples[((samples.len() as f64 - 1.0) * p).round() as usize] * 1e3;
    (at(0.5), at(0.99))
}
