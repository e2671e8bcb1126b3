"""``scn report --html`` on committed results archives, opened in headless Chromium: no console
error, no request leaving the file system, a chart per task, a row per run, sortable tables,
Table 1 with its intervals, the axis switches, and a screenshot that is not blank."""

from __future__ import annotations

import base64
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from scn.cli import main
from scn.experiments.report import write_report

RESULTS = Path(__file__).parents[2] / "results"


def _data(page: Path) -> dict:
    """The JSON the page is made from."""
    text = page.read_text()
    blob = re.search(r'<script id="scn-data" type="application/json">(.*?)</script>', text, re.S)
    return json.loads(blob.group(1))


def _not_blank(png: bytes) -> None:
    shot = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    assert shot.shape[0] > 500 and shot.shape[1] > 1000
    assert shot.std() > 15 and len(np.unique(shot.reshape(-1, 3), axis=0)) > 200


def _check_page(open_page, html: Path, tmp_path: Path) -> dict:
    """Everything a reader does with the page, checked; returns the page's data."""
    data = _data(html)
    algo = "ppo" if "ppo" in data["curves"] else next(iter(data["curves"]))
    envs = len(data["curves"][algo])
    page = open_page(html.resolve().as_uri())
    page.wait_for("window.scnReport && window.scnReport.ready")
    charts = "document.querySelectorAll('#curve-charts .js-plotly-plot')"
    assert page.evaluate(f"{charts}.length") == envs
    traces = page.evaluate(f"Array.from({charts}).map(d => d.data.length)")
    assert min(traces) >= 2  # a mean and a band at least, per policy shown
    assert page.evaluate("document.querySelectorAll('#curve-charts .main-svg').length") >= envs
    shot = base64.b64decode(page.call("Page.captureScreenshot", format="png")["data"])
    (tmp_path / "curves.png").write_bytes(shot)
    _not_blank(shot)

    # wall-time axis and log scale redraw every chart
    page.evaluate("document.querySelector('input[name=x][value=wall]').click()")
    page.evaluate("document.querySelector('input[name=y][value=log]').click()")
    assert page.evaluate(f"{charts}[0].layout.xaxis.title.text") == "wall time (h)"
    assert page.evaluate(f"{charts}[0].layout.yaxis.type") == "log"
    # a seed switched off leaves its curves out
    before = page.evaluate(f"{charts}[0].data.length")
    page.evaluate("document.querySelector('#seed-toggles input').click()")
    assert page.evaluate(f"{charts}[0].data.length") < before
    # every algo's charts
    for other in data["curves"]:
        page.evaluate(f"(s => {{ s.value = '{other}'; s.dispatchEvent(new Event('change')); }})"
                      "(document.getElementById('algo'))")
        assert page.evaluate(f"{charts}.length") == len(data["curves"][other])

    # the runs: a row each, links to config.json that resolve, sortable
    page.evaluate("document.getElementById('nav-runs').click()")
    rows = "document.querySelectorAll('#runs-table tbody tr')"
    assert page.evaluate(f"{rows}.length") == len(data["runs"]["rows"])
    href = page.evaluate("document.querySelector('#runs-table tbody a').getAttribute('href')")
    assert (html.parent / href).resolve().name == "config.json"
    assert (html.parent / href).resolve().is_file()
    final = data["runs"]["columns"].index("final")
    page.evaluate(f"document.querySelectorAll('#runs-table th')[{final}].click()")
    first = page.evaluate(f"{rows}[0].children[{final}].textContent")
    lowest = min(r[final] for r in data["runs"]["rows"] if r[final] is not None)
    assert float(first.replace(",", "")) == pytest.approx(lowest, rel=1e-2, abs=0.1)

    # Table 1: section 2's rows with their intervals and p-values, and the interval chart
    page.evaluate("document.getElementById('nav-table1').click()")
    vs = data["tables"]["scn_vs_mlp"]
    assert page.evaluate("document.querySelectorAll('#table1-table tbody tr').length") == \
        len(vs["rows"])
    cell = page.evaluate("document.querySelector('#table1-table tbody tr').textContent")
    assert re.search(r"\[-?[\d.,]+, -?[\d.,]+\]", cell)  # an interval
    assert page.evaluate("document.querySelectorAll('#view-table1 .js-plotly-plot').length") == 1
    for view in ("table2", "table3", "tables"):
        page.evaluate(f"document.getElementById('nav-{view}').click()")
    assert page.evaluate("document.querySelectorAll('#view-tables table').length") == \
        len(data["tables"])

    assert page.errors() == []
    assert all(u.startswith(("file:", "data:", "about:")) for u in page.requests()), \
        page.requests()
    return data


def test_the_page_of_an_archive_works_in_chromium(chromium, tmp_path):
    out = tmp_path / "report"
    write_report(RESULTS / "roboschool-ppo-1m", out, page=True)
    assert (out / "plotly.min.js").stat().st_size > 1_000_000  # the offline bundle, shipped
    data = _check_page(chromium, out / "report.html", tmp_path)
    assert len(data["runs"]["rows"]) == 8
    assert set(data["curves"]["ppo"]) == {"HopperBulletEnv-v0",
                                          "scn/AtlasForwardWalkBulletEnv-v0"}
    seeds = data["curves"]["ppo"]["HopperBulletEnv-v0"]["policies"]["scn-16"]["seeds"]
    assert [s["seed"] for s in seeds] == [1, 2] and all(len(s["wall"]) == 100 for s in seeds)
    vs = data["tables"]["scn_vs_mlp"]["columns"]
    assert {"final_diff_low", "final_diff_high", "final_p", "curve_p"} <= set(vs)


def test_the_page_of_a_broken_sweep_works_too(chromium, tmp_path):
    """test_report's runs directory: corrupt, failed, unfinished and missing runs, no
    progress.csv (so no wall times), evaluations: the page still loads without an error."""
    from test_report import build_runs_dir

    runs = build_runs_dir(tmp_path / "runs")
    write_report(runs, tmp_path / "report", page=True)
    data = _check_page(chromium, tmp_path / "report" / "report.html", tmp_path)
    statuses = {r[data["runs"]["columns"].index("status")] for r in data["runs"]["rows"]}
    assert statuses == {"finished", "incomplete", "failed"}
    assert {"robustness", "ablation", "aggregates"} <= set(data["tables"])


def test_without_html_no_page_and_a_stale_one_is_removed(tmp_path):
    out = tmp_path / "report"
    write_report(RESULTS / "roboschool-ppo-1m", out, page=True)
    write_report(RESULTS / "roboschool-ppo-1m", out)
    assert not (out / "report.html").exists() and not (out / "plotly.min.js").exists()


@pytest.mark.slow
def test_the_page_of_the_scn_vs_mlp_archive(chromium, tmp_path, capsys):
    """The committed archive of experiment set 1 (535 runs, four algos): ``scn report --html``."""
    out = tmp_path / "report"
    main(["report", str(RESULTS / "scn-vs-mlp"), "--out", str(out), "--html"])
    assert "report.html" in capsys.readouterr().out
    data = _check_page(chromium, out / "report.html", tmp_path)
    assert len(data["runs"]["rows"]) == 535 and len(data["curves"]["ppo"]) == 6
    assert set(data["curves"]) == {"acktr", "es", "es-theta", "ppo"}
