"""The exploration fingerprint, both simulators: runs lab/scripts/fingerprint_mujoco.py
(MuJoCo's FetchPickAndPlace) and lab/examples/fingerprint.rs (ours) for each
behaviour, keeps every result as JSON in --out, and prints the markdown table
of docs/sim.md ("Exploration fingerprint"): per row the share of episodes with
its 95% Wilson interval in each simulator, ours / MuJoCo, and whether the row
agrees (within 1.5x, or the intervals overlap).

    python3 lab/scripts/fingerprint.py                                # everything (about 3 hours on 2 cores)
    python3 lab/scripts/fingerprint.py --table                        # the table from what --out holds
    python3 lab/scripts/fingerprint.py --summary                      # ratios only, original, calibrated, calibrated-lag and calibrated-floor side by side
    python3 lab/scripts/fingerprint.py --sims qmp                     # ours only, the default physics (calibrated-floor)
    python3 lab/scripts/fingerprint.py --sims qmp --physics original  # ours only, the physics of runs before 2026-12-24
    python3 lab/scripts/fingerprint.py --sims qmp --physics FILE.json # ours only, other physics
    python3 lab/scripts/fingerprint.py --task push                    # push's fingerprint (pushes, coasting, goal)

A result already in --out with as many episodes is reused, and one with
fewer is extended by the episodes it lacks, so a run interrupted part way
continues; --fresh reruns. The MuJoCo side needs the
venv of fingerprint_mujoco.py's docstring (--python, default venv/bin/python
or $QMP_MUJOCO_PYTHON); ours builds the lab example (cargo, release).
"""
import argparse
import json
import math
import os
import pathlib
import subprocess
import sys

REPO = pathlib.Path(__file__).resolve().parents[2]
# Relative to the repository root, where the commands run.
BEHAVIOURS = {
    "pick-and-place": ["uniform"] + [f"her:lab/fingerprint/policies/{n}" for n in ("her-c5", "her-c25", "her-c100")],
    "push": ["uniform"] + [f"her:lab/fingerprint/policies/{n}" for n in ("push-her-c5", "push-her-c30")],
}
PUSH_ROWS = [
    ("touched", "touched (block moved 3 mm)"),
    ("moved", "moved 1 cm"),
    ("moved_5cm", "pushed 5 cm"),
    ("moved_10cm", "pushed 10 cm"),
    ("coasted_1cm", "coasted 1 cm on the table (gripper 9+ cm away)"),
    ("coasted_3cm", "coasted 3 cm"),
    ("fell_off", "fell off the table"),
    ("at_goal", "at the goal at the end"),
]
ROWS = [
    ("touched", "touched (block moved 3 mm)"),
    ("moved", "moved 1 cm"),
    ("rose_2cm", "rose 2 cm"),
    ("rose_5cm", "rose 5 cm"),
    ("rose_10cm", "rose 10 cm"),
    ("held", "held (2 cm up for 5+ steps)"),
    ("flung", "flung (rose 2 cm, not held)"),
]
AGREE = 1.5


def wilson(k, n, z=1.96):
    if n == 0:
        return 0.0, 0.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def quantile(hist, bin_w, q):
    total = sum(hist)
    if total == 0:
        return float("nan")
    acc = 0
    for i, c in enumerate(hist):
        acc += c
        if acc >= q * total:
            return (i + 0.5) * bin_w
    return (len(hist) - 0.5) * bin_w


def label(behaviour):
    return behaviour if behaviour == "uniform" else "HER " + pathlib.Path(behaviour[4:]).name


def file_for(out, sim, behaviour, tag, task="pick-and-place"):
    name = label(behaviour).replace(" ", "-")
    prefix = "" if task == "pick-and-place" else task + "-"
    return out / f"{sim}{'-' + tag if tag else ''}-{prefix}{name}.json"


def run_side(sim, behaviour, args, first, episodes):
    if sim == "mujoco":
        cmd = [args.python, str(REPO / "lab/scripts/fingerprint_mujoco.py"), "--workers", str(args.workers),
               "--task", args.task]
    else:
        subprocess.run(["cargo", "build", "--release", "--quiet", "--manifest-path", str(REPO / "lab/Cargo.toml"),
                        "--example", "fingerprint"], check=True, cwd=REPO)
        target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "lab/target"))
        cmd = [str(target / "release/examples/fingerprint"), "--threads", str(args.workers), "--task", args.task]
        if args.physics:
            cmd += ["--physics", args.physics]
    cmd += ["--behaviour", behaviour, "--first", str(first), "--episodes", str(episodes), "--seed", str(args.seed)]
    print("$", " ".join(cmd), file=sys.stderr, flush=True)
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=REPO).stdout
    return json.loads(out.strip().splitlines()[-1])


def merge(a, b):
    """Two results of the same behaviour and simulator over consecutive episodes, as one."""
    assert a["first"] + a["episodes"] == b["first"] and a["seed"] == b["seed"], "consecutive episodes"
    out = dict(a)
    out["episodes"] = a["episodes"] + b["episodes"]
    out["counts"] = {k: a["counts"][k] + b["counts"][k] for k in a["counts"]}
    h = a["touch_speed_hist"]
    out["touch_speed_hist"] = dict(h, counts=[x + y for x, y in zip(h["counts"], b["touch_speed_hist"]["counts"])])
    out["env_steps"] = a["env_steps"] + b["env_steps"]
    out["seconds"] = round(a["seconds"] + b["seconds"], 1)
    return out


def episodes_of(behaviour, args):
    return args.episodes if behaviour == "uniform" else args.her_episodes


def fmt(p):
    return f"{100 * p:.3f}%" if p < 0.01 else f"{100 * p:.2f}%"


def table(results, behaviours, rows=ROWS):
    lines = []
    worst = []
    for b in behaviours:
        mj, ours = results.get(("mujoco", b)), results.get(("qmp", b))
        if not (mj and ours):
            continue
        nm, no = mj["episodes"], ours["episodes"]
        lines.append(f"\n**{label(b)}** ({nm:,} episodes in MuJoCo, {no:,} here)\n")
        lines.append("| row | MuJoCo | ours | ours / MuJoCo | agrees |")
        lines.append("|---|---|---|---|---|")
        for key, name in rows:
            km, ko = mj["counts"][key], ours["counts"][key]
            (lm, hm), (lo, ho) = wilson(km, nm), wilson(ko, no)
            pm, po = km / nm, ko / no
            ratio = po / pm if pm > 0 else float("inf") if po > 0 else 1.0
            ok = (1 / AGREE <= ratio <= AGREE) or (lo <= hm and lm <= ho)
            worst.append((ok, b, key))
            lines.append(f"| {name} | {fmt(pm)} ({km}; {fmt(lm)}-{fmt(hm)}) | {fmt(po)} ({ko}; {fmt(lo)}-{fmt(ho)}) "
                         f"| {ratio:.2f} | {'yes' if ok else '**no**'} |")
        for q, qn in ((0.5, "median"), (0.9, "90th percentile")):
            hm_, ho_ = mj["touch_speed_hist"], ours["touch_speed_hist"]
            sm = quantile(hm_["counts"], hm_["bin_m_per_s"], q)
            so = quantile(ho_["counts"], ho_["bin_m_per_s"], q)
            ratio = so / sm if sm > 0 else float("nan")
            ok = 1 / AGREE <= ratio <= AGREE
            worst.append((ok, b, f"speed {qn}"))
            lines.append(f"| block speed after the first touch, {qn} | {sm:.2f} m/s | {so:.2f} m/s | {ratio:.2f} "
                         f"| {'yes' if ok else '**no**'} |")
    bad = [f"{label(b)}: {k}" for ok, b, k in worst if not ok]
    lines.append(f"\n{len(worst) - len(bad)} of {len(worst)} rows agree" + (f"; not: {', '.join(bad)}" if bad else ""))
    return "\n".join(lines)


def ratio_cell(mj, ours, key):
    """Ours / MuJoCo for one row, marked as the full table judges it."""
    if key not in mj["counts"] or key not in ours["counts"]:
        return "(not counted)"  # a result from before the row existed
    (nm, no), (km, ko) = (mj["episodes"], ours["episodes"]), (mj["counts"][key], ours["counts"][key])
    if km == 0 and ko == 0:
        return "(0 and 0)"
    (lm, hm), (lo, ho) = wilson(km, nm), wilson(ko, no)
    ratio = (ko / no) / (km / nm) if km else float("inf")
    overlap = lo <= hm and lm <= ho
    cell = f"{ratio:.2f}" if km else f"{ko} of {no:,}, none there"
    if 1 / AGREE <= ratio <= AGREE:
        return cell
    return cell + " (overlap)" if overlap else f"**{cell}**"


def summary(out, behaviours, tags, task="pick-and-place", rows=ROWS):
    """The ratios of every row, one column per behaviour and physics tag."""
    head = [f"{label(b)}: {t}" for b in behaviours for t in tags]
    lines = ["| row | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    load = lambda sim, b, t: json.loads(file_for(out, sim, b, t, task).read_text())
    for key, name in rows:
        cells = [ratio_cell(load("mujoco", b, ""), load("qmp", b, t), key) for b in behaviours for t in tags]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    cells = []
    for b in behaviours:
        for t in tags:
            hm, ho = load("mujoco", b, "")["touch_speed_hist"], load("qmp", b, t)["touch_speed_hist"]
            r = [quantile(ho["counts"], ho["bin_m_per_s"], q) / quantile(hm["counts"], hm["bin_m_per_s"], q)
                 for q in (0.5, 0.9)]
            cells.append(f"{r[0]:.2f} / {r[1]:.2f}")
    lines.append("| block speed after the first touch, median / 90th percentile | " + " | ".join(cells) + " |")
    episodes = ", ".join(f"{label(b)} {load('mujoco', b, '')['episodes']:,} / "
                         + " / ".join(f"{load('qmp', b, t)['episodes']:,}" for t in tags) for b in behaviours)
    return "\n".join(lines) + f"\n\nEpisodes, MuJoCo / ours per physics: {episodes}."


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=60000, help="uniform-random episodes per simulator")
    p.add_argument("--her-episodes", type=int, default=10000, help="episodes per HER behaviour and simulator")
    p.add_argument("--seed", type=int, default=10000)
    p.add_argument("--workers", type=int, default=os.cpu_count())
    p.add_argument("--task", default="pick-and-place", choices=sorted(BEHAVIOURS))
    p.add_argument("--behaviours", nargs="*", help="default: the task's (uniform and its HER policies)")
    p.add_argument("--sims", nargs="*", default=["mujoco", "qmp"], choices=["mujoco", "qmp"])
    p.add_argument("--physics", help="ours: a preset (calibrated-floor, calibrated-lag, calibrated, original) or a JSON file of "
                   "qmp_sim::Physics fields over the default (results tagged with its name)")
    p.add_argument("--python", default=os.environ.get("QMP_MUJOCO_PYTHON", str(REPO / "venv/bin/python")))
    p.add_argument("--out", default=str(REPO / "lab/fingerprint/results"))
    p.add_argument("--table", action="store_true", help="print the table from --out, run nothing")
    p.add_argument("--fresh", action="store_true", help="rerun results already in --out")
    p.add_argument("--summary", nargs="*", metavar="TAG",
                   help="print only the ratios, ours / MuJoCo, for these physics tags "
                   "(empty: original, calibrated, calibrated-lag, calibrated-floor)")
    args = p.parse_args()
    args.behaviours = args.behaviours or BEHAVIOURS[args.task]
    rows = PUSH_ROWS if args.task == "push" else ROWS
    out = pathlib.Path(args.out)
    if args.summary is not None:
        print(summary(out, args.behaviours, args.summary or ["original", "calibrated", "calibrated-lag", "calibrated-floor"],
                      args.task, rows))
        return
    out.mkdir(parents=True, exist_ok=True)
    # Ours is tagged with its physics: a preset's name (the default is the
    # calibrated-floor one) or the JSON file's stem.
    tag = pathlib.Path(args.physics).stem if args.physics else "calibrated-floor"
    tag = "calibrated-floor" if tag == "default" else tag
    results = {}
    for b in args.behaviours:
        for sim in ("mujoco", "qmp"):
            f = file_for(out, sim, b, tag if sim == "qmp" else "", args.task)
            have = json.loads(f.read_text()) if f.exists() else None
            want = episodes_of(b, args)
            if not args.table and sim in args.sims:
                if args.fresh or not have or have["episodes"] > want:
                    have = run_side(sim, b, args, 0, want)
                elif have["episodes"] < want:
                    have = merge(have, run_side(sim, b, args, have["episodes"], want - have["episodes"]))
                f.write_text(json.dumps(have) + "\n")
            if have:
                results[(sim, b)] = have
    print(table(results, args.behaviours, rows))


if __name__ == "__main__":
    main()
