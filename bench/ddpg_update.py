"""The DDPG update of qmp (SPEC section 3) in PyTorch, for a side-by-side speed figure.

Same networks (obs 25 + goal 3 inputs, 3 x 256 ReLU, tanh actor with 4 outputs,
critic on input ++ action), Adam 1e-3 for both, TD target from target networks
clipped to [-1/(1-gamma), 0], actor loss -mean Q + 1.0 * mean(pi^2), Polyak 0.95
once per 20 updates (once per stored episode).

    python3 bench/ddpg_update.py --batch 256 --threads 1
prints one JSON line: {"framework": "pytorch", "batch": .., "threads": .., "ms_per_update": ..}
"""
import argparse
import json
import time

import torch
from torch import nn


def mlp(inp, out, tanh):
    layers = [nn.Linear(inp, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(),
              nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, out)]
    if tanh:
        layers.append(nn.Tanh())
    net = nn.Sequential(*layers)
    for m in net:
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)
    return net


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--updates", type=int, default=300)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    obs_dim, goal_dim, act_dim, gamma = 25, 3, 4, 0.98
    inp = obs_dim + goal_dim
    actor, critic = mlp(inp, act_dim, True), mlp(inp + act_dim, 1, False)
    actor_t, critic_t = mlp(inp, act_dim, True), mlp(inp + act_dim, 1, False)
    actor_t.load_state_dict(actor.state_dict())
    critic_t.load_state_dict(critic.state_dict())
    opt_a = torch.optim.Adam(actor.parameters(), lr=1e-3)
    opt_c = torch.optim.Adam(critic.parameters(), lr=1e-3)
    b = args.batch
    x, x2 = torch.randn(b, inp), torch.randn(b, inp)
    a, r = torch.rand(b, act_dim) * 2 - 1, -torch.ones(b, 1)

    def update():
        with torch.no_grad():
            q2 = critic_t(torch.cat([x2, actor_t(x2)], 1))
            y = (r + gamma * q2).clamp(-1.0 / (1.0 - gamma), 0.0)
        q_loss = (critic(torch.cat([x, a], 1)) - y).pow(2).mean()
        opt_c.zero_grad(set_to_none=True)
        q_loss.backward()
        pi = actor(x)
        for prm in critic.parameters():
            prm.requires_grad_(False)
        pi_loss = -critic(torch.cat([x, pi], 1)).mean() + 1.0 * pi.pow(2).mean()
        opt_a.zero_grad(set_to_none=True)
        pi_loss.backward()
        for prm in critic.parameters():
            prm.requires_grad_(True)
        opt_c.step()
        opt_a.step()

    def polyak():
        with torch.no_grad():
            for net, tgt in ((actor, actor_t), (critic, critic_t)):
                for p_, t_ in zip(net.parameters(), tgt.parameters()):
                    t_.mul_(0.95).add_(0.05 * p_)

    for i in range(30):
        update()
    start = time.perf_counter()
    for i in range(args.updates):
        update()
        if i % 20 == 19:
            polyak()
    ms = (time.perf_counter() - start) / args.updates * 1e3
    print(json.dumps({"framework": "pytorch", "version": torch.__version__, "batch": b,
                      "threads": args.threads, "ms_per_update": round(ms, 2)}))


if __name__ == "__main__":
    main()
