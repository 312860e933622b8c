//! Hindsight Goal Generation: the goal-choosing core of HGG (Ren et al.,
//! NeurIPS 2019, "Exploration via Hindsight Goal Generation") and G-HGG
//! (Bing et al., graph-based HGG with obstacle-aware distances).
//!
//! Each cycle, the learner samples target pairs from the task (initial
//! achieved goal, desired goal), values the achieved goals of its recent
//! trajectories with its critic, and asks [`Hgg::select`] for one
//! intermediate goal per episode: the assignment ([`assign`]) of targets to
//! trajectories that minimises distance to the targets, dissimilarity of
//! starts, and lack of value. The goal distance is a [`Metric`]: straight
//! line (HGG) or around obstacles on a grid graph ([`GridDistance`], G-HGG).
//!
//! ```
//! use qmp_hgg::{Candidate, Hgg, HggParams, Metric, Target};
//!
//! let hgg = Hgg::new(HggParams::default(), Metric::Euclidean, 0.3).unwrap();
//! let targets = [Target { init: [1.3, 0.5, 0.425], goal: [1.3, 0.95, 0.425] }];
//! let achieved = [[1.3, 0.5, 0.425], [1.3, 0.6, 0.425], [1.3, 0.7, 0.425]];
//! let values = [0.0, -2.0, -5.0]; // critic: Q(s0 of that episode, goal = achieved[t])
//! let selection = hgg.select(&targets, &[Candidate { achieved: &achieved, values: &values }]).unwrap();
//! assert_eq!(selection.choices[0].goal, [1.3, 0.7, 0.425]);
//! ```
//!
//! What it is not: it owns no replay (the caller offers its recent
//! trajectories), critic, environment or randomness.
//! It takes plain numbers and returns goals; the caller adds the goal noise,
//! runs the episodes and keeps the stop rule's state. No dependencies.

#![forbid(unsafe_code)]
#![warn(missing_docs)]

mod assign;
mod graph;
mod hgg;
mod metric;
#[cfg(test)]
mod test_rng;

pub use assign::{AssignError, Assignment, assign};
pub use graph::{GHGG_MARGIN, GHGG_NODES, GoalField, GraphError, GridDistance, GridSpec, MAX_NODES, Obstacle};
pub use hgg::{
    Candidate, Choice, Hgg, HggError, HggParams, Match, Selection, Target, UNREACHABLE, estimate_diameter,
    fraction_inside,
};
pub use metric::{Field, Metric, euclidean};
