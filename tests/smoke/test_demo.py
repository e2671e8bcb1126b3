from scn.demo import DemoConfig, run_demo


def test_demo_compares_policies(tmp_path, capsys):
    cfg = DemoConfig("Pendulum-v1", ("scn-16", "linear"), total_timesteps=4096, seed=0,
                     out=str(tmp_path))
    summaries = run_demo(cfg)
    assert [s["policy"] for s in summaries] == ["scn-16", "linear"]
    assert all(s["timesteps"] == 4096 and len(s["curve"]) == 10 for s in summaries)
    out = capsys.readouterr().out
    assert "learning curve" in out and "scn-16" in out and "linear" in out
    # a second call reuses the finished runs
    again = run_demo(cfg)
    assert [s["final_reward"] for s in again] == [s["final_reward"] for s in summaries]
