//! Running mean/std input normaliser (std floored at 0.01, output clipped to ±5).

use serde::{Deserialize, Serialize};

/// Smallest standard deviation used to scale an input (SPEC: 0.01).
pub const STD_FLOOR: f32 = 0.01;
/// Normalised inputs are clipped to `[-CLIP, CLIP]` (SPEC: 5).
pub const CLIP: f32 = 5.0;

/// Running statistics of a vector input over everything it was shown.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Per-component sums.
    pub sum: Vec<f64>,
    /// Per-component sums of squares.
    pub sumsq: Vec<f64>,
    /// Rows seen.
    pub count: f64,
    /// Current mean (recomputed by [`Normalizer::update`]).
    pub mean: Vec<f32>,
    /// Current standard deviation, floored.
    pub std: Vec<f32>,
}

impl Normalizer {
    /// Statistics for `dim` components: mean 0, std 1 until data arrives.
    pub fn new(dim: usize) -> Self {
        Normalizer {
            sum: vec![0.0; dim],
            sumsq: vec![0.0; dim],
            count: 0.0,
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Width of the input.
    pub fn dim(&self) -> usize {
        self.sum.len()
    }

    /// Adds `rows` (row-major, `dim` columns) and refreshes mean and std.
    pub fn update(&mut self, rows: &[f32]) {
        let dim = self.dim();
        assert_eq!(rows.len() % dim, 0, "rows must have {dim} columns");
        for row in rows.chunks_exact(dim) {
            for ((s, q), &x) in self.sum.iter_mut().zip(&mut self.sumsq).zip(row) {
                *s += x as f64;
                *q += (x as f64) * (x as f64);
            }
        }
        self.count += (rows.len() / dim) as f64;
        for i in 0..dim {
            let mean = self.sum[i] / self.count;
            let var = (self.sumsq[i] / self.count - mean * mean).max(0.0);
            self.mean[i] = mean as f32;
            self.std[i] = (var.sqrt() as f32).max(STD_FLOOR);
        }
    }

    /// Writes the normalised, clipped `x` into `out`.
    pub fn normalize_into(&self, x: &[f32], out: &mut [f32]) {
        for (((o, &x), &m), &s) in out.iter_mut().zip(x).zip(&self.mean).zip(&self.std) {
            *o = ((x - m) / s).clamp(-CLIP, CLIP);
        }
    }
}

/// The network input: observation and goal, each with its own statistics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputNormalizer {
    /// Observation statistics.
    pub obs: Normalizer,
    /// Goal statistics.
    pub goal: Normalizer,
}

impl InputNormalizer {
    /// Fresh statistics for the given widths.
    pub fn new(obs_dim: usize, goal_dim: usize) -> Self {
        InputNormalizer {
            obs: Normalizer::new(obs_dim),
            goal: Normalizer::new(goal_dim),
        }
    }

    /// Width of the network input (observation then goal).
    pub fn input_dim(&self) -> usize {
        self.obs.dim() + self.goal.dim()
    }

    /// Normalised `obs ++ goal` rows for row-major batches of observations and goals.
    pub fn normalize_batch(&self, obs: &[f32], goals: &[f32]) -> Vec<f32> {
        let (od, gd) = (self.obs.dim(), self.goal.dim());
        let n = obs.len() / od;
        assert_eq!(goals.len(), n * gd, "one goal per observation");
        let mut x = Vec::with_capacity(n * (od + gd));
        for i in 0..n {
            self.push_row(&obs[i * od..(i + 1) * od], &goals[i * gd..(i + 1) * gd], &mut x);
        }
        x
    }

    /// Appends the normalised `obs ++ goal` row to `out`.
    pub fn push_row(&self, obs: &[f32], goal: &[f32], out: &mut Vec<f32>) {
        let (o, g) = (self.obs.dim(), self.goal.dim());
        let start = out.len();
        out.resize(start + o + g, 0.0);
        self.obs.normalize_into(obs, &mut out[start..start + o]);
        self.goal.normalize_into(goal, &mut out[start + o..]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_match_a_direct_computation() {
        let rows: Vec<f32> = (0..300).map(|i| ((i * 37 % 101) as f32) * 0.1 - 3.0).collect();
        let mut n = Normalizer::new(3);
        n.update(&rows[..150]);
        n.update(&rows[150..]);
        for c in 0..3 {
            let col: Vec<f64> = rows.iter().skip(c).step_by(3).map(|&x| x as f64).collect();
            let mean = col.iter().sum::<f64>() / col.len() as f64;
            let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / col.len() as f64;
            assert!((n.mean[c] as f64 - mean).abs() < 1e-5);
            assert!((n.std[c] as f64 - var.sqrt()).abs() < 1e-5);
        }
    }

    #[test]
    fn std_is_floored_and_output_clipped() {
        let mut n = Normalizer::new(2);
        n.update(&[1.0, 0.0, 1.0, 10.0]);
        assert_eq!(n.std[0], STD_FLOOR, "constant column");
        let mut out = [0.0; 2];
        n.normalize_into(&[2.0, 5.0], &mut out);
        assert_eq!(out[0], CLIP, "(2 - 1) / 0.01 = 100, clipped");
        assert!((out[1] - 0.0).abs() < 1e-6);
    }

    #[test]
    fn input_rows_are_obs_then_goal() {
        let mut n = InputNormalizer::new(2, 1);
        n.obs.update(&[0.0, 0.0, 2.0, 2.0]);
        n.goal.update(&[1.0, 3.0]);
        let mut out = vec![];
        n.push_row(&[2.0, 0.0], &[3.0], &mut out);
        assert_eq!(out, vec![1.0, -1.0, 1.0]);
    }
}
