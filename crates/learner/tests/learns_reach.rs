//! A short end-to-end training run: DDPG + HER must learn Reach.

use qmp_learner::Config;
use qmp_learner::trainer::{Method, Quiet, Run, TrainOptions};
use qmp_sim::Task;

#[test]
fn her_learns_reach_within_a_few_short_cycles() {
    let dir = std::env::temp_dir().join(format!("qmp-learns-reach-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // The paper's networks and update; a shorter protocol so that CI can afford it.
    let config = Config {
        warmup_steps: 500,
        episodes_per_cycle: 10,
        batch_size: 128,
        test_episodes: 50,
        ..Config::default()
    };
    let opts = TrainOptions {
        task: Task::Reach,
        config,
        cycles: 8,
        seed: 1,
        out: dir.clone(),
        method: Method::Her,
        primitives_dir: "primitives".into(),
        primitives: Vec::new(),
    };
    let mut run = Run::start(&opts).unwrap();
    run.warmup(&mut Quiet).unwrap();
    let mut best = 0.0;
    for _ in 0..8 {
        let row = run.cycle(&mut Quiet).unwrap();
        best = row.success_rate;
        if best >= 0.8 {
            break;
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(best >= 0.8, "reach success after {} cycles: {best}", run.state.cycle);
}
