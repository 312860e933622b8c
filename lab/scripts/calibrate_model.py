"""The calibration's model-based phase: after lab/examples/calibrate.rs's
random candidates, fit for every fingerprint row (per behaviour) a linear
model of its log ratio to MuJoCo's over the searched parameters (their unit
coordinates), propose the point of smallest predicted loss within a trust
region around the best candidate so far, evaluate it with `calibrate
--candidate`, refit, repeat. The trust region's radius (in unit coordinates,
the largest step along any parameter) shrinks by 30% when a proposal is no
better than the best, and grows by half when it is.

    python3 lab/scripts/calibrate_model.py --log lab/logs/calibrate-2026-12-23.jsonl --rounds 20 [--radius 0.3] [--seed 0]

Every proposal is a line of the log (phase "model"), so rerunning continues.
Needs numpy. The loss is calibrate.rs's: squared log ratios of the shares
and of the touch speed's median and 90th percentile, each divided by its
variance from counting plus 0.04 (so a row of a few episodes weighs
little, and no row weighs more than a 20% gap allows; a simulator that
explores like MuJoCo scores about one per row). The trust
region is centred on the evaluated candidate the model rates best.
"""
import argparse
import glob
import json
import os
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[2]
# The log ratio's variance beyond counting: a row 1.5 times MuJoCo's
# (log 0.405) with no counting noise scores about 4.
TOLERANCE = 0.04
ROWS = ["touched", "moved", "rose_2cm", "rose_5cm", "rose_10cm", "held", "flung"]


def quantiles(hist, bin_w):
    c = np.cumsum(hist)
    return [(int(np.searchsorted(c, q * c[-1])) + 0.5) * bin_w for q in (0.5, 0.9)]


def responses(cand, targets):
    """The candidate's log ratios, one per (behaviour, row), in a fixed order, and
    the variance of each: from counting (the speeds' taken as 0.01), plus TOLERANCE."""
    out, var = [], []
    for b in sorted(targets):
        t, rows = targets[b], cand["rows"][b]
        for r in ROWS:
            k, n = rows[r]
            km = t["counts"][r]
            out.append(np.log((k + 0.5) / (n + 1) / ((km + 0.5) / (t["episodes"] + 1))))
            var.append(1 / (k + 0.5) + 1 / (km + 0.5) + TOLERANCE)
        for ours, theirs in zip(rows["touch_speed_p50_p90"], t["speed"]):
            out.append(np.log(ours / theirs))
            var.append(0.01 + TOLERANCE)
    return np.array(out), np.array(var)


def load(log, target_dir):
    targets = {}
    for f in glob.glob(os.path.join(target_dir, "mujoco-*.json")):
        t = json.load(open(f))
        h = t["touch_speed_hist"]
        t["speed"] = quantiles(h["counts"], h["bin_m_per_s"])
        targets[t["behaviour"]] = t
    cands = [json.loads(l) for l in open(log) if l.strip()]
    cands = [c for c in cands if "unit" in c]
    for c in cands:  # the weighted loss, also for lines logged before it
        y, var = responses(c, targets)
        c["loss"] = float(np.nansum(y ** 2 / var))
    return targets, cands


def fit(cands, targets, names, ridge=1e-2):
    """Linear models of every response, and each response's weight (1 / its
    counting variance, with the candidates' mean counts)."""
    X = np.array([[c["unit"][k] for k in names] for c in cands])
    X1 = np.hstack([X, np.ones((len(X), 1))])
    YV = [responses(c, targets) for c in cands]
    Y = np.array([y for y, _ in YV])
    weight = 1 / np.mean([v for _, v in YV], axis=0)
    A = X1.T @ X1 + ridge * np.eye(X1.shape[1])
    return np.linalg.solve(A, X1.T @ Y), weight  # (dims + 1, responses), (responses,)


def predicted(model, u):
    coef, weight = model
    u = np.atleast_2d(u)
    pred = np.hstack([u, np.ones((len(u), 1))]) @ coef
    return (weight * pred ** 2).sum(axis=1)


def propose(model, centre, radius, rng, samples=200_000):
    d = len(centre)
    u = np.clip(centre + rng.uniform(-radius, radius, (samples, d)), 0, 1)
    loss = predicted(model, u)
    i = int(np.argmin(loss))
    return u[i], float(loss[i])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--log", required=True)
    p.add_argument("--rounds", type=int, default=20)
    p.add_argument("--radius", type=float, default=0.3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--target", default=str(REPO / "lab/fingerprint/results"))
    p.add_argument("--calibrate", default=str(REPO / "lab/target/release/examples/calibrate"))
    p.add_argument("--episodes", type=int, default=20000)
    p.add_argument("--her-episodes", type=int, default=5000)
    args, rest = p.parse_known_args()
    rng = np.random.default_rng(args.seed)
    radius = args.radius
    targets, cands = load(args.log, args.target)
    # Replay the trust region's history, so that a rerun continues with it.
    best = None
    for c in cands:
        better = c["feasible"] and (best is None or c["loss"] < best["loss"])
        if c["phase"] == "model":
            radius = min(args.radius, radius * 1.5) if better else max(0.03, radius * 0.7)
        if better:
            best = c
    names = list(cands[0]["unit"])
    done = sum(c["phase"] == "model" for c in cands)
    for k in range(done, args.rounds):
        feasible = [c for c in cands if c["feasible"]]
        model = fit(feasible, targets, names)
        # The centre: the evaluated candidate the model rates best (its own
        # loss is one noisy draw; the model's is smoothed over all of them).
        at = np.array([[c["unit"][n] for n in names] for c in feasible])
        centre = at[int(np.argmin(predicted(model, at)))]
        u, guess = propose(model, centre, radius, rng)
        print(f"round {k}: radius {radius:.3f}, best {best['loss']:.3f} (#{best['i']}), predicted {guess:.3f}",
              file=sys.stderr, flush=True)
        with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
            json.dump(dict(zip(names, map(float, u))), f)
        subprocess.run([args.calibrate, "--log", args.log, "--candidate", f.name, "--phase", "model",
                        "--target", args.target, "--episodes", str(args.episodes),
                        "--her-episodes", str(args.her_episodes)] + rest, check=True, cwd=REPO)
        os.unlink(f.name)
        targets, cands = load(args.log, args.target)
        c = cands[-1]
        better = c["feasible"] and c["loss"] < best["loss"]
        radius = min(args.radius, radius * 1.5) if better else max(0.03, radius * 0.7)
        if better:
            best = c
    print(json.dumps({"best": best["i"], "loss": best["loss"], "physics": best["physics"]}))


if __name__ == "__main__":
    main()
