"""scripts/es_first_generation.py: the first generation's numbers against the run's, per policy."""

import gzip
import json
from pathlib import Path

SCRIPT = "es_first_generation"  # the conftest fixture ``script`` loads it


def write_run(root: Path, policy: str, seed: int, rows: list[tuple], algo: str = "es",
              archived: bool = False) -> None:
    d = root / "Ant-v5" / algo / policy / f"seed-{seed}"
    d.mkdir(parents=True)
    (d / "summary.json").write_text(json.dumps({"env_id": "Ant-v5", "algo": algo,
                                                "policy": policy, "seed": seed}))
    text = "generation,timesteps,episodes,pop_return_mean,theta_return\n" + "".join(
        ",".join(str(v) for v in row) + "\n" for row in rows)
    if archived:
        (d / "progress.csv.gz").write_bytes(gzip.compress(text.encode()))
    else:
        (d / "progress.csv").write_text(text)


def test_first_generation_against_the_whole_run_mean_over_seeds_once_each(script, tmp_path,
                                                                       capsys):
    runs, archive = tmp_path / "runs", tmp_path / "archive"
    write_run(runs, "scn-16", 1, [(1, 6000, 60, -100.0, 900.0), (2, 9000, 120, -50.0, 5.0)])
    write_run(archive, "scn-16", 1, [(1, 6000, 60, -100.0, 900.0), (2, 9000, 120, -50.0, 5.0)],
              archived=True)                      # the same run, archived: counted once
    write_run(archive, "scn-16", 2, [(1, 12000, 60, 300.0, 980.0), (2, 30000, 120, 10.0, 1.0)],
              archived=True)
    write_run(runs, "mlp-64", 1, [])              # logged no generation: left out
    write_run(runs, "scn-16", 3, [(1, 1, 1, 1.0, 1.0)], algo="ppo")  # not ES: left out
    script.main([str(runs), str(archive)])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3
    # generation 1: returns -100 and 300, 100 and 200 steps per episode; whole run 75 and 250
    assert lines[2] == "| Ant-v5 | scn-16 | 1,2 | 100 | 150 | 162 | 940 / 3 |"
