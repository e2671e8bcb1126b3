from scn.demo import DemoConfig, run_demo


def test_demo_runs_and_improves(capsys):
    curve = run_demo(DemoConfig(generations=3, pairs=4, seed=1))
    assert [row["generation"] for row in curve] == [1, 2, 3]
    assert all(row["timesteps"] > 0 for row in curve)
    assert curve[-1]["timesteps"] > curve[0]["timesteps"]
    out = capsys.readouterr().out
    assert "ES scn-16 on CartPole-v1" in out and "done:" in out
