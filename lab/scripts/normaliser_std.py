"""The input normaliser's spread of the block's height, its height relative
to the gripper and the goal's height, per policy directory (qmp's
policy.safetensors): how far observations of blocks that fell off the table
stretched it (docs/sim.md, "The floor"). A run's current policy comes out
with `qmp export-primitive runs/NAME --out DIR`.

    VENV/bin/python lab/scripts/normaliser_std.py lab/fingerprint/policies/her-c25 DIR ...
"""
import json
import pathlib
import sys

from safetensors.numpy import load_file

for d in sys.argv[1:]:
    t = load_file(f"{d}/policy.safetensors")
    manifest = pathlib.Path(d, "manifest.json")
    m = json.loads(manifest.read_text()) if manifest.exists() else {}
    obs, goal = t["norm.obs.std"], t["norm.goal.std"]
    print(f"{d}: task {m.get('task')}, cycle {m.get('cycles')}: std of block z {obs[5]:.3f} m, "
          f"block z - gripper z {obs[8]:.3f} m, goal z {goal[2]:.3f} m")
