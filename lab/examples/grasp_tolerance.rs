//! How far off-centre a scripted grasp of the block may be and still lift it,
//! in our PickAndPlace: our side of the grasp-tolerance comparison with MuJoCo
//! (are chance grasps rarer, or do they hold less, here? docs/results.md, "Why
//! the lift comes late"). The MuJoCo side is `lab/scripts/mujoco_grasp_tolerance.py`;
//! both run the same probe and print the same fields.
//!
//! The probe, per seed and offset, using only actions (`a[0..3] * 0.05` m moves
//! the gripper target, `a[3] > 0` opens the fingers, `a[3] < 0` closes them; the
//! fingers close along world y in both simulators):
//! 1. reset, read the block centre `b` from the observation;
//! 2. fingers open, move (action = clip((target - grip) / 0.05), on the
//!    observed grip position) to `b + (across, along, dz)` + 6 cm up, then
//!    straight down to `b + (across, along, dz)`, each leg ending once the grip
//!    is within 2 mm (1 mm) of its target and at rest, or after 25 (15) steps;
//!    `along` is the offset along the finger-closing axis (world y), `across`
//!    along the other horizontal axis (world x), `dz` the grip point's height
//!    above the block centre;
//! 3. close the fingers for `close_steps` steps while holding that point;
//! 4. lift: action (0, 0, 1, -1) for 10 steps; "lift" = the block centre rose
//!    at least 5 cm above its resting height at some step;
//! 5. hold: action (0, 0, 0, -1) for 10 more steps; "hold" = it is still at
//!    least 2 cm up at the last step.
//!
//! Grids: along x across at dz = 0; a dz sweep at along = across = 0; and the
//! along sweep (across = dz = 0) under variants: fewer close steps; closing
//! while still descending, from 1 or 2 cm above the grasp height; closing
//! while moving along x (action 0.25 to 1); random x and y actions while
//! lifting and holding (the jerks of random exploration).
//!
//! The JSON also holds a free-space calibration (gripper displacement per
//! step for x actions 0.25-1 and z = 1, pad gap while closing), since the two
//! simulators move the gripper different distances per unit of action.
//!
//! Run: `cargo run --release --manifest-path lab/Cargo.toml --example grasp_tolerance [-- --seeds 3 --max-cm 3 --step-cm 0.5]` (`-- --help` lists the flags)
//! (seeds 0..N-1 per cell). Prints one JSON line (an ASCII map of the grids
//! goes to stderr). `-- --trace SEED ALONG_CM ACROSS_CM DZ_CM` instead prints
//! every step of one probe (variant flags: `--close-steps N`,
//! `--close-early-cm H`, `--move-x V`, `--jitter`).

use std::collections::BTreeMap;
use std::time::Instant;

use qmp_sim::scene::{FINGER_HALF, FINGER_OFFSET_Z, PALM_HALF, PALM_OFFSET_Z};
use qmp_sim::task::{ACTION_SCALE, BLOCK_HALF_SIZE, FINGER_TRAVEL, TABLE_TOP_Z};
use qmp_sim::{FetchEnv, Physics, Task};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const HOVER: f32 = 0.06;
const APPROACH_STEPS: usize = 25;
const DESCEND_STEPS: usize = 15;
const CLOSE_STEPS: usize = 8;
const LIFT_STEPS: usize = 10;
const HOLD_STEPS: usize = 10;
const LIFT_MIN: f32 = 0.05;
const HOLD_MIN: f32 = 0.02;

/// The probe's view of the simulator: reset, step, observation.
struct Sim {
    env: FetchEnv,
    steps: usize,
    /// Print every step to stderr (`--trace`).
    trace: bool,
}

impl Sim {
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.env.reset(seed).observation
    }

    fn step(&mut self, a: [f32; 4]) -> Vec<f32> {
        self.steps += 1;
        let o = self.env.step(&a).expect("finite action of length 4").obs.observation;
        if self.trace {
            let s = self.env.snapshot().expect("reset");
            eprintln!(
                "a {a:+.2?} grip {:.4?} block {:.4?} rot {:+.3?} fingers {:.4?} left {:.4?} right {:.4?}",
                &o[0..3],
                &o[3..6],
                &o[11..14],
                &o[9..11],
                s.finger_left,
                s.finger_right
            );
        }
        o
    }
}

/// Distance between the inner faces of the finger pads (a finger body's origin is its inner face).
fn pad_gap(o: &[f32]) -> f32 {
    o[9] + o[10]
}

fn v3(o: &[f32], i: usize) -> [f32; 3] {
    [o[i], o[i + 1], o[i + 2]]
}

fn toward(o: &[f32], target: [f32; 3], f: f32) -> [f32; 4] {
    let c = |i: usize| ((target[i] - o[i]) / ACTION_SCALE).clamp(-1.0, 1.0);
    [c(0), c(1), c(2), f]
}

fn max_abs_err(o: &[f32], target: [f32; 3]) -> f32 {
    (0..3).map(|i| (target[i] - o[i]).abs()).fold(0.0, f32::max)
}

/// Whether the gripper has come to rest (under 0.5 mm per step on every axis): a
/// gripper caught while still moving fast overshoots its target here.
fn still(o: &[f32]) -> bool {
    o[20..23].iter().all(|v| v.abs() < 0.0005)
}

/// How a grasp is closed and the block lifted.
#[derive(Clone, Copy)]
struct Variant {
    close_steps: usize,
    /// Start closing during the descent once the grip is this close above the grasp height (0: after it).
    close_early: f32,
    /// x action while closing (0: hold the grasp point), as when random actions close on the move.
    close_move_x: f32,
    /// Random x and y actions, uniform in [-1, 1], while lifting and holding: the jerks of random exploration.
    jitter: bool,
}

const STANDARD: Variant = Variant {
    close_steps: CLOSE_STEPS,
    close_early: 0.0,
    close_move_x: 0.0,
    jitter: false,
};

struct Outcome {
    lift: bool,
    hold: bool,
    max_rise: f32,
    reach_err_z: f32,
    pad_gap: f32,
    block_shift: f32,
    descent_blocked: bool,
}

/// One grasp attempt; offsets in metres.
fn probe(sim: &mut Sim, seed: u64, along: f32, across: f32, dz: f32, v: Variant) -> Outcome {
    let mut o = sim.reset(seed);
    let b0 = v3(&o, 3);
    let z0 = b0[2];
    let grasp = [b0[0] + across, b0[1] + along, z0 + dz];
    let hover = [grasp[0], grasp[1], grasp[2] + HOVER];
    for _ in 0..APPROACH_STEPS {
        if max_abs_err(&o, hover) < 0.002 && still(&o) {
            break;
        }
        o = sim.step(toward(&o, hover, 1.0));
    }
    let mut closing = false;
    for _ in 0..DESCEND_STEPS {
        if max_abs_err(&o, grasp) < 0.001 && still(&o) {
            break;
        }
        if v.close_early > 0.0 && o[2] - grasp[2] < v.close_early {
            closing = true;
        }
        o = sim.step(toward(&o, grasp, if closing { -1.0 } else { 1.0 }));
    }
    let reach_err_z = o[2] - grasp[2];
    for _ in 0..v.close_steps {
        let mut a = toward(&o, grasp, -1.0);
        if v.close_move_x != 0.0 {
            a[0] = v.close_move_x;
        }
        o = sim.step(a);
    }
    let gap = pad_gap(&o);
    let block_shift = ((o[3] - b0[0]).powi(2) + (o[4] - b0[1]).powi(2)).sqrt();
    let mut rise = Vec::with_capacity(LIFT_STEPS + HOLD_STEPS);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut xy = || match v.jitter {
        true => [rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)],
        false => [0.0, 0.0],
    };
    for _ in 0..LIFT_STEPS {
        let [x, y] = xy();
        o = sim.step([x, y, 1.0, -1.0]);
        rise.push(o[5] - z0);
    }
    for _ in 0..HOLD_STEPS {
        let [x, y] = xy();
        o = sim.step([x, y, 0.0, -1.0]);
        rise.push(o[5] - z0);
    }
    let lift_rise = rise[..LIFT_STEPS].iter().copied().fold(f32::MIN, f32::max);
    Outcome {
        lift: lift_rise >= LIFT_MIN,
        hold: rise[rise.len() - 1] >= HOLD_MIN,
        max_rise: rise.iter().copied().fold(f32::MIN, f32::max),
        reach_err_z,
        pad_gap: gap,
        block_shift,
        descent_blocked: reach_err_z > 0.005,
    }
}

/// Free-space gripper and finger response (seed 0's start): per action in
/// [`CALIBRATION_ACTIONS`], the x displacement of each of 6 steps of that x
/// action and of 3 steps of zero action after them (cm); the same for z = +1;
/// and the pad gap (mm) over 4 steps of closing from open.
fn calibration(sim: &mut Sim) -> Calibration {
    let mut run = |axis: usize, a: f32| -> Vec<f32> {
        let mut o = sim.reset(0);
        let mut d = Vec::new();
        for t in 0..9 {
            let mut act = [0.0; 4];
            if t < 6 {
                act[axis] = a;
            }
            let before = o[axis];
            o = sim.step(act);
            d.push(round2(100.0 * (o[axis] - before)));
        }
        d
    };
    let x_disp_cm_by_action = CALIBRATION_ACTIONS.iter().map(|&(name, a)| (name, run(0, a))).collect();
    let z_disp_cm_action_1 = run(2, 1.0);
    let mut o = sim.reset(0);
    for _ in 0..3 {
        o = sim.step([0.0, 0.0, 0.0, 1.0]);
    }
    let mut finger_close_gap_mm = vec![round2(1000.0 * pad_gap(&o))];
    for _ in 0..4 {
        o = sim.step([0.0, 0.0, 0.0, -1.0]);
        finger_close_gap_mm.push(round2(1000.0 * pad_gap(&o)));
    }
    Calibration {
        x_disp_cm_by_action,
        z_disp_cm_action_1,
        finger_close_gap_mm,
    }
}

/// Free-space displacement per step, and the pad gap while closing.
#[derive(serde::Serialize)]
struct Calibration {
    x_disp_cm_by_action: BTreeMap<&'static str, Vec<f32>>,
    z_disp_cm_action_1: Vec<f32>,
    finger_close_gap_mm: Vec<f32>,
}

/// One variant of the along sweep.
#[derive(serde::Serialize)]
struct VariantOut {
    lift_by_along_cm: Vec<f32>,
    hold_by_along_cm: Vec<f32>,
    lift_range_along_cm: Option<[f32; 2]>,
    lift_width_along_cm: f32,
}

/// The probe's settings, as printed.
#[derive(serde::Serialize)]
struct ProbeOut {
    hover_m: f32,
    close_steps: usize,
    lift_steps: usize,
    hold_steps: usize,
    lift_min_m: f32,
    hold_min_m: f32,
}

/// Gripper and block geometry, m.
#[derive(serde::Serialize)]
struct Geometry {
    block_width_m: f32,
    table_top_z: f32,
    fingertip_below_grip_m: f32,
    palm_bottom_above_grip_m: f32,
    pad_width_across_m: f32,
    pad_height_m: f32,
    open_pad_gap_m: f32,
}

/// The output line (field order as printed).
#[derive(serde::Serialize)]
struct Report<'a> {
    sim: &'static str,
    env_id: &'static str,
    versions: BTreeMap<&'static str, &'static str>,
    seeds: Vec<u64>,
    closing_axis: &'static str,
    open_sign: f32,
    probe: ProbeOut,
    offsets_cm: Vec<f32>,
    dz_cm: Vec<f32>,
    grid_rows: &'static str,
    grid_lift: Vec<Vec<f32>>,
    grid_hold: Vec<Vec<f32>>,
    grid_max_rise_cm: Vec<Vec<f32>>,
    dz_lift: Vec<f32>,
    dz_hold: Vec<f32>,
    dz_max_rise_cm: Vec<f32>,
    dz_reach_err_z_mm: Vec<f32>,
    dz_pad_overlap_mm: Vec<f32>,
    lift_range_along_cm: Option<[f32; 2]>,
    lift_width_along_cm: f32,
    lift_range_across_cm: Option<[f32; 2]>,
    lift_width_across_cm: f32,
    lift_range_dz_cm: Option<[f32; 2]>,
    lift_width_dz_cm: f32,
    grid_share_lift: f32,
    grid_share_hold: f32,
    variants: BTreeMap<&'static str, VariantOut>,
    centre: &'a Cell,
    calibration: Calibration,
    pad_gap_by_along_mm: Vec<f32>,
    block_shift_by_along_mm: Vec<f32>,
    geometry: Geometry,
    env_steps: usize,
    steps_per_s: f64,
}

/// Actions of the speed calibration, named as in the JSON.
const CALIBRATION_ACTIONS: [(&str, f32); 4] = [("0.25", 0.25), ("0.5", 0.5), ("0.75", 0.75), ("1", 1.0)];

/// Shares over the seeds of one (along, across, dz) cell, offsets in cm.
#[derive(serde::Serialize)]
struct Cell {
    #[serde(rename = "along_cm")]
    along: f32,
    #[serde(rename = "across_cm")]
    across: f32,
    #[serde(rename = "dz_cm")]
    dz: f32,
    lift: f32,
    hold: f32,
    max_rise_cm: f32,
    pad_gap_mm: f32,
    block_shift_mm: f32,
    reach_err_z_mm: f32,
    descent_blocked: f32,
}

fn round2(x: f32) -> f32 {
    (x * 100.0).round() / 100.0
}

fn round4(x: f32) -> f32 {
    (x * 10000.0).round() / 10000.0
}

fn sweep(sim: &mut Sim, seeds: &[u64], cells: &[[f32; 3]], v: Variant) -> Vec<Cell> {
    cells
        .iter()
        .map(|&[along, across, dz]| {
            let rs: Vec<Outcome> = seeds
                .iter()
                .map(|&s| probe(sim, s, along / 100.0, across / 100.0, dz / 100.0, v))
                .collect();
            let n = rs.len() as f32;
            let share = |f: fn(&Outcome) -> bool| rs.iter().filter(|r| f(r)).count() as f32 / n;
            let mean = |f: fn(&Outcome) -> f32| rs.iter().map(f).sum::<f32>() / n;
            Cell {
                along,
                across,
                dz,
                lift: share(|r| r.lift),
                hold: share(|r| r.hold),
                max_rise_cm: round2(100.0 * mean(|r| r.max_rise)),
                pad_gap_mm: round2(1000.0 * mean(|r| r.pad_gap)),
                block_shift_mm: round2(1000.0 * mean(|r| r.block_shift)),
                reach_err_z_mm: round2(1000.0 * mean(|r| r.reach_err_z)),
                descent_blocked: share(|r| r.descent_blocked),
            }
        })
        .collect()
}

/// The contiguous run of offsets around 0 whose cells lift in at least half the seeds, and its width.
fn success_range(cells: &[&Cell], offset: fn(&Cell) -> f32) -> (Option<[f32; 2]>, f32) {
    let mut cs: Vec<&&Cell> = cells.iter().collect();
    cs.sort_by(|a, b| offset(a).total_cmp(&offset(b)));
    let Some(i) = cs.iter().position(|c| offset(c) == 0.0 && c.lift >= 0.5) else {
        return (None, 0.0);
    };
    let (mut lo, mut hi) = (i, i);
    while lo > 0 && cs[lo - 1].lift >= 0.5 {
        lo -= 1;
    }
    while hi + 1 < cs.len() && cs[hi + 1].lift >= 0.5 {
        hi += 1;
    }
    let (a, b) = (offset(cs[lo]), offset(cs[hi]));
    (Some([a, b]), (1000.0 * (b - a)).round() / 1000.0)
}

fn offsets(lo: f32, hi: f32, step: f32) -> Vec<f32> {
    let n = ((hi - lo) / step).round() as usize;
    (0..=n)
        .map(|i| ((lo + i as f32 * step) * 1000.0).round() / 1000.0)
        .collect()
}

fn line_map<'a>(cells: impl IntoIterator<Item = &'a Cell>) -> String {
    cells
        .into_iter()
        .map(|c| match (c.lift >= 0.5, c.hold >= 0.5) {
            (true, true) => '#',
            (true, false) => 'L',
            _ => '.',
        })
        .collect()
}

/// A scripted grasp at offsets from the block centre, then a lift and a hold.
#[derive(clap::Parser)]
struct Args {
    /// Seeds per cell (0..N-1).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Largest horizontal offset, cm.
    #[arg(long, default_value_t = 3.0)]
    max_cm: f32,
    /// Offset step, cm (also of the grip-height sweep).
    #[arg(long, default_value_t = 0.5)]
    step_cm: f32,
    /// Instead of the sweeps, one probe with every step on stderr.
    #[arg(long, num_args = 4, value_names = ["SEED", "ALONG_CM", "ACROSS_CM", "DZ_CM"], allow_negative_numbers = true)]
    trace: Option<Vec<f32>>,
    /// With --trace: closing steps.
    #[arg(long, default_value_t = CLOSE_STEPS)]
    close_steps: usize,
    /// With --trace: start closing this far above the grasp height, cm.
    #[arg(long, default_value_t = 0.0)]
    close_early_cm: f32,
    /// With --trace: x action while closing.
    #[arg(long, default_value_t = 0.0)]
    move_x: f32,
    /// With --trace: random x and y actions while lifting and holding.
    #[arg(long)]
    jitter: bool,
}

fn main() {
    let args = <Args as clap::Parser>::parse();
    let mut sim = Sim {
        // The physics of the logged runs (lab/logs/lift-probes-2026-12-15.log),
        // the default until 2026-12-25: the pads' constants below are its.
        env: FetchEnv::with_physics(Task::PickAndPlace, Physics::original()).expect("a valid preset"),
        steps: 0,
        trace: false,
    };
    if let Some(t) = &args.trace {
        sim.trace = true;
        let r = probe(
            &mut sim,
            t[0] as u64,
            t[1] / 100.0,
            t[2] / 100.0,
            t[3] / 100.0,
            Variant {
                close_steps: args.close_steps,
                close_early: args.close_early_cm / 100.0,
                close_move_x: args.move_x,
                jitter: args.jitter,
            },
        );
        eprintln!(
            "lift {} hold {} max_rise {:.4} pad_gap {:.4} block_shift {:.4} reach_err_z {:.4}",
            r.lift, r.hold, r.max_rise, r.pad_gap, r.block_shift, r.reach_err_z
        );
        return;
    }
    let (max_cm, step_cm) = (args.max_cm, args.step_cm);
    let seeds: Vec<u64> = (0..args.seeds).collect();
    let offs = offsets(-max_cm, max_cm, step_cm);
    let dzs = offsets(-1.5, 4.5, step_cm);
    let t0 = Instant::now();

    let cells: Vec<[f32; 3]> = offs
        .iter()
        .flat_map(|&c| offs.iter().map(move |&a| [a, c, 0.0]))
        .collect();
    let grid = sweep(&mut sim, &seeds, &cells, STANDARD);
    let centre_row: Vec<&Cell> = grid.iter().filter(|c| c.across == 0.0).collect();
    let centre_col: Vec<&Cell> = grid.iter().filter(|c| c.along == 0.0).collect();
    let dz_cells: Vec<[f32; 3]> = dzs.iter().map(|&z| [0.0, 0.0, z]).collect();
    let dz_sweep = sweep(&mut sim, &seeds, &dz_cells, STANDARD);
    let along_cells: Vec<[f32; 3]> = offs.iter().map(|&a| [a, 0.0, 0.0]).collect();
    let timing = |close_steps, close_early| Variant {
        close_steps,
        close_early,
        ..STANDARD
    };
    let moving = |close_move_x| Variant {
        close_move_x,
        ..STANDARD
    };
    let mut variants = BTreeMap::new();
    for (name, t) in [
        ("close_steps_1", timing(1, 0.0)),
        ("close_steps_2", timing(2, 0.0)),
        ("close_steps_4", timing(4, 0.0)),
        ("close_while_descending_1cm", timing(CLOSE_STEPS, 0.01)),
        ("close_while_descending_2cm", timing(CLOSE_STEPS, 0.02)),
        ("close_while_moving_x_0.25", moving(0.25)),
        ("close_while_moving_x_0.35", moving(0.35)),
        ("close_while_moving_x_0.5", moving(0.5)),
        ("close_while_moving_x_0.75", moving(0.75)),
        ("close_while_moving_x_1", moving(1.0)),
        (
            "random_xy_while_lifting_and_holding",
            Variant {
                jitter: true,
                ..STANDARD
            },
        ),
    ] {
        let cs = sweep(&mut sim, &seeds, &along_cells, t);
        let refs: Vec<&Cell> = cs.iter().collect();
        let (r, w) = success_range(&refs, |c| c.along);
        let v = VariantOut {
            lift_by_along_cm: cs.iter().map(|c| c.lift).collect(),
            hold_by_along_cm: cs.iter().map(|c| c.hold).collect(),
            lift_range_along_cm: r,
            lift_width_along_cm: w,
        };
        variants.insert(name, v);
    }
    let calib = calibration(&mut sim);
    let dt = t0.elapsed().as_secs_f64();

    let (along_r, along_w) = success_range(&centre_row, |c| c.along);
    let (across_r, across_w) = success_range(&centre_col, |c| c.across);
    let dz_refs: Vec<&Cell> = dz_sweep.iter().collect();
    let (dz_r, dz_w) = success_range(&dz_refs, |c| c.dz);
    let centre = grid
        .iter()
        .find(|c| c.along == 0.0 && c.across == 0.0)
        .expect("0 is on the grid");
    let rows = |f: fn(&Cell) -> f32| -> Vec<Vec<f32>> {
        offs.iter()
            .map(|&r| grid.iter().filter(|c| c.across == r).map(f).collect())
            .collect()
    };
    let mean = |f: fn(&Cell) -> f32| grid.iter().map(f).sum::<f32>() / grid.len() as f32;
    let dz_of = |f: fn(&Cell) -> f32| -> Vec<f32> { dz_sweep.iter().map(f).collect() };
    let row_of = |f: fn(&Cell) -> f32| -> Vec<f32> { centre_row.iter().map(|c| f(c)).collect() };
    // How much of the block's height the pads cover at each dz, by geometry.
    let tip = FINGER_HALF[2] - FINGER_OFFSET_Z;
    let overlap = |dz: f32| {
        let bottom = dz / 100.0 - tip;
        let top = bottom + 2.0 * FINGER_HALF[2];
        round2(1000.0 * (top.min(BLOCK_HALF_SIZE) - bottom.max(-BLOCK_HALF_SIZE)).max(0.0))
    };
    let report = Report {
        sim: "qmp-sim (rapier3d)",
        env_id: Task::PickAndPlace.name(),
        versions: BTreeMap::from([("qmp_sim", env!("CARGO_PKG_VERSION"))]),
        seeds,
        closing_axis: "y",
        open_sign: 1.0,
        probe: ProbeOut {
            hover_m: HOVER,
            close_steps: CLOSE_STEPS,
            lift_steps: LIFT_STEPS,
            hold_steps: HOLD_STEPS,
            lift_min_m: LIFT_MIN,
            hold_min_m: HOLD_MIN,
        },
        offsets_cm: offs.clone(),
        dz_cm: dzs.clone(),
        grid_rows: "across_cm (world x), one row per offset; columns along_cm (world y, finger-closing axis)",
        grid_lift: rows(|c| c.lift),
        grid_hold: rows(|c| c.hold),
        grid_max_rise_cm: rows(|c| c.max_rise_cm),
        dz_lift: dz_of(|c| c.lift),
        dz_hold: dz_of(|c| c.hold),
        dz_max_rise_cm: dz_of(|c| c.max_rise_cm),
        dz_reach_err_z_mm: dz_of(|c| c.reach_err_z_mm),
        dz_pad_overlap_mm: dzs.iter().map(|&z| overlap(z)).collect(),
        lift_range_along_cm: along_r,
        lift_width_along_cm: along_w,
        lift_range_across_cm: across_r,
        lift_width_across_cm: across_w,
        lift_range_dz_cm: dz_r,
        lift_width_dz_cm: dz_w,
        grid_share_lift: mean(|c| c.lift),
        grid_share_hold: mean(|c| c.hold),
        variants,
        centre,
        calibration: calib,
        pad_gap_by_along_mm: row_of(|c| c.pad_gap_mm),
        block_shift_by_along_mm: row_of(|c| c.block_shift_mm),
        geometry: Geometry {
            block_width_m: 2.0 * BLOCK_HALF_SIZE,
            table_top_z: TABLE_TOP_Z,
            fingertip_below_grip_m: round4(FINGER_HALF[2] - FINGER_OFFSET_Z),
            palm_bottom_above_grip_m: round4(PALM_OFFSET_Z - PALM_HALF[2]),
            pad_width_across_m: 2.0 * FINGER_HALF[0],
            pad_height_m: 2.0 * FINGER_HALF[2],
            open_pad_gap_m: 2.0 * FINGER_TRAVEL,
        },
        env_steps: sim.steps,
        steps_per_s: sim.steps as f64 / dt,
    };

    eprintln!("lift/hold map, rows across_cm, columns along_cm ('#' lift+hold, 'L' lift only):");
    for &r in &offs {
        eprintln!("{r:+5.1} {}", line_map(grid.iter().filter(|c| c.across == r)));
    }
    eprintln!("dz    {}  ({}..{} cm)", line_map(&dz_sweep), dzs[0], dzs[dzs.len() - 1]);
    println!("{}", serde_json::to_string(&report).expect("plain data serialises"));
}
