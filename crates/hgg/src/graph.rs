//! Obstacle-aware distance on a grid graph, the metric of G-HGG.
//!
//! The workspace box is sampled by a regular grid of nodes; nodes inside an
//! obstacle (grown by a safety margin) are dropped, and each free node is
//! linked to its neighbours by straight edges that stay clear of the grown
//! obstacles. [`GridDistance::from_goal`] runs one Dijkstra from a goal and
//! returns a [`GoalField`] that answers "how far is this point from the goal,
//! going around obstacles" for as many points as needed.
//!
//! Paths are measured any-angle: the Dijkstra lets a node hang straight from
//! an earlier node it can see (Basic Theta*), so a path is a taut polyline
//! rather than a staircase along grid edges, and exact in free space.
//!
//! How this differs from the authors' `DistanceGraph` (`envs/distance_graph.py`
//! in the G-HGG code, e.g. Hongkuan-Zhou/G-HGG-KukaEnv; zhenshan-bing/G-HGG
//! loads it from there):
//! - both link the 26 neighbours, but they check only the end nodes of an
//!   edge and measure along the edges (straight lines come out up to about
//!   25% long on their anisotropic 31x31x11 grid); we check each edge's
//!   segment, so thin obstacles cannot be jumped over, and measure taut
//!   paths (a 98-neighbour staircase was still 12% long, and 3x slower);
//! - they always measure through the grid; we take the straight line when it
//!   is clear;
//! - they return infinity for points outside the workspace and for points
//!   whose nearest node is blocked; we clamp into the workspace (adding the
//!   clamped-off length) and join a point to the path of a cell corner it
//!   sees, or failing that to the free node nearest its nearest node.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::fmt;

use crate::metric::euclidean;

mod field;
pub use field::GoalField;

/// Nodes per axis (x, y, z) of the authors' grid: `--n_x 31 --n_y 31 --n_z 11`
/// (`common.py` in zhenshan-bing/G-HGG; also its README's G-HGG commands for
/// FetchPushLabyrinth, FetchPickObstacle and FetchPickNoObstacle).
pub const GHGG_NODES: [usize; 3] = [31, 31, 11];

/// Growth of every obstacle half-extent on each side, metres: `l += 0.02`
/// (and `w`, `h`) in `DistanceGraph.is_obstacle`, `envs/distance_graph.py`.
pub const GHGG_MARGIN: f32 = 0.02;

/// Most nodes a grid may have (node indices and link masks stay small).
pub const MAX_NODES: usize = 1 << 22;

/// An axis-aligned box obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Centre of the box.
    pub centre: [f32; 3],
    /// Half extents along x, y, z (MuJoCo's `size`).
    pub half: [f32; 3],
}

/// How to lay the grid: workspace box, resolution and obstacle margin.
#[derive(Debug, Clone, PartialEq)]
pub struct GridSpec {
    /// Lower corner of the workspace.
    pub lo: [f32; 3],
    /// Upper corner of the workspace.
    pub hi: [f32; 3],
    /// Nodes along x, y, z, corners included (at least 2 each).
    pub nodes: [usize; 3],
    /// Growth of each obstacle half-extent, metres.
    pub margin: f32,
}

impl GridSpec {
    /// A workspace box with the authors' resolution ([`GHGG_NODES`]) and
    /// margin ([`GHGG_MARGIN`]). Their FetchPickObstacle box is
    /// x 1.05..1.55, y 0.40..1.10, z 0.40..0.80 (`adapt_dict["field"]` in
    /// `gym/envs/robotics/fetch/pick_obstacle.py` of mbrucker07/gym).
    pub fn new(lo: [f32; 3], hi: [f32; 3]) -> Self {
        Self {
            lo,
            hi,
            nodes: GHGG_NODES,
            margin: GHGG_MARGIN,
        }
    }

    /// Sets the node counts per axis.
    pub fn with_nodes(mut self, nodes: [usize; 3]) -> Self {
        self.nodes = nodes;
        self
    }

    /// Sets the node counts so that cells are at most `cell` metres wide.
    pub fn with_cell(mut self, cell: f32) -> Self {
        for k in 0..3 {
            let spans = ((self.hi[k] - self.lo[k]) / cell).ceil();
            self.nodes[k] = if spans.is_finite() && spans >= 1.0 {
                spans as usize + 1
            } else {
                0
            };
        }
        self
    }

    /// Sets the obstacle margin.
    pub fn with_margin(mut self, margin: f32) -> Self {
        self.margin = margin;
        self
    }
}

/// Why a grid cannot be built.
#[derive(Debug, Clone, PartialEq)]
pub enum GraphError {
    /// The workspace box is empty or not finite along an axis.
    EmptyBox {
        /// Axis (0 = x, 1 = y, 2 = z).
        axis: usize,
        /// Lower bound given.
        lo: f32,
        /// Upper bound given.
        hi: f32,
    },
    /// Fewer than two nodes along an axis.
    TooFewNodes {
        /// Axis (0 = x, 1 = y, 2 = z).
        axis: usize,
        /// Nodes asked for.
        nodes: usize,
    },
    /// More nodes than [`MAX_NODES`].
    TooManyNodes {
        /// Nodes asked for (saturated).
        total: usize,
    },
    /// The margin is negative or not finite.
    BadMargin {
        /// The margin given.
        margin: f32,
    },
    /// An obstacle with a non-finite value or a negative half extent.
    BadObstacle {
        /// Index in the obstacle list.
        index: usize,
    },
}

impl fmt::Display for GraphError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::EmptyBox { axis, lo, hi } => write!(
                f,
                "workspace axis {axis} runs from {lo} to {hi}: give finite bounds with lo < hi"
            ),
            Self::TooFewNodes { axis, nodes } => write!(
                f,
                "{nodes} nodes along axis {axis}: give at least 2 (or a positive cell size)"
            ),
            Self::TooManyNodes { total } => write!(
                f,
                "{total} grid nodes, more than {MAX_NODES}: use fewer nodes or larger cells"
            ),
            Self::BadMargin { margin } => {
                write!(f, "obstacle margin {margin}: give a finite margin >= 0")
            }
            Self::BadObstacle { index } => write!(
                f,
                "obstacle {index} has a non-finite value or a negative half extent: fix its \
                 centre and half sizes"
            ),
        }
    }
}

impl std::error::Error for GraphError {}

/// One neighbour offset: index difference and edge length.
#[derive(Debug, Clone, Copy)]
struct Step {
    offset: [isize; 3],
    delta: isize,
    length: f32,
}

/// The grid graph: free nodes and clear edges, ready for Dijkstra.
#[derive(Debug, Clone)]
pub struct GridDistance {
    lo: [f32; 3],
    hi: [f32; 3],
    n: [usize; 3],
    cell: [f32; 3],
    /// Grown obstacles as (lower, upper) corners.
    boxes: Vec<([f32; 3], [f32; 3])>,
    free: Vec<bool>,
    /// Neighbour offsets, paired: `steps[2h + 1]` is `steps[2h]` reversed.
    steps: Vec<Step>,
    /// Per node, bit `s` set when the edge along `steps[s]` exists.
    links: Vec<u32>,
    /// Per node, the nearest free node (itself if free); `NO_NODE` if none.
    snap: Vec<u32>,
    /// Per node, its position.
    pos: Vec<[f32; 3]>,
}

/// Marks "no free node" in `GridDistance::snap` and "not reached" in a
/// field's parents.
const NO_NODE: u32 = u32::MAX;

/// A field's parent that is the goal point itself, not a node.
const SOURCE: u32 = u32::MAX - 1;

impl GridDistance {
    /// Lays the grid over `spec`'s workspace, drops nodes inside the grown
    /// `obstacles` and links the rest.
    pub fn new(spec: &GridSpec, obstacles: &[Obstacle]) -> Result<Self, GraphError> {
        for axis in 0..3 {
            let (lo, hi) = (spec.lo[axis], spec.hi[axis]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(GraphError::EmptyBox { axis, lo, hi });
            }
            if spec.nodes[axis] < 2 {
                return Err(GraphError::TooFewNodes {
                    axis,
                    nodes: spec.nodes[axis],
                });
            }
        }
        let total = spec.nodes.iter().fold(1usize, |t, &n| t.saturating_mul(n));
        if total > MAX_NODES {
            return Err(GraphError::TooManyNodes { total });
        }
        if !(spec.margin.is_finite() && spec.margin >= 0.0) {
            return Err(GraphError::BadMargin { margin: spec.margin });
        }
        let mut boxes = Vec::with_capacity(obstacles.len());
        for (index, o) in obstacles.iter().enumerate() {
            let ok = (0..3).all(|k| o.centre[k].is_finite() && o.half[k].is_finite() && o.half[k] >= 0.0);
            if !ok {
                return Err(GraphError::BadObstacle { index });
            }
            let grown = o.half.map(|h| h + spec.margin);
            boxes.push((
                [0, 1, 2].map(|k| o.centre[k] - grown[k]),
                [0, 1, 2].map(|k| o.centre[k] + grown[k]),
            ));
        }

        let n = spec.nodes;
        let cell = [0, 1, 2].map(|k| (spec.hi[k] - spec.lo[k]) / (n[k] - 1) as f32);
        let mut grid = Self {
            lo: spec.lo,
            hi: spec.hi,
            n,
            cell,
            boxes,
            free: Vec::new(),
            steps: neighbour_steps(n, cell),
            links: vec![0; total],
            snap: Vec::new(),
            pos: Vec::new(),
        };
        grid.pos = (0..total).map(|i| grid.locate(i)).collect();
        grid.free = grid.pos.iter().map(|&p| grid.point_is_free(p)).collect();
        grid.link();
        grid.snap = (0..total).map(|i| grid.search_free(i)).collect();
        Ok(grid)
    }

    /// Sets, for every pair of free nodes one step apart, the link bits in
    /// both directions when the segment between them is clear.
    fn link(&mut self) {
        // An edge spans at most one cell per axis, so from a node farther
        // than that from every box no edge can meet one.
        let reach = self.cell.map(|c| 1.01 * c);
        let grown: Vec<_> = self
            .boxes
            .iter()
            .map(|(lo, hi)| ([0, 1, 2].map(|k| lo[k] - reach[k]), [0, 1, 2].map(|k| hi[k] + reach[k])))
            .collect();
        for node in 0..self.free.len() {
            if !self.free[node] {
                continue;
            }
            let ijk = self.coords(node);
            let a = self.position(node);
            let near = grown
                .iter()
                .any(|(lo, hi)| (0..3).all(|k| lo[k] <= a[k] && a[k] <= hi[k]));
            for pair in 0..self.steps.len() / 2 {
                let step = self.steps[2 * pair];
                let Some(other) = self.neighbour(ijk, step) else {
                    continue;
                };
                if self.free[other] && (!near || self.segment_is_clear(a, self.position(other))) {
                    self.links[node] |= 1 << (2 * pair);
                    self.links[other] |= 1 << (2 * pair + 1);
                }
            }
        }
    }

    /// Node counts along x, y, z.
    pub fn nodes(&self) -> [usize; 3] {
        self.n
    }

    /// Spacing between neighbouring nodes along x, y, z.
    pub fn cell(&self) -> [f32; 3] {
        self.cell
    }

    /// How many nodes lie outside every grown obstacle.
    pub fn free_nodes(&self) -> usize {
        self.free.iter().filter(|&&f| f).count()
    }

    /// Whether `p` lies outside every grown obstacle (box boundaries count
    /// as inside).
    pub fn point_is_free(&self, p: [f32; 3]) -> bool {
        !self
            .boxes
            .iter()
            .any(|(lo, hi)| (0..3).all(|k| lo[k] <= p[k] && p[k] <= hi[k]))
    }

    /// Whether the straight segment `a`–`b` misses every grown obstacle.
    pub fn segment_is_clear(&self, a: [f32; 3], b: [f32; 3]) -> bool {
        !self.boxes.iter().any(|(lo, hi)| segment_hits_box(a, b, lo, hi))
    }

    /// `p` moved to the nearest point of the workspace box.
    pub fn clamp(&self, p: [f32; 3]) -> [f32; 3] {
        [0, 1, 2].map(|k| p[k].max(self.lo[k]).min(self.hi[k]))
    }

    /// Measures every node's distance to `goal` around the obstacles (one
    /// any-angle Dijkstra, see `sweep`) and returns the field that answers
    /// queries. A goal outside the workspace is clamped into it first; with
    /// no free node at all, every distance through the grid is infinite.
    pub fn from_goal(&self, goal: [f32; 3]) -> GoalField<'_> {
        let source = self.clamp(goal);
        let mut dist = vec![f32::INFINITY; self.free.len()];
        let mut parent = vec![NO_NODE; self.free.len()];
        self.sweep(source, &mut dist, &mut parent);
        GoalField {
            grid: self,
            goal,
            source,
            dist,
            parent,
        }
    }

    /// Shortest paths from the point `source` to every node: Dijkstra over
    /// the grid edges, except that a node may hang straight from its
    /// predecessor's own predecessor when the segment between them is clear
    /// (Basic Theta*, Nash et al., AAAI 2007). Lengths are those of taut
    /// polylines, not grid staircases, and exact in free space; each is the
    /// length of a real clear polyline, so never below the true distance
    /// around the obstacles. `parent[v]` is `SOURCE` where `v` hangs from
    /// the source point itself.
    fn sweep(&self, source: [f32; 3], dist: &mut [f32], parent: &mut [u32]) {
        // Distances are non-negative, so their bits sort like the values:
        // key = distance bits above, node below, one integer to compare.
        let key = |d: f32, node: usize| Reverse(u64::from(d.to_bits()) << 32 | node as u64);
        let mut heap = BinaryHeap::new();
        // Seed the corners of the source's cell that see it; failing that
        // (the source inside an obstacle's margin), its nearest free node.
        let mut seeds: Vec<usize> = self
            .corners(source)
            .into_iter()
            .filter(|&c| self.free[c] && self.segment_is_clear(source, self.pos[c]))
            .collect();
        if seeds.is_empty() {
            seeds.extend(self.nearest_free(source));
        }
        for c in seeds {
            dist[c] = euclidean(source, self.pos[c]);
            parent[c] = SOURCE;
            heap.push(key(dist[c], c));
        }
        let mut settled = vec![false; dist.len()];
        while let Some(Reverse(k)) = heap.pop() {
            let node = (k & u64::from(u32::MAX)) as usize;
            if settled[node] {
                continue;
            }
            settled[node] = true;
            let up = parent[node];
            let (up_at, up_dist) = if up == SOURCE {
                (source, 0.0)
            } else {
                (self.pos[up as usize], dist[up as usize])
            };
            let mut links = self.links[node];
            while links != 0 {
                let s = links.trailing_zeros() as usize;
                links &= links - 1;
                let next = node.wrapping_add_signed(self.steps[s].delta);
                if settled[next] {
                    continue;
                }
                let (through, via) = if self.segment_is_clear(up_at, self.pos[next]) {
                    (up_dist + euclidean(up_at, self.pos[next]), up)
                } else {
                    (dist[node] + self.steps[s].length, node as u32)
                };
                if through < dist[next] {
                    dist[next] = through;
                    parent[next] = via;
                    heap.push(key(through, next));
                }
            }
        }
    }

    /// The eight nodes at the corners of the grid cell holding `p` (which
    /// must lie in the workspace).
    fn corners(&self, p: [f32; 3]) -> [usize; 8] {
        let base = self.cell_index(p, 0.0, 1);
        let mut out = [0; 8];
        for (bits, slot) in out.iter_mut().enumerate() {
            let ijk = [0, 1, 2].map(|k| base[k] + (bits >> k & 1));
            *slot = self.index(ijk);
        }
        out
    }

    /// The free node for `p`, which must lie in the workspace: the nearest
    /// free node to the grid node nearest `p`.
    fn nearest_free(&self, p: [f32; 3]) -> Option<usize> {
        let snapped = self.snap[self.round(p)];
        (snapped != NO_NODE).then_some(snapped as usize)
    }

    /// The grid node nearest `p` (free or not).
    fn round(&self, p: [f32; 3]) -> usize {
        self.index(self.cell_index(p, 0.5, 0))
    }

    /// Per axis, `floor((p - lo) / cell + shift)` kept within
    /// `0..=n - 1 - spare`. (A cast truncates towards zero, which is the
    /// floor wherever the clamp does not decide anyway; NaN casts to 0. It
    /// is also far faster than `f32::floor` without SSE4.1.)
    fn cell_index(&self, p: [f32; 3], shift: f32, spare: usize) -> [usize; 3] {
        [0, 1, 2].map(|k| {
            let i = ((p[k] - self.lo[k]) / self.cell[k] + shift) as isize;
            i.clamp(0, (self.n[k] - 1 - spare) as isize) as usize
        })
    }

    /// The free node nearest (straight line) to node `from`: itself if
    /// free, else the best of a search in growing shells of neighbours.
    fn search_free(&self, from: usize) -> u32 {
        if self.free[from] {
            return from as u32;
        }
        let centre = self.coords(from).map(|i| i as isize);
        let p = self.position(from);
        let min_cell = self.cell.iter().copied().fold(f32::INFINITY, f32::min);
        let max_r = *self.n.iter().max().unwrap_or(&0) as isize;
        let mut best: Option<(f32, usize)> = None;
        for r in 1..=max_r {
            // Every node of shell r is at least r * min_cell away.
            if best.is_some_and(|(d, _)| r as f32 * min_cell > d) {
                break;
            }
            for di in -r..=r {
                for dj in -r..=r {
                    let on_side = di.abs() == r || dj.abs() == r;
                    let mut dk = -r;
                    while dk <= r {
                        let c = [centre[0] + di, centre[1] + dj, centre[2] + dk];
                        if (0..3).all(|k| c[k] >= 0 && c[k] < self.n[k] as isize) {
                            let node = self.index(c.map(|i| i as usize));
                            if self.free[node] {
                                let d = euclidean(p, self.position(node));
                                if best.is_none_or(|(b, _)| d < b) {
                                    best = Some((d, node));
                                }
                            }
                        }
                        // Inside the shell only its two z faces are visited.
                        dk += if on_side { 1 } else { 2 * r };
                    }
                }
            }
        }
        best.map_or(NO_NODE, |(_, node)| node as u32)
    }

    fn index(&self, ijk: [usize; 3]) -> usize {
        ijk[0] + self.n[0] * (ijk[1] + self.n[1] * ijk[2])
    }

    fn coords(&self, node: usize) -> [usize; 3] {
        [
            node % self.n[0],
            (node / self.n[0]) % self.n[1],
            node / (self.n[0] * self.n[1]),
        ]
    }

    fn position(&self, node: usize) -> [f32; 3] {
        self.pos[node]
    }

    fn locate(&self, node: usize) -> [f32; 3] {
        let ijk = self.coords(node);
        [0, 1, 2].map(|k| self.lo[k] + ijk[k] as f32 * self.cell[k])
    }

    fn neighbour(&self, ijk: [usize; 3], step: Step) -> Option<usize> {
        let mut c = [0usize; 3];
        for k in 0..3 {
            let v = ijk[k] as isize + step.offset[k];
            if v < 0 || v >= self.n[k] as isize {
                return None;
            }
            c[k] = v as usize;
        }
        Some(self.index(c))
    }
}

/// The 26 offsets to neighbouring nodes, in pairs `(o, -o)`.
fn neighbour_steps(n: [usize; 3], cell: [f32; 3]) -> Vec<Step> {
    let stride = [1, n[0] as isize, (n[0] * n[1]) as isize];
    let make = |o: [isize; 3]| Step {
        offset: o,
        delta: o[0] * stride[0] + o[1] * stride[1] + o[2] * stride[2],
        length: euclidean([0.0; 3], [0, 1, 2].map(|k| o[k] as f32 * cell[k])),
    };
    let mut steps = Vec::new();
    for a in -1..=1isize {
        for b in -1..=1isize {
            for c in -1..=1isize {
                let o = [a, b, c];
                // Keep one of each pair (first non-zero component positive).
                if o.iter().find(|&&v| v != 0).is_some_and(|&v| v > 0) {
                    steps.push(make(o));
                    steps.push(make(o.map(|v| -v)));
                }
            }
        }
    }
    steps
}

/// Whether segment `a`–`b` meets the closed box `lo`..`hi` (slab test).
fn segment_hits_box(a: [f32; 3], b: [f32; 3], lo: &[f32; 3], hi: &[f32; 3]) -> bool {
    // Cheap reject first: the segment's bounding box misses the box.
    if (0..3).any(|k| a[k].max(b[k]) < lo[k] || a[k].min(b[k]) > hi[k]) {
        return false;
    }
    let (mut enter, mut leave) = (0.0f32, 1.0f32);
    for k in 0..3 {
        let d = b[k] - a[k];
        if d == 0.0 {
            if a[k] < lo[k] || a[k] > hi[k] {
                return false;
            }
        } else {
            let inv = 1.0 / d;
            let (t0, t1) = ((lo[k] - a[k]) * inv, (hi[k] - a[k]) * inv);
            enter = enter.max(t0.min(t1));
            leave = leave.min(t0.max(t1));
            if enter > leave {
                return false;
            }
        }
    }
    true
}

#[cfg(test)]
mod tests;
