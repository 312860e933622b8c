"""A run's milestones from its progress.csv: the first cycle whose test
success reaches 50 / 80 / 90 / 95%, and the mean success of each block of
20 cycles. The figures docs/results.md quotes as "first 90% at cycle N" and
"cycles 41-60 at 0.20" come from here.

    python3 experiments/firsts.py docs/runs/pick-and-place-her-gain09-s0 runs/NAME ...
    python3 experiments/firsts.py --block 10 DIR...
"""
import argparse
import csv
import pathlib

LEVELS = (0.5, 0.8, 0.9, 0.95)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="run directories (each with a progress.csv)")
    p.add_argument("--block", type=int, default=20, help="cycles per block mean")
    args = p.parse_args()
    for run in args.runs:
        path = pathlib.Path(run) / "progress.csv"
        try:
            rows = list(csv.DictReader(path.open()))
        except OSError as e:
            print(f"{run}: {e}")
            continue
        success = [(int(r["cycle"]), float(r["success_rate"])) for r in rows]
        firsts = []
        for level in LEVELS:
            hit = next((c for c, s in success if s >= level), None)
            firsts.append(f"{round(level * 100)}%: {hit if hit is not None else '-'}")
        means = []
        for k in range(0, len(success), args.block):
            block = success[k:k + args.block]
            means.append(f"{block[0][0]}-{block[-1][0]} {sum(s for _, s in block) / len(block):.2f}")
        print(f"{pathlib.Path(run).name} ({len(success)} cycles): first " + ", ".join(firsts))
        print("  means: " + "; ".join(means))


if __name__ == "__main__":
    main()
