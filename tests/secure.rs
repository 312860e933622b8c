//! A secured run: a router with mutual TLS (certificates from
//! `deploy/certs.sh`), a learner and an actor as its clients, and rogue
//! sessions without the run's credentials, which can neither join nor read
//! nor publish.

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
    certs(&ours, &["router", "learner", "actor"]);
    certs(&theirs, &["actor"]);
    let run_id = "t-secure";
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let cfg = |name: &str| ours.join(format!("{name}.json5")).display().to_string();
    let with_run = |mut v: Vec<String>| {
        v.extend(["--run".into(), run_id.into()]);
        v
    };
    let router = Role::spawn(
        &dir,
        "router",
        &[
            "router".into(),
            "--listen".into(),
            endpoint.clone(),
            "--zenoh-config".into(),
            cfg("router"),
        ],
    );
    assert!(
        wait_until(Duration::from_secs(10), || router.stderr().contains("router ready")),
        "{}",
        router.stderr()
    );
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
    let plain = endpoint.replacen("tls/", "tcp/", 1);
    let other_ca = theirs.join("ca.pem").display().to_string();
    let (other_key, other_pem) = (theirs.join("actor.key"), theirs.join("actor.pem"));
    let attempts = [
        ("plain TCP", plain.as_str(), String::new()),
        (
            "TLS without a client certificate",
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
    // The secured run itself went on all along, untouched.
    let before = cycles(&run);
    assert!(
        wait_until(Duration::from_secs(60), || cycles(&run) > before),
        "{}",
        learner.stderr()
    );
    assert!(actor.alive() && learner.alive(), "{}", actor.stderr());
    assert!(!actor.stderr().contains("refused a message"), "{}", actor.stderr());
    actor.kill();
    learner.kill();
}
