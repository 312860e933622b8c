//! The learner's side of the protocol fed from outside, as the distributed
//! learner and the embedded loop feed it: warm-up, the update ratio,
//! cycles, free-running actors.

use qmp_learner::checkpoint::RunEnv;
use qmp_learner::{LearnerConfig, Quiet, Received, Run, StartOptions, Tester};
use qmp_nets::Policy;
use qmp_proto::{Episode, RunRecord};
use qmp_sim::{FetchEnv, Task};
use rand::{Rng, SeedableRng};

fn run(name: &str) -> Run {
    let dir = std::env::temp_dir().join(format!("qmp-receive-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let config = LearnerConfig {
        hidden: vec![16, 16],
        batch_size: 16,
        warmup_steps: 100,
        episodes_per_cycle: 3,
        batches_per_episode: 4,
        test_episodes: 2,
        ..LearnerConfig::default()
    };
    let record = RunRecord {
        task: "reach".into(),
        method: qmp_proto::Method::Her,
        seed: 0,
        switch: "none".into(),
        primitives_dir: "primitives".into(),
        primitives: Vec::new(),
        commits: vec!["test".into()],
    };
    Run::start(&StartOptions {
        env: RunEnv::Fetch(Task::Reach),
        config,
        actor_config: String::new(),
        record,
        primitive_choices: Vec::new(),
        out: dir,
    })
    .unwrap()
}

/// Episodes of uniform random actions, every step's source `random` (id 1).
fn episodes(n: u64) -> Vec<Episode> {
    let mut env = FetchEnv::new(Task::Reach);
    let spec = env.spec();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    (0..n)
        .map(|seed| {
            let mut ep = Episode::with_capacity(spec.obs_dim, spec.goal_dim, spec.action_dim, spec.episode_len);
            let first = env.reset(seed);
            ep.goal = first.desired_goal.to_vec();
            ep.obs.extend(&first.observation);
            ep.achieved.extend(first.achieved_goal);
            for _ in 0..spec.episode_len {
                let a: [f32; 4] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
                let step = env.step(&a).unwrap();
                ep.actions.extend(a);
                ep.obs.extend(&step.obs.observation);
                ep.achieved.extend(step.obs.achieved_goal);
                ep.sources.push(1);
                ep.len += 1;
                ep.success = step.is_success;
            }
            assert!(ep.is_consistent());
            ep
        })
        .collect()
}

/// A tester that counts its calls and reports a fixed success.
struct Counting(u32);

impl Tester for Counting {
    fn success(&mut self, _: &RunEnv, _: u64, cycle: u64, episodes: usize, _: &Policy) -> Result<f64, String> {
        assert_eq!((cycle, episodes), (1, 2), "cycle 1's test, with the config's episodes");
        self.0 += 1;
        Ok(0.5)
    }
}

#[test]
fn received_episodes_warm_up_then_train_at_the_papers_ratio() {
    let mut run = run("ratio");
    let names = vec!["actor".to_string(), "random".to_string()];
    let eps = episodes(5);
    let mut tester = Counting(0);
    let mut receive = |run: &mut Run, ep: &Episode| run.receive(ep, &names, true, &mut tester, &mut Quiet).unwrap();
    // 100 warm-up steps = two 50-step episodes, stored without updates.
    for ep in &eps[..2] {
        assert_eq!(receive(&mut run, ep), Received::Warmup);
    }
    assert_eq!(run.updates(), 0);
    assert_eq!(receive(&mut run, &eps[2]), Received::Trained);
    assert_eq!(run.updates(), 4);
    receive(&mut run, &eps[3]);
    let Received::Cycle(row) = receive(&mut run, &eps[4]) else {
        panic!("the third trained episode completes the cycle");
    };
    assert_eq!((row.cycle, row.episodes, run.updates()), (1, 5, 12));
    assert_eq!((row.success_rate, tester.0), (0.5, 1), "tested once, by the tester");
    // Every executed action of the cycle was random.
    assert_eq!(row.shares, vec![("actor".into(), 0.0), ("random".into(), 1.0)]);
    let _ = std::fs::remove_dir_all(run.dir());
}

#[test]
fn free_running_episodes_are_stored_and_counted_without_updates() {
    let mut run = run("free");
    let names = vec!["actor".to_string(), "random".to_string()];
    let eps = episodes(5);
    let mut tester = Counting(0);
    let mut receive = |run: &mut Run, ep: &Episode| run.receive(ep, &names, false, &mut tester, &mut Quiet).unwrap();
    receive(&mut run, &eps[0]);
    assert!(!run.train_once().unwrap(), "no updates during warm-up");
    receive(&mut run, &eps[1]);
    receive(&mut run, &eps[2]);
    assert_eq!(run.updates(), 0);
    assert!(run.train_once().unwrap());
    assert_eq!(run.updates(), 4);
    receive(&mut run, &eps[3]);
    let r = receive(&mut run, &eps[4]);
    assert!(matches!(r, Received::Cycle(ref row) if row.cycle == 1), "{r:?}");
    assert_eq!(run.updates(), 4);
    let _ = std::fs::remove_dir_all(run.dir());
}
