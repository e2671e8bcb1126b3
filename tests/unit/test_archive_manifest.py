"""How ``scn archive`` merges the manifest of a new runs directory into the archive's."""

from scn.experiments.archive import _merge_manifests


def manifest(experiment, cells):
    return {"format": "scn-sweep", "version": 1, "experiment": experiment,
            "cells": [{"path": p, "v": v} for p, v in cells], "evaluations": []}


def test_an_archive_of_several_sets_names_them_all_in_order():
    merged = _merge_manifests(manifest("scn-vs-mlp", [("a", 1)]),
                              manifest("robustness", [("b", 1)]))
    assert merged["experiment"] == "scn-vs-mlp+robustness"
    merged = _merge_manifests(merged, manifest("scn-vs-mlp", [("c", 1)]))
    assert merged["experiment"] == "scn-vs-mlp+robustness"  # a set already named stays once
    merged = _merge_manifests(merged, manifest("ablation", []))
    assert merged["experiment"] == "scn-vs-mlp+robustness+ablation"
    assert [c["path"] for c in merged["cells"]] == ["a", "b", "c"]


def test_the_newer_entry_of_a_cell_wins_and_a_nameless_sweep_adds_no_name():
    merged = _merge_manifests(manifest("sweep", [("a", 1), ("b", 1)]),
                              manifest(None, [("b", 2)]))
    assert merged["experiment"] == "sweep"
    assert merged["cells"] == [{"path": "a", "v": 1}, {"path": "b", "v": 2}]
