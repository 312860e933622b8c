//! `qmp-bench fuzz`: a mutation fuzzer over every decoder and validator a
//! message from the network meets, seeded by a committed corpus
//! (`crates/bench/fuzz-corpus/`, rewritten by `--write-corpus`).
//!
//! Each input is a corpus file mutated a few times (bit flips, interesting
//! bytes and integers, cuts, insertions, repeats, splices with another
//! file). It goes to the targets of its file's prefix:
//!
//! | prefix | targets |
//! |---|---|
//! | `episode` | `decode::<EpisodeMsg>`, then the learner's check against each task ([`RunShape::episode`]) |
//! | `weights` | `decode::<Weights>`, then both safetensors files as an actor parses them |
//! | `policy` | a safetensors policy file, as actors and the primitive-server parse them |
//! | `request` | `decode::<CandidateRequest>`, then the primitive-server's answer |
//! | `reply`, `control`, `test` | their decoders (`test`: a tap's test request) |
//! | `metrics` | the tap's page, as a metrics message of each role |
//! | `progress` | the tap's parse of the learner's progress reply |
//!
//! A crash is a panic in any target; the fuzzer catches it, keeps going
//! and reports the input (hex, first bytes) and the panic message.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use qmp_learner::checkpoint::RunEnv;
use qmp_nets::{Activation, InputNormalizer, Mlp, Policy, PolicyMeta, SavedPolicy};
use qmp_proto::{CandidateReply, CandidateRequest, Control, ControlMsg, EpisodeMsg, Weights};
use qmp_sim::Task;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Where the committed corpus lives.
pub const CORPUS: &str = "crates/bench/fuzz-corpus";

/// Runs `inputs` mutated inputs from the corpus in `dir`; prints one JSON
/// line with what was tried and every crash, and fails if there was one.
pub fn run(dir: &Path, inputs: u64, seed: u64, primitives: &Path) -> Result<()> {
    let report = fuzz(dir, inputs, seed, primitives)?;
    println!("{}", report.json);
    anyhow::ensure!(report.crashes == 0, "{} inputs crashed a target", report.crashes);
    Ok(())
}

/// What a pass found.
pub struct Report {
    /// Inputs that made a target panic.
    pub crashes: u64,
    /// The JSON line printed.
    pub json: serde_json::Value,
}

/// The fuzzing pass itself.
pub fn fuzz(dir: &Path, inputs: u64, seed: u64, primitives: &Path) -> Result<Report> {
    let corpus = read_corpus(dir)?;
    let library = qmp_primitive_server::PrimitiveLibrary::load_all(primitives)
        .with_context(|| format!("loading primitives from {}", primitives.display()))?;
    let targets = Targets { library };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // A target's panic is caught and counted; its default report would
    // print a backtrace per input.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let start = Instant::now();
    let (mut crashes, mut examples) = (0u64, Vec::new());
    // Per target: inputs tried, and those that got past the first decoder.
    let mut per_prefix: std::collections::BTreeMap<String, [u64; 2]> = std::collections::BTreeMap::new();
    for _ in 0..inputs {
        let (name, bytes) = &corpus[rng.random_range(0..corpus.len())];
        let other = &corpus[rng.random_range(0..corpus.len())].1;
        let input = mutate(bytes, other, &mut rng);
        let prefix = name.split('-').next().unwrap_or("");
        let counts = per_prefix.entry(prefix.to_string()).or_default();
        counts[0] += 1;
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| targets.feed(prefix, &input)));
        if outcome.as_ref().is_ok_and(|&decoded| decoded) {
            counts[1] += 1;
        }
        if let Err(panic) = outcome {
            crashes += 1;
            if examples.len() < 5 {
                let why = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                let head: String = input.iter().take(64).map(|b| format!("{b:02x}")).collect();
                examples.push(serde_json::json!({"file": name, "panic": why, "len": input.len(), "head": head}));
            }
        }
    }
    std::panic::set_hook(hook);
    let json = serde_json::json!({
        "bench": "fuzz",
        "inputs": inputs,
        "crashes": crashes,
        "seconds": (start.elapsed().as_secs_f64() * 10.0).round() / 10.0,
        "corpus_files": corpus.len(),
        "inputs_by_target_tried_and_decoded": per_prefix,
        "crash_examples": examples,
    });
    Ok(Report { crashes, json })
}

fn read_corpus(dir: &Path) -> Result<Vec<(String, Vec<u8>)>> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading the corpus {}", dir.display()))? {
        let path = entry?.path();
        if path.extension().is_some_and(|e| e == "bin") {
            let name = path.file_stem().unwrap_or_default().to_string_lossy().into_owned();
            files.push((name, std::fs::read(&path)?));
        }
    }
    files.sort();
    anyhow::ensure!(
        !files.is_empty(),
        "no *.bin files in {}: `qmp-bench fuzz --write-corpus`",
        dir.display()
    );
    Ok(files)
}

struct Targets {
    library: qmp_primitive_server::PrimitiveLibrary,
}

impl Targets {
    /// Every target of `prefix`; their results do not matter, only that
    /// they return. `true` when the input got past the first decoder (it
    /// reached the checks behind it).
    fn feed(&self, prefix: &str, input: &[u8]) -> bool {
        match prefix {
            "episode" => qmp_proto::decode::<EpisodeMsg>(input).is_ok_and(|m| {
                for task in Task::ALL {
                    let _ = qmp_learner::net::run_shape(&RunEnv::Fetch(task)).episode(&m);
                }
                true
            }),
            "weights" => qmp_proto::decode::<Weights>(input).is_ok_and(|w| {
                let _ = SavedPolicy::from_bytes(&w.acting, "weights.acting");
                if let Some(online) = &w.online_actor {
                    let _ = SavedPolicy::from_bytes(online, "weights.online_actor");
                }
                let _ = w
                    .run
                    .task
                    .parse::<Task>()
                    .map(|t| qmp_learner::net::run_shape(&RunEnv::Fetch(t)).run_info(&w.run));
                true
            }),
            "policy" => SavedPolicy::from_bytes(input, "policy").is_ok_and(|p| {
                // A policy that parses must act on inputs of its widths.
                let (o, g) = (vec![0.5; p.meta.obs_dim], vec![0.1; p.meta.goal_dim]);
                let _ = p.policy.act(&o, &g);
                true
            }),
            "request" => qmp_proto::decode::<CandidateRequest>(input).is_ok_and(|r| {
                let _ = self.library.answer(&r);
                true
            }),
            "reply" => qmp_proto::decode::<CandidateReply>(input).is_ok(),
            "control" => qmp_proto::decode::<ControlMsg>(input).is_ok(),
            "test" => qmp_proto::decode::<Control>(input).is_ok(),
            "metrics" => {
                let mut board = qmp_tap::board::Board::default();
                let now = Instant::now();
                for role in ["learner", "actor", "primitive-server", "other"] {
                    board.metrics(&format!("qmp/f/metrics/{role}/x"), input, now);
                }
                let _ = board.runs_json(now);
                board
                    .state_json("f", now)
                    .is_some_and(|s| !s["actors"].as_array().is_none_or(Vec::is_empty))
            }
            "progress" => serde_json::from_slice::<qmp_proto::ProgressReply>(input).is_ok_and(|p| {
                let mut board = qmp_tap::board::Board::default();
                board.progress("f", &p, Instant::now());
                if let Some(r) = board.run("f") {
                    let _ = qmp_tap::http::success_chart("f", r).to_svg();
                    let _ = qmp_tap::http::shares_chart("f", r).to_svg();
                }
                true
            }),
            _ => false,
        }
    }
}

/// `bytes` changed one to four times.
fn mutate(bytes: &[u8], other: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    const BYTES: [u8; 8] = [0x00, 0x01, 0x7f, 0x80, 0xfb, 0xfc, 0xfd, 0xff];
    const WORDS: [u64; 6] = [0, 1, u32::MAX as u64, u64::MAX, 1 << 31, 0x7fc0_0000]; // 0x7fc00000: f32 NaN
    let mut v = bytes.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        let at = |rng: &mut ChaCha8Rng, len: usize| rng.random_range(0..len.max(1));
        match rng.random_range(0..8) {
            0 if !v.is_empty() => {
                let i = at(rng, v.len());
                v[i] ^= 1 << rng.random_range(0..8);
            }
            1 if !v.is_empty() => {
                let i = at(rng, v.len());
                v[i] = BYTES[rng.random_range(0..BYTES.len())];
            }
            2 if v.len() >= 8 => {
                let i = rng.random_range(0..=v.len() - 8);
                let w = WORDS[rng.random_range(0..WORDS.len())].to_le_bytes();
                let n = [1, 2, 4, 8][rng.random_range(0..4)];
                v[i..i + n].copy_from_slice(&w[..n]);
            }
            3 => {
                let n = at(rng, v.len());
                v.truncate(n);
            }
            4 => {
                let i = at(rng, v.len()).min(v.len());
                let n = rng.random_range(1..=16);
                let fresh: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                v.splice(i..i, fresh);
            }
            5 if !v.is_empty() => {
                let (i, n) = (at(rng, v.len()), rng.random_range(1..=64));
                let chunk: Vec<u8> = v[i..(i + n).min(v.len())].to_vec();
                let j = at(rng, v.len()).min(v.len());
                v.splice(j..j, chunk);
            }
            6 if !other.is_empty() => {
                let (i, j) = (at(rng, v.len()).min(v.len()), at(rng, other.len()));
                v.truncate(i);
                v.extend_from_slice(&other[j..]);
            }
            _ if !v.is_empty() => {
                let i = at(rng, v.len());
                v.remove(i);
            }
            _ => v.push(rng.random()),
        }
    }
    v
}

/// Writes the seed inputs: one valid message (or file) per target, small.
pub fn write_corpus(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)?;
    let write = |name: &str, bytes: &[u8]| -> Result<()> {
        std::fs::write(dir.join(format!("{name}.bin")), bytes).with_context(|| format!("writing {name}.bin"))
    };
    for (task, len) in [(Task::Reach, 3), (Task::Push, 5)] {
        write(
            &format!("episode-{}", task.name()),
            &qmp_proto::encode(&episode(task, len)),
        )?;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let small = small_policy(Task::Reach, &mut rng)?;
    let policy = small.to_bytes()?;
    write("policy-reach", &policy)?;
    let weights = Weights {
        learner_id: "learner".into(),
        learner: 1,
        version: 20,
        warmup: false,
        run: qmp_proto::RunInfo {
            task: "reach".into(),
            method: qmp_proto::Method::Her,
            config_toml: "random_eps = 0.3\nnoise_eps = 0.2\n".into(),
            primitives: vec![],
        },
        acting: small.to_bytes_as(qmp_nets::Precision::F16)?,
        online_actor: Some(policy),
        plan: Some(qmp_proto::GoalPlan {
            cycle: 3,
            seeds: vec![11, 12],
            goals: vec![[1.3, 0.75, 0.42], [1.25, 0.6, 0.45]],
        }),
    };
    write("weights-reach", &qmp_proto::encode(&weights))?;
    let spec = Task::Push.spec();
    let request = CandidateRequest {
        task: "push".into(),
        obs_dim: spec.obs_dim as u32,
        queries: vec![qmp_proto::PrimitiveQuery {
            primitive: "reach".into(),
            obs: vec![0.1; 2 * spec.obs_dim],
            goals: vec![0.2; 2 * 2 * 3],
            per_obs: 2,
        }],
    };
    write("request-push", &qmp_proto::encode(&request))?;
    let reply = CandidateReply {
        actions: Ok(vec![vec![0.5; 8]]),
    };
    write("reply-ok", &qmp_proto::encode(&reply))?;
    let control = |control| ControlMsg {
        learner_id: "learner".into(),
        learner: 1,
        control,
    };
    write(
        "control-status",
        &qmp_proto::encode(&control(Control::Status(qmp_proto::LearnerStatus {
            version: 3,
            cycle: 1,
            received: 9,
            backlog: 2,
            free_run: false,
        }))),
    )?;
    let test = Control::Test {
        request: 5,
        episodes: 10,
        seed: 1,
    };
    write("control-test", &qmp_proto::encode(&control(test.clone())))?;
    write("test-request", &qmp_proto::encode(&test))?;
    json_seeds(&write)
}

/// The JSON seeds: metrics as roles put them, the learner's progress reply.
fn json_seeds(write: &dyn Fn(&str, &[u8]) -> Result<()>) -> Result<()> {
    write(
        "metrics-learner",
        br#"{"cycle":3,"success_rate":0.5,"env_steps_per_s":900.0,"updates_per_s":50.0,"backlog":1,"shares":{"actor":0.7,"random":0.3},"bad_messages":{"episodes/garbage":2},"role":"learner","id":"learner","time":1.0}"#,
    )?;
    write(
        "metrics-actor",
        br#"{"envs":4,"published":12,"env_steps_per_s":400.0,"version":20,"candidate_p99_ms":1.5,"bad_messages":{},"role":"actor","id":"a","time":1.0}"#,
    )?;
    let progress = qmp_proto::ProgressReply {
        task: "push".into(),
        method: qmp_proto::Method::Qmp,
        rows: (1..=3)
            .map(|cycle| qmp_proto::ProgressRow {
                cycle,
                episodes: cycle * 50,
                env_steps: cycle * 2500,
                success_rate: cycle as f64 / 4.0,
                q_loss: 0.1,
                pi_loss: -0.5,
                mean_q: -1.0,
                seconds: 5.0,
                shares: vec![("actor".into(), 0.6), ("reach/goal".into(), 0.4)],
                goal_distance: None,
            })
            .collect(),
    };
    write("progress-push", &serde_json::to_vec(&progress)?)?;
    Ok(())
}

fn episode(task: Task, len: usize) -> EpisodeMsg {
    let s = task.spec();
    let mut e = qmp_proto::Episode::with_capacity(s.obs_dim, s.goal_dim, s.action_dim, len);
    e.obs = (0..(len + 1) * s.obs_dim).map(|i| i as f32 * 0.01).collect();
    e.achieved = vec![0.2; (len + 1) * s.goal_dim];
    e.goal = vec![0.3; s.goal_dim];
    e.actions = vec![0.25; len * s.action_dim];
    e.sources = vec![1; len];
    e.len = len;
    EpisodeMsg {
        task: task.name().into(),
        actor: "a".into(),
        incarnation: 1,
        seq: 4,
        policy_version: 20,
        source_names: vec!["actor".into(), "random".into()],
        episode: e,
    }
}

/// A policy of `task`'s widths with one hidden layer of 8.
fn small_policy(task: Task, rng: &mut ChaCha8Rng) -> Result<SavedPolicy> {
    let s = task.spec();
    let input = s.obs_dim + s.goal_dim;
    let fields = task
        .observation_fields()
        .iter()
        .map(|(n, w)| (n.to_string(), *w))
        .collect();
    Ok(SavedPolicy {
        meta: PolicyMeta {
            format_version: qmp_nets::FORMAT_VERSION,
            task: task.name().into(),
            obs_fields: fields,
            obs_dim: s.obs_dim,
            goal_dim: s.goal_dim,
            action_dim: s.action_dim,
            hidden: vec![8],
            has_critic: true,
        },
        policy: Policy {
            actor: Mlp::new(&[input, 8, s.action_dim], Activation::Tanh, rng)?,
            critic: Some(Mlp::new(&[input + s.action_dim, 8, 1], Activation::Linear, rng)?),
            norm: InputNormalizer::new(s.obs_dim, s.goal_dim),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    /// CI's short pass over the committed corpus.
    #[test]
    fn a_short_pass_over_the_committed_corpus_finds_no_crash() {
        let report = fuzz(&root().join(CORPUS), 20_000, 1, &root().join("primitives")).unwrap();
        assert_eq!(report.crashes, 0, "{}", report.json);
    }

    /// The committed corpus is what `--write-corpus` writes, and every seed
    /// passes its targets' checks unmutated (so mutations start from inputs
    /// that reach the deepest checks).
    #[test]
    fn the_committed_corpus_is_current_and_its_seeds_are_valid() {
        let dir = std::env::temp_dir().join(format!("qmp-corpus-{}", std::process::id()));
        write_corpus(&dir).unwrap();
        let fresh = read_corpus(&dir).unwrap();
        let committed = read_corpus(&root().join(CORPUS)).unwrap();
        assert_eq!(
            fresh.iter().map(|f| &f.0).collect::<Vec<_>>(),
            committed.iter().map(|f| &f.0).collect::<Vec<_>>()
        );
        for ((name, a), (_, b)) in fresh.iter().zip(&committed) {
            assert!(a == b, "{name}.bin differs: `qmp-bench fuzz --write-corpus {CORPUS}`");
        }
        std::fs::remove_dir_all(&dir).unwrap();
        let m = qmp_proto::decode::<EpisodeMsg>(&committed.iter().find(|f| f.0 == "episode-push").unwrap().1).unwrap();
        qmp_learner::net::run_shape(&RunEnv::Fetch(Task::Push))
            .episode(&m)
            .unwrap();
        let w = qmp_proto::decode::<Weights>(&committed.iter().find(|f| f.0 == "weights-reach").unwrap().1).unwrap();
        SavedPolicy::from_bytes(&w.acting, "w").unwrap();
        SavedPolicy::from_bytes(w.online_actor.as_ref().unwrap(), "w").unwrap();
        let lib = qmp_primitive_server::PrimitiveLibrary::load_all(&root().join("primitives")).unwrap();
        let r = qmp_proto::decode::<CandidateRequest>(&committed.iter().find(|f| f.0 == "request-push").unwrap().1)
            .unwrap();
        lib.answer(&r).unwrap();
    }
}
