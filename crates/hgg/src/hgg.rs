//! Hindsight goal selection: for each target pair, the achieved goal of a
//! replayed trajectory that is close to the target goal, started near the
//! target's initial state, and is valued by the critic; all targets matched
//! to distinct trajectories at minimal total cost.
//!
//! Read against `MatchSampler.update` in `learner/hgg.py`
//! (Stilwell-Git/Hindsight-Goal-Generation; zhenshan-bing/G-HGG for the
//! graph distance). For target `i` = (initial achieved goal `a_i`, desired
//! goal `g_i`) and trajectory `j` with achieved goals `x_j[t]` and clipped
//! values `V_j[t]`:
//!
//! ```text
//! cost(i, j) = c · |x_j[0] − a_i|  +  min_t ( d(x_j[t], g_i) − V_j[t] · (1 − γ) · D / L )
//! ```
//!
//! `|·|` is always the straight line (also in G-HGG), `d` is the chosen
//! [`Metric`], and `D` is the task's diameter, the largest `d(a, g)` over
//! sampled target pairs ([`estimate_diameter`]). The authors write the value
//! term as `V / (L / D / (1 − γ))`: with `V` in `[−1/(1 − γ), 0]` it is at
//! most `D / L`.

use std::fmt;

use crate::assign::{AssignError, assign};
use crate::metric::{Field, Metric, euclidean};

/// Cost standing in for an unreachable goal: `MatchSampler.get_graph_goal_distance`
/// (`learner/hgg.py`, zhenshan-bing/G-HGG) returns 9999 where the graph has
/// no path.
pub const UNREACHABLE: f32 = 9999.0;

/// HGG's hyperparameters, with the authors' defaults. Files named below are
/// in Stilwell-Git/Hindsight-Goal-Generation (zhenshan-bing/G-HGG has the
/// same values) unless another repository is named; `learner/hgg.py` holds
/// `TrajectoryPool`, `MatchSampler` and `HGGLearner`.
#[derive(Debug, Clone, PartialEq)]
pub struct HggParams {
    /// Weight `c` of the initial-state distance: `--hgg_c 3.0` (`common.py`).
    pub c: f32,
    /// Lipschitz constant `L` of the value: `--hgg_L 5.0` (`common.py`).
    pub lipschitz: f32,
    /// Discount `γ` the critic was trained with: `--gamma 0.98` (`common.py`).
    pub gamma: f32,
    /// Pool capacity and the length the candidates are padded to by
    /// repetition while fewer: `--hgg_pool_size 1000` (`common.py`,
    /// `TrajectoryPool.pad` in `learner/hgg.py`).
    pub pool_size: usize,
    /// A trajectory enters the pool only if its achieved goal moved more
    /// than this (metres, straight line, first to last): `0.01` in
    /// `HGGLearner.learn`.
    pub min_movement: f32,
    /// Gaussian noise (std, metres) the caller adds to x and y of every
    /// chosen goal on Fetch tasks, at the time it hands the goal to an
    /// episode: `MatchSampler.add_noise`, std = the task's distance
    /// threshold (0.05).
    pub goal_noise: f32,
    /// Target pairs sampled (resets) to estimate the diameter `D`: 1000 in
    /// `MatchSampler.__init__`.
    pub diameter_samples: usize,
    /// Stop HGG for good once more than this fraction of chosen goals lie
    /// within the distance threshold of fresh target goals
    /// ([`fraction_inside`]): `--stop_hgg_threshold`, default 2 (never) in
    /// zhenshan-bing/G-HGG `common.py`; its README uses 0.3 for
    /// FetchPickObstacle, FetchPushLabyrinth, FetchPickNoObstacle and 0.9
    /// for FetchPickAndThrow.
    pub stop_threshold: f32,
}

impl Default for HggParams {
    fn default() -> Self {
        Self {
            c: 3.0,
            lipschitz: 5.0,
            gamma: 0.98,
            pool_size: 1000,
            min_movement: 0.01,
            goal_noise: 0.05,
            diameter_samples: 1000,
            stop_threshold: 2.0,
        }
    }
}

/// One target pair sampled from the task (one reset).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Achieved goal at reset (the block's position).
    pub init: [f32; 3],
    /// The task's desired goal.
    pub goal: [f32; 3],
}

/// A replayed trajectory offered for matching.
#[derive(Debug, Clone, Copy)]
pub struct Candidate<'a> {
    /// Achieved goal at reset and after each step (`achieved[0]` is the
    /// trajectory's initial achieved goal).
    pub achieved: &'a [[f32; 3]],
    /// Critic value of the trajectory's initial state with goal
    /// `achieved[t]`, one per entry of `achieved`; clipped here to
    /// `[−1/(1 − γ), 0]`.
    pub values: &'a [f32],
}

/// How a target was matched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Index of the candidate trajectory.
    pub trajectory: usize,
    /// Step of that trajectory whose achieved goal was chosen.
    pub step: usize,
    /// The pair's cost in the assignment.
    pub cost: f64,
}

/// The goal chosen for one target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    /// Goal for the episode (before the caller's noise, see
    /// [`HggParams::goal_noise`]).
    pub goal: [f32; 3],
    /// The trajectory it came from; `None` when the target kept its own
    /// desired goal (no candidates, or fewer columns than targets).
    pub matched: Option<Match>,
}

/// The goals for one cycle and how far they still are from the targets.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// One choice per target, in target order.
    pub choices: Vec<Choice>,
    /// Sum of the matched costs.
    pub total_cost: f64,
    /// Mean distance (under the metric) from chosen to target goals, over
    /// the targets where it is finite (a target that kept its own goal
    /// counts 0): the curriculum's progress.
    pub mean_distance: f32,
    /// Targets whose chosen goal has no path to the target goal.
    pub unreachable: usize,
}

/// Why goals cannot be selected.
#[derive(Debug, Clone, PartialEq)]
pub enum HggError {
    /// A parameter out of range.
    BadParam {
        /// Which parameter, and what it must be.
        what: &'static str,
    },
    /// The diameter is not a positive finite number.
    BadDiameter {
        /// The value given.
        diameter: f32,
    },
    /// A candidate with no achieved goals.
    EmptyTrajectory {
        /// Index of the candidate.
        candidate: usize,
    },
    /// A candidate whose values do not match its steps one to one.
    ValuesLength {
        /// Index of the candidate.
        candidate: usize,
        /// Achieved goals given.
        steps: usize,
        /// Values given.
        values: usize,
    },
    /// A NaN or infinite coordinate or value.
    NonFinite {
        /// Where: "target" or "candidate".
        what: &'static str,
        /// Index of the target or candidate.
        index: usize,
    },
    /// The assignment failed (a bug: costs are finite by construction).
    Assign(AssignError),
}

impl fmt::Display for HggError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BadParam { what } => write!(f, "bad HGG parameter: {what}"),
            Self::BadDiameter { diameter } => write!(
                f,
                "diameter {diameter}: give a positive finite value, e.g. estimate_diameter over \
                 sampled target pairs"
            ),
            Self::EmptyTrajectory { candidate } => write!(
                f,
                "candidate {candidate} has no achieved goals: give at least the one at reset"
            ),
            Self::ValuesLength {
                candidate,
                steps,
                values,
            } => write!(
                f,
                "candidate {candidate} has {steps} achieved goals but {values} values: give one \
                 value per achieved goal"
            ),
            Self::NonFinite { what, index } => {
                write!(
                    f,
                    "{what} {index} has a NaN or infinite number: check its goals and values"
                )
            }
            Self::Assign(e) => write!(f, "assignment failed: {e}"),
        }
    }
}

impl std::error::Error for HggError {}

impl From<AssignError> for HggError {
    fn from(e: AssignError) -> Self {
        Self::Assign(e)
    }
}

/// The goal selector: parameters, goal metric and task diameter.
#[derive(Debug, Clone)]
pub struct Hgg {
    params: HggParams,
    metric: Metric,
    diameter: f32,
}

impl Hgg {
    /// A selector; `diameter` is `D` of the value-term scale (see the
    /// module doc and [`estimate_diameter`]).
    pub fn new(params: HggParams, metric: Metric, diameter: f32) -> Result<Self, HggError> {
        let p = &params;
        if !(p.c.is_finite() && p.c >= 0.0) {
            return Err(HggError::BadParam {
                what: "c must be finite and >= 0",
            });
        }
        if !(p.lipschitz.is_finite() && p.lipschitz > 0.0) {
            return Err(HggError::BadParam {
                what: "lipschitz must be finite and > 0",
            });
        }
        if !(p.gamma >= 0.0 && p.gamma < 1.0) {
            return Err(HggError::BadParam {
                what: "gamma must lie in [0, 1)",
            });
        }
        if !(diameter.is_finite() && diameter > 0.0) {
            return Err(HggError::BadDiameter { diameter });
        }
        Ok(Self {
            params,
            metric,
            diameter,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &HggParams {
        &self.params
    }

    /// The goal metric.
    pub fn metric(&self) -> &Metric {
        &self.metric
    }

    /// The task diameter `D`.
    pub fn diameter(&self) -> f32 {
        self.diameter
    }

    /// Chooses one goal per target from the candidates' achieved goals.
    ///
    /// Columns of the assignment are the candidates; while there are fewer
    /// than [`HggParams::pool_size`], they are repeated in turn up to that
    /// many (the authors' `pad`), so one trajectory may serve several
    /// targets. If there are still fewer columns than targets, the targets
    /// left out keep their own desired goal (the assignment then picks which
    /// targets are served); with no candidates at all every target keeps its
    /// desired goal, as the authors do before the pool has anything.
    ///
    /// Targets are scored on scoped threads, one slice per available core;
    /// the result does not depend on the thread count.
    pub fn select(&self, targets: &[Target], candidates: &[Candidate<'_>]) -> Result<Selection, HggError> {
        check_inputs(targets, candidates)?;
        let (fields, best) = self.score(targets, candidates);
        let (rows, n) = (targets.len(), candidates.len());
        let mut choices: Vec<Choice> = targets
            .iter()
            .map(|t| Choice {
                goal: t.goal,
                matched: None,
            })
            .collect();
        let mut total_cost = 0.0;

        if n > 0 && rows > 0 {
            let cols = n.max(self.params.pool_size);
            let column = |k: usize| k % n;
            let matched: Vec<(usize, usize)> = if cols >= rows {
                let costs: Vec<f64> = (0..rows * cols)
                    .map(|e| best[(e / cols) * n + column(e % cols)].1)
                    .collect();
                let a = assign(&costs, rows, cols)?;
                a.col_of_row.iter().enumerate().map(|(i, &k)| (i, column(k))).collect()
            } else {
                // Fewer columns than targets: give each column a target.
                let costs: Vec<f64> = (0..cols * rows)
                    .map(|e| best[(e % rows) * n + column(e / rows)].1)
                    .collect();
                let a = assign(&costs, cols, rows)?;
                a.col_of_row.iter().enumerate().map(|(k, &i)| (i, column(k))).collect()
            };
            for (i, j) in matched {
                let (step, cost) = best[i * n + j];
                choices[i] = Choice {
                    goal: candidates[j].achieved[step],
                    matched: Some(Match {
                        trajectory: j,
                        step,
                        cost,
                    }),
                };
                total_cost += cost;
            }
        }

        let mut sum = 0.0f64;
        let mut unreachable = 0;
        for (choice, field) in choices.iter().zip(&fields) {
            let d = field.distance(choice.goal);
            if d.is_finite() {
                sum += f64::from(d);
            } else {
                unreachable += 1;
            }
        }
        let reached = rows - unreachable;
        let mean_distance = if reached > 0 {
            (sum / reached as f64) as f32
        } else {
            0.0
        };
        Ok(Selection {
            choices,
            total_cost,
            mean_distance,
            unreachable,
        })
    }

    /// Each target's distance field, and the best step and cost of every
    /// (target, candidate) pair, row after row. Targets are independent
    /// (one Dijkstra each on the grid), so they are spread over threads.
    fn score(&self, targets: &[Target], candidates: &[Candidate<'_>]) -> (Vec<Field<'_>>, Vec<(usize, f64)>) {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let chunk = targets.len().div_ceil(threads.max(1)).max(1);
        let scored: Vec<(Field<'_>, Vec<(usize, f64)>)> = std::thread::scope(|scope| {
            let workers: Vec<_> = targets
                .chunks(chunk)
                .map(|part| {
                    scope.spawn(move || {
                        part.iter()
                            .map(|t| {
                                let field = self.metric.field(t.goal);
                                let row = candidates.iter().map(|c| self.pair_cost(t, &field, c)).collect();
                                (field, row)
                            })
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            workers
                .into_iter()
                .flat_map(|w| w.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
                .collect()
        });
        let mut fields = Vec::with_capacity(targets.len());
        let mut best = Vec::with_capacity(targets.len() * candidates.len());
        for (field, row) in scored {
            fields.push(field);
            best.extend(row);
        }
        (fields, best)
    }

    /// The best step of `cand` for `target` and the pair's cost.
    fn pair_cost(&self, target: &Target, field: &Field<'_>, cand: &Candidate<'_>) -> (usize, f64) {
        let p = &self.params;
        let floor = -1.0 / (1.0 - p.gamma);
        let scale = (1.0 - p.gamma) * self.diameter / p.lipschitz;
        let mut best = (0, f32::INFINITY);
        for (t, (&x, &v)) in cand.achieved.iter().zip(cand.values).enumerate() {
            // A step equal to the one before (the block at rest) cannot do better.
            if t > 0 && x == cand.achieved[t - 1] && v == cand.values[t - 1] {
                continue;
            }
            let d = field.distance(x);
            let d = if d.is_finite() { d } else { UNREACHABLE };
            let term = d - v.clamp(floor, 0.0) * scale;
            if term < best.1 {
                best = (t, term);
            }
        }
        let start = p.c * euclidean(cand.achieved[0], target.init);
        (best.0, f64::from(start) + f64::from(best.1))
    }
}

fn check_inputs(targets: &[Target], candidates: &[Candidate<'_>]) -> Result<(), HggError> {
    let finite = |p: &[f32; 3]| p.iter().all(|v| v.is_finite());
    if let Some(index) = targets.iter().position(|t| !(finite(&t.init) && finite(&t.goal))) {
        return Err(HggError::NonFinite { what: "target", index });
    }
    for (candidate, c) in candidates.iter().enumerate() {
        if c.achieved.is_empty() {
            return Err(HggError::EmptyTrajectory { candidate });
        }
        if c.values.len() != c.achieved.len() {
            return Err(HggError::ValuesLength {
                candidate,
                steps: c.achieved.len(),
                values: c.values.len(),
            });
        }
        if !(c.achieved.iter().all(finite) && c.values.iter().all(|v| v.is_finite())) {
            return Err(HggError::NonFinite {
                what: "candidate",
                index: candidate,
            });
        }
    }
    Ok(())
}

/// The task diameter `D`: the largest finite distance from a target's
/// initial achieved goal to its desired goal (the authors sample 1000
/// resets, [`HggParams::diameter_samples`]). Unreachable pairs are skipped
/// (G-HGG counts them as 9999); 0 when there is no finite pair.
pub fn estimate_diameter(metric: &Metric, samples: &[Target]) -> f32 {
    samples
        .iter()
        .map(|t| metric.distance(t.init, t.goal))
        .filter(|d| d.is_finite())
        .fold(0.0, f32::max)
}

/// Fraction of `goals` lying within `threshold` (straight line, inclusive)
/// of at least one of `samples`: G-HGG's "average inside", the chosen goals
/// against fresh target goals (one per episode), checked after every cycle
/// but the first; above [`HggParams::stop_threshold`], HGG stops. 0 when
/// `goals` is empty.
pub fn fraction_inside(goals: &[[f32; 3]], samples: &[[f32; 3]], threshold: f32) -> f32 {
    if goals.is_empty() {
        return 0.0;
    }
    let inside = goals
        .iter()
        .filter(|&&g| samples.iter().any(|&s| euclidean(g, s) <= threshold))
        .count();
    inside as f32 / goals.len() as f32
}

#[cfg(test)]
mod tests;
