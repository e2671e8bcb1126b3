"""scripts/ablation_table.py: the docs' ablation table from the CSVs the report writes."""

from scn.experiments.report.rows import AblationRow, StructureRow, write_csv

SCRIPT = "ablation_table"  # the conftest fixture ``script`` loads it


def test_rows_per_env_with_near_zero_references_marked(script, tmp_path):
    ablation = [AblationRow(env, "es", "scn-16", role, policy, seeds, final, 1.0, 0.0, 0.0)
                for env, seeds in (("Ant-v5", 3), ("Swimmer-v5", 5))
                for role, policy, final in (("scn", "scn-16", 216.4), ("linear", "linear", 61.0),
                                            ("ablation-mlp", "mlp1-16", 1073.5))]
    ablation.append(AblationRow("Swimmer-v5", "ppo", "scn-16", "scn", "scn-16", 5, 9, 0, 0, 0))
    write_csv(tmp_path / "ablation.csv", ablation)
    write_csv(tmp_path / "learned_structure.csv", [
        StructureRow("Swimmer-v5", "es", "SCN-L / Linear", "scn-16 [linear]", 5, 255.9,
                     "linear", 5, 117.1, 218.5),
        StructureRow("Swimmer-v5", "es", "SCN-N / ablation MLP", "scn-16 [nonlinear]", 5, -0.4,
                     "mlp1-16", 5, 1022.4, -0.04),
        StructureRow("Swimmer-v5", "es", "pseudo-SCN / SCN", "pseudo-scn1-16", 4, 97.0,
                     "scn-16", 4, 20.0, 485.0)])  # 20 is under 5% of the env's largest, 1022.4
    lines = script.table(tmp_path, "es")
    assert len(lines) == 4  # header, rule, Swimmer before Ant (the paper's order), no ppo row
    assert lines[2] == ("| Swimmer-v5 | 4 / 5 | 216 / 61 / 1,074 | 256 / 117 (218%) | "
                        "0 / 1,022 (0%) | 97 / 20 (-) |")
    assert lines[3] == "| Ant-v5 | 3 | 216 / 61 / 1,074 | ? | ? | ? |"
