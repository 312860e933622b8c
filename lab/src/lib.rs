//! The exploration fingerprint's episodes and rows on our side (the twin of
//! `lab/scripts/fingerprint_mujoco.py`, whose docstring defines them), shared by
//! `examples/fingerprint.rs` and `examples/calibrate.rs`: pick-and-place's
//! rows (lifts) and push's (pushes, coasting, the goal).

use qmp_nets::SavedPolicy;
use qmp_sim::expert::Expert;
use qmp_sim::task::STEP_DT;
use qmp_sim::{FetchEnv, Physics, Task, run_episode};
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
/// Horizontal pushes counted on push, m.
pub const PUSHES: [f32; 2] = [0.05, 0.10];
/// Distances a block coasts on push (its path while the gripper is too far to touch it), m.
pub const COASTS: [f32; 2] = [0.01, 0.03];
/// Gripper-block distance beyond which no part of the gripper can touch the block, m.
pub const FREE: f32 = 0.09;
/// Lowest height below its start at which a block still counts as on the table, m.
pub const ON_TABLE: f32 = -0.02;
/// Height below its start at which a block has fallen off the table, m.
pub const FELL: f32 = -0.10;
/// Most rows a task has (push's).
pub const MAX_ROWS: usize = 8;
/// The success threshold, m.
pub const GOAL: f32 = 0.05;
/// Pick-and-place's rows, in the order of [`Tally::counts`].
pub const ROWS: [&str; 7] = ["touched", "moved", "rose_2cm", "rose_5cm", "rose_10cm", "held", "flung"];
/// Push's rows, in the order of [`Tally::counts`].
pub const PUSH_ROWS: [&str; MAX_ROWS] = [
    "touched",
    "moved",
    "moved_5cm",
    "moved_10cm",
    "coasted_1cm",
    "coasted_3cm",
    "fell_off",
    "at_goal",
];

/// The rows of a task: push's or pick-and-place's (any other task).
pub fn rows(task: Task) -> &'static [&'static str] {
    if task == Task::Push { &PUSH_ROWS } else { &ROWS }
}

/// What one chunk of episodes counted.
#[derive(Default)]
pub struct Tally {
    /// Episodes per row, in [`rows`] order (pick-and-place leaves the last one at zero).
    pub counts: [u64; MAX_ROWS],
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

/// The rows of one episode's observations and final goal: flags (in
/// [`rows`] order) and the touch speed.
pub fn episode_rows(task: Task, obs: &[Vec<f32>], goal: [f32; 3]) -> ([bool; MAX_ROWS], Option<f32>) {
    let b0 = [obs[0][3], obs[0][4], obs[0][5]];
    let mut f = [false; MAX_ROWS];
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
    if task == Task::Push {
        push_rows(obs, goal, &mut f);
    }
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

/// Overwrites rows 2-7 with push's: pushed 5 / 10 cm, coasted 1 / 3 cm on
/// the table, fell off it, at the goal.
fn push_rows(obs: &[Vec<f32>], goal: [f32; 3], f: &mut [bool; MAX_ROWS]) {
    let norm = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
    let b0 = &obs[0][3..5];
    let up = |o: &Vec<f32>| o[5] - obs[0][5];
    let far: f32 = obs
        .iter()
        .map(|o| norm(&[o[3] - b0[0], o[4] - b0[1]]))
        .fold(0.0, f32::max);
    let coast: f32 = obs
        .windows(2)
        .filter(|w| norm(&w[0][6..9]) > FREE && norm(&w[1][6..9]) > FREE)
        .filter(|w| up(&w[0]) > ON_TABLE && up(&w[1]) > ON_TABLE)
        .map(|w| norm(&[w[1][3] - w[0][3], w[1][4] - w[0][4]]))
        .sum();
    let last = &obs[obs.len() - 1][3..6];
    f[2] = far >= PUSHES[0];
    f[3] = far >= PUSHES[1];
    f[4] = coast >= COASTS[0];
    f[5] = coast >= COASTS[1];
    f[6] = obs.iter().any(|o| up(o) <= FELL);
    f[7] = norm(&[last[0] - goal[0], last[1] - goal[1], last[2] - goal[2]]) < GOAL;
}

/// Episodes stepped together, so that the actor runs on a batch.
const BATCH: u64 = 16;

/// Runs episodes `episodes` of `task` (episode i resets with `seed + i`)
/// with `actor` (HER's behaviour) or uniform actions (`None`), [`BATCH`] at
/// a time.
pub fn run_chunk(
    task: Task,
    physics: Physics,
    actor: Option<&SavedPolicy>,
    seed: u64,
    episodes: std::ops::Range<u64>,
) -> Tally {
    let noise = Normal::new(0.0, NOISE_EPS).expect("finite");
    let mut envs: Vec<FetchEnv> = (0..BATCH)
        .map(|_| FetchEnv::with_physics(task, physics).expect("validated"))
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
        for (episode, o) in obs.iter().zip(&now) {
            let (f, speed) = episode_rows(task, episode, o.desired_goal);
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

/// Episodes `first..first + episodes` of `task` on `threads` threads.
pub fn run(
    task: Task,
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
                s.spawn(move || run_chunk(task, physics, actor, seed, from..to))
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
    // Over the default's fields, the floor included (serde alone leaves it off).
    let fields: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(&text).map_err(|e| format!("{arg}: {e}"))?;
    let mut all = match serde_json::to_value(Physics::default()).expect("serialisable") {
        serde_json::Value::Object(m) => m,
        _ => unreachable!("a struct serialises to an object"),
    };
    all.extend(fields);
    let p: Physics = serde_json::from_value(all.into()).map_err(|e| format!("{arg}: {e}"))?;
    p.validate().map_err(|e| format!("{arg}: {e}"))?;
    Ok(p)
}

/// The scripted experts' SPEC bars.
pub const EXPERT_BARS: [(Task, f64); 5] = [
    (Task::Reach, 0.99),
    (Task::Push, 0.90),
    (Task::PickAndPlace, 0.95),
    (Task::PickObstacle, 0.90),
    (Task::PickAndThrow, 0.40),
];

/// Each scripted expert's success over `episodes` episodes from seed
/// `first` on, and whether every one is at its bar ([`EXPERT_BARS`]).
pub fn experts(physics: Physics, first: u64, episodes: u64) -> (Vec<(Task, f64)>, bool) {
    let mut all = true;
    let rates = EXPERT_BARS
        .iter()
        .map(|&(task, bar)| {
            let mut env = FetchEnv::with_physics(task, physics).expect("validated");
            let expert = Expert::new(task);
            let ok = (0..episodes)
                .filter(|i| {
                    run_episode(&mut env, first + i, |o| expert.act(o), |_| {})
                        .expect("expert actions are finite")
                        .success
                })
                .count() as f64
                / episodes as f64;
            all &= ok >= bar;
            (task, ok)
        })
        .collect();
    (rates, all)
}
