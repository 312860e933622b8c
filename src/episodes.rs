//! `qmp episodes DIR`: what a run's logged training episodes did with the
//! block, cycle by cycle (how often exploration moved it, lifted it, and
//! still held it up at the end).
//!
//! It reads the run's episode log (`episodes.bin`, every stored episode,
//! warm-up included), so it answers for runs made before it existed. It is
//! not an evaluation: these are the behaviour policy's episodes, exploration
//! noise, primitive candidates and grasped starts included.

use std::path::Path;

use anyhow::{Context, Result, bail};
use qmp_learner::checkpoint::{TrainState, for_each_episode};
use qmp_proto::Episode;
use qmp_sim::lift::Lift;

/// The block is the achieved goal of every task that has one.
fn lift(ep: &Episode) -> Lift {
    let g = ep.goal_dim;
    let at = |t: usize| &ep.achieved[t * g..t * g + 3];
    let mut out = Lift::default();
    for t in 1..=ep.len {
        out.step(at(0), at(t));
    }
    out
}

/// Runs `qmp episodes DIR`: prints one CSV row per cycle (cycle 0 is the
/// warm-up) to stdout.
pub fn run(dir: &Path) -> Result<()> {
    let state = TrainState::load(dir, None).with_context(|| format!("{} is not a run directory", dir.display()))?;
    let Some(task) = state.env.task() else {
        bail!(
            "{} trained in `{}`: no block of qmp's tasks to follow",
            dir.display(),
            state.env
        );
    };
    if !task.has_block() {
        bail!("{task} has no block: its achieved goal is the gripper");
    }
    eprintln!("reading {} logged episodes of {}", state.episodes_logged, dir.display());
    // One `Lift` per episode, not the episodes: a long run's log is large.
    let mut lifts = Vec::with_capacity(state.episodes_logged as usize);
    for_each_episode(dir, state.episodes_logged, |ep| lifts.push(lift(&ep)))?;
    // Cycle k holds the episodes up to progress row k's cumulative count;
    // those before the first cycle's share are the warm-up.
    let first = state.progress.first().map_or(lifts.len() as u64, |r| {
        r.episodes.saturating_sub(state.config.episodes_per_cycle as u64)
    });
    let mut bounds = vec![(0u64, first)];
    let mut prev = first;
    for r in &state.progress {
        bounds.push((prev, r.episodes));
        prev = r.episodes;
    }
    println!("cycle,episodes,moved,rose_2cm,rose_5cm,up_at_end,mean_steps_up");
    for (cycle, &(lo, hi)) in bounds.iter().enumerate() {
        let lifts = &lifts[(lo as usize).min(lifts.len())..(hi as usize).min(lifts.len())];
        if lifts.is_empty() {
            continue;
        }
        let n = lifts.len() as f64;
        let share = |f: fn(&Lift) -> bool| lifts.iter().filter(|l| f(l)).count() as f64 / n;
        println!(
            "{cycle},{},{:.4},{:.4},{:.4},{:.4},{:.3}",
            lifts.len(),
            share(|l| l.moved),
            share(|l| l.rose_low),
            share(|l| l.rose_high),
            share(|l| l.up_at_end),
            lifts.iter().map(|l| l.steps_up as f64).sum::<f64>() / n,
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use qmp_sim::task::BLOCK_REST_Z;

    use super::*;

    fn episode(zs: &[f32], x_shift: f32) -> Episode {
        let mut ep = Episode::with_capacity(1, 3, 1, zs.len() - 1);
        ep.len = zs.len() - 1;
        for (t, &z) in zs.iter().enumerate() {
            let x = if t == 0 { 1.3 } else { 1.3 + x_shift };
            ep.achieved.extend([x, 0.75, z]);
        }
        ep
    }

    #[test]
    fn lifts_are_measured_from_the_resting_height() {
        let rest = BLOCK_REST_Z;
        let still = lift(&episode(&[rest, rest, rest], 0.0));
        assert_eq!(still, Lift::default());
        let raised = lift(&episode(&[rest, rest + 0.03, rest + 0.06, rest + 0.01], 0.02));
        assert_eq!(
            raised,
            Lift {
                moved: true,
                rose_low: true,
                rose_high: true,
                up_at_end: false,
                steps_up: 2
            }
        );
        // A block that starts in the air (grasped starts) and stays there counts.
        let held = lift(&episode(&[rest + 0.1, rest + 0.1], 0.0));
        assert!(held.rose_high && held.up_at_end && !held.moved);
    }
}
