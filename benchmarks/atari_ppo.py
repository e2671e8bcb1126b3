"""PPO on Breakout with 8 envs: our steps/s and its split, against CleanRL's PPO Atari recipe in
PyTorch on the same envs, side by side.

Run: python benchmarks/atari_ppo.py [--iterations 3] [--policy cnn-mlp-512]
         [--torch /work/venv-torch/bin/python]

Ours: ``PPOLearner`` with ``ATARI_PPO`` (8 envs x 128 steps, 4 minibatches x 4 epochs) on
``BreakoutNoFrameskip-v4`` (``scn.envs.atari.AtariEnvs``), timed per iteration after one warm-up
iteration (compilation): env steps, the rollout's policy forward (+ sampling), the update.

``--torch PYTHON``: the same loop in PyTorch with CleanRL's ``ppo_atari.py`` recipe (the Nature
CNN + fc 512 trunk shared by a policy and a value head, Adam 2.5e-4 eps 1e-5, clip 0.1, entropy
0.01, value 0.5 with clipping, grad norm 0.5, 4 x 4 minibatch epochs, GAE 0.95), written here
from those settings, on the same ``AtariEnvs`` (so only the learner differs), in that
interpreter (a venv with torch, never the product's; our package and the envs come from this
interpreter's site-packages), ``torch.set_num_threads(os.cpu_count())``. Prints both rates and
the ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ENV = "BreakoutNoFrameskip-v4"
NUM_ENVS, NUM_STEPS, MINIBATCHES, EPOCHS = 8, 128, 4, 4


def ours(iterations: int, policy: str) -> dict[str, float]:
    import jax
    import numpy as np

    from scn.trainers import RunSpec
    from scn.trainers.ppo import ATARI_PPO, PPOLearner, epoch_permutations

    run = RunSpec(ENV, policy, 0, ATARI_PPO.batch_size * (iterations + 1), "gymnasium", 10)
    learner = PPOLearner(run, ATARI_PPO)
    collector = learner.collector
    envs, agent = collector.envs, collector.agent
    spent = {"env": 0.0, "forward": 0.0}
    env_step, act = envs.step, agent.act

    def timed(name, fn):
        def call(*a):
            t = time.perf_counter()
            out = fn(*a)
            spent[name] += time.perf_counter() - t
            return out
        return call

    envs.step, agent.act = timed("env", env_step), timed("forward", act)
    learner.start()
    totals = {"env": 0.0, "forward": 0.0, "collect": 0.0, "update": 0.0}
    for it in range(iterations + 1):
        spent.update(env=0.0, forward=0.0)
        t0 = time.perf_counter()
        batch, _ = collector.collect(learner.state.params["policy"])
        t1 = time.perf_counter()
        state, metrics = learner.update(learner.state, batch,
                                        epoch_permutations(ATARI_PPO, 0, it),
                                        np.float32(ATARI_PPO.clip_coef))
        jax.block_until_ready(metrics)
        learner.state = state
        t2 = time.perf_counter()
        if it > 0:  # the first iteration compiles
            for k, v in (("env", spent["env"]), ("forward", spent["forward"]),
                         ("collect", t1 - t0), ("update", t2 - t1)):
                totals[k] += v
    learner.close()
    return {k: v / iterations for k, v in totals.items()}


TORCH = r'''
import json, os, sys, time
import numpy as np
import torch
import torch.nn as nn
from scn.envs.atari import AtariEnvs

iterations, N, T, MB, EPOCHS = (int(a) for a in sys.argv[1:6])
torch.set_num_threads(os.cpu_count())
torch.manual_seed(0)


def layer(m, gain):
    nn.init.orthogonal_(m.weight, gain)
    nn.init.zeros_(m.bias)
    return m


class Agent(nn.Module):
    def __init__(self, n):
        super().__init__()
        g = 2 ** 0.5
        self.trunk = nn.Sequential(layer(nn.Conv2d(4, 32, 8, 4), g), nn.ReLU(),
                                   layer(nn.Conv2d(32, 64, 4, 2), g), nn.ReLU(),
                                   layer(nn.Conv2d(64, 64, 3, 1), g), nn.ReLU(), nn.Flatten(),
                                   layer(nn.Linear(3136, 512), g), nn.ReLU())
        self.pi, self.v = layer(nn.Linear(512, n), 0.01), layer(nn.Linear(512, 1), 1.0)

    def forward(self, x):
        h = self.trunk(x.float() / 255.0)
        return self.pi(h), self.v(h).squeeze(-1)


envs = AtariEnvs("BreakoutNoFrameskip-v4", N, 0)
agent = Agent(envs.action_space.n)
opt = torch.optim.Adam(agent.parameters(), lr=2.5e-4, eps=1e-5)
obs = torch.as_tensor(envs.reset())
B, mb = N * T, N * T // MB
totals = {"env": 0.0, "forward": 0.0, "collect": 0.0, "update": 0.0}
for it in range(iterations + 1):
    spent = {"env": 0.0, "forward": 0.0}
    t0 = time.perf_counter()
    O = torch.zeros((T, N, 4, 84, 84), dtype=torch.uint8)
    A, LP, V = torch.zeros((T, N), dtype=torch.long), torch.zeros((T, N)), torch.zeros((T, N))
    R, D = torch.zeros((T, N)), torch.zeros((T, N))
    for t in range(T):
        O[t] = obs
        f0 = time.perf_counter()
        with torch.no_grad():
            logits, v = agent(obs)
            dist = torch.distributions.Categorical(logits=logits)
            a = dist.sample()
        A[t], LP[t], V[t] = a, dist.log_prob(a), v
        f1 = time.perf_counter()
        o, r, d, _ = envs.step(a.numpy())
        spent["forward"] += f1 - f0
        spent["env"] += time.perf_counter() - f1
        obs = torch.as_tensor(o.copy())
        R[t], D[t] = torch.as_tensor(r), torch.as_tensor(d.astype(np.float32))
    with torch.no_grad():
        next_v = agent(obs)[1]
    adv = torch.zeros((T, N))
    last = torch.zeros(N)
    for t in reversed(range(T)):
        nv = next_v if t == T - 1 else V[t + 1]
        nd = 1.0 - D[t]
        delta = R[t] + 0.99 * nv * nd - V[t]
        last = delta + 0.99 * 0.95 * nd * last
        adv[t] = last
    ret = adv + V
    t1 = time.perf_counter()
    fO, fA, fLP, fV = O.reshape(B, 4, 84, 84), A.reshape(B), LP.reshape(B), V.reshape(B)
    fAdv, fR = adv.reshape(B), ret.reshape(B)
    for g in opt.param_groups:
        g["lr"] = 2.5e-4 * (1 - it / (iterations + 1))
    for _ in range(EPOCHS):
        perm = torch.randperm(B)
        for k in range(MB):
            i = perm[k * mb:(k + 1) * mb]
            logits, v = agent(fO[i])
            dist = torch.distributions.Categorical(logits=logits)
            ratio = (dist.log_prob(fA[i]) - fLP[i]).exp()
            a_ = fAdv[i]
            a_ = (a_ - a_.mean()) / (a_.std() + 1e-8)
            pg = torch.max(-a_ * ratio, -a_ * ratio.clamp(0.9, 1.1)).mean()
            vc = fV[i] + (v - fV[i]).clamp(-0.1, 0.1)
            vl = 0.5 * torch.max((v - fR[i]) ** 2, (vc - fR[i]) ** 2).mean()
            loss = pg - 0.01 * dist.entropy().mean() + 0.5 * vl
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
            opt.step()
    t2 = time.perf_counter()
    if it > 0:
        for key, val in (("env", spent["env"]), ("forward", spent["forward"]),
                         ("collect", t1 - t0), ("update", t2 - t1)):
            totals[key] += val
envs.close()
print(json.dumps({k: v / iterations for k, v in totals.items()}))
'''


def torch_recipe(python: str, iterations: int) -> dict[str, float]:
    here = sys.path[:]  # our package and the envs: this interpreter's paths after torch's own
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(Path(__file__).resolve().parents[1] / "src"),
         *[p for p in here if p.endswith("site-packages")]])}
    # the torch venv's own site-packages must win for torch and numpy: put them first
    site = subprocess.run([python, "-c", "import site; print(site.getsitepackages()[0])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    env["PYTHONPATH"] = site + os.pathsep + env["PYTHONPATH"]
    out = subprocess.run([python, "-c", TORCH, str(iterations), str(NUM_ENVS), str(NUM_STEPS),
                          str(MINIBATCHES), str(EPOCHS)], capture_output=True, text=True,
                         env=env, check=False)
    if out.returncode:
        raise SystemExit(f"the torch run failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def show(name: str, r: dict[str, float]) -> float:
    batch = NUM_ENVS * NUM_STEPS
    total = r["collect"] + r["update"]
    print(f"{name:>10}: {batch / total:6.1f} steps/s; per iteration {total:6.2f} s = env "
          f"{r['env']:5.2f} + rollout forward {r['forward']:5.2f} + other collection "
          f"{r['collect'] - r['env'] - r['forward']:5.2f} + update {r['update']:5.2f}")
    return batch / total


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=3, help="timed, after one warm-up")
    ap.add_argument("--policy", default="cnn-mlp-512")
    ap.add_argument("--torch", default=None, help="a Python interpreter that has torch")
    args = ap.parse_args()
    print(f"PPO on {ENV}, {NUM_ENVS} envs x {NUM_STEPS} steps, {MINIBATCHES} minibatches x "
          f"{EPOCHS} epochs, {os.cpu_count()} CPUs")
    mine = show(f"scn {args.policy}", ours(args.iterations, args.policy))
    if args.torch:
        theirs = show("torch", torch_recipe(args.torch, args.iterations))
        print(f"scn / torch: {mine / theirs:.2f}x")


if __name__ == "__main__":
    main()
