"""How far off-centre a scripted grasp of the block may be and still lift it,
in MuJoCo's FetchPickAndPlace (Gymnasium-Robotics): the reference physics'
side of the grasp-tolerance comparison (are chance grasps rarer, or do they
hold less, in our simulator? docs/results.md, "Why the lift comes late").

Our side is `cargo run --release --manifest-path lab/Cargo.toml --example grasp_tolerance`
(lab/examples/grasp_tolerance.rs); both run the same probe and print
the same fields.

The probe, per seed and offset, using only actions (a[0..3] * 0.05 m moves
the gripper target, a[3] > 0 opens the fingers, a[3] < 0 closes them; the
fingers close along world y in both simulators):
  1. reset, read the block centre b from the observation;
  2. fingers open, move (action = clip((target - grip) / 0.05), on the
     observed grip position) to b + (across, along, dz) + 6 cm up, then
     straight down to b + (across, along, dz), each leg ending once the grip
     is within 2 mm (1 mm) of its target and at rest, or after 25 (15) steps;
     `along` is the offset along the finger-closing axis (world y), `across`
     along the other horizontal axis (world x), dz the grip point's height
     above the block centre;
  3. close the fingers for `close_steps` steps while holding that point;
  4. lift: action (0, 0, 1, -1) for 10 steps; "lift" = the block centre
     rose >= 5 cm above its resting height at some step;
  5. hold: action (0, 0, 0, -1) for 10 more steps; "hold" = it is still
     >= 2 cm up at the last step.
Grids: along x across at dz = 0; a dz sweep at along = across = 0; and the
along sweep (across = dz = 0) under variants: fewer close steps; closing
while still descending, from 1 or 2 cm above the grasp height; closing while
moving along x (action 0.25 to 1); random x and y actions while lifting
and holding (the jerks of random exploration).

The JSON also holds a free-space calibration (gripper displacement per step
for x actions 0.25-1 and z = 1, pad gap while closing), since the two
simulators move the gripper different distances per unit of action.

Setup (gymnasium-robotics 1.4.2 breaks on mujoco >= 3.12):
    python3 -m venv venv && venv/bin/pip install gymnasium-robotics "mujoco==3.11.0" numpy
    OMP_NUM_THREADS=1 venv/bin/python lab/scripts/mujoco_grasp_tolerance.py --seeds 3 --max-cm 3 --step-cm 0.5
(seeds 0..N-1 per cell; about 1 minute per 3 seeds on one core). Prints one
JSON line (an ASCII map of the grids goes to stderr).
"""
import argparse
import json
import os
import sys
import time
import warnings

os.environ.setdefault("OMP_NUM_THREADS", "1")
warnings.filterwarnings("ignore")

import numpy as np
import gymnasium as gym
import gymnasium_robotics
import mujoco

gym.register_envs(gymnasium_robotics)

ACTION_SCALE = 0.05
HOVER = 0.06
APPROACH_STEPS = 25
DESCEND_STEPS = 15
CLOSE_STEPS = 8
LIFT_STEPS = 10
HOLD_STEPS = 10
LIFT_MIN = 0.05
HOLD_MIN = 0.02
BLOCK_WIDTH = 0.05
# Fingertips sit 18.5 mm below the grip site (pad centre 20 mm above it, half-length 38.5 mm).
FINGERTIP_BELOW_GRIP = 0.0185
PAD_HEIGHT = 0.077
# Inner faces of MuJoCo's finger pads sit 0.9 mm further out than the finger
# joint positions (body offset 15.9 mm, pad centre 8 mm in, half-thickness 7 mm).
PAD_FACE_EXTRA = 0.0009


def newest_pick_and_place():
    ids = [k for k in gym.registry if k.startswith("FetchPickAndPlace-v")]
    return max(ids, key=lambda k: int(k.rsplit("-v", 1)[1]))


def offsets(lo_cm, hi_cm, step_cm):
    n = int(round((hi_cm - lo_cm) / step_cm))
    return [round(lo_cm + i * step_cm, 3) for i in range(n + 1)]


class Sim:
    """The probe's view of the simulator: reset, step, observation."""

    def __init__(self):
        self.env = gym.make(newest_pick_and_place()).unwrapped
        self.steps = 0

    def reset(self, seed):
        obs, _ = self.env.reset(seed=seed)
        return obs["observation"]

    def step(self, a):
        self.steps += 1
        obs, _, _, _, _ = self.env.step(np.clip(np.asarray(a, dtype=float), -1.0, 1.0))
        return obs["observation"]

    def pad_gap(self, o):
        return float(o[9] + o[10] + 2 * PAD_FACE_EXTRA)


def toward(o, target, f):
    d = (np.asarray(target) - o[0:3]) / ACTION_SCALE
    return [*np.clip(d, -1.0, 1.0), f]


def still(o):
    """Whether the gripper has come to rest (under 0.5 mm per step on every axis)."""
    return bool(np.abs(o[20:23]).max() < 0.0005)


def probe(sim, seed, along, across, dz, close_steps=CLOSE_STEPS, close_early=0.0, close_move_x=0.0, jitter=False):
    """One grasp attempt; offsets in metres. Returns the outcome as a dict."""
    o = sim.reset(seed)
    b0 = o[3:6].copy()
    z0 = b0[2]
    grasp = np.array([b0[0] + across, b0[1] + along, z0 + dz])
    hover = grasp + np.array([0.0, 0.0, HOVER])
    for _ in range(APPROACH_STEPS):
        if np.abs(hover - o[0:3]).max() < 0.002 and still(o):
            break
        o = sim.step(toward(o, hover, 1.0))
    closing_from = None
    for t in range(DESCEND_STEPS):
        err = grasp - o[0:3]
        if np.abs(err).max() < 0.001 and still(o):
            break
        f = 1.0
        if close_early > 0.0 and (closing_from is not None or o[2] - grasp[2] < close_early):
            closing_from = t if closing_from is None else closing_from
            f = -1.0
        o = sim.step(toward(o, grasp, f))
    reach_err = o[0:3] - grasp
    for _ in range(close_steps):
        a = toward(o, grasp, -1.0)
        if close_move_x != 0.0:
            a[0] = close_move_x
        o = sim.step(a)
    gap = sim.pad_gap(o)
    rel = o[3:6] - o[0:3]
    shift = float(np.linalg.norm(o[3:5] - b0[:2]))
    rng = np.random.default_rng(seed)

    def xy():
        return rng.uniform(-1.0, 1.0, size=2) if jitter else np.zeros(2)

    rise = []
    for _ in range(LIFT_STEPS):
        o = sim.step([*xy(), 1.0, -1.0])
        rise.append(o[5] - z0)
    for _ in range(HOLD_STEPS):
        o = sim.step([*xy(), 0.0, -1.0])
        rise.append(o[5] - z0)
    lift_rise = max(rise[:LIFT_STEPS])
    return {
        "lift": bool(lift_rise >= LIFT_MIN),
        "hold": bool(rise[-1] >= HOLD_MIN),
        "max_rise": float(max(rise)),
        "final_rise": float(rise[-1]),
        "reach_err": [float(x) for x in reach_err],
        "pad_gap": gap,
        "block_rel_after_close": [float(x) for x in rel],
        "block_shift_xy_during_grasp": shift,
        "descent_blocked": bool(reach_err[2] > 0.005),
    }


CALIBRATION_ACTIONS = [("0.25", 0.25), ("0.5", 0.5), ("0.75", 0.75), ("1", 1.0)]


def calibration(sim):
    """Free-space gripper and finger response (seed 0's start): per action in
    CALIBRATION_ACTIONS, the x displacement of each of 6 steps of that x action
    and of 3 steps of zero action after them (cm); the same for z = +1; and the
    pad gap (mm) over 4 steps of closing from open."""

    def run(axis, a):
        o = sim.reset(0)
        d = []
        for t in range(9):
            act = [0.0] * 4
            if t < 6:
                act[axis] = a
            before = o[axis]
            o = sim.step(act)
            d.append(round(100 * float(o[axis] - before), 2))
        return d

    out = {"x_disp_cm_by_action": {name: run(0, a) for name, a in CALIBRATION_ACTIONS}}
    out["z_disp_cm_action_1"] = run(2, 1.0)
    o = sim.reset(0)
    for _ in range(3):
        o = sim.step([0.0, 0.0, 0.0, 1.0])
    gaps = [round(1000 * sim.pad_gap(o), 2)]
    for _ in range(4):
        o = sim.step([0.0, 0.0, 0.0, -1.0])
        gaps.append(round(1000 * sim.pad_gap(o), 2))
    out["finger_close_gap_mm"] = gaps
    return out


def pad_overlap_mm(dz_cm):
    bottom = dz_cm / 100 - FINGERTIP_BELOW_GRIP
    top = bottom + PAD_HEIGHT
    half = BLOCK_WIDTH / 2
    return round(1000 * max(0.0, min(top, half) - max(bottom, -half)), 2)


def sweep(sim, seeds, cells, **kw):
    """Runs every (along, across, dz) cell (cm) on every seed."""
    out = []
    for along, across, dz in cells:
        rs = [probe(sim, s, along / 100, across / 100, dz / 100, **kw) for s in seeds]
        out.append(
            {
                "along_cm": along,
                "across_cm": across,
                "dz_cm": dz,
                "lift": sum(r["lift"] for r in rs) / len(rs),
                "hold": sum(r["hold"] for r in rs) / len(rs),
                "max_rise_cm": round(100 * float(np.mean([r["max_rise"] for r in rs])), 2),
                "pad_gap_mm": round(1000 * float(np.mean([r["pad_gap"] for r in rs])), 2),
                "block_shift_mm": round(1000 * float(np.mean([r["block_shift_xy_during_grasp"] for r in rs])), 2),
                "reach_err_z_mm": round(1000 * float(np.mean([r["reach_err"][2] for r in rs])), 2),
                "descent_blocked": sum(r["descent_blocked"] for r in rs) / len(rs),
            }
        )
    return out


def success_range(cells, key, axis):
    """The contiguous run of offsets around 0 whose cells lift in at least half the seeds."""
    ok = {c[axis]: c[key] >= 0.5 for c in cells}
    xs = sorted(ok)
    if not ok.get(0.0, False):
        return None, 0.0
    i = xs.index(0.0)
    lo = hi = i
    while lo > 0 and ok[xs[lo - 1]]:
        lo -= 1
    while hi < len(xs) - 1 and ok[xs[hi + 1]]:
        hi += 1
    return [xs[lo], xs[hi]], round(xs[hi] - xs[lo], 3)


def line_map(cells):
    return "".join("#" if c["lift"] >= 0.5 and c["hold"] >= 0.5 else ("L" if c["lift"] >= 0.5 else ".") for c in cells)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 per cell")
    p.add_argument("--max-cm", type=float, default=3.0)
    p.add_argument("--step-cm", type=float, default=0.5)
    args = p.parse_args()

    sim = Sim()
    seeds = list(range(args.seeds))
    offs = offsets(-args.max_cm, args.max_cm, args.step_cm)
    dzs = offsets(-1.5, 4.5, args.step_cm)
    t0 = time.perf_counter()

    grid = sweep(sim, seeds, [(a, c, 0.0) for c in offs for a in offs])
    centre_row = [c for c in grid if c["across_cm"] == 0.0]
    centre_col = [c for c in grid if c["along_cm"] == 0.0]
    dz_sweep = sweep(sim, seeds, [(0.0, 0.0, z) for z in dzs])
    variants = {}
    for name, kw in [
        ("close_steps_1", {"close_steps": 1}),
        ("close_steps_2", {"close_steps": 2}),
        ("close_steps_4", {"close_steps": 4}),
        ("close_while_descending_1cm", {"close_early": 0.01}),
        ("close_while_descending_2cm", {"close_early": 0.02}),
        ("close_while_moving_x_0.25", {"close_move_x": 0.25}),
        ("close_while_moving_x_0.35", {"close_move_x": 0.35}),
        ("close_while_moving_x_0.5", {"close_move_x": 0.5}),
        ("close_while_moving_x_0.75", {"close_move_x": 0.75}),
        ("close_while_moving_x_1", {"close_move_x": 1.0}),
        ("random_xy_while_lifting_and_holding", {"jitter": True}),
    ]:
        cells = sweep(sim, seeds, [(a, 0.0, 0.0) for a in offs], **kw)
        rng, width = success_range(cells, "lift", "along_cm")
        variants[name] = {
            "lift_by_along_cm": [c["lift"] for c in cells],
            "hold_by_along_cm": [c["hold"] for c in cells],
            "lift_range_along_cm": rng,
            "lift_width_along_cm": width,
        }
    calib = calibration(sim)
    dt = time.perf_counter() - t0

    along_rng, along_w = success_range(centre_row, "lift", "along_cm")
    across_rng, across_w = success_range(centre_col, "lift", "across_cm")
    dz_rng, dz_w = success_range(dz_sweep, "lift", "dz_cm")
    centre = [c for c in grid if c["along_cm"] == 0.0 and c["across_cm"] == 0.0][0]

    u = sim.env
    m = u.model
    table_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "table0")
    gid = [g for g in range(m.ngeom) if m.geom_bodyid[g] == table_id][0]
    table_top = float(u.data.geom_xpos[gid][2] + m.geom_size[gid][2])

    out = {
        "sim": "mujoco",
        "env_id": newest_pick_and_place(),
        "versions": {
            "gymnasium": gym.__version__,
            "gymnasium_robotics": gymnasium_robotics.__version__,
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
        },
        "seeds": seeds,
        "closing_axis": "y",
        "open_sign": 1.0,
        "probe": {
            "hover_m": HOVER,
            "close_steps": CLOSE_STEPS,
            "lift_steps": LIFT_STEPS,
            "hold_steps": HOLD_STEPS,
            "lift_min_m": LIFT_MIN,
            "hold_min_m": HOLD_MIN,
        },
        "offsets_cm": offs,
        "dz_cm": dzs,
        "grid_rows": "across_cm (world x), one row per offset; columns along_cm (world y, finger-closing axis)",
        "grid_lift": [[c["lift"] for c in grid if c["across_cm"] == r] for r in offs],
        "grid_hold": [[c["hold"] for c in grid if c["across_cm"] == r] for r in offs],
        "grid_max_rise_cm": [[c["max_rise_cm"] for c in grid if c["across_cm"] == r] for r in offs],
        "dz_lift": [c["lift"] for c in dz_sweep],
        "dz_hold": [c["hold"] for c in dz_sweep],
        "dz_max_rise_cm": [c["max_rise_cm"] for c in dz_sweep],
        "dz_reach_err_z_mm": [c["reach_err_z_mm"] for c in dz_sweep],
        # How much of the block's height the pads cover at each dz, by geometry.
        "dz_pad_overlap_mm": [pad_overlap_mm(z) for z in dzs],
        "lift_range_along_cm": along_rng,
        "lift_width_along_cm": along_w,
        "lift_range_across_cm": across_rng,
        "lift_width_across_cm": across_w,
        "lift_range_dz_cm": dz_rng,
        "lift_width_dz_cm": dz_w,
        "grid_share_lift": float(np.mean([c["lift"] for c in grid])),
        "grid_share_hold": float(np.mean([c["hold"] for c in grid])),
        "variants": variants,
        "centre": centre,
        "calibration": calib,
        "pad_gap_by_along_mm": [c["pad_gap_mm"] for c in centre_row],
        "block_shift_by_along_mm": [c["block_shift_mm"] for c in centre_row],
        "geometry": {
            "block_width_m": BLOCK_WIDTH,
            "table_top_z": table_top,
            "fingertip_below_grip_m": FINGERTIP_BELOW_GRIP,
            "palm_bottom_above_grip_m": 0.052,
            "pad_width_across_m": 0.027,
            "pad_height_m": PAD_HEIGHT,
            "open_pad_gap_m": 0.1018,
        },
        "env_steps": sim.steps,
        "steps_per_s": sim.steps / dt,
    }
    print("lift/hold map, rows across_cm, columns along_cm ('#' lift+hold, 'L' lift only):", file=sys.stderr)
    for r in offs:
        print(f"{r:+5.1f} {line_map([c for c in grid if c['across_cm'] == r])}", file=sys.stderr)
    print(f"dz    {line_map(dz_sweep)}  ({dzs[0]}..{dzs[-1]} cm)", file=sys.stderr)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
