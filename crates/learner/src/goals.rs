//! HGG and G-HGG goal generation, where the replay and the critic are: before
//! a cycle's episodes, one intermediate goal per episode, chosen by
//! [`qmp_hgg::Hgg::select`] among the achieved goals of recent replayed
//! trajectories, valued by the critic. Episode `i` of the cycle starts from
//! the reset of `seeds[i]` (its target pair) and explores toward `goals[i]`;
//! HER relabelling, tests and success stay on the task's own goals.
//!
//! What it is not: the matching or the graph (`qmp-hgg`), or who runs the
//! episodes (the embedded loop, or actors that receive the plan).

pub use qmp_hgg::Target;
use qmp_hgg::{Candidate, GridDistance, GridSpec, Hgg, HggParams, Metric, Obstacle};
use qmp_nets::Policy;
use qmp_sim::Task;
use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::config::LearnerConfig;
use crate::learner::{LearnError, Learner};

/// Which goal distance the matching uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GoalDistance {
    /// Straight line: HGG.
    Euclidean,
    /// Shortest path around the task's fixed geometry on a grid: G-HGG.
    Graph,
}

/// One cycle's plan: episode `i` resets with `seeds[i]` and explores toward `goals[i]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Episode seeds, one per episode of the cycle.
    pub seeds: Vec<u64>,
    /// Exploration goals (noise included), one per seed.
    pub goals: Vec<[f32; 3]>,
    /// Mean distance (the run's metric) from the generated goals, before
    /// noise, to their target goals: the curriculum's progress.
    pub mean_distance: f64,
    /// Fraction of the generated goals within the task's threshold of
    /// fresh target goals (G-HGG's stop rule).
    pub inside: f64,
}

/// Where the target pairs of episode seeds come from: the environment the
/// episodes run in, reset with each seed (a Gymnasium env stepped from
/// Python, whose starts and goals qmp cannot sample itself).
pub trait TargetPairs: Send {
    /// The target pair of each seed's reset: the block's start (the achieved
    /// goal at the reset) and the episode's goal.
    fn pairs(&mut self, seeds: &[u64]) -> Result<Vec<Target>, String>;
}

/// The target pairs of a run: qmp's own task sampling, or an environment's.
enum Source {
    Task(Task),
    Env(Box<dyn TargetPairs>),
}

impl Source {
    fn pairs(&mut self, seeds: &[u64]) -> Result<Vec<Target>, LearnError> {
        match self {
            Source::Task(task) => Ok(seeds.iter().map(|&s| target(*task, s)).collect()),
            Source::Env(env) => {
                let pairs = env.pairs(seeds).map_err(LearnError::Goals)?;
                if pairs.len() != seeds.len() {
                    return Err(LearnError::Goals(format!(
                        "the environment gave {} target pairs for {} seeds",
                        pairs.len(),
                        seeds.len()
                    )));
                }
                Ok(pairs)
            }
        }
    }
}

/// The goal generator of a run.
pub struct Goals {
    source: Source,
    threshold: f32,
    hgg: Hgg,
    noise: f32,
    pool: usize,
    min_movement: f32,
}

/// Seeds of the target pairs that measure a task's diameter (fixed: the
/// scale of the value term is a property of the task, not of the run).
const DIAMETER_SEED: u64 = 0xd1a3_e7e2;

impl Goals {
    /// The generator for `task` with `config`'s HGG keys and `distance`.
    pub fn new(task: Task, distance: GoalDistance, config: &LearnerConfig) -> Result<Goals, LearnError> {
        let threshold = task.spec().threshold;
        Goals::build(Source::Task(task), Some(task), threshold, distance, config)
    }

    /// The generator for episodes in an environment of qmp's own: target
    /// pairs from `pairs` (its resets), success within `threshold`. G-HGG's
    /// grid is the fixed geometry of `like`, the qmp task the environment
    /// reproduces; HGG's straight lines need none.
    pub fn from_env(
        pairs: Box<dyn TargetPairs>,
        like: Option<Task>,
        threshold: f32,
        distance: GoalDistance,
        config: &LearnerConfig,
    ) -> Result<Goals, LearnError> {
        if distance == GoalDistance::Graph && like.is_none() {
            return Err(LearnError::Goals(
                "G-HGG measures goal distances around the fixed geometry of one of qmp's tasks, and this environment is none of them: plan with HGG (straight lines)".into(),
            ));
        }
        Goals::build(Source::Env(pairs), like, threshold, distance, config)
    }

    fn build(
        mut source: Source,
        geometry: Option<Task>,
        threshold: f32,
        distance: GoalDistance,
        config: &LearnerConfig,
    ) -> Result<Goals, LearnError> {
        let params = HggParams {
            c: config.hgg_c,
            lipschitz: config.hgg_lipschitz,
            gamma: config.gamma,
            pool_size: config.hgg_pool,
            goal_noise: config.hgg_goal_noise,
            stop_threshold: config.hgg_stop,
            ..HggParams::default()
        };
        let metric = match (distance, geometry) {
            (GoalDistance::Graph, Some(task)) => Metric::graph(task_grid(task, config.hgg_grid)?),
            _ => Metric::Euclidean,
        };
        let seeds: Vec<u64> = (0..params.diameter_samples as u64)
            .map(|k| DIAMETER_SEED.wrapping_add(k))
            .collect();
        let samples = source.pairs(&seeds)?;
        let diameter = qmp_hgg::estimate_diameter(&metric, &samples).max(threshold);
        let (noise, min_movement) = (params.goal_noise, params.min_movement);
        let hgg = Hgg::new(params, metric, diameter).map_err(|e| LearnError::Goals(e.to_string()))?;
        Ok(Goals {
            source,
            threshold,
            hgg,
            noise,
            pool: config.hgg_pool,
            min_movement,
        })
    }

    /// The task diameter `D` the value term is scaled by.
    pub fn diameter(&self) -> f32 {
        self.hgg.diameter()
    }

    /// The plan for the episodes of `seeds`, from `learner`'s replay and
    /// critic; `rng` draws the goals' noise. With nothing in replay that
    /// moved, every episode keeps its own goal.
    pub fn plan<R: Rng>(&mut self, learner: &Learner, seeds: Vec<u64>, rng: &mut R) -> Result<Plan, LearnError> {
        let targets = self.source.pairs(&seeds)?;
        let replay = &learner.replay;
        let slots: Vec<usize> = replay
            .newest_first()
            .filter(|&s| {
                let a = replay.achieved_trajectory(s);
                let (first, last) = (point(&a[..3]), point(&a[a.len() - 3..]));
                qmp_hgg::euclidean(first, last) > self.min_movement
            })
            .take(self.pool)
            .collect();
        let achieved: Vec<Vec<[f32; 3]>> = slots
            .iter()
            .map(|&s| replay.achieved_trajectory(s).chunks_exact(3).map(point).collect())
            .collect();
        let threads = learner.config.threads;
        let values = trajectory_values(&learner.agent.policy(), replay, &slots, &achieved, threads)?;
        let candidates: Vec<Candidate<'_>> = achieved
            .iter()
            .zip(&values)
            .map(|(a, v)| Candidate { achieved: a, values: v })
            .collect();
        let selection = self
            .hgg
            .select(&targets, &candidates)
            .map_err(|e| LearnError::Goals(e.to_string()))?;
        let chosen: Vec<[f32; 3]> = selection.choices.iter().map(|c| c.goal).collect();
        let fresh_seeds: Vec<u64> = (0..seeds.len()).map(|_| rng.random()).collect();
        let fresh: Vec<[f32; 3]> = self.source.pairs(&fresh_seeds)?.iter().map(|t| t.goal).collect();
        let inside = qmp_hgg::fraction_inside(&chosen, &fresh, self.threshold);
        let normal = Normal::new(0.0f32, self.noise).map_err(|e| LearnError::Goals(e.to_string()))?;
        let goals = chosen
            .iter()
            .map(|g| [g[0] + normal.sample(rng), g[1] + normal.sample(rng), g[2]])
            .collect();
        Ok(Plan {
            seeds,
            goals,
            mean_distance: f64::from(selection.mean_distance),
            inside: f64::from(inside),
        })
    }
}

fn point(p: &[f32]) -> [f32; 3] {
    [p[0], p[1], p[2]]
}

/// The target pair of the episode seeded `seed`: the block's start (the
/// gripper's for tasks without a block) and the task's goal.
fn target(task: Task, seed: u64) -> Target {
    let (block, goal) = qmp_sim::sampling::start_and_goal(task, seed);
    Target {
        init: block.unwrap_or(task.gripper_start()),
        goal,
    }
}

/// The critic's value `Q(s0, g, pi(s0, g))` of each trajectory's first
/// state with each of its achieved goals as the goal (the authors' `q_pi`).
/// A goal equal to the one before it (the block at rest) has the same value:
/// it is valued once. The rows are split over `threads` threads.
fn trajectory_values(
    policy: &Policy,
    replay: &crate::replay::ReplayBuffer,
    slots: &[usize],
    achieved: &[Vec<[f32; 3]>],
    threads: usize,
) -> Result<Vec<Vec<f32>>, LearnError> {
    const ROWS: usize = 8192;
    let mut obs = Vec::new();
    let mut goals = Vec::new();
    for (&s, a) in slots.iter().zip(achieved) {
        for (j, g) in a.iter().enumerate() {
            if j == 0 || a[j - 1] != *g {
                obs.extend_from_slice(replay.first_obs(s));
                goals.extend_from_slice(g);
            }
        }
    }
    let (od, n) = (policy.obs_dim(), goals.len() / 3);
    // Rows of `start..end`, valued in blocks of `ROWS`.
    let value = |start: usize, end: usize| -> Result<Vec<f32>, LearnError> {
        let mut q = Vec::with_capacity(end - start);
        for at in (start..end).step_by(ROWS) {
            let to = (at + ROWS).min(end);
            let (o, g) = (&obs[at * od..to * od], &goals[at * 3..to * 3]);
            let a = policy.act(o, g)?;
            let v = policy
                .q_values(o, g, &a)?
                .ok_or_else(|| LearnError::Goals("the policy has no critic".into()))?;
            q.extend(v);
        }
        Ok(q)
    };
    // The matrix products run on one thread each (`RAYON_NUM_THREADS=1`),
    // so the rows are split over the learner's threads, in whole blocks:
    // a row's value does not depend on the split.
    let per_thread = n.div_ceil(ROWS).div_ceil(threads.max(1)) * ROWS;
    let parts: Vec<Result<Vec<f32>, LearnError>> = if threads <= 1 || n <= ROWS {
        vec![value(0, n)]
    } else {
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..n)
                .step_by(per_thread)
                .map(|start| scope.spawn(move || value(start, (start + per_thread).min(n))))
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join()
                        .unwrap_or_else(|_| Err(LearnError::Goals("a valuing thread panicked".into())))
                })
                .collect()
        })
    };
    let mut flat = Vec::with_capacity(n);
    for part in parts {
        flat.extend(part?);
    }
    tracing::debug!(
        valued = n,
        steps = achieved.iter().map(Vec::len).sum::<usize>(),
        "HGG critic pass"
    );
    let mut out = Vec::with_capacity(achieved.len());
    let mut at = 0;
    for a in achieved {
        let mut v = Vec::with_capacity(a.len());
        for (j, g) in a.iter().enumerate() {
            if j > 0 && a[j - 1] == *g {
                v.push(v[j - 1]);
            } else {
                v.push(flat[at]);
                at += 1;
            }
        }
        out.push(v);
    }
    Ok(out)
}

/// G-HGG's grid over where the block can be: the table's top (both parts
/// for PickAndThrow) up to 0.4 m above it, without the task's walls and bins.
pub fn task_grid(task: Task, nodes: [usize; 3]) -> Result<GridDistance, LearnError> {
    let boxes = qmp_sim::scene::fixed_boxes(task);
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    let table_top = qmp_sim::task::TABLE_TOP_Z;
    for b in boxes.iter().filter(|b| b.centre[2] + b.half[2] <= table_top + 1e-4) {
        for k in 0..2 {
            lo[k] = lo[k].min(b.centre[k] - b.half[k]);
            hi[k] = hi[k].max(b.centre[k] + b.half[k]);
        }
    }
    lo[2] = table_top;
    hi[2] = table_top + 0.4;
    // The table itself is the grid's floor, not an obstacle.
    let obstacles: Vec<Obstacle> = boxes
        .iter()
        .filter(|b| b.centre[2] + b.half[2] > table_top + 1e-4)
        .map(|b| Obstacle {
            centre: b.centre,
            half: b.half,
        })
        .collect();
    GridDistance::new(&GridSpec::new(lo, hi).with_nodes(nodes), &obstacles)
        .map_err(|e| LearnError::Goals(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use qmp_sim::task::{WALL_CENTRE, WALL_HALF};

    #[test]
    fn the_pick_obstacle_grid_leads_around_the_wall() {
        let grid = task_grid(Task::PickObstacle, [31, 31, 11]).unwrap();
        let metric = Metric::graph(grid);
        let z = 0.425;
        let near = [WALL_CENTRE[0], WALL_CENTRE[1] + WALL_HALF[1] + 0.1, z];
        let far = [WALL_CENTRE[0], WALL_CENTRE[1] - WALL_HALF[1] - 0.1, z];
        let straight = qmp_hgg::euclidean(near, far);
        let around = metric.distance(near, far);
        // Over the wall's top, with its margin: at least up and down again.
        let up = WALL_CENTRE[2] + WALL_HALF[2] - z;
        assert!(around > straight + up, "{around} vs straight {straight}");
        // On one side of the wall it is the straight line.
        let beside = [near[0] + 0.2, near[1] + 0.1, z];
        let d = metric.distance(near, beside);
        assert!((d - qmp_hgg::euclidean(near, beside)).abs() < 1e-4, "{d}");
    }

    /// A PickObstacle learner whose replay holds `n` trajectories of 121
    /// distinct achieved goals each (the worst case: no step repeats a goal),
    /// with their slots and achieved goals, newest first.
    fn moving_pool(n: usize, rng: &mut impl Rng) -> (Learner, Vec<usize>, Vec<Vec<[f32; 3]>>) {
        let task = Task::PickObstacle;
        let spec = crate::checkpoint::fetch_shape(task);
        let mut learner = Learner::new(spec, LearnerConfig::default(), 1).unwrap();
        for _ in 0..n {
            let mut e =
                qmp_proto::Episode::with_capacity(spec.obs_dim, spec.goal_dim, spec.action_dim, spec.episode_len);
            let (start, goal) = qmp_sim::sampling::start_and_goal(task, rng.random());
            let start = start.unwrap();
            e.goal.extend(goal);
            for t in 0..=spec.episode_len {
                let f = t as f32 / spec.episode_len as f32;
                let p = [
                    start[0] + 0.1 * f,
                    start[1] - 0.2 * f,
                    start[2] + 0.1 * f * rng.random::<f32>(),
                ];
                e.obs.extend((0..spec.obs_dim).map(|k| if k < 3 { p[k] } else { 0.0 }));
                e.achieved.extend(p);
                if t < spec.episode_len {
                    e.actions.extend([0.0; 4]);
                    e.sources.push(0);
                    e.len += 1;
                }
            }
            learner.store(&e).unwrap();
        }
        let slots: Vec<usize> = learner.replay.newest_first().take(n).collect();
        let achieved = slots
            .iter()
            .map(|&s| {
                learner
                    .replay
                    .achieved_trajectory(s)
                    .chunks_exact(3)
                    .map(point)
                    .collect()
            })
            .collect();
        (learner, slots, achieved)
    }

    #[test]
    fn values_do_not_depend_on_how_many_threads_compute_them() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        // 80 x 121 rows: more than one block, so two threads share them.
        let (learner, slots, achieved) = moving_pool(80, &mut rng);
        let policy = learner.agent.policy();
        let one = trajectory_values(&policy, &learner.replay, &slots, &achieved, 1).unwrap();
        let two = trajectory_values(&policy, &learner.replay, &slots, &achieved, 2).unwrap();
        let three = trajectory_values(&policy, &learner.replay, &slots, &achieved, 3).unwrap();
        assert_eq!(one.len(), 80);
        assert!(one.iter().all(|v| v.len() == 121));
        assert_eq!(one, two);
        assert_eq!(one, three);
    }

    /// The planning benchmarks time the matrix products on one thread each,
    /// as `qmp` runs them: candle reads `RAYON_NUM_THREADS`, which the
    /// command sets (a test cannot set it safely beside other threads).
    fn one_thread_matmuls() {
        let set = std::env::var("RAYON_NUM_THREADS");
        assert_eq!(set.as_deref(), Ok("1"), "run the benchmark with RAYON_NUM_THREADS=1");
    }

    /// What planning costs with a full pool: 1,000 PickObstacle-length
    /// trajectories (121 achieved goals each) valued by the paper's networks,
    /// matched to 50 targets, with both metrics, the matrix products on one
    /// thread each as in `qmp`. A benchmark, not a check (run it alone):
    /// `RAYON_NUM_THREADS=1 cargo test --release -p qmp-learner plan_cost -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn plan_cost_with_a_full_pool() {
        use rand::SeedableRng;
        one_thread_matmuls();
        let task = Task::PickObstacle;
        let config = LearnerConfig::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let (learner, slots, achieved) = moving_pool(config.hgg_pool, &mut rng);
        for threads in [1, 2] {
            let start = std::time::Instant::now();
            trajectory_values(&learner.agent.policy(), &learner.replay, &slots, &achieved, threads).unwrap();
            eprintln!(
                "critic pass on {threads} thread(s): {:.2} s",
                start.elapsed().as_secs_f64()
            );
        }
        for distance in [GoalDistance::Euclidean, GoalDistance::Graph] {
            let mut goals = Goals::new(task, distance, &config).unwrap();
            let seeds: Vec<u64> = (0..50).collect();
            let start = std::time::Instant::now();
            let plan = goals.plan(&learner, seeds, &mut rng).unwrap();
            eprintln!(
                "{distance:?}: plan of 50 goals from {} trajectories on {} threads in {:.2} s (mean distance {:.3} m)",
                config.hgg_pool,
                config.threads,
                start.elapsed().as_secs_f64(),
                plan.mean_distance
            );
        }
    }

    /// What planning costs on a real run's pool: `QMP_PLAN_RUN` names a
    /// copy of an HGG or G-HGG run's directory (resuming rewrites the episode
    /// log's tail, so never a live run's), planned as its next cycle would be
    /// on 1 and 2 threads. A benchmark, not a check (run it alone):
    /// `QMP_PLAN_RUN=DIR RAYON_NUM_THREADS=1 cargo test --release --workspace plan_cost_on -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn plan_cost_on_a_runs_pool() {
        use rand::SeedableRng;
        let Some(dir) = std::env::var_os("QMP_PLAN_RUN") else {
            eprintln!("QMP_PLAN_RUN names no run: nothing measured");
            return;
        };
        one_thread_matmuls();
        let mut run = crate::run::Run::resume(std::path::Path::new(&dir), None).unwrap();
        let mut goals = crate::run::goal_generator(&run.state)
            .unwrap()
            .unwrap_or_else(|| panic!("{} plans no goals", run.state.record.method));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for threads in [1, 2, 1, 2] {
            // The plan splits its critic pass over the learner's threads.
            run.learner.config.threads = threads;
            let seeds: Vec<u64> = (0..50).collect();
            let start = std::time::Instant::now();
            let plan = goals.plan(&run.learner, seeds, &mut rng).unwrap();
            eprintln!(
                "{} after cycle {}: plan on {threads} thread(s) in {:.2} s (mean distance {:.3} m)",
                run.state.record.method,
                run.state.cycle,
                start.elapsed().as_secs_f64(),
                plan.mean_distance
            );
        }
    }

    #[test]
    fn diameters_are_those_of_the_tasks_goal_spaces() {
        let c = LearnerConfig::default();
        let push = Goals::new(Task::Push, GoalDistance::Euclidean, &c).unwrap().diameter();
        assert!((0.2..0.6).contains(&push), "{push}");
        let po = Goals::new(Task::PickObstacle, GoalDistance::Graph, &c).unwrap();
        let po_straight = Goals::new(Task::PickObstacle, GoalDistance::Euclidean, &c).unwrap();
        assert!(
            po.diameter() > po_straight.diameter(),
            "{} {}",
            po.diameter(),
            po_straight.diameter()
        );
    }
}
