"""What shipping a run through Ray costs next to training it (``--executor ray --ray-files ship``).

Run: .venv/bin/python benchmarks/ray_shipping.py [--scale 1] [--checkpoint-every 10]

Each row is one real run trained by a sweep with the Ray executor on a local Ray instance, its
files shipped back at every checkpoint exactly as on a cluster without a shared disk (the
transfer itself is local here: on a cluster add the network time of the bytes shown). Rows: PPO
on HalfCheetah-v5 (the trainer's defaults: 2048 steps per iteration), ES on Hopper-v5 (population
60) and PPO on scn/Merge-v1 with the JAX backend and the driving set's settings, each with a
checkpoint every ``--checkpoint-every`` iterations (the sweeps' default, 10). Columns: training
wall time (``summary.json``), shipments, bytes shipped (archives and output), seconds the node
spent packing them (on the node, beside the training process) and the driver installing them
(on the driver's machine, while the node trains on), each as a share of the training time.
Prints a markdown table for docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from scn.experiments.sets import DRIVING_PPO
from scn.experiments.sweep import Cell, RayExecutor, Sweep, run_sweep
from scn.trainers.es import ESConfig
from scn.trainers.ppo import PPOConfig


def cells(scale: int, every: int) -> list[tuple[str, Cell]]:
    return [
        ("PPO HalfCheetah-v5 scn-16", Cell("ppo", "HalfCheetah-v5", "scn-16", 1, 2048 * 40 * scale,
                                           PPOConfig(), every)),
        ("ES Hopper-v5 scn-16, population 60", Cell("es", "Hopper-v5", "scn-16", 1,
                                                    120_000 * scale, ESConfig(population=60),
                                                    every)),
        ("PPO scn/Merge-v1 (jax) scn-16", Cell("ppo", "scn/Merge-v1", "scn-16", 1,
                                               256 * 32 * 50 * scale, DRIVING_PPO, every,
                                               backend="jax")),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=int, default=1, help="multiply every budget")
    ap.add_argument("--checkpoint-every", type=int, default=10)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, cell in cells(args.scale, args.checkpoint_every):
            ex = RayExecutor(workers=1, files="ship")
            start = time.time()
            result = run_sweep(Sweep("bench", (cell,)), Path(tmp) / "runs", ex, lambda _: None)
            sweep_s = time.time() - start
            assert result.ok, result.failed
            summary = json.loads((Path(tmp) / "runs" / cell.run_dir / "summary.json").read_text())
            t = ex.traffic[cell.run_dir]
            wall = summary["wall_time_s"]
            size = sum(p.stat().st_size for p in (Path(tmp) / "runs" / cell.run_dir).rglob("*")
                       if p.is_file())
            rows.append(f"| {label} | {summary['timesteps']} | {wall:.1f} | {sweep_s:.1f} | "
                        f"{t.shipments} | {t.bytes / 1e6:.2f} | {size / 1e6:.2f} | "
                        f"{t.pack_s:.2f} ({100 * t.pack_s / wall:.1f}%) | "
                        f"{t.install_s:.2f} ({100 * t.install_s / wall:.1f}%) |")
    print("| run | env steps | training wall (s) | sweep wall (s) | shipments | MB shipped | "
          "run dir MB | node: pack (s, share) | driver: install (s, share) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
