//! How often uniform random actions move, lift and hold the block in our
//! PickAndPlace, optionally with the gripper slowed: our side of the
//! random-exploration comparison with MuJoCo in docs/results.md ("Why the
//! lift comes late"), and the test of whether chance lifts are rarer here
//! because random actions move our gripper faster (they are not: slowing it
//! makes touches and 2 cm rises rarer, and 5 cm lifts no more common).
//!
//! Each episode resets `Task::PickAndPlace` (plain resets, no grasped starts)
//! with a seed drawn from the run's generator and takes 50 actions drawn
//! uniform in [-1, 1]^4, whose x, y and z components are then multiplied by
//! `--scale` (the finger component is left as drawn). The counts are those of
//! `qmp episodes` (both use `qmp_sim::lift`): "moved" = the block centre came 1 cm
//! (horizontally) from where the first observation had it, at some step after
//! it; "rose 2 cm" / "rose 5 cm" = at some step after the first observation
//! it was that far above its resting height `BLOCK_REST_Z`; "up at end" = still
//! 2 cm above it at the last step.
//!
//! Also measured, from the same steps: how far the gripper moved per step in
//! free space (block at least 12 cm away and gripper 5 cm above the table before
//! and after the step, target not clipped by the workspace), next to how far the
//! action asked it to move.
//!
//! Run: `cargo run --release --manifest-path lab/Cargo.toml --example random_lifts -- --episodes N --scale S --seed K [--classify]`
//! (defaults 2000, 1, 0). Prints one JSON line (two with `--classify`).
//!
//! At `--scale 1` these are the episodes of HER's random warm-up, so its shares
//! compare with the cycle-0 row of `qmp episodes DIR` after `qmp train
//! pick-and-place --method her --cycles 1 --set warmup_steps=100000 --out DIR`
//! (2,000 random episodes, other seeds) and with `lab/scripts/mujoco_lift_rates.py`
//! (MuJoCo's FetchPickAndPlace; it measures rises from the first observation's
//! block height, which is the resting height there).
//!
//! `--classify` adds a second JSON line (the first stays as without it): what
//! the block was doing at each episode's first step 2 cm up, read from that
//! step's observation (the same rules as `--classify` of the MuJoCo script),
//! and how many of each kind went on to 5 cm. Offsets are of the block centre
//! from the grip point (x; y measured from the midpoint of the two finger pads,
//! along the closing axis; z); the opening is the sum of the finger positions
//! (about the block width, 0.05 m, when it is pinched). The kinds, first match:
//! - "held": between the pads (|x| <= 3 cm, |y| <= 1 cm, z from -4.5 to +3 cm),
//!   opening 3 to 6.5 cm, and not tumbling about the two axes that a pinch
//!   does not pivot about (x and z, below 5 rad/s);
//! - "tumbling": spinning at 5 rad/s or more, i.e. knocked into the air;
//! - "tipped": tilted 20 degrees or more (angle between the vertical and the
//!   block's nearest face normal, from its Euler angles), spinning slower;
//! - "other": the rest.
//!
//! For each kind: the median upward speed of the block at the 2 cm step, and
//! its highest upward speed up to that step. For the held rises that did not
//! reach 5 cm, what ended the hold, at the first later step at which the
//! block was no longer held or had sunk below 2 cm: "fingers_opened" (opening
//! past 6.5 cm), "slipped_out" (out of the pad region, spinning, or the fingers
//! closed past it, with the opening at most 6.5 cm), "lowered_while_held"
//! (still held but below 2 cm: the gripper moved down), "episode_ended" (held
//! and up to the last step).

use std::time::Instant;

use qmp_sim::lift::{LOW, Lift};
use qmp_sim::task::{ACTION_SCALE, BLOCK_REST_Z, STEP_DT, TABLE_TOP_Z};
use qmp_sim::{FetchEnv, Physics, Task};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::glamx::{EulerRot, Quat, Vec3};

/// Free space: the block at least this far from the grip point ...
const FREE_BLOCK_DIST: f32 = 0.12;
/// ... and the grip point at least this high above the table top.
const FREE_ABOVE_TABLE: f32 = 0.05;

/// `--classify`: the pad region (block centre from the grip point, m) ...
const PAD_X: f32 = 0.03;
const PAD_Y: f32 = 0.01;
const PAD_Z: [f32; 2] = [-0.045, 0.03];
/// ... the finger opening of a pinched block (m) ...
const PINCH_OPENING: [f32; 2] = [0.03, 0.065];
/// ... the spin (rad/s) that counts as tumbling ...
const TUMBLING: f32 = 5.0;
/// ... and the tilt (degrees) that counts as tipped.
const TIPPED: f32 = 20.0;

/// What the block was doing at an episode's first 2 cm step.
#[derive(Clone, Copy, PartialEq)]
enum Rise {
    Held,
    Tumbling,
    Tipped,
    Other,
}

impl Rise {
    const ALL: [Rise; 4] = [Rise::Held, Rise::Tumbling, Rise::Tipped, Rise::Other];

    fn name(self) -> &'static str {
        match self {
            Rise::Held => "held",
            Rise::Tumbling => "tumbling",
            Rise::Tipped => "tipped",
            Rise::Other => "other",
        }
    }
}

/// What ended the hold of a held rise that did not reach 5 cm.
#[derive(Clone, Copy)]
enum End {
    FingersOpened,
    SlippedOut,
    LoweredWhileHeld,
    EpisodeEnded,
}

const ENDS: [(End, &str); 4] = [
    (End::FingersOpened, "fingers_opened"),
    (End::SlippedOut, "slipped_out"),
    (End::LoweredWhileHeld, "lowered_while_held"),
    (End::EpisodeEnded, "episode_ended"),
];

/// The block as one observation shows it (SPEC section 2 layout).
struct Look {
    /// Block centre from the grip point: x, y from the pads' midpoint, z (m).
    off: [f32; 3],
    /// Sum of the two finger positions (m).
    opening: f32,
    /// Angle between the vertical and the block's nearest face normal (degrees).
    tilt: f32,
    /// Angular speed, all axes and about x and z only (rad/s).
    spin: f32,
    spin_xz: f32,
    /// Upward speed of the block (m/s).
    vz: f32,
}

fn look(o: &[f32]) -> Look {
    let q = Quat::from_euler(EulerRot::XYZ, o[11], o[12], o[13]);
    let up = [Vec3::X, Vec3::Y, Vec3::Z]
        .map(|a| (q * a).z.abs())
        .into_iter()
        .fold(0.0, f32::max);
    let w = [o[17] / STEP_DT, o[18] / STEP_DT, o[19] / STEP_DT];
    Look {
        off: [o[6], o[7] - 0.5 * (o[9] - o[10]), o[8]],
        opening: o[9] + o[10],
        tilt: up.min(1.0).acos().to_degrees(),
        spin: norm(w),
        spin_xz: w[0].hypot(w[2]),
        // The observation has the block's velocity relative to the gripper.
        vz: (o[16] + o[22]) / STEP_DT,
    }
}

impl Look {
    fn held(&self) -> bool {
        let [x, y, z] = self.off;
        x.abs() <= PAD_X
            && y.abs() <= PAD_Y
            && (PAD_Z[0]..=PAD_Z[1]).contains(&z)
            && (PINCH_OPENING[0]..=PINCH_OPENING[1]).contains(&self.opening)
            && self.spin_xz < TUMBLING
    }

    fn rise(&self) -> Rise {
        if self.held() {
            Rise::Held
        } else if self.spin >= TUMBLING {
            Rise::Tumbling
        } else if self.tilt >= TIPPED {
            Rise::Tipped
        } else {
            Rise::Other
        }
    }
}

/// One episode's rise, as `--classify` follows it.
#[derive(Default)]
struct Follow {
    /// Highest upward block speed so far, until the rise.
    peak_vz: f32,
    /// Kind, upward speed at the rise, peak upward speed up to it.
    rise: Option<(Rise, f32, f32)>,
    /// What ended the hold (held rises).
    end: Option<End>,
}

impl Follow {
    fn step(&mut self, o: &[f32], up: f32) {
        let l = look(o);
        match self.rise {
            None => {
                self.peak_vz = self.peak_vz.max(l.vz);
                if up >= LOW {
                    self.rise = Some((l.rise(), l.vz, self.peak_vz));
                }
            }
            Some((Rise::Held, ..)) if self.end.is_none() => {
                let held = l.held();
                if !held || up < LOW {
                    self.end = Some(if held {
                        End::LoweredWhileHeld
                    } else if l.opening > PINCH_OPENING[1] {
                        End::FingersOpened
                    } else {
                        End::SlippedOut
                    });
                }
            }
            Some(_) => {}
        }
    }
}

/// Rises of one kind, over the run.
#[derive(Default)]
struct Kind {
    count: u64,
    rose_high: u64,
    vz: Vec<f32>,
    peak_vz: Vec<f32>,
}

/// The median to 3 decimals, `None` (JSON null) for no values.
fn median(v: &mut [f32]) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    let n = v.len();
    let m = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    Some((m * 1000.0).round() / 1000.0)
}

#[derive(Default)]
struct Counts {
    moved: u64,
    rose_low: u64,
    rose_high: u64,
    up_at_end: u64,
    steps_up: u64,
}

/// Gripper displacement per step, summed over the free-space steps.
#[derive(Default)]
struct Speed {
    steps: u64,
    free: u64,
    /// Sum of |displacement| (m).
    moved: f64,
    /// Sum of |commanded displacement| (m): |a_xyz| * ACTION_SCALE after scaling.
    asked: f64,
    /// Sum of |displacement| along each axis (m).
    moved_axis: [f64; 3],
}

fn norm(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn sub(a: &[f32], b: &[f32]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The first output line (field order as printed).
#[derive(serde::Serialize)]
struct Summary {
    sim: &'static str,
    task: &'static str,
    scale: f32,
    episodes: u64,
    steps_per_episode: usize,
    seed: u64,
    moved: f64,
    rose_2cm: f64,
    rose_5cm: f64,
    up_at_end: f64,
    moved_count: u64,
    rose_2cm_count: u64,
    rose_5cm_count: u64,
    up_at_end_count: u64,
    mean_steps_up: f64,
    free_steps: u64,
    free_step_share: f64,
    grip_step_cm_free: f64,
    asked_step_cm_free: f64,
    grip_step_cm_free_by_axis: [f64; 3],
    block_rest_z: f32,
    first_reset_block_z: Option<f32>,
    env_steps: u64,
    steps_per_s: u64,
}

/// The `--classify` line.
#[derive(serde::Serialize)]
struct ClassifyLine {
    classify: Classify,
}

/// Its body.
#[derive(serde::Serialize)]
struct Classify {
    seed: u64,
    episodes: u64,
    rose_2cm_count: u64,
    kinds: Vec<KindOut>,
    held_not_5cm_ended_by: EndedBy,
}

/// One kind of 2 cm rise.
#[derive(serde::Serialize)]
struct KindOut {
    kind: &'static str,
    count: u64,
    share: f64,
    rose_5cm: u64,
    vz_at_rise_median: Option<f32>,
    peak_vz_median: Option<f32>,
}

/// Counts by [`End`], written as a map keyed by the names in [`ENDS`].
struct EndedBy([u64; 4]);

impl serde::Serialize for EndedBy {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(ENDS.iter().map(|&(e, name)| (name, self.0[e as usize])))
    }
}

/// Uniform random PickAndPlace episodes: how often they move, lift and hold the block.
#[derive(clap::Parser)]
struct Args {
    /// Episodes to run.
    #[arg(long, default_value_t = 2000)]
    episodes: u64,
    /// Factor on the x, y and z action components (the fingers' is left as drawn).
    #[arg(long, default_value_t = 1.0)]
    scale: f32,
    /// Seed of the generator that draws the reset seeds and the actions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also print what the block was doing at each first 2 cm rise (a second JSON line).
    #[arg(long)]
    classify: bool,
}

fn main() {
    let Args {
        episodes,
        scale,
        seed,
        classify,
    } = <Args as clap::Parser>::parse();

    let task = Task::PickAndPlace;
    let len = task.spec().episode_len;
    let [lo, hi] = task.workspace();
    // The physics of the logged runs (lab/logs/lift-probes-2026-12-15.log), the
    // default until 2026-12-25.
    let mut env = FetchEnv::with_physics(task, Physics::original()).expect("a valid preset");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut c = Counts::default();
    let mut sp = Speed::default();
    let mut first_block_z = None;
    let mut kinds: [Kind; 4] = Default::default();
    let mut ends = [0u64; 4];
    let free = |o: &[f32]| norm(sub(&o[3..6], &o[0..3])) >= FREE_BLOCK_DIST && o[2] >= TABLE_TOP_Z + FREE_ABOVE_TABLE;
    let t0 = Instant::now();

    for _ in 0..episodes {
        let mut o = env.reset(rng.next_u64()).observation;
        let start = [o[3], o[4], o[5]];
        first_block_z.get_or_insert(start[2]);
        let mut lift = Lift::default();
        let mut follow = Follow::default();
        for _ in 0..len {
            let mut a: [f32; 4] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
            for x in &mut a[..3] {
                *x *= scale;
            }
            let next = env.step(&a).expect("finite action of length 4").obs.observation;
            // The gripper's step, where nothing but the servo moved it.
            let delta = [a[0] * ACTION_SCALE, a[1] * ACTION_SCALE, a[2] * ACTION_SCALE];
            let clipped = (0..3).any(|i| !(lo[i]..=hi[i]).contains(&(o[i] + delta[i])));
            sp.steps += 1;
            if !clipped && free(&o) && free(&next) {
                let d = sub(&next[0..3], &o[0..3]);
                sp.free += 1;
                sp.moved += f64::from(norm(d));
                sp.asked += f64::from(norm(delta));
                for (s, x) in sp.moved_axis.iter_mut().zip(d) {
                    *s += f64::from(x.abs());
                }
            }
            o = next;
            lift.step(&start, &o[3..6]);
            if classify {
                follow.step(&o, o[5] - BLOCK_REST_Z);
            }
        }
        if let Some((rise, vz, peak_vz)) = follow.rise {
            let k = &mut kinds[rise as usize];
            k.count += 1;
            k.rose_high += u64::from(lift.rose_high);
            k.vz.push(vz);
            k.peak_vz.push(peak_vz);
            if rise == Rise::Held && !lift.rose_high {
                ends[follow.end.unwrap_or(End::EpisodeEnded) as usize] += 1;
            }
        }
        c.moved += u64::from(lift.moved);
        c.rose_low += u64::from(lift.rose_low);
        c.rose_high += u64::from(lift.rose_high);
        c.up_at_end += u64::from(lift.up_at_end);
        c.steps_up += lift.steps_up as u64;
    }
    let dt = t0.elapsed().as_secs_f64();

    let n = episodes.max(1) as f64;
    let share = |k: u64| k as f64 / n;
    let free_n = sp.free.max(1) as f64;
    let cm = |m: f64| (m / free_n * 1e4).round() / 100.0;
    let summary = Summary {
        sim: "qmp-sim (rapier3d)",
        task: task.name(),
        scale,
        episodes,
        steps_per_episode: len,
        seed,
        moved: share(c.moved),
        rose_2cm: share(c.rose_low),
        rose_5cm: share(c.rose_high),
        up_at_end: share(c.up_at_end),
        moved_count: c.moved,
        rose_2cm_count: c.rose_low,
        rose_5cm_count: c.rose_high,
        up_at_end_count: c.up_at_end,
        mean_steps_up: c.steps_up as f64 / n,
        free_steps: sp.free,
        free_step_share: sp.free as f64 / sp.steps.max(1) as f64,
        grip_step_cm_free: cm(sp.moved),
        asked_step_cm_free: cm(sp.asked),
        grip_step_cm_free_by_axis: sp.moved_axis.map(cm),
        block_rest_z: BLOCK_REST_Z,
        first_reset_block_z: first_block_z,
        env_steps: sp.steps,
        steps_per_s: (sp.steps as f64 / dt).round() as u64,
    };
    println!("{}", serde_json::to_string(&summary).expect("plain data serialises"));
    if classify {
        let rises: u64 = kinds.iter().map(|k| k.count).sum();
        let kinds = Rise::ALL
            .iter()
            .zip(&mut kinds)
            .map(|(r, k)| KindOut {
                kind: r.name(),
                count: k.count,
                share: k.count as f64 / rises.max(1) as f64,
                rose_5cm: k.rose_high,
                vz_at_rise_median: median(&mut k.vz),
                peak_vz_median: median(&mut k.peak_vz),
            })
            .collect();
        let classify = Classify {
            seed,
            episodes,
            rose_2cm_count: rises,
            kinds,
            held_not_5cm_ended_by: EndedBy(ends),
        };
        let line = serde_json::to_string(&ClassifyLine { classify }).expect("plain data serialises");
        println!("{line}");
    }
}
