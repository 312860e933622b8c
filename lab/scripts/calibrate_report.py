"""The calibration search's log, readable: per candidate its loss, whether the
experts held their bars, the searched parameters, and per behaviour the
ratio of each fingerprint row to MuJoCo's.

    python3 lab/scripts/calibrate_report.py lab/logs/calibrate-2026-12-23.jsonl [--top 10] [--target lab/fingerprint/results]
"""
import argparse
import glob
import json
import os

ROWS = ["touched", "moved", "rose_2cm", "rose_5cm", "rose_10cm", "held", "flung"]
SHORT = {"touched": "tch", "moved": "mov", "rose_2cm": "r2", "rose_5cm": "r5", "rose_10cm": "r10", "held": "hld",
         "flung": "fl"}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("log")
    p.add_argument("--top", type=int, default=10)
    p.add_argument("--target", default="lab/fingerprint/results")
    args = p.parse_args()
    target = {}
    for f in glob.glob(os.path.join(args.target, "mujoco-*.json")):
        t = json.load(open(f))
        target[t["behaviour"]] = t
    lines = [json.loads(l) for l in open(args.log) if l.strip()]
    lines.sort(key=lambda c: (not c["feasible"], c["loss"]))
    for c in lines[: args.top]:
        print(f"#{c['i']} {c['phase']} loss {c['loss']:.2f} feasible {c['feasible']} experts {c['experts']}")
        print("   unit " + " ".join(f"{k}={v:.2f}" for k, v in c.get("unit", {}).items()))
        ph = c["physics"]
        print("   physics " + " ".join(f"{k}={v}" for k, v in ph.items() if k not in ("substeps", "solver_iterations")))
        for b, rows in c["rows"].items():
            t = target[b]
            ratios = []
            for r in ROWS:
                k, n = rows[r]
                mine = (k + 0.5) / (n + 1)
                theirs = (t["counts"][r] + 0.5) / (t["episodes"] + 1)
                ratios.append(f"{SHORT[r]} {mine / theirs:.2f}")
            name = b if b == "uniform" else b.rsplit("/", 1)[-1]
            print(f"   {name:>9}: " + "  ".join(ratios) + f"  speed {rows['touch_speed_p50_p90']}")


if __name__ == "__main__":
    main()
