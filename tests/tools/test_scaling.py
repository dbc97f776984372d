"""tools/scaling.py: the exponent fit, the scenes it builds, and a quick run's outputs."""

import csv
from pathlib import Path

import numpy as np

from tests.helpers import load_tool

ROOT = Path(__file__).resolve().parents[2]
scaling = load_tool("scaling")


def test_exponent_of_a_power_law():
    sizes = [10, 100, 1000]
    overall, tail = scaling.exponent(sizes, [2e-3 * s ** 1.5 for s in sizes])
    assert np.isclose(overall, 1.5) and np.isclose(tail, 1.5)


def test_sweep_scenes_have_the_sizes_they_claim():
    assert scaling.floor_scene(10_000).objects[0].positions.shape[0] == 100 ** 2
    canopy = scaling.canopy_scene(3)
    assert sum(len(o.triangles) for o in canopy.objects[1:]) == 16 * 20 * 4 ** 3
    assert len(scaling.lights_scene(5).lights) == 5


def test_quick_run_writes_the_table(tmp_path):
    rows = scaling.main(["--quick", "--out", str(tmp_path)])
    got = list(csv.DictReader(open(tmp_path / "scaling.csv")))
    assert [r["sweep"] for r in got] == [r["sweep"] for r in rows] and len(got) == 8
    by = {}
    for r in rows:
        by.setdefault(r["sweep"], []).append(r)
    assert by["vertices"][1]["vertices"] > by["vertices"][0]["vertices"]
    assert by["occluder triangles"][1]["triangles"] > by["occluder triangles"][0]["triangles"]
    # Only the floor is sampled in the triangle sweep: the same vertices at both sizes.
    assert by["occluder triangles"][0]["vertices"] == by["occluder triangles"][1]["vertices"]
    assert by["lights"][1]["jobs"] > by["lights"][0]["jobs"]
    # The executor's counters: every occluder draw of a job is made or culled, and the
    # light draws (two queries per job at least) are among the made ones.
    for r in rows:
        assert r["draws_made"] + r["draws_culled"] >= r["occluder_draws"]
        assert r["draws_made"] >= r["queries"]
    md = (tmp_path / "scaling.md").read_text()
    assert md.count("### ") == 4 and "time ~ lights^" in md
