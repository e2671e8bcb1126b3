"""scripts/size_sweep_table.py: Table 1's size sweep per seed, and beside the paper's Table 1."""

import json

SCRIPT = "size_sweep_table"  # the conftest fixture ``script`` loads it


def _run(root, env, policy, seed, returns, algo="ppo"):
    run = root / env / algo / policy / f"seed-{seed}"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(
        {"algo": algo, "env_id": env, "policy": policy, "seed": seed}))
    (run / "episodes.csv").write_text("timesteps,return\n" + "".join(
        f"{1000 * (i + 1)},{r}\n" for i, r in enumerate(returns)))
    (run / "progress.csv").write_text(f"timesteps\n{1000 * len(returns)}\n")
    (run / "summary.json").write_text(json.dumps({"status": "finished"}))


def _grid(root):
    for seed, shift in ((1, 0.0), (2, 100.0), (3, 1000.0)):
        _run(root, "Hopper-v5", "mlp-64", seed, [0.0] * 100 + [200.0 + shift] * 100)
        _run(root, "Hopper-v5", "scn-8", seed, [300.0 + shift] * 100)
        _run(root, "HalfCheetah-v5", "scn-16", seed, [50.0 + shift] * 100)
    _run(root, "Hopper-v5", "linear", 1, [5.0] * 100)  # not a size of the sweep
    _run(root, "Hopper-v5", "mlp1-16", 1, [5.0] * 100)  # an explicit depth: not a size either
    _run(root, "Hopper-v4", "scn-8", 1, [5.0] * 100)  # not one of the v5 tasks
    _run(root, "Hopper-v5", "scn-8", 4, [9.0] * 100, algo="es")  # not PPO


def test_per_seed_table_of_every_ppo_cell(script, tmp_path, capsys):
    _grid(tmp_path)
    script.main(str(tmp_path), {1, 2})
    lines = capsys.readouterr().out.splitlines()
    assert "| Hopper-v5 | mlp-64 | 1:200 / 2:300 | 250 | 125 |" in lines
    assert "| Hopper-v5 | linear | 1:5 | 5 | 5 |" in lines
    assert not any("1100" in line or " es " in line for line in lines)


def test_table1_lists_the_sizes_in_the_papers_order_beside_its_numbers(script, tmp_path, capsys):
    _grid(tmp_path)
    script.table1(str(tmp_path), {1, 2, 3})
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("| task | policy | final, seeds 1 / 2 / 3 | mean final |")
    assert lines[2:] == [
        "| HalfCheetah-v5 | scn-16 | 50 / 150 / 1050 | 417 | 417 | 3310 / 2148 |",
        "| Hopper-v5 | scn-8 | 300 / 400 / 1300 | 667 | 667 | 2479 / 1936 |",
        "| Hopper-v5 | mlp-64 | 200 / 300 / 1200 | 567 | 283 | 2619 / 1977 |",
    ]


def test_another_trainers_runs(script, tmp_path, capsys):
    _grid(tmp_path)
    script.main(str(tmp_path), None, algo="es")
    assert capsys.readouterr().out.splitlines()[2:] == ["| Hopper-v5 | scn-8 | 4:9 | 9 | 9 |"]


def test_bad_arguments_exit_2_with_one_line(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / f"{SCRIPT}.py"
    for args, says in ((["1,x"], "seeds are integers"),
                       (["--table1", "--algo", "es"], "leave out --algo")):
        done = subprocess.run([sys.executable, str(path), str(tmp_path), *args],
                              capture_output=True, text=True)
        assert done.returncode == 2 and says in done.stderr.splitlines()[-1]
