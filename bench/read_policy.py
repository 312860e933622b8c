"""Reads a qmp policy directory with Python's safetensors and numpy alone, and
runs its actor on the observation in the file's metadata order.

    python3 bench/read_policy.py primitives/reach
prints the tensor names and shapes, the metadata, and one action.
"""
import json
import sys

import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file


def main():
    d = sys.argv[1] if len(sys.argv) > 1 else "primitives/reach"
    t = load_file(f"{d}/policy.safetensors")
    with safe_open(f"{d}/policy.safetensors", "np") as f:
        header = json.loads(f.metadata()["qmp"])
    meta = json.load(open(f"{d}/policy.json"))
    assert header == meta, "the metadata in the header and policy.json agree"
    for name in sorted(t):
        print(name, t[name].dtype, t[name].shape)
    obs = np.zeros(meta["obs_dim"], np.float32)
    goal = np.zeros(meta["goal_dim"], np.float32)
    x = np.concatenate([
        np.clip((obs - t["norm.obs.mean"]) / t["norm.obs.std"], -5, 5),
        np.clip((goal - t["norm.goal.mean"]) / t["norm.goal.std"], -5, 5),
    ])
    layers = len(meta["hidden"]) + 1
    for i in range(layers):
        x = x @ t[f"actor.{i}.w"] + t[f"actor.{i}.b"]
        x = np.maximum(x, 0) if i < layers - 1 else np.tanh(x)
    print("task", meta["task"], "fields", meta["obs_fields"])
    print("action", x)
    assert x.shape == (meta["action_dim"],) and np.all(np.abs(x) <= 1)


if __name__ == "__main__":
    main()
