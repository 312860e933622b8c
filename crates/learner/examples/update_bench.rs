use qmp_learner::{Batch, Config, Ddpg};
use rand::{Rng, SeedableRng};
fn main() {
    let b: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(256);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut agent = Ddpg::new(25, 3, 4, &Config::default(), &mut rng).unwrap();
    agent.parallel = std::env::var("PAR").is_ok();
    let mut batch = Batch::default();
    for _ in 0..b {
        batch.obs.extend((0..25).map(|_| rng.random::<f32>()));
        batch.next_obs.extend((0..25).map(|_| rng.random::<f32>()));
        batch.goals.extend((0..3).map(|_| rng.random::<f32>()));
        batch
            .actions
            .extend((0..4).map(|_| rng.random_range(-1.0..1.0f32)));
        batch.rewards.push(-1.0);
    }
    for _ in 0..20 {
        agent.update(&batch).unwrap();
    }
    let n = 200;
    let t = std::time::Instant::now();
    for _ in 0..n {
        agent.update(&batch).unwrap();
    }
    println!(
        "batch {b}: {:.2} ms/update",
        t.elapsed().as_secs_f64() / n as f64 * 1e3
    );
}
