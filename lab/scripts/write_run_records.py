#!/usr/bin/env python3
"""Writes run.json, the run record, into every committed run table that
lacks one or whose record is out of date (docs/runs/*/ and lab/runs/*/).

The tables were made before runs wrote their own record, so it is rebuilt
from what each directory holds: commands.txt (one line per invocation:
commit, tab, command line, and since 2026-12-15 a tab and `switch=KERNEL`)
and config.toml (the resolved configuration), plus the manifests of the
primitives as committed at the run's first commit.

    python3 lab/scripts/write_run_records.py           # every table
    python3 lab/scripts/write_run_records.py DIR...    # just these
    python3 lab/scripts/write_run_records.py --check   # exit 1 if any is out of date

A run.json the run wrote itself is the record and is left as it is: every
qmp run's since runs write their record (keys in sorted order, as serde
writes them), and every run of the Python trainers
(experiments/train_gym.py, experiments/sb3_ddpg_her.py).

Standard library only; rerunning it changes nothing. The rules:
- task, method, seed: the first command line that starts a run
  (`qmp train TASK [--method M] [--seed S] ...`; method defaults to qmp,
  seed to 0); `--resume` lines only add commits. The directory's name must
  contain TASK-METHOD and end in -sSEED, or the script stops.
- commits: the first tab-separated field of each line, in order.
- switch: "none" for her, hgg and g-hgg. Otherwise per line its
  `switch=K` field (an unknown K reads as f32), or where a line has none, "amx-bf16" if the
  directory's name has an `amx`, `pp150` or `chain2` part, else "f32";
  "mixed" when the lines differ. These are the rules the CLI applied to
  label runs before records existed (`switch_kernel` in src/train.rs, up to
  commit f9e587c).
- primitives_dir: the `--primitives-dir D` of the starting line, else
  "primitives".
- primitives: [] for her, hgg and g-hgg; else the `--primitive NAME`
  flags of the starting line if any, or the names under [[qmp.primitives]] in config.toml, then
  for curriculum the primitives of its [[qmp.curriculum]] stages, in order,
  without repeats. digest: the first 16 hex digits of the SHA-256 of
  `primitives/NAME/manifest.json` at the run's first commit (without its
  `+dirty`), or null when primitives_dir is not "primitives" or git does not
  have that commit or file. One exception: when that commit is `+dirty` and
  the next commit to change the manifest holds one exported from the same
  dirty checkout (`export_commit` equal to the run's first commit), the run
  read that one, so its digest is used (pick-obstacle-qmp-s0 and
  pick-obstacle-curriculum-chain2-s0 started in the checkouts that exported
  the next pick-and-place primitive).
"""
import argparse
import hashlib
import json
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TABLES = ["docs/runs", "lab/runs"]
KNOWN_SWITCHES = ["amx-int8", "amx-bf16", "actors"]
# Methods that act with their own actor alone: no primitives, no switch.
NO_PRIMITIVES = ("her", "hgg", "g-hgg")


def flag(words, name):
    """Every value of `--name V` or `--name=V` in a command line's words."""
    values = []
    for i, w in enumerate(words):
        if w == name and i + 1 < len(words):
            values.append(words[i + 1])
        elif w.startswith(name + "="):
            values.append(w[len(name) + 1 :])
    return values


def command_words(command):
    """The words of a command line, without a trailing `# comment`."""
    words = command.split()
    return words[: words.index("#")] if "#" in words else words


def start(words):
    """(task, method, seed, words) if the line starts a run, else None."""
    for role in ("train", "learner"):
        if role in words:
            i = words.index(role)
            if i + 1 < len(words) and not words[i + 1].startswith("-"):
                method = (flag(words, "--method") or ["qmp"])[-1]
                seed = int((flag(words, "--seed") or ["0"])[-1])
                return words[i + 1], method, seed, words
    return None


def switch_of(lines, name, method):
    if method in NO_PRIMITIVES:
        return "none"
    before = "amx-bf16" if any(p in ("amx", "pp150", "chain2") for p in name.split("-")) else "f32"
    kernels = []
    for fields in lines:
        recorded = [f[len("switch=") :] for f in fields[2:] if f.startswith("switch=")]
        if recorded:
            kernels.append(recorded[0] if recorded[0] in KNOWN_SWITCHES else "f32")
        else:
            kernels.append(before)
    if not kernels:
        return before
    return kernels[0] if all(k == kernels[0] for k in kernels) else "mixed"


def primitive_names(run, method, words):
    if method in NO_PRIMITIVES:
        return []
    chosen = flag(words, "--primitive")
    if chosen:
        return list(dict.fromkeys(chosen))
    config = tomllib.loads((run / "config.toml").read_text())
    qmp = config.get("qmp", {})
    names = [p["name"] for p in qmp.get("primitives", [])]
    if method == "curriculum":
        names += [stage["primitive"] for stage in qmp.get("curriculum", [])]
    return list(dict.fromkeys(names))


def git_show(rev, path):
    shown = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"], capture_output=True)
    return shown.stdout if shown.returncode == 0 else None


def digest(commit, name):
    """First 16 hex digits of sha256 of primitives/NAME/manifest.json as the run at COMMIT read it, or None.

    That is the file at COMMIT, except where COMMIT is `+dirty` and the next
    commit that changes the file holds a manifest exported from that same
    dirty checkout (its `export_commit` is COMMIT): that one was in the
    working tree when the run started, not the committed one.
    """
    path = f"primitives/{name}/manifest.json"
    rev = commit.removesuffix("+dirty")
    data = git_show(rev, path)
    if commit.endswith("+dirty") and data is not None:
        later = subprocess.run(
            ["git", "-C", str(ROOT), "log", "--reverse", "--format=%H", f"{rev}..HEAD", "--", path],
            capture_output=True,
            text=True,
        ).stdout.split()
        newer = git_show(later[0], path) if later else None
        if newer is not None and json.loads(newer).get("export_commit") == commit:
            data = newer
    return hashlib.sha256(data).hexdigest()[:16] if data is not None else None


def record(run):
    name = run.name
    lines = [l.split("\t") for l in (run / "commands.txt").read_text().splitlines() if l.strip()]
    if not lines:
        sys.exit(f"{run}/commands.txt is empty")
    starts = [s for s in (start(command_words(f[1])) for f in lines if len(f) > 1) if s]
    if not starts:
        sys.exit(f"{run}/commands.txt has no line that starts a run (qmp train TASK ...)")
    task, method, seed, words = starts[0]
    for other in starts[1:]:
        if other[:3] != (task, method, seed):
            sys.exit(f"{run}/commands.txt starts the run twice, differently: {other[:3]} against {(task, method, seed)}")
    if f"{task}-{method}" not in name or not name.endswith(f"-s{seed}"):
        sys.exit(f"{run}: the directory's name does not match its command line (task {task}, method {method}, seed {seed})")
    commits = [f[0] for f in lines]
    primitives_dir = (flag(words, "--primitives-dir") or ["primitives"])[-1]
    primitives = [
        {"name": p, "digest": digest(commits[0], p) if primitives_dir == "primitives" else None}
        for p in primitive_names(run, method, words)
    ]
    return {
        "task": task,
        "method": method,
        "seed": seed,
        "switch": switch_of(lines, name, method),
        "primitives_dir": primitives_dir,
        "primitives": primitives,
        "commits": commits,
    }


def written_by_run(run):
    """Whether run.json is the record the run wrote itself: a Python
    trainer's run, or sorted keys."""
    path = run / "run.json"
    if not path.is_file():
        return False
    commands = (run / "commands.txt").read_text()
    if "experiments/train_gym.py" in commands or "experiments/sb3_ddpg_her.py" in commands:
        return True
    keys = list(json.loads(path.read_text()))
    return keys == sorted(keys)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dirs", nargs="*", type=Path, help="run directories (default: docs/runs/* and lab/runs/*)")
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a run.json is missing or differs")
    args = parser.parse_args()
    runs = args.dirs or sorted(d for t in TABLES for d in (ROOT / t).glob("*") if (d / "commands.txt").is_file())
    runs = [run for run in runs if not written_by_run(run)]
    records = {run: record(run) for run in runs}
    stale = 0
    for run, rec in records.items():
        text = json.dumps(rec, indent=2) + "\n"
        path = run / "run.json"
        if path.is_file() and path.read_text() == text:
            continue
        stale += 1
        if args.check:
            print(f"out of date: {path}")
        else:
            path.write_text(text)
            print(f"wrote {path}")
    nulls = [f"{run.name}: {p['name']}" for run, rec in records.items() for p in rec["primitives"] if p["digest"] is None]
    if nulls:
        print(f"{len(nulls)} primitives without a digest:", *nulls, sep="\n  ")
    print(f"{len(runs)} runs, {stale} {'out of date' if args.check else 'written'}")
    if args.check and stale:
        sys.exit(1)

if __name__ == "__main__":
    main()
