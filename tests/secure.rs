//! A secured run: a router with mutual TLS over Zenoh's QUIC link and access
//! control (certificates and configurations from `deploy/certs.sh`), a
//! learner and an actor as its clients; rogue sessions without the run's credentials, which can neither
//! join nor read nor publish; and certificate holders of one role, which
//! cannot put what only another role may.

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

/// A client session to `endpoint` with `tls` settings (JSON5 or empty);
/// `Err` when it cannot join the router.
fn rogue(endpoint: &str, tls: &str) -> zenoh::Result<zenoh::Session> {
    // Through a file, as the roles read theirs (`--zenoh-config`).
    let file = std::env::temp_dir().join(format!("qmp-secure-{}-{}.json5", std::process::id(), tls.len()));
    let tls = if tls.is_empty() { "{}" } else { tls };
    std::fs::write(&file, format!("{{ transport: {{ link: {{ tls: {tls} }} }} }}")).unwrap();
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
fn without_the_runs_certificates_nobody_joins_reads_or_publishes() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("secure");
    let (ours, theirs) = (dir.join("certs"), dir.join("other-authority"));
    certs(&ours, &["router", "learner", "actor", "tap", "learner-2", "actor-2"]);
    certs(&theirs, &["actor"]);
    let run_id = "t-secure";
    let endpoint = format!("quic/127.0.0.1:{}", free_port());
    let cfg = |name: &str| ours.join(format!("{name}.json5")).display().to_string();
    let with_run = |mut v: Vec<String>| {
        v.extend(["--run".into(), run_id.into()]);
        v
    };
    let _router = secured_router(&dir, &endpoint, cfg("router"));
    let client = |name: &str| {
        vec![
            "--mode".to_string(),
            "client".into(),
            "--connect".into(),
            endpoint.clone(),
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
    learner_args.extend(client("learner"));
    let mut learner = Role::spawn(&dir, "learner", &with_run(learner_args));
    let mut actor_args = vec!["actor".to_string(), "--envs".into(), "2".into()];
    actor_args.extend(client("actor"));
    let mut actor = Role::spawn(&dir, "actor", &with_run(actor_args));
    assert!(
        wait_until(Duration::from_secs(60), || actor
            .stderr()
            .contains("acting with the learner's weights")),
        "the secured actor never acted: {}",
        actor.stderr()
    );

    let ca = ours.join("ca.pem").display().to_string();
    // The same helper with the run's credentials joins and hears the run:
    // the refusals above are the credentials', not the helper's.
    let ours_tls = format!(
        r#"{{ root_ca_certificate: "{ca}", connect_private_key: "{}", connect_certificate: "{}", enable_mtls: true }}"#,
        ours.join("actor.key").display(),
        ours.join("actor.pem").display()
    );
    let member = rogue(&endpoint, &ours_tls).expect("the run's credentials join");
    let (heard, _sub) = listen(&member, run_id);
    assert!(
        wait_until(Duration::from_secs(10), || heard
            .load(std::sync::atomic::Ordering::Relaxed)
            > 0),
        "with the run's certificate the helper hears nothing"
    );
    drop(member);
    let plain = endpoint.replacen("quic/", "tcp/", 1);
    let other_ca = theirs.join("ca.pem").display().to_string();
    let (other_key, other_pem) = (theirs.join("actor.key"), theirs.join("actor.pem"));
    let attempts = [
        ("plain TCP", plain.as_str(), String::new()),
        (
            "QUIC without a client certificate",
            endpoint.as_str(),
            format!(r#"{{ root_ca_certificate: "{ca}" }}"#),
        ),
        (
            "a certificate of another authority",
            endpoint.as_str(),
            format!(
                r#"{{ root_ca_certificate: "{ca}", connect_private_key: "{}", connect_certificate: "{}", enable_mtls: true }}"#,
                other_key.display(),
                other_pem.display()
            ),
        ),
        (
            "another authority's view of the router",
            endpoint.as_str(),
            format!(r#"{{ root_ca_certificate: "{other_ca}" }}"#),
        ),
    ];
    for (what, endpoint, tls) in &attempts {
        match rogue(endpoint, tls) {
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
    access_control(&endpoint, &ours, run_id, &learner);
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

/// The mTLS settings of certificate `name` in `dir`.
fn credentials(dir: &Path, name: &str) -> String {
    format!(
        r#"{{ root_ca_certificate: "{}", connect_private_key: "{}", connect_certificate: "{}", enable_mtls: true }}"#,
        dir.join("ca.pem").display(),
        dir.join(format!("{name}.key")).display(),
        dir.join(format!("{name}.pem")).display()
    )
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

/// Access control within the run's certificate holders: what a role may
/// not put never reaches the role it is for, and the same put under the
/// role that may make it does (so the router's rules, not the topic, stop it).
fn access_control(endpoint: &str, certs: &Path, run: &str, learner: &Role) {
    let tap = rogue(endpoint, &credentials(certs, "tap")).expect("the tap's certificate joins");
    let (latest, _sub) = watch_metrics(&tap, run);
    let bad = |role: &str, key: &str| -> Option<u64> {
        let m = latest.lock().unwrap();
        let v = m.get(role)?;
        Some(v["bad_messages"][key].as_u64().unwrap_or(0))
    };
    assert!(
        wait_until(Duration::from_secs(10), || bad("actor", "x").is_some()
            && bad("learner", "x").is_some()),
        "the tap's certificate hears no metrics"
    );
    let garbage = b"not a qmp message".to_vec();
    let put = |name: &str, topic: &str| {
        let s = rogue(endpoint, &credentials(certs, name)).unwrap_or_else(|e| panic!("{name} joins: {e}"));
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
    let impostor = rogue(endpoint, &credentials(certs, "actor-2")).unwrap();
    let _token = impostor
        .liveliness()
        .declare_token(format!("qmp/{run}/alive/learner/impostor"))
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    for (role, key) in [
        ("actor", "weights/garbage"),
        ("actor", "control/garbage"),
        ("learner", "episodes/garbage"),
    ] {
        assert_eq!(
            bad(role, key),
            Some(0),
            "{key} got through to the {role}: {:?}",
            latest.lock().unwrap()
        );
    }
    assert!(
        !learner.stderr().contains("another learner joined"),
        "an actor's certificate made a learner's token: {}",
        learner.stderr()
    );
    // Allowed, the same bytes: counted by the role they reach.
    held.push(put("learner-2", "weights"));
    held.push(put("learner-2", "control"));
    held.push(put("actor-2", "episodes"));
    for (role, key) in [
        ("actor", "weights/garbage"),
        ("actor", "control/garbage"),
        ("learner", "episodes/garbage"),
    ] {
        assert!(
            wait_until(Duration::from_secs(10), || bad(role, key) == Some(1)),
            "{key} from the role that may put it was not counted by the {role}: {:?}",
            latest.lock().unwrap()
        );
    }
    drop(held);
}

/// Candidate queries through mutual TLS under load: a free-running push
/// learner, a primitive-server and two actors, all over QUIC. Every query
/// is answered within the actors' 200 ms (no candidate miss, no step
/// without primitives). Zenoh's TLS-over-TCP link shares one rustls stream
/// between its reading and writing tasks (eclipse-zenoh/zenoh#2557) and
/// lost replies in this test; its QUIC link reads and writes separate
/// streams. Then the server is paused for a second: the misses it causes
/// are counted, so the check above sees lost replies when there are some.
#[test]
fn candidate_queries_over_quic_are_answered_under_load() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("secure-load");
    let certs_dir = dir.join("certs");
    certs(&certs_dir, &["router", "learner", "primitive-server", "actor", "tap"]);
    let run_id = "t-secure-load";
    let endpoint = format!("quic/127.0.0.1:{}", free_port());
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
    let tap = rogue(&endpoint, &credentials(&certs_dir, "tap")).expect("the tap's certificate joins");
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
                "{key}: candidate replies went missing over QUIC ({counter}; p99 {} ms)",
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
