//! Queries on one Dijkstra's result: the distance from any point to the
//! goal it ran from, joining the point to the goal's taut paths through the
//! grid. The sweep itself is [`GridDistance::from_goal`].

use super::{GridDistance, SOURCE};
use crate::metric::euclidean;

/// Distances to one goal, from one Dijkstra run; query it for many points.
#[derive(Debug, Clone)]
pub struct GoalField<'g> {
    pub(super) grid: &'g GridDistance,
    pub(super) goal: [f32; 3],
    /// The goal clamped into the workspace, where the paths start.
    pub(super) source: [f32; 3],
    pub(super) dist: Vec<f32>,
    /// Per node, the node (or `SOURCE`) its taut path hangs from.
    pub(super) parent: Vec<u32>,
}

impl GoalField<'_> {
    /// The goal this field measures to.
    pub fn goal(&self) -> [f32; 3] {
        self.goal
    }

    /// Distance from `p` to the goal avoiding the grown obstacles: the
    /// straight line when it is clear, otherwise [`Self::path_distance`].
    /// Never less than the straight-line distance; `f32::INFINITY` when the
    /// goal cannot be reached from `p` through free space.
    pub fn distance(&self, p: [f32; 3]) -> f32 {
        if self.grid.segment_is_clear(p, self.goal) {
            euclidean(p, self.goal)
        } else {
            self.path_distance(p)
        }
    }

    /// Distance through the grid, even where the straight line is clear (the
    /// authors' measure, but along taut paths): `p` and the goal are clamped
    /// into the workspace (the clamped-off lengths are added); `p` joins the
    /// path of its nearest node, going straight to that path's next turn if
    /// it sees it; if it cannot (the node blocked or hidden), the best such
    /// join over its cell's corners; if none (`p` inside an obstacle's
    /// margin), the free node nearest its nearest node. `f32::INFINITY` when
    /// no path exists.
    pub fn path_distance(&self, p: [f32; 3]) -> f32 {
        let grid = self.grid;
        let inside = grid.clamp(p);
        // Usually the nearest node is free and seen, and so is the node its
        // taut path turns at: join there. Otherwise try every cell corner.
        let mut best = f32::INFINITY;
        if let Some(joined) = self.join(inside, grid.round(inside)) {
            best = joined;
        } else {
            for c in grid.corners(inside) {
                best = best.min(self.join(inside, c).unwrap_or(f32::INFINITY));
            }
        }
        if best == f32::INFINITY {
            let Some(node) = grid.nearest_free(inside) else {
                return f32::INFINITY;
            };
            best = euclidean(inside, grid.pos[node]) + self.dist[node];
        }
        euclidean(p, inside) + best + euclidean(self.source, self.goal)
    }

    /// Length from `q` into the goal's path through node `c`: straight to
    /// the node `c` hangs from if `q` sees it, else via `c` if `q` sees `c`.
    fn join(&self, q: [f32; 3], c: usize) -> Option<f32> {
        let grid = self.grid;
        if !(grid.free[c] && self.dist[c].is_finite()) {
            return None;
        }
        let (up_at, up_dist) = self.hang(self.parent[c]);
        if grid.segment_is_clear(q, up_at) {
            Some(euclidean(q, up_at) + up_dist)
        } else if grid.segment_is_clear(q, grid.pos[c]) {
            Some(euclidean(q, grid.pos[c]) + self.dist[c])
        } else {
            None
        }
    }

    /// Where a path hanging from `parent` continues, and its distance there.
    fn hang(&self, parent: u32) -> ([f32; 3], f32) {
        if parent == SOURCE {
            (self.source, 0.0)
        } else {
            (self.grid.pos[parent as usize], self.dist[parent as usize])
        }
    }
}
