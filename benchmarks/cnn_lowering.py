"""Nature CNN forward+backward at minibatch 256: our GEMM lowering vs lax.conv (vs PyTorch).

Run: python benchmarks/cnn_lowering.py [--batch 256] [--repeats 10] [--torch PYTHON]

Times one Adam-free gradient step of Baselines' CnnPolicy loss shape (Nature CNN trunk + fc 512 +
a 6-way head, a sum-of-outputs loss) for each convolution method of ``scn.policies.conv``
(``patches``: space-to-depth + patches + one GEMM per layer; ``s2d-conv``: space-to-depth, then
lax.conv at stride 1; ``xla``: lax.conv_general_dilated as Flax nn.Conv runs it), side by side in
one process, and prints ms per step and the ratio to ``xla``. ``--torch PYTHON`` also runs the
same network in PyTorch with that interpreter (a separate venv with torch; never the product's),
at ``torch.get_num_threads()`` = the CPU count, and prints its ratio too. Also the forward alone
at batch 8 (one rollout step of 8 envs).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from scn.policies.modules import NatureCNN

TORCH_SCRIPT = r"""
import json, sys, time, torch, torch.nn as nn
batch, repeats = int(sys.argv[1]), int(sys.argv[2])
net = nn.Sequential(nn.Conv2d(4, 32, 8, 4), nn.ReLU(), nn.Conv2d(32, 64, 4, 2), nn.ReLU(),
                    nn.Conv2d(64, 64, 3, 1), nn.ReLU(), nn.Flatten(), nn.Linear(3136, 512),
                    nn.ReLU(), nn.Linear(512, 6))
def timed(b, grad):
    x = torch.randint(0, 256, (b, 4, 84, 84), dtype=torch.uint8)
    def once():
        if grad:
            net.zero_grad(); net(x.float() / 255.0).sum().backward()
        else:
            with torch.no_grad(): net(x.float() / 255.0)
    for _ in range(3): once()
    t = time.perf_counter()
    for _ in range(repeats): once()
    return (time.perf_counter() - t) / repeats * 1e3
print(json.dumps({"train": timed(batch, True), "forward8": timed(8, False),
                  "threads": torch.get_num_threads()}))
"""


class Net(nn.Module):
    method: str

    @nn.compact
    def __call__(self, x):
        h = NatureCNN(channels_first=False, method=self.method)(x)
        h = nn.relu(nn.Dense(512)(h))
        return nn.Dense(6)(h)


def time_method(method: str, batch: int, repeats: int) -> dict[str, float]:
    net = Net(method)
    x = jax.random.randint(jax.random.key(0), (batch, 84, 84, 4), 0, 256).astype(jnp.uint8)
    params = net.init(jax.random.key(1), x[:1])
    grad = jax.jit(jax.grad(lambda p, x: net.apply(p, x).sum()))
    fwd = jax.jit(net.apply)
    x8 = x[:8]

    def run(f, *args):
        for _ in range(3):
            jax.block_until_ready(f(*args))
        t = time.perf_counter()
        for _ in range(repeats):
            jax.block_until_ready(f(*args))
        return (time.perf_counter() - t) / repeats * 1e3

    return {"train": run(grad, params, x), "forward8": run(fwd, params, x8)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--methods", default="patches,s2d-conv,xla")
    ap.add_argument("--torch", default=None, help="a Python interpreter that has torch")
    args = ap.parse_args()
    flops = 2 * 3 * args.batch * (400 * 256 * 32 + 81 * 512 * 64 + 49 * 576 * 64 + 3136 * 512)
    print(f"Nature CNN + fc512, batch {args.batch}, fwd+bwd (~{flops / 1e9:.1f} GFLOP), "
          f"{os.cpu_count()} CPUs, jax {jax.__version__} on {jax.default_backend()}")
    results = {m: time_method(m, args.batch, args.repeats) for m in args.methods.split(",")}
    if args.torch:
        out = subprocess.run([args.torch, "-c", TORCH_SCRIPT, str(args.batch), str(args.repeats)],
                             capture_output=True, text=True, check=True)
        results["torch"] = json.loads(out.stdout)
    base = results.get("xla")
    for name, r in results.items():
        line = (f"{name:>9}: train step {r['train']:8.1f} ms ({flops / r['train'] / 1e6:5.1f} "
                f"GFLOP/s), forward of 8 {r['forward8']:6.2f} ms")
        if base is not None:
            line += (f"; xla/this: train {base['train'] / r['train']:.2f}x, "
                     f"forward {base['forward8'] / r['forward8']:.2f}x")
        print(line)
    if "torch" in results:
        for m in results:
            if m != "torch":
                r = results[m]
                print(f"torch/{m}: train {results['torch']['train'] / r['train']:.2f}x, forward "
                      f"{results['torch']['forward8'] / r['forward8']:.2f}x (>1: {m} is faster)")
    np.set_printoptions()
    sys.stdout.flush()


if __name__ == "__main__":
    main()
