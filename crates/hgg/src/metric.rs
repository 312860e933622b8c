//! The goal distance HGG uses, behind one interface: straight-line (HGG) or
//! around obstacles on a grid (G-HGG).
//!
//! Distances to one goal are asked for many points (every step of every
//! replayed trajectory), so a [`Metric`] first makes a [`Field`] for the goal
//! (for the grid, one Dijkstra) and the field answers each point.

use crate::graph::{GoalField, GridDistance};

/// Straight-line distance between two points.
pub fn euclidean(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// Which distance between achieved and desired goals.
#[derive(Debug, Clone)]
pub enum Metric {
    /// Straight line, as in HGG.
    Euclidean,
    /// Around obstacles, as in G-HGG (boxed: the grid is large).
    Graph(Box<GridDistance>),
}

impl Metric {
    /// The grid metric.
    pub fn graph(grid: GridDistance) -> Self {
        Self::Graph(Box::new(grid))
    }

    /// Prepares distances to `goal`.
    pub fn field(&self, goal: [f32; 3]) -> Field<'_> {
        match self {
            Self::Euclidean => Field::Euclidean(goal),
            Self::Graph(grid) => Field::Graph(grid.from_goal(goal)),
        }
    }

    /// Distance from `a` to `b`. For the grid this runs a Dijkstra each
    /// call; use [`Self::field`] when measuring many points to one goal.
    pub fn distance(&self, a: [f32; 3], b: [f32; 3]) -> f32 {
        self.field(b).distance(a)
    }
}

/// Distances to one goal under a [`Metric`].
#[derive(Debug, Clone)]
pub enum Field<'m> {
    /// Straight line to this goal.
    Euclidean([f32; 3]),
    /// Around obstacles (see [`GoalField::distance`]; may be infinite).
    Graph(GoalField<'m>),
}

impl Field<'_> {
    /// The goal measured to.
    pub fn goal(&self) -> [f32; 3] {
        match self {
            Self::Euclidean(goal) => *goal,
            Self::Graph(field) => field.goal(),
        }
    }

    /// Distance from `p` to the goal; `f32::INFINITY` if the grid has no
    /// path.
    pub fn distance(&self, p: [f32; 3]) -> f32 {
        match self {
            Self::Euclidean(goal) => euclidean(p, *goal),
            Self::Graph(field) => field.distance(p),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::{GridSpec, Obstacle};

    #[test]
    fn euclidean_is_the_norm() {
        assert_eq!(euclidean([0.0; 3], [3.0, 4.0, 0.0]), 5.0);
        assert_eq!(euclidean([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]), 0.0);
    }

    #[test]
    fn both_metrics_through_one_interface() {
        let wall = Obstacle {
            centre: [0.5, 0.5, 0.25],
            half: [0.6, 0.02, 0.25],
        };
        let grid = GridDistance::new(&GridSpec::new([0.0; 3], [1.0; 3]), &[wall]).unwrap();
        let (a, b) = ([0.5, 0.2, 0.1], [0.5, 0.8, 0.1]);
        let metrics = [Metric::Euclidean, Metric::graph(grid)];
        let d: Vec<f32> = metrics.iter().map(|m| m.distance(a, b)).collect();
        assert!((d[0] - 0.6).abs() < 1e-6);
        assert!(d[1] > d[0] + 0.5, "{d:?}");
        for m in &metrics {
            assert_eq!(m.field(b).goal(), b);
            assert_eq!(m.field(b).distance(a), m.distance(a, b));
        }
    }
}
