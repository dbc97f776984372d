"""tools/stability.py (the front of softocc.validation): a --quick run writes its CSV,
markdown report and chart (and, with --docs, the docs/ copies), every sweep and method
present, nothing non-finite."""

import csv
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from softocc.validation import runs, sweeps

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("stability", ROOT / "tools" / "stability.py")
st = sys.modules.setdefault("stability", importlib.util.module_from_spec(spec))
if not hasattr(st, "main"):  # dataclasses need the module registered first
    spec.loader.exec_module(st)


def test_ranges_and_config_filter():
    xs = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    assert runs.ranges(xs, np.array([1, 1, 0, 1, 0], bool)) == "1..2, 4"
    assert runs.ranges(xs, np.zeros(5, bool)) == "none"
    assert runs.ranges(xs, np.array([0, 0, 0, 1, 1], bool)) == "4..5"
    assert all("label" in c and "method" in c for c in runs.available_configs(runs.CONFIGS))


@pytest.mark.slow
def test_quick_run_writes_csv_report_and_chart(tmp_path, monkeypatch):
    monkeypatch.setattr(st, "ROOT", tmp_path / "repo")  # --docs writes under ROOT/docs
    out = tmp_path / "out"
    st.main(["--quick", "--docs", "--out", str(out)])
    rows = list(csv.DictReader(open(out / "stability.csv")))
    keys = {s.key for s in sweeps.sweeps(quick=True)}
    labels = [c["label"] for c in runs.available_configs(runs.QUICK_CONFIGS)]
    assert {r["sweep"] for r in rows} == keys
    assert {r["method"] for r in rows} == set(labels)
    # One row per sweep point and method.
    assert len(rows) == sum(len(s.cases) for s in sweeps.sweeps(quick=True)) * len(labels)
    for r in rows:
        assert r["nonfinite"] == "0", r
        assert np.isfinite(float(r["error"])) and float(r["error"]) >= 0, r
    # The documented failures show up as failures (lq outside its cone), and what was fixed
    # does not: a light whose centre is under the receivers' plane while part of it is
    # above is counted by every ratio method.
    fails = {(r["sweep"], float(r["x"]), r["method"]): r["fails"] == "True" for r in rows}
    lq = next(lab for lab in labels if lab.startswith("lq "))
    assert fails[("cone", 88.0, lq)] and not fails[("cone", 30.0, "hq R=8")]
    assert not any(fails[("cut", -0.1, lab)] for lab in labels if "weighted" not in lab)
    text = (out / "stability.md").read_text()
    for s in sweeps.sweeps(quick=True):
        assert f"## {s.title}" in text
    assert "| method | worst error where valid |" in text and "camera moving" in text
    assert (out / "stability.png").stat().st_size > 20_000
    assert (tmp_path / "repo" / "docs" / "stability.md").read_text() == text
    assert (tmp_path / "repo" / "docs" / "stability.png").stat().st_size > 20_000
