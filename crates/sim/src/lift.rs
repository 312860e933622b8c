//! What an episode did with the block, by one set of rules: moved 1 cm
//! horizontally from its first position, rose 2 cm or 5 cm above its
//! resting height, still 2 cm up at the last step. `qmp episodes` counts
//! logged training episodes by them, and the `random_lifts` example counts
//! random ones, so the two compare. Bookkeeping on block positions only; it
//! steps nothing.

use crate::task::BLOCK_REST_Z;

/// Height above the resting block's centre that counts as a rise.
pub const LOW: f32 = 0.02;
/// Height above the resting block's centre that counts as a lift.
pub const HIGH: f32 = 0.05;
/// Horizontal travel that counts as having moved the block.
pub const MOVED: f32 = 0.01;

/// What one episode did with the block, counted step by step.
#[derive(Clone, Copy, Default, Debug, PartialEq)]
pub struct Lift {
    /// The block came [`MOVED`] from its first position at some step.
    pub moved: bool,
    /// It was [`LOW`] above its resting height at some step.
    pub rose_low: bool,
    /// It was [`HIGH`] above its resting height at some step.
    pub rose_high: bool,
    /// It was [`LOW`] up at the last step counted.
    pub up_at_end: bool,
    /// Steps at which it was [`LOW`] up.
    pub steps_up: usize,
}

impl Lift {
    /// Counts the block at `p` after a step, `start` being where the
    /// episode's first observation had it (x, y, z).
    pub fn step(&mut self, start: &[f32], p: &[f32]) {
        let (dx, dy) = (p[0] - start[0], p[1] - start[1]);
        self.moved |= (dx * dx + dy * dy).sqrt() >= MOVED;
        let up = p[2] - BLOCK_REST_Z;
        self.rose_low |= up >= LOW;
        self.rose_high |= up >= HIGH;
        self.steps_up += usize::from(up >= LOW);
        self.up_at_end = up >= LOW;
    }
}
