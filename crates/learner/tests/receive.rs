//! The learner's side of the protocol fed from outside, as the distributed
//! learner feeds it: warm-up, the update ratio, cycles, free-running actors.

use qmp_actor::{Behaviour, run_episodes};
use qmp_learner::Config;
use qmp_learner::trainer::{Method, Quiet, Received, Run, TrainOptions};
use qmp_sim::{Task, VecEnv};
use rand::SeedableRng;

fn run(name: &str) -> Run {
    let dir = std::env::temp_dir().join(format!("qmp-receive-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let config = Config {
        hidden: vec![16, 16],
        batch_size: 16,
        warmup_steps: 100,
        episodes_per_cycle: 3,
        batches_per_episode: 4,
        test_episodes: 2,
        ..Config::default()
    };
    let opts = TrainOptions {
        task: Task::Reach,
        config,
        cycles: 1,
        seed: 0,
        out: dir,
        method: Method::Her,
        primitives_dir: "primitives".into(),
        primitives: Vec::new(),
    };
    Run::start_with(&opts, false).unwrap()
}

fn episodes(n: usize) -> Vec<qmp_proto::Episode> {
    let mut envs = VecEnv::new(Task::Reach, n);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let seeds: Vec<u64> = (0..n as u64).collect();
    run_episodes(&mut envs, &seeds, &Behaviour::Random, &mut rng)
        .unwrap()
        .into_iter()
        .map(|r| r.episode)
        .collect()
}

#[test]
fn received_episodes_warm_up_then_train_at_the_papers_ratio() {
    let mut run = run("ratio");
    let names = vec!["actor".to_string(), "random".to_string()];
    let eps = episodes(5);
    // 100 warm-up steps = two 50-step episodes, stored without updates.
    for ep in &eps[..2] {
        assert_eq!(run.receive(ep, &names, true, &mut Quiet).unwrap(), Received::Warmup);
    }
    assert_eq!(run.updates(), 0);
    assert_eq!(
        run.receive(&eps[2], &names, true, &mut Quiet).unwrap(),
        Received::Trained
    );
    assert_eq!(run.updates(), 4);
    run.receive(&eps[3], &names, true, &mut Quiet).unwrap();
    let Received::Cycle(row) = run.receive(&eps[4], &names, true, &mut Quiet).unwrap() else {
        panic!("the third trained episode completes the cycle");
    };
    assert_eq!((row.cycle, row.episodes, run.updates()), (1, 5, 12));
    // Every executed action of the cycle was random.
    assert_eq!(row.shares, vec![("actor".into(), 0.0), ("random".into(), 1.0)]);
    let _ = std::fs::remove_dir_all(run.dir());
}

#[test]
fn free_running_episodes_are_stored_and_counted_without_updates() {
    let mut run = run("free");
    let names = vec!["actor".to_string(), "random".to_string()];
    let eps = episodes(5);
    run.receive(&eps[0], &names, false, &mut Quiet).unwrap();
    assert!(!run.train_once().unwrap(), "no updates during warm-up");
    run.receive(&eps[1], &names, false, &mut Quiet).unwrap();
    run.receive(&eps[2], &names, false, &mut Quiet).unwrap();
    assert_eq!(run.updates(), 0);
    assert!(run.train_once().unwrap());
    assert_eq!(run.updates(), 4);
    run.receive(&eps[3], &names, false, &mut Quiet).unwrap();
    let r = run.receive(&eps[4], &names, false, &mut Quiet).unwrap();
    assert!(matches!(r, Received::Cycle(ref row) if row.cycle == 1), "{r:?}");
    assert_eq!(run.updates(), 4);
    let _ = std::fs::remove_dir_all(run.dir());
}
