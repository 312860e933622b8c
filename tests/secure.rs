//! A secured run: a router with mutual TLS over Zenoh's QUIC link, a Unix
//! socket for the roles on its machine, a password per role and access
//! control (certificates, passwords and configurations from
//! `deploy/certs.sh`), a learner and an actor as its clients; rogue sessions
//! without the run's credentials, which can neither join nor read nor
//! publish; and holders of one role's credentials, which cannot put what
//! only another role may, on either link.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use common::*;
use zenoh::Wait;

fn certs(dir: &Path, names: &[&str]) {
    let out = Command::new(format!("{}/deploy/certs.sh", env!("CARGO_MANIFEST_DIR")))
        .arg(dir)
        .args(names)
        .output()
        .expect("run deploy/certs.sh");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// A router listening on `endpoint` with the Zenoh configuration `config`, once ready.
fn secured_router(dir: &Path, endpoint: &str, config: String) -> Role {
    let router = Role::spawn(
        dir,
        "router",
        &[
            "router".into(),
            "--listen".into(),
            endpoint.into(),
            "--zenoh-config".into(),
            config,
        ],
    );
    assert!(
        wait_until(Duration::from_secs(10), || router.stderr().contains("router ready")),
        "{}",
        router.stderr()
    );
    router
}

/// What a helper session shows the router: TLS settings and user-password
/// settings, each a JSON5 object or empty for none.
#[derive(Clone, Default)]
struct Creds {
    tls: String,
    auth: String,
}

impl Creds {
    fn tls(tls: String) -> Creds {
        Creds {
            tls,
            ..Creds::default()
        }
    }
    /// The same, with the password of `role` from `dir`.
    fn with_password(self, dir: &Path, role: &str) -> Creds {
        Creds {
            auth: format!(r#"{{ user: "{role}", password: "{}" }}"#, password(dir, role)),
            ..self
        }
    }
}

/// The password `deploy/certs.sh` gave `role` in `dir`.
fn password(dir: &Path, role: &str) -> String {
    let all = std::fs::read_to_string(dir.join("passwords")).expect("the run's passwords");
    all.lines()
        .find_map(|l| l.strip_prefix(&format!("{role}:")))
        .unwrap_or_else(|| panic!("no password for {role}"))
        .to_string()
}

/// The role a certificate name stands for (`actor-2` is an actor).
fn role_of(name: &str) -> &'static str {
    ["primitive-server", "learner", "actor", "tap", "router"]
        .into_iter()
        .find(|r| name.starts_with(r))
        .unwrap_or_else(|| panic!("no role in {name}"))
}

/// A client session to `endpoint` showing `creds`; `Err` when it cannot join the router.
fn rogue(endpoint: &str, creds: &Creds) -> zenoh::Result<zenoh::Session> {
    static FILES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    // Through a file, as the roles read theirs (`--zenoh-config`).
    let n = FILES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let file = std::env::temp_dir().join(format!("qmp-secure-{}-{n}.json5", std::process::id()));
    let or_none = |v: &str| if v.is_empty() { "{}".to_string() } else { v.to_string() };
    let (tls, auth) = (or_none(&creds.tls), or_none(&creds.auth));
    std::fs::write(
        &file,
        format!("{{ transport: {{ auth: {{ usrpwd: {auth} }}, link: {{ tls: {tls} }} }} }}"),
    )
    .unwrap();
    let mut c = zenoh::Config::from_file(&file).unwrap();
    c.insert_json5("mode", r#""client""#).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    c.insert_json5("connect/endpoints", &format!(r#"["{endpoint}"]"#))
        .unwrap();
    c.insert_json5("connect/timeout_ms", "3000").unwrap();
    c.insert_json5("connect/exit_on_failure", "true").unwrap();
    zenoh::open(c).wait()
}

type Heard = std::sync::Arc<std::sync::atomic::AtomicU64>;

/// Counts every message `session` hears of run `run`, while the subscriber lives.
fn listen(session: &zenoh::Session, run: &str) -> (Heard, zenoh::pubsub::Subscriber<()>) {
    let heard = Heard::default();
    let h = heard.clone();
    let sub = session
        .declare_subscriber(format!("qmp/{run}/**"))
        .callback(move |_| {
            h.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .wait()
        .unwrap();
    (heard, sub)
}

#[test]
fn without_the_runs_credentials_nobody_joins_reads_or_publishes() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("secure");
    let (ours, theirs) = (dir.join("certs"), dir.join("other-authority"));
    certs(&ours, &["router", "learner", "actor", "tap", "learner-2", "actor-2"]);
    certs(&theirs, &["actor"]);
    let run_id = "t-secure";
    let endpoint = format!("quic/127.0.0.1:{}", free_port());
    let socket = format!("unixsock-stream/{}", dir.join("router.sock").display());
    let cfg = |name: &str| ours.join(format!("{name}.json5")).display().to_string();
    let with_run = |mut v: Vec<String>| {
        v.extend(["--run".into(), run_id.into()]);
        v
    };
    let _router = secured_router(&dir, &format!("{endpoint},{socket}"), cfg("router"));
    // The learner over QUIC, the actor over the router's Unix socket.
    let client = |name: &str, endpoint: &str| {
        vec![
            "--mode".to_string(),
            "client".into(),
            "--connect".into(),
            endpoint.to_string(),
            "--zenoh-config".into(),
            cfg(name),
        ]
    };
    let run = dir.join("run");
    let mut learner_args: Vec<String> = [
        "learner",
        "reach",
        "--method",
        "her",
        "--cycles",
        "1000",
        "--out",
        &run.display().to_string(),
        "--set",
        "warmup_steps=1000",
        "--set",
        "test_episodes=10",
        "--set",
        "batches_per_episode=5",
    ]
    .map(String::from)
    .to_vec();
    learner_args.extend(client("learner", &endpoint));
    let mut learner = Role::spawn(&dir, "learner", &with_run(learner_args));
    let mut actor_args = vec!["actor".to_string(), "--envs".into(), "2".into()];
    actor_args.extend(client("actor", &socket));
    let mut actor = Role::spawn(&dir, "actor", &with_run(actor_args));
    assert!(
        wait_until(Duration::from_secs(60), || actor
            .stderr()
            .contains("acting with the learner's weights")),
        "the secured actor never acted: {}",
        actor.stderr()
    );

    let ca = ours.join("ca.pem").display().to_string();
    // The same helper with the run's credentials joins and hears the run, on
    // both links: the refusals below are the credentials', not the helper's.
    for (link, endpoint, creds) in [
        ("QUIC", &endpoint, credentials(&ours, "actor")),
        (
            "the Unix socket",
            &socket,
            Creds::default().with_password(&ours, "actor"),
        ),
    ] {
        let member = rogue(endpoint, &creds).unwrap_or_else(|e| panic!("the run's credentials join over {link}: {e}"));
        let (heard, _sub) = listen(&member, run_id);
        assert!(
            wait_until(Duration::from_secs(10), || heard
                .load(std::sync::atomic::Ordering::Relaxed)
                > 0),
            "with the run's credentials the helper hears nothing over {link}"
        );
    }
    let plain = endpoint.replacen("quic/", "tcp/", 1);
    let other_ca = theirs.join("ca.pem").display().to_string();
    let (other_key, other_pem) = (theirs.join("actor.key"), theirs.join("actor.pem"));
    let wrong = Creds::default().with_password(&theirs, "actor");
    // Each with the actor's password where it lacks something else, so that
    // what is refused is the missing certificate, and the other way round.
    let attempts = [
        ("plain TCP", plain.as_str(), Creds::default().with_password(&ours, "actor")),
        (
            "QUIC without a client certificate",
            endpoint.as_str(),
            Creds::tls(format!(r#"{{ root_ca_certificate: "{ca}" }}"#)).with_password(&ours, "actor"),
        ),
        (
            "a certificate of another authority",
            endpoint.as_str(),
            Creds::tls(format!(
                r#"{{ root_ca_certificate: "{ca}", connect_private_key: "{}", connect_certificate: "{}", enable_mtls: true }}"#,
                other_key.display(),
                other_pem.display()
            ))
            .with_password(&ours, "actor"),
        ),
        (
            "another authority's view of the router",
            endpoint.as_str(),
            Creds::tls(format!(r#"{{ root_ca_certificate: "{other_ca}" }}"#)).with_password(&ours, "actor"),
        ),
        (
            "the run's certificate without a password",
            endpoint.as_str(),
            Creds::tls(credentials(&ours, "actor").tls),
        ),
        (
            "the run's certificate with another run's password",
            endpoint.as_str(),
            Creds { tls: credentials(&ours, "actor").tls, ..wrong.clone() },
        ),
        ("the Unix socket without a password", socket.as_str(), Creds::default()),
        ("the Unix socket with another run's password", socket.as_str(), wrong.clone()),
    ];
    for (what, endpoint, creds) in &attempts {
        match rogue(endpoint, creds) {
            Err(e) => eprintln!("{what}: refused ({e})"),
            Ok(session) => {
                // Joined nothing it can use: it hears no traffic, and what it
                // puts reaches no role.
                let (heard, _sub) = listen(&session, run_id);
                let stop = qmp_proto::ControlMsg {
                    learner_id: "learner".into(),
                    learner: 0,
                    control: qmp_proto::Control::Stop { reason: "rogue".into() },
                };
                let _ = session
                    .put(format!("qmp/{run_id}/control"), qmp_proto::encode(&stop))
                    .wait();
                std::thread::sleep(Duration::from_secs(3));
                assert_eq!(
                    heard.load(std::sync::atomic::Ordering::Relaxed),
                    0,
                    "{what}: it read the run"
                );
            }
        }
    }
    access_control(&|name| rogue(&endpoint, &credentials(&ours, name)), run_id, &learner);
    access_control(
        &|name| rogue(&socket, &Creds::default().with_password(&ours, role_of(name))),
        run_id,
        &learner,
    );
    // The secured run itself went on all along, untouched.
    let before = cycles(&run);
    assert!(
        wait_until(Duration::from_secs(60), || cycles(&run) > before),
        "{}",
        learner.stderr()
    );
    assert!(actor.alive() && learner.alive(), "{}", actor.stderr());
    actor.kill();
    learner.kill();
}

/// The mTLS settings of certificate `name` in `dir` and its role's password.
fn credentials(dir: &Path, name: &str) -> Creds {
    Creds::tls(format!(
        r#"{{ root_ca_certificate: "{}", connect_private_key: "{}", connect_certificate: "{}", enable_mtls: true }}"#,
        dir.join("ca.pem").display(),
        dir.join(format!("{name}.key")).display(),
        dir.join(format!("{name}.pem")).display()
    ))
    .with_password(dir, role_of(name))
}

type Latest = std::sync::Arc<std::sync::Mutex<std::collections::BTreeMap<String, serde_json::Value>>>;

/// The latest metrics of every role of `run`, by role.
fn watch_metrics(session: &zenoh::Session, run: &str) -> (Latest, zenoh::pubsub::Subscriber<()>) {
    let latest = Latest::default();
    let l = latest.clone();
    let sub = session
        .declare_subscriber(format!("qmp/{run}/metrics/*/*"))
        .callback(move |s| {
            let Ok(v) = serde_json::from_slice::<serde_json::Value>(&s.payload().to_bytes()) else {
                return;
            };
            if let Some(role) = v["role"].as_str() {
                l.lock().unwrap().insert(role.to_string(), v.clone());
            }
        })
        .wait()
        .unwrap();
    (latest, sub)
}

/// Access control within the run's credential holders: what a role may
/// not put never reaches the role it is for, and the same put under the
/// role that may make it does (so the router's rules, not the topic, stop
/// it). `join(name)` opens a session with the credentials of `name`.
fn access_control(join: &dyn Fn(&str) -> zenoh::Result<zenoh::Session>, run: &str, learner: &Role) {
    let tap = join("tap").expect("the tap's credentials join");
    let (latest, _sub) = watch_metrics(&tap, run);
    let bad = |role: &str, key: &str| -> Option<u64> {
        let m = latest.lock().unwrap();
        let v = m.get(role)?;
        Some(v["bad_messages"][key].as_u64().unwrap_or(0))
    };
    assert!(
        wait_until(Duration::from_secs(10), || bad("actor", "x").is_some()
            && bad("learner", "x").is_some()),
        "the tap's credentials hear no metrics"
    );
    // What each role has counted so far (an earlier round's allowed puts).
    let counted = [
        ("actor", "weights/garbage"),
        ("actor", "control/garbage"),
        ("learner", "episodes/garbage"),
    ];
    let before: Vec<u64> = counted.iter().map(|(r, k)| bad(r, k).unwrap_or(0)).collect();
    let garbage = b"not a qmp message".to_vec();
    let put = |name: &str, topic: &str| {
        let s = join(name).unwrap_or_else(|e| panic!("{name} joins: {e}"));
        s.put(format!("qmp/{run}/{topic}"), garbage.clone()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(500));
        s
    };
    // Forbidden: weights and control from an actor's or a tap's certificate,
    // episodes from a learner's or a tap's, a learner's liveliness from an actor's.
    let mut held = vec![
        put("actor-2", "weights"),
        put("actor-2", "control"),
        put("tap", "weights"),
        put("tap", "control"),
        put("learner-2", "episodes"),
        put("tap", "episodes"),
    ];
    let impostor = join("actor-2").unwrap();
    let _token = impostor
        .liveliness()
        .declare_token(format!("qmp/{run}/alive/learner/impostor"))
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    for ((role, key), before) in counted.iter().zip(&before) {
        assert_eq!(
            bad(role, key),
            Some(*before),
            "{key} got through to the {role}: {:?}",
            latest.lock().unwrap()
        );
    }
    assert!(
        !learner.stderr().contains("another learner joined"),
        "an actor's credentials made a learner's token: {}",
        learner.stderr()
    );
    // Allowed, the same bytes: counted by the role they reach.
    held.push(put("learner-2", "weights"));
    held.push(put("learner-2", "control"));
    held.push(put("actor-2", "episodes"));
    for ((role, key), before) in counted.iter().zip(&before) {
        assert!(
            wait_until(Duration::from_secs(10), || bad(role, key) == Some(before + 1)),
            "{key} from the role that may put it was not counted by the {role}: {:?}",
            latest.lock().unwrap()
        );
    }
    drop(held);
}

/// Candidate queries under load, over QUIC (mutual TLS) and over the
/// router's Unix socket (a password per role): a free-running push learner,
/// a primitive-server and two actors, all on the one link. Every query
/// is answered within the actors' 200 ms (no candidate miss, no step
/// without primitives). Zenoh's TLS-over-TCP link shares one rustls stream
/// between its reading and writing tasks (eclipse-zenoh/zenoh#2557) and
/// lost replies in this test; its QUIC link reads and writes separate
/// streams. Then the server is paused for a second: the misses it causes
/// are counted, so the check above sees lost replies when there are some.
#[test]
fn candidate_queries_over_quic_are_answered_under_load() {
    candidates_under_load(Link::Quic);
}

/// The same over the router's Unix socket, the secured deploy's link within a machine.
#[test]
fn candidate_queries_over_the_unix_socket_are_answered_under_load() {
    candidates_under_load(Link::UnixSocket);
}

#[derive(Clone, Copy, Debug)]
enum Link {
    Quic,
    UnixSocket,
}

fn candidates_under_load(link: Link) {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch(&format!("secure-load-{link:?}"));
    let certs_dir = dir.join("certs");
    certs(&certs_dir, &["router", "learner", "primitive-server", "actor", "tap"]);
    let run_id = "t-secure-load";
    let endpoint = match link {
        Link::Quic => format!("quic/127.0.0.1:{}", free_port()),
        Link::UnixSocket => format!("unixsock-stream/{}", dir.join("router.sock").display()),
    };
    let cfg = |name: &str| certs_dir.join(format!("{name}.json5")).display().to_string();
    let _router = secured_router(&dir, &endpoint, cfg("router"));
    let role = |name: &str, file: &str, args: &[&str]| {
        let mut v: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        v.extend(
            [
                "--run",
                run_id,
                "--mode",
                "client",
                "--connect",
                &endpoint,
                "--zenoh-config",
                &cfg(file),
            ]
            .map(String::from),
        );
        Role::spawn(&dir, name, &v)
    };
    let run = dir.join("run").display().to_string();
    let mut learner = role(
        "learner",
        "learner",
        &["learner", "push", "--cycles", "1000", "--free-run", "--out", &run],
    );
    let mut server = role(
        "primitive-server",
        "primitive-server",
        &["primitive-server", "--primitives-dir", &primitives_dir()],
    );
    let mut actors: Vec<Role> = ["a1", "a2"]
        .map(|id| role(&format!("actor-{id}"), "actor", &["actor", "--id", id, "--envs", "4"]))
        .into();
    for a in &actors {
        assert!(
            wait_until(Duration::from_secs(90), || a
                .stderr()
                .contains("acting with the learner's weights")),
            "an actor never acted: {}",
            a.stderr()
        );
    }
    let tap = rogue(&endpoint, &credentials(&certs_dir, "tap")).expect("the tap's credentials join");
    type ByKey = std::sync::Arc<std::sync::Mutex<std::collections::BTreeMap<String, serde_json::Value>>>;
    let latest = ByKey::default();
    let l = latest.clone();
    let _sub = tap
        .declare_subscriber(format!("qmp/{run_id}/metrics/actor/*"))
        .callback(move |s| {
            if let Ok(v) = serde_json::from_slice::<serde_json::Value>(&s.payload().to_bytes()) {
                l.lock().unwrap().insert(s.key_expr().to_string(), v);
            }
        })
        .wait()
        .unwrap();
    // 30 s of training with both actors querying at every step.
    std::thread::sleep(Duration::from_secs(30));
    let m = latest.lock().unwrap().clone();
    assert_eq!(m.len(), 2, "metrics of both actors: {m:?}");
    for (key, v) in &m {
        let steps = v["env_steps"].as_u64().unwrap_or(0);
        assert!(steps > 10_000, "{key} hardly stepped ({steps})");
        for counter in ["candidate_misses", "steps_without_primitives"] {
            assert_eq!(
                v[counter].as_u64(),
                Some(0),
                "{key}: candidate replies went missing over {link:?} ({counter}; p99 {} ms)",
                v["candidate_p99_ms"]
            );
        }
    }
    // Replies that do not come are counted: the server paused past the timeout.
    let signal = |sig: &str| {
        let ok = Command::new("kill")
            .args([sig, &server.child.id().to_string()])
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "kill {sig} the primitive-server");
    };
    signal("-STOP");
    std::thread::sleep(Duration::from_millis(1500));
    signal("-CONT");
    let missed = |l: &ByKey| {
        let m = l.lock().unwrap();
        m.len() == 2 && m.values().all(|v| v["candidate_misses"].as_u64().unwrap_or(0) > 0)
    };
    assert!(
        wait_until(Duration::from_secs(10), || missed(&latest)),
        "a paused server's lost replies were not counted: {:?}",
        latest.lock().unwrap()
    );
    assert!(server.alive() && learner.alive(), "{}", learner.stderr());
    for a in &mut actors {
        a.kill();
    }
    server.kill();
    learner.kill();
}
