//! The exploration fingerprint's episodes and rows on our side (the twin of
//! `lab/scripts/fingerprint_mujoco.py`, whose docstring defines them), shared by
//! `examples/fingerprint.rs` and `examples/calibrate.rs`.

use qmp_nets::SavedPolicy;
use qmp_sim::task::STEP_DT;
use qmp_sim::{FetchEnv, Physics, Task};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Displacement that counts as a touch, m.
pub const TOUCH: f32 = 0.003;
/// Horizontal displacement that counts as moved, m.
pub const MOVED: f32 = 0.01;
/// Rises above the first observation's height, m.
pub const RISES: [f32; 3] = [0.02, 0.05, 0.10];
/// Consecutive steps 2 cm up that count as held.
pub const HELD_STEPS: usize = 5;
/// HER's random-action probability (SPEC section 3).
pub const RANDOM_EPS: f32 = 0.3;
/// HER's Gaussian action noise (SPEC section 3).
pub const NOISE_EPS: f32 = 0.2;
/// Touch speed histogram bin, m/s.
pub const SPEED_BIN: f32 = 0.01;
/// Touch speed histogram bins.
pub const SPEED_BINS: usize = 1000;
/// The rows, in the order of [`Tally::counts`].
pub const ROWS: [&str; 7] = ["touched", "moved", "rose_2cm", "rose_5cm", "rose_10cm", "held", "flung"];

/// What one chunk of episodes counted.
#[derive(Default)]
pub struct Tally {
    /// Episodes per row, in `ROWS` order.
    pub counts: [u64; ROWS.len()],
    /// Touch speeds in `SPEED_BIN` bins.
    pub hist: Vec<u64>,
    /// Environment steps taken.
    pub steps: u64,
}

impl Tally {
    /// Adds another chunk's counts.
    pub fn add(&mut self, other: Tally) {
        for (a, b) in self.counts.iter_mut().zip(other.counts) {
            *a += b;
        }
        if self.hist.is_empty() {
            self.hist = vec![0; SPEED_BINS];
        }
        for (a, b) in self.hist.iter_mut().zip(&other.hist) {
            *a += b;
        }
        self.steps += other.steps;
    }
}

/// The rows of one episode's observations: flags (in `ROWS` order) and the touch speed.
pub fn episode_rows(obs: &[Vec<f32>]) -> ([bool; ROWS.len()], Option<f32>) {
    let b0 = [obs[0][3], obs[0][4], obs[0][5]];
    let mut f = [false; ROWS.len()];
    let (mut run, mut best, mut touch_at) = (0, 0, None);
    for (t, o) in obs.iter().enumerate() {
        let d = [o[3] - b0[0], o[4] - b0[1], o[5] - b0[2]];
        let disp = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if disp >= TOUCH {
            f[0] = true;
            touch_at.get_or_insert(t);
        }
        f[1] |= (d[0] * d[0] + d[1] * d[1]).sqrt() >= MOVED;
        for (k, r) in RISES.iter().enumerate() {
            f[2 + k] |= d[2] >= *r;
        }
        run = if d[2] >= RISES[0] { run + 1 } else { 0 };
        best = best.max(run);
    }
    f[5] = best >= HELD_STEPS;
    f[6] = f[2] && !f[5];
    let speed = touch_at.map(|t| {
        obs[t..(t + 4).min(obs.len())]
            .iter()
            .map(|o| {
                let v: Vec<f32> = (0..3).map(|i| (o[14 + i] + o[20 + i]) / STEP_DT).collect();
                (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
            })
            .fold(0.0, f32::max)
    });
    (f, speed)
}

/// Episodes stepped together, so that the actor runs on a batch.
const BATCH: u64 = 16;

/// Runs episodes `episodes` (episode i resets with `seed + i`) with `actor`
/// (HER's behaviour) or uniform actions (`None`), [`BATCH`] at a time.
pub fn run_chunk(physics: Physics, actor: Option<&SavedPolicy>, seed: u64, episodes: std::ops::Range<u64>) -> Tally {
    let noise = Normal::new(0.0, NOISE_EPS).expect("finite");
    let mut envs: Vec<FetchEnv> = (0..BATCH)
        .map(|_| FetchEnv::with_physics(Task::PickAndPlace, physics).expect("validated"))
        .collect();
    let mut tally = Tally {
        hist: vec![0; SPEED_BINS],
        ..Tally::default()
    };
    let mut from = episodes.start;
    while from < episodes.end {
        let ids: Vec<u64> = (from..(from + BATCH).min(episodes.end)).collect();
        from += ids.len() as u64;
        let n = ids.len();
        let mut rngs: Vec<ChaCha8Rng> = ids
            .iter()
            .map(|i| ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ i))
            .collect();
        let mut now: Vec<_> = ids.iter().zip(&mut envs).map(|(i, e)| e.reset(seed + i)).collect();
        let mut obs: Vec<Vec<Vec<f32>>> = now.iter().map(|o| vec![o.observation.clone()]).collect();
        let len = envs[0].spec().episode_len;
        for _ in 0..len {
            let greedy = actor.map(|p| {
                let o: Vec<f32> = now.iter().flat_map(|o| o.observation.iter().copied()).collect();
                let g: Vec<f32> = now.iter().flat_map(|o| o.desired_goal).collect();
                p.policy.act(&o, &g).expect("act")
            });
            for k in 0..n {
                let rng = &mut rngs[k];
                let a: Vec<f32> = match &greedy {
                    Some(all) if rng.random::<f32>() >= RANDOM_EPS => all[4 * k..4 * k + 4]
                        .iter()
                        .map(|x| (x + noise.sample(rng)).clamp(-1.0, 1.0))
                        .collect(),
                    _ => (0..4).map(|_| rng.random_range(-1.0..=1.0)).collect(),
                };
                let s = envs[k].step(&a).expect("finite action");
                tally.steps += 1;
                obs[k].push(s.obs.observation.clone());
                now[k] = s.obs;
            }
        }
        for episode in &obs {
            let (f, speed) = episode_rows(episode);
            for (c, hit) in tally.counts.iter_mut().zip(f) {
                *c += hit as u64;
            }
            if let Some(v) = speed {
                tally.hist[((v / SPEED_BIN) as usize).min(SPEED_BINS - 1)] += 1;
            }
        }
    }
    tally
}

/// Episodes `first..first + episodes` on `threads` threads.
pub fn run(
    physics: Physics,
    actor: Option<&SavedPolicy>,
    seed: u64,
    first: u64,
    episodes: u64,
    threads: usize,
) -> Tally {
    let threads = threads.max(1) as u64;
    let per = episodes.div_ceil(threads);
    let end = first + episodes;
    let mut total = Tally::default();
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|k| {
                let from = (first + k * per).min(end);
                let to = (from + per).min(end);
                s.spawn(move || run_chunk(physics, actor, seed, from..to))
            })
            .collect();
        for h in handles {
            total.add(h.join().expect("no panic"));
        }
    });
    total
}

/// The behaviour `uniform` (`None`) or `her:DIR` (its policy).
pub fn behaviour(name: &str) -> Result<Option<SavedPolicy>, String> {
    match name {
        "uniform" => Ok(None),
        b if b.starts_with("her:") => {
            let p = SavedPolicy::load(std::path::Path::new(&b[4..])).map_err(|e| e.to_string())?;
            if p.meta.obs_dim != 25 {
                return Err(format!("{}: a policy for 25-number observations", &b[4..]));
            }
            Ok(Some(p))
        }
        b => Err(format!("behaviour {b}: uniform or her:POLICY_DIR")),
    }
}

/// A `--physics` argument: a preset's name (`default`, `calibrated`) or a
/// JSON file of [`Physics`] fields (the others at their defaults), validated.
pub fn physics(arg: &str) -> Result<Physics, String> {
    if let Some(p) = Physics::preset(arg) {
        return Ok(p);
    }
    let text = std::fs::read_to_string(arg).map_err(|e| format!("{arg}: {e}"))?;
    let p: Physics = serde_json::from_str(&text).map_err(|e| format!("{arg}: {e}"))?;
    p.validate().map_err(|e| format!("{arg}: {e}"))?;
    Ok(p)
}
