//! The distributed roles as separate processes on loopback: learning,
//! failures of each role, and bad bytes on every topic.

mod common;

use std::time::{Duration, Instant};

use common::*;

/// `qmp learner` arguments: QMP on reach with the shipped reach primitive,
/// short warm-up and tests, `cycles` cycles into `run`.
fn quick_qmp_reach(dir: &std::path::Path, run: &std::path::Path, cycles: u32) -> Vec<String> {
    let cfg = reach_qmp_config(dir).display().to_string();
    let (run, cycles) = (run.display().to_string(), cycles.to_string());
    [
        "reach",
        "--method",
        "qmp",
        "--config",
        &cfg,
        "--cycles",
        &cycles,
        "--out",
        &run,
        "--set",
        "warmup_steps=1000",
        "--set",
        "test_episodes=20",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn sum(roles: &[&Role], key: &str) -> u64 {
    roles.iter().map(|r| r.last_json()[key].as_u64().unwrap()).sum()
}

#[test]
fn learner_server_and_two_actors_train_reach() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("dist-reach");
    let net = Net::new("t-reach");
    let run = dir.join("run");
    let cfg = reach_qmp_config(&dir);
    let (run_s, cfg_s) = (run.display().to_string(), cfg.display().to_string());
    let mut learner = Role::spawn(
        &dir,
        "learner",
        &net.learner_args(&[
            "reach", "--method", "qmp", "--config", &cfg_s, "--cycles", "2", "--out", &run_s,
        ]),
    );
    let server = Role::spawn(&dir, "server", &net.server_args());
    assert!(wait_until(Duration::from_secs(20), || server
        .stderr()
        .contains("primitive-server ready")));
    let mut a0 = Role::spawn(&dir, "a0", &net.actor_args("a0", 4));
    let mut a1 = Role::spawn(&dir, "a1", &net.actor_args("a1", 4));
    // Actors run test episodes when asked (here by a tap), with their current weights.
    assert!(
        wait_until(Duration::from_secs(120), || cycles(&run) >= 1),
        "{}",
        learner.stderr()
    );
    let mut tap = Role::spawn(&dir, "tap", &net.tap_args(&["--test", "20", "--count", "2"]));
    tap.join(Duration::from_secs(60));
    let answers: Vec<serde_json::Value> = tap.stdout().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(answers.len(), 2, "{}", tap.stdout());
    for a in &answers {
        assert_eq!(a["episodes"], 20);
        assert!(a["success_rate"].as_f64().unwrap() >= 0.8, "{a}");
    }
    learner.join(Duration::from_secs(240));
    a0.join(Duration::from_secs(10));
    a1.join(Duration::from_secs(10));
    let rows = progress(&run);
    assert_eq!(rows.len(), 2);
    let last = rows.last().unwrap();
    assert!(last["success_rate"] >= 0.9, "success {}", last["success_rate"]);
    // The primitive-server's candidates were executed, not just asked for.
    assert!(rows.iter().any(|r| r["share_reach/goal"] > 0.0), "{rows:?}");
    // In a clean run every published episode arrives.
    let received = learner.last_json()["received"].as_u64().unwrap();
    assert_eq!(sum(&[&a0, &a1], "published"), received);
    assert_eq!(sum(&[&a0, &a1], "steps_without_primitives"), 0);
}

#[test]
fn an_actor_with_its_own_primitives_needs_no_server() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("dist-local-primitives");
    let net = Net::new("t-local");
    let run = dir.join("run");
    let mut learner = Role::spawn(&dir, "learner", &net.learner_args(&quick_qmp_reach(&dir, &run, 1)));
    let mut args = net.actor_args("a0", 4);
    args.extend(["--primitives-dir".to_string(), primitives_dir()]);
    let mut a0 = Role::spawn(&dir, "a0", &args);
    learner.join(Duration::from_secs(240));
    a0.join(Duration::from_secs(10));
    assert!(
        a0.stderr().contains("candidates answered in this process"),
        "{}",
        a0.stderr()
    );
    let rows = progress(&run);
    assert_eq!(rows.len(), 1, "{}", learner.stderr());
    // The primitives' actions were executed, with no primitive-server in the run.
    assert!(rows[0]["share_reach/goal"] > 0.0, "{rows:?}");
    let m = a0.last_json();
    assert_eq!(m["steps_without_primitives"], 0, "{m}");
    assert_eq!(m["candidate_misses"], 0, "{m}");

    // A directory without the primitives the learner names is refused at the start.
    let empty = dir.join("none");
    std::fs::create_dir_all(&empty).unwrap();
    let mut args = net.actor_args("a1", 1);
    args.extend(["--primitives-dir".to_string(), empty.display().to_string()]);
    let mut bad = Role::spawn(&dir, "a1", &args);
    assert!(wait_until(Duration::from_secs(30), || !bad.alive()), "still running");
    assert!(
        bad.stderr().contains("no exported primitives there"),
        "{}",
        bad.stderr()
    );
}

/// QMP-TD3 trains distributed (the switch ranks with TD3's first critic),
/// and the TD3 policy it makes exports as a primitive that a
/// primitive-server serves to another run.
#[test]
fn a_td3_run_trains_distributed_and_serves_as_a_primitive() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("dist-td3");
    let net = Net::new("t-td3");
    let run = dir.join("run");
    let mut args = net.learner_args(&quick_qmp_reach(&dir, &run, 1));
    args.extend(["--set".to_string(), "agent=td3".to_string()]);
    let mut learner = Role::spawn(&dir, "learner", &args);
    let mut server = Role::spawn(&dir, "server", &net.server_args());
    let mut a0 = Role::spawn(&dir, "a0", &net.actor_args("a0", 4));
    learner.join(Duration::from_secs(240));
    a0.join(Duration::from_secs(10));
    server.kill();
    let rows = progress(&run);
    assert_eq!(rows.len(), 1, "{}", learner.stderr());
    assert!(rows[0]["share_reach/goal"] > 0.0, "{rows:?}");
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(config.contains("agent = \"td3\""), "{config}");

    let prims = dir.join("prims");
    let exported = prims.join("td3reach");
    let mut export = Role::spawn(
        &dir,
        "export",
        &[
            "export-primitive".to_string(),
            run.display().to_string(),
            "--out".to_string(),
            exported.display().to_string(),
        ],
    );
    export.join(Duration::from_secs(120));
    assert!(exported.join("policy.json").exists(), "{}", export.stderr());

    let net = Net::new("t-td3-prim");
    let cfg = dir.join("td3-prim.toml");
    std::fs::write(
        &cfg,
        "[qmp]\n[[qmp.primitives]]\nname = \"td3reach\"\nobjectives = [\"goal\"]\n[qmp.objectives.goal]\nfrom = \"goal\"\n",
    )
    .unwrap();
    let run2 = dir.join("run2");
    let (cfg_s, run2_s) = (cfg.display().to_string(), run2.display().to_string());
    let rest = [
        "reach",
        "--method",
        "qmp",
        "--config",
        &cfg_s,
        "--cycles",
        "1",
        "--out",
        &run2_s,
        "--set",
        "warmup_steps=1000",
        "--set",
        "test_episodes=20",
    ];
    let mut learner = Role::spawn(&dir, "learner2", &net.learner_args(&rest));
    let mut server_args = net.server_args();
    server_args[2] = prims.display().to_string();
    let mut server = Role::spawn(&dir, "server2", &server_args);
    // The actor starts once the server serves the TD3 primitive, so that
    // every one of its steps can have the primitive's candidate.
    assert!(wait_until(Duration::from_secs(20), || server
        .stderr()
        .contains("primitive-server ready")));
    let mut a1 = Role::spawn(&dir, "a1", &net.actor_args("a1", 4));
    learner.join(Duration::from_secs(240));
    a1.join(Duration::from_secs(10));
    server.kill();
    let rows = progress(&run2);
    assert_eq!(rows.len(), 1, "{}", learner.stderr());
    assert!(rows[0]["share_td3reach/goal"] > 0.0, "{rows:?}");
    assert_eq!(a1.last_json()["steps_without_primitives"], 0);
}

#[test]
fn actors_and_the_learner_survive_each_others_restarts() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("dist-restart");
    let net = Net::new("t-restart");
    let run = dir.join("run");
    let run_s = run.display().to_string();
    let fast = ["--set", "warmup_steps=1000", "--set", "test_episodes=20"];
    let mut args = vec!["reach", "--method", "her", "--cycles", "5", "--out", &run_s];
    args.extend(fast);
    let mut learner = Role::spawn(&dir, "learner", &net.learner_args(&args));
    let mut a0 = Role::spawn(&dir, "a0", &net.actor_args("a0", 2));
    let mut a1 = Role::spawn(&dir, "a1-first", &net.actor_args("a1", 2));
    assert!(
        wait_until(Duration::from_secs(120), || cycles(&run) >= 1),
        "{}",
        learner.stderr()
    );

    // Kill one actor: training goes on with the other.
    a1.kill();
    let c = cycles(&run);
    assert!(
        wait_until(Duration::from_secs(120), || cycles(&run) > c),
        "{}",
        learner.stderr()
    );
    // A restarted actor acts with the current weights within a second of joining.
    let mut a1 = Role::spawn(&dir, "a1", &net.actor_args("a1", 2));
    assert!(wait_until(Duration::from_secs(20), || a1
        .stderr()
        .contains("acting with the learner's weights")));

    // Kill the learner; resume it: cycle numbers continue, actors carry on.
    let c = cycles(&run);
    learner.kill();
    std::thread::sleep(Duration::from_millis(500));
    assert!(a0.alive() && a1.alive());
    let resume = ["--resume", &run_s, "--cycles", "5"];
    let mut learner = Role::spawn(&dir, "learner-resumed", &net.learner_args(&resume));
    learner.join(Duration::from_secs(300));
    a0.join(Duration::from_secs(10));
    a1.join(Duration::from_secs(10));
    let numbers: Vec<u64> = progress(&run).iter().map(|r| r["cycle"] as u64).collect();
    assert_eq!(numbers, vec![1, 2, 3, 4, 5], "resumed from cycle {c}");
    assert!(learner.last_json()["received"].as_u64().unwrap() > 0);
    let first = a1.last_json()["first_weights_s"].as_f64().unwrap();
    assert!(first <= 1.0, "restarted actor waited {first} s for weights");
}

#[test]
fn actors_act_without_primitives_while_the_server_is_down() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("dist-server");
    let net = Net::new("t-server");
    let run = dir.join("run");
    let mut learner = Role::spawn(&dir, "learner", &net.learner_args(&quick_qmp_reach(&dir, &run, 3)));
    let mut server = Role::spawn(&dir, "server", &net.server_args());
    let mut a0 = Role::spawn(&dir, "a0", &net.actor_args("a0", 2));
    assert!(
        wait_until(Duration::from_secs(120), || cycles(&run) >= 1),
        "{}",
        learner.stderr()
    );
    server.kill();
    assert!(
        wait_until(Duration::from_secs(20), || a0
            .stderr()
            .contains("acting with the actor and random candidates")),
        "{}",
        a0.stderr()
    );
    let c = cycles(&run);
    assert!(
        wait_until(Duration::from_secs(120), || cycles(&run) > c),
        "{}",
        learner.stderr()
    );
    let _server = Role::spawn(&dir, "server-again", &net.server_args());
    assert!(
        wait_until(Duration::from_secs(20), || a0.stderr().contains("primitives are back")),
        "{}",
        a0.stderr()
    );
    learner.join(Duration::from_secs(240));
    a0.join(Duration::from_secs(10));
    assert!(a0.last_json()["steps_without_primitives"].as_u64().unwrap() > 0);
    let rows = progress(&run);
    assert_eq!(rows.len(), 3);
    assert!(rows.last().unwrap()["share_reach/goal"] > 0.0, "{rows:?}");
}

/// G-HGG across processes: the learner plans each cycle's goals from its
/// replay and sends the plan with the weights; the actor's episodes follow
/// it, and the progress table has the curriculum's distance per cycle.
#[test]
fn actors_follow_the_learners_g_hgg_goal_plan() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("dist-g-hgg");
    let net = Net::new("t-g-hgg");
    let run = dir.join("run");
    let args: Vec<String> = [
        "pick-obstacle",
        "--method",
        "g-hgg",
        "--cycles",
        "3",
        "--out",
        &run.display().to_string(),
        "--set",
        "warmup_steps=240",
        "--set",
        "episodes_per_cycle=4",
        "--set",
        "batches_per_episode=2",
        "--set",
        "test_episodes=4",
        "--set",
        "hidden=[32, 32]",
        "--set",
        "batch_size=16",
    ]
    .map(String::from)
    .to_vec();
    let mut learner = Role::spawn(&dir, "learner", &net.learner_args(&args));
    let mut a0 = Role::spawn(&dir, "a0", &net.actor_args("a0", 2));
    learner.join(Duration::from_secs(240));
    a0.join(Duration::from_secs(10));
    let rows = progress(&run);
    assert_eq!(rows.len(), 3, "{}", learner.stderr());
    for r in &rows {
        let d = r.get("goal_distance").copied().unwrap_or(f64::NAN);
        assert!((0.0..1.0).contains(&d), "goal distance {d} in {rows:?}");
    }
    let planned = a0.last_json()["planned_episodes"].as_u64().unwrap();
    let published = a0.last_json()["published"].as_u64().unwrap();
    assert!(planned > 0 && planned <= published, "planned {planned} of {published}");
}

/// Puts `bytes` on `key` from an outside Zenoh client.
fn put(session: &zenoh::Session, key: &str, bytes: Vec<u8>) {
    use zenoh::Wait;
    // Block, not the default Drop: the oversized payloads must be delivered.
    session
        .put(key, bytes)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .unwrap();
}

/// Encoded weights of learner `id` (process `learner`) for a HER reach run,
/// acting with the bytes `policy`.
fn reach_weights(id: &str, learner: u64, version: u64, policy: Vec<u8>) -> Vec<u8> {
    qmp_proto::encode(&qmp_proto::Weights {
        learner_id: id.into(),
        learner,
        version,
        warmup: false,
        run: qmp_proto::RunInfo {
            task: "reach".into(),
            method: qmp_proto::Method::Her,
            config_toml: String::new(),
            primitives: vec![],
        },
        acting: policy,
        online_actor: None,
        plan: None,
    })
}

/// A well-formed reach episode of actor `actor`, sequence number `seq`.
fn reach_episode(actor: &str, seq: u64) -> qmp_proto::EpisodeMsg {
    let len = 50;
    let mut e = qmp_proto::Episode::with_capacity(10, 3, 4, len);
    (e.obs, e.achieved, e.goal, e.actions, e.len) = (
        vec![0.1; (len + 1) * 10],
        vec![0.2; (len + 1) * 3],
        vec![0.3; 3],
        vec![0.0; len * 4],
        len,
    );
    qmp_proto::EpisodeMsg {
        task: "reach".into(),
        incarnation: 7,
        actor: actor.into(),
        seq,
        policy_version: 0,
        source_names: vec!["actor".into()],
        episode: e,
    }
}

/// Messages that decode but do not fit the run, one of each kind per
/// topic, are refused and counted; the learner goes on training and the
/// actor goes on acting with its weights; episodes of an actor that never
/// arrived are counted lost, those that came twice duplicate.
fn put_unfit_messages(session: &zenoh::Session, keys: &qmp_proto::Keys) {
    let spoilt = |f: &dyn Fn(&mut qmp_proto::EpisodeMsg)| {
        let mut m = reach_episode("rogue", 0);
        f(&mut m);
        qmp_proto::encode(&m)
    };
    for bytes in [
        spoilt(&|m| m.task = "push".into()),
        spoilt(&|m| {
            let e = &mut m.episode;
            (e.obs_dim, e.obs) = (11, vec![0.0; (e.len + 1) * 11]);
        }),
        spoilt(&|m| m.episode.obs[17] = f32::NAN),
        spoilt(&|m| {
            let e = &mut m.episode;
            (e.len, e.obs, e.achieved, e.actions) = (51, vec![0.0; 520], vec![0.0; 156], vec![0.0; 204]);
        }),
        spoilt(&|m| m.episode.actions[3] = 7.0),
    ] {
        put(session, &keys.episodes(), bytes);
    }
    // Actor "ghost" publishes 0..=9 but 3, 4 and 7 never arrive; 6 comes twice.
    for seq in [0, 1, 2, 5, 6, 6, 8, 9] {
        put(
            session,
            &keys.episodes(),
            qmp_proto::encode(&reach_episode("ghost", seq)),
        );
    }
    // Weights in a valid envelope whose networks are not the run's: files
    // that do not parse, and a reach primitive (other widths than the task's).
    let primitive = std::fs::read(format!("{}/reach/policy.safetensors", primitives_dir())).unwrap();
    for (policy, version) in [(b"not safetensors".to_vec(), u64::MAX - 1), (primitive, u64::MAX)] {
        put(session, &keys.weights(), reach_weights("learner", 99, version, policy));
        // The actor keeps only the latest weights between its batches.
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// Weights and control from a learner that is not the one the actors
/// follow (which is alive): refused, counted; the actor neither switches
/// nor stops.
fn put_foreign_learner_messages(session: &zenoh::Session, keys: &qmp_proto::Keys) {
    put(
        session,
        &keys.weights(),
        reach_weights("rogue-learner", 5, u64::MAX, vec![]),
    );
    let stop = qmp_proto::ControlMsg {
        learner_id: "rogue-learner".into(),
        learner: 5,
        control: qmp_proto::Control::Stop {
            reason: "taken over".into(),
        },
    };
    put(session, &keys.control(), qmp_proto::encode(&stop));
}

#[test]
fn bad_bytes_on_every_topic_are_counted_and_nothing_else_is_lost() {
    use qmp_proto::{Control, LearnerStatus, Message};
    use zenoh::Wait;
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("dist-bad");
    let net = Net::new("t-bad");
    let run = dir.join("run");
    let mut learner = Role::spawn(&dir, "learner", &net.learner_args(&quick_qmp_reach(&dir, &run, 2)));
    let mut server = Role::spawn(&dir, "server", &net.server_args());
    let mut a0 = Role::spawn(&dir, "a0", &net.actor_args("a0", 2));
    assert!(wait_until(Duration::from_secs(30), || a0
        .stderr()
        .contains("acting with the learner's weights")));

    let session = peer_session(&[&net.learner, &net.server]);
    std::thread::sleep(Duration::from_millis(1500));
    let keys = qmp_proto::Keys::new(&net.run).unwrap();
    // Per topic: garbage, a valid message cut short, one of another
    // protocol version, one over the size limit.
    let bads = |valid: Vec<u8>, max: usize| -> Vec<Vec<u8>> {
        let mut versioned = valid.clone();
        versioned[2] = 0xee;
        vec![
            b"\x00\x01garbage".to_vec(),
            valid[..valid.len() - 1].to_vec(),
            versioned,
            vec![b'Q'; max + 1],
        ]
    };
    let mut ep = qmp_proto::Episode::with_capacity(1, 3, 4, 1);
    (ep.obs, ep.achieved, ep.goal, ep.actions, ep.len) = (vec![0.0; 2], vec![0.0; 6], vec![0.0; 3], vec![0.0; 4], 1);
    let episode = qmp_proto::encode(&qmp_proto::EpisodeMsg {
        task: "reach".into(),
        incarnation: 0,
        actor: "x".into(),
        seq: 0,
        policy_version: 0,
        source_names: vec![],
        episode: ep,
    });
    let weights = reach_weights("learner", 1, 0, vec![]);
    let control = qmp_proto::encode(&qmp_proto::ControlMsg {
        learner_id: "learner".into(),
        learner: 1,
        control: Control::Status(LearnerStatus::default()),
    });
    let request = qmp_proto::encode(&qmp_proto::CandidateRequest {
        task: "reach".into(),
        obs_dim: 10,
        queries: vec![],
    });
    for b in bads(episode, qmp_proto::EpisodeMsg::MAX_BYTES) {
        put(&session, &keys.episodes(), b);
    }
    put(&session, &keys.episodes(), control.clone()); // wrong kind
    for b in bads(weights, qmp_proto::Weights::MAX_BYTES) {
        put(&session, &keys.weights(), b);
    }
    for b in bads(control, qmp_proto::ControlMsg::MAX_BYTES) {
        put(&session, &keys.control(), b);
    }
    let started = Instant::now();
    for b in bads(request, qmp_proto::CandidateRequest::MAX_BYTES) {
        let replies = session
            .get(keys.candidates(qmp_proto::DEFAULT_SITE))
            .payload(b)
            .timeout(Duration::from_secs(5))
            .wait()
            .unwrap();
        let reply = replies.recv().expect("the server answers a bad request");
        let bytes = reply.result().unwrap().payload().to_bytes().into_owned();
        let answer = qmp_proto::decode::<qmp_proto::CandidateReply>(&bytes).unwrap();
        assert!(answer.actions.is_err());
    }
    assert!(started.elapsed() < Duration::from_secs(5));
    put(&session, &keys.metrics("learner", "fake"), b"{not json".to_vec());
    put_unfit_messages(&session, &keys);
    put_foreign_learner_messages(&session, &keys);
    // A second learner for the same run is refused while the first lives.
    let second_out = dir.join("second").display().to_string();
    let second_listen = format!("tcp/127.0.0.1:{}", free_port());
    let mut second = Role::spawn(
        &dir,
        "second-learner",
        &[
            "learner",
            "reach",
            "--out",
            &second_out,
            "--run",
            &net.run,
            "--id",
            "learner2",
            "--listen",
            &second_listen,
            "--connect",
            &net.learner,
        ]
        .map(String::from),
    );
    assert!(
        wait_until(Duration::from_secs(20), || !second.alive()),
        "the second learner runs"
    );
    assert!(
        second.stderr().contains(&format!(
            "learner `learner` is alive in run `{}`: a run has one learner",
            net.run
        )),
        "{}",
        second.stderr()
    );

    learner.join(Duration::from_secs(240));
    a0.join(Duration::from_secs(10));
    let lj = learner.last_json();
    let lbad = &lj["bad_messages"];
    for r in ["garbage", "truncated", "wrong_version", "oversized", "wrong_kind"] {
        assert_eq!(lbad[format!("episodes/{r}")], 1, "learner {lbad}");
    }
    for r in ["wrong_task", "wrong_widths", "not_finite", "wrong_length", "unfit"] {
        assert_eq!(lbad[format!("episodes/{r}")], 1, "learner {lbad}");
    }
    assert_eq!(lj["lost_episodes"]["ghost"], 3, "{lj}");
    assert_eq!(lj["duplicate_episodes"]["ghost"], 1, "{lj}");
    assert_eq!(lj["received_by_actor"]["ghost"], 7, "{lj}");
    let abad = &a0.last_json()["bad_messages"];
    for t in ["weights", "control"] {
        for r in ["garbage", "truncated", "wrong_version", "oversized"] {
            assert_eq!(abad[format!("{t}/{r}")], 1, "actor {abad}");
        }
    }
    assert!(abad["weights/unfit"].as_u64() >= Some(1), "actor {abad}");
    assert_eq!(abad["weights/foreign_learner"], 1, "actor {abad}");
    assert_eq!(abad["control/foreign_learner"], 1, "actor {abad}");
    assert!(server.alive(), "the server survived bad requests");
    server.kill();
    assert!(
        server.stderr().matches("refused a message").count() >= 4,
        "{}",
        server.stderr()
    );
    // Nothing else was lost: the run finished and every episode arrived.
    assert_eq!(progress(&run).len(), 2);
    assert_eq!(a0.last_json()["published"], lj["received_by_actor"]["a0"]);
}

/// Resident memory of a process, MB.
fn rss_mb(pid: u32) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(0.0, |kb| kb / 1024.0)
}

/// 10,000 messages a second for 30 s at the learner's episode topic
/// (garbage, and well-formed episodes of another task): the learner counts
/// them, its memory stays within 64 MB of where it was, and it trains on.
#[test]
fn a_flood_of_bad_episodes_is_counted_and_the_learner_trains_on() {
    use zenoh::Wait;
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("dist-flood");
    let net = Net::new("t-flood");
    let run = dir.join("run");
    let run_s = run.display().to_string();
    let args = [
        "reach",
        "--method",
        "her",
        "--cycles",
        "1000",
        "--out",
        &run_s,
        "--set",
        "warmup_steps=1000",
        "--set",
        "test_episodes=10",
        "--set",
        "batches_per_episode=5",
    ];
    let learner = Role::spawn(&dir, "learner", &net.learner_args(&args));
    let _a0 = Role::spawn(&dir, "a0", &net.actor_args("a0", 2));
    assert!(
        wait_until(Duration::from_secs(120), || cycles(&run) >= 1),
        "{}",
        learner.stderr()
    );

    let session = peer_session(&[&net.learner]);
    let keys = qmp_proto::Keys::new(&net.run).unwrap();
    let latest = std::sync::Arc::new(std::sync::Mutex::new(serde_json::Value::Null));
    let l = latest.clone();
    let _metrics = session
        .declare_subscriber(keys.metrics("learner", "learner"))
        .callback(move |s| {
            if let Ok(v) = serde_json::from_slice(&s.payload().to_bytes()) {
                *l.lock().unwrap() = v;
            }
        })
        .wait()
        .unwrap();
    let flood = session
        .declare_publisher(keys.episodes())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1000));

    let pid = learner.child.id();
    let (rss_before, cycles_before) = (rss_mb(pid), cycles(&run));
    let mut unfit = reach_episode("flood", 0);
    unfit.task = "push".into();
    let unfit = qmp_proto::encode(&unfit);
    let garbage: Vec<u8> = (0..200u32).map(|i| (i * 37 % 251) as u8).collect();
    let (start, mut sent, mut rss_peak) = (Instant::now(), 0u64, rss_before);
    while start.elapsed() < Duration::from_secs(30) {
        // 100 every 10 ms: 10,000 a second.
        for i in 0..100 {
            let bytes = if i % 10 == 0 { unfit.clone() } else { garbage.clone() };
            flood.put(bytes).wait().unwrap();
            sent += 1;
        }
        let due = start + Duration::from_millis(10 * sent / 100);
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
        if sent % 10_000 == 0 {
            rss_peak = rss_peak.max(rss_mb(pid));
        }
    }
    let rate = sent as f64 / start.elapsed().as_secs_f64();
    assert!(rate > 9_000.0, "sent {sent} in {:?}", start.elapsed());
    // It trains on: cycles during the flood and after it.
    let cycles_after_flood = cycles(&run);
    assert!(
        wait_until(Duration::from_secs(60), || cycles(&run) > cycles_after_flood),
        "{}",
        learner.stderr()
    );
    assert!(cycles_after_flood > cycles_before, "no cycle during the flood");
    let counted = |m: &serde_json::Value| {
        let bad = &m["bad_messages"];
        bad["episodes/garbage"].as_u64().unwrap_or(0) + bad["episodes/wrong_task"].as_u64().unwrap_or(0)
    };
    assert!(
        wait_until(Duration::from_secs(10), || counted(&latest.lock().unwrap())
            >= sent * 99 / 100),
        "sent {sent}, counted {}",
        latest.lock().unwrap()["bad_messages"]
    );
    assert!(
        rss_peak - rss_before < 64.0,
        "the learner's memory went from {rss_before:.0} MB to {rss_peak:.0} MB"
    );
    // The log says it once per kind, not 300,000 times.
    assert_eq!(
        learner.stderr().matches("refused a message").count(),
        2,
        "{}",
        learner.stderr()
    );
    eprintln!(
        "flood: {sent} messages at {rate:.0}/s; learner RSS {rss_before:.0} -> at most {rss_peak:.0} MB; cycles {cycles_before} -> {cycles_after_flood}"
    );
}
